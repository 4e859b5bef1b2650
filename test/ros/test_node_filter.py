"""filter_node / ekf_node / ukf_node in process (fresh Context each): parameters, semantics,
diagnostics.

The oracle is the offline LandmarkTracker fed the same float32 measurements: the node must publish
exactly what it computes (docs/DESIGN.md › Message semantics).
"""

from __future__ import annotations

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import ParameterType
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from ros_env import spin_until
from sensor_msgs.msg import PointCloud2, PointField
from std_srvs.srv import Trigger

from face_filter.core.filters import make_filter
from face_filter.core.filters.models import FilterConfig
from face_filter.core.tracker import LandmarkTracker
from face_filter.io.pointcloud import cloud_to_points, landmarks_to_cloud
from face_filter.nodes.common import StartupError, landmark_qos
from face_filter.nodes.filter_node import FilterNode

N = 54
T0_NS = 1_700_000_000_000_000_000
FRAME_NS = 33_333_333
OUTPUT_FIELDS = ("x", "y", "z", "var_x", "var_y", "var_z")


def landmarks(k: int) -> np.ndarray:
    """Frame k of a smooth, noisy landmark cloud around 0.5 m, as float32-exact float64 (m)."""
    rng = np.random.default_rng(k)
    base = np.random.default_rng(1234).normal(scale=0.05, size=(N, 3)) + [0.0, 0.0, 0.5]
    return (
        (base + 0.002 * k + rng.normal(scale=0.001, size=(N, 3))).astype(np.float32).astype(float)
    )


def stamp(k: float) -> int:
    return T0_NS + int(round(k * FRAME_NS))


class Oracle:
    """The offline tracker the node must agree with."""

    def __init__(self, kind: str = "ukf", config: FilterConfig = FilterConfig()) -> None:
        self.tracker = LandmarkTracker(make_filter(kind, config, N))

    def process(self, z: np.ndarray, stamp_ns: int) -> np.ndarray | None:
        """(N, 6) float32 output (positions, variances) the node publishes, or None if dropped."""
        outcome = self.tracker.process(z, stamp_ns)
        if not outcome.has_estimate:
            return None
        filt = self.tracker.filter
        return np.hstack([filt.positions, filt.position_variances]).astype(np.float32)


class Harness:
    """A FilterNode and a test node publishing measurements and collecting its outputs."""

    def __init__(self, context, preset: str | None = "ukf", **params: object) -> None:
        overrides = [Parameter("diagnostics_period_s", value=0.1)]
        overrides += [
            Parameter(name.replace("__", "."), value=value) for name, value in params.items()
        ]
        name = f"{preset}_node" if preset else "filter_node"
        self.node = FilterNode(preset, name, context=context, parameter_overrides=overrides)
        self.client = Node("filter_test_client", context=context)
        qos = landmark_qos("reliable", 100)
        self.pub = self.client.create_publisher(PointCloud2, "landmarks/measured", qos)
        self.estimates: list[PointCloud2] = []
        self.diagnostics: list[DiagnosticStatus] = []
        self.client.create_subscription(
            PointCloud2, "landmarks/filtered", self.estimates.append, qos
        )
        self.client.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.client)
        spin_until(
            self.executor,
            lambda: (
                self.pub.get_subscription_count() >= 1
                and self.node.estimate_pub.get_subscription_count() >= 1
            ),
            what="matching",
        )

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        self.diagnostics += [
            s for s in msg.status if s.name.startswith(self.node.get_fully_qualified_name())
        ]

    def send(self, msg: PointCloud2) -> None:
        self.pub.publish(msg)

    def send_points(
        self, z: np.ndarray, stamp_ns: int, frame_id: str = "camera_optical_frame"
    ) -> None:
        self.send(landmarks_to_cloud(z, stamp_ns, frame_id))

    def wait_estimates(self, count: int) -> list[PointCloud2]:
        spin_until(self.executor, lambda: len(self.estimates) >= count, what=f"{count} estimates")
        return self.estimates

    def output(self, index: int) -> np.ndarray:
        return cloud_to_points(self.wait_estimates(index + 1)[index], OUTPUT_FIELDS).astype(
            np.float32
        )

    def wait_diagnostics(self, received: int) -> dict[str, str]:
        """The first diagnostics status whose 'received' count reached ``received``."""

        def values(status: DiagnosticStatus) -> dict[str, str]:
            return {kv.key: kv.value for kv in status.values}

        spin_until(
            self.executor,
            lambda: any(int(values(s)["received"]) >= received for s in self.diagnostics),
            what=f"diagnostics with received >= {received}",
        )
        status = next(s for s in self.diagnostics if int(values(s)["received"]) >= received)
        return {"level": status.level, "message": status.message, **values(status)}

    def call(self, future):
        spin_until(self.executor, future.done, what="service response")
        return future.result()


@pytest.fixture
def harness(ros_context):
    return lambda preset="ukf", **params: Harness(ros_context, preset, **params)


# -- semantics ------------------------------------------------------------------------------------


@pytest.mark.parametrize("preset", ["ekf", "ukf"])
def test_first_message_published_as_is_with_its_header(harness, preset):
    h = harness(preset)
    z0 = landmarks(0)
    z0[7] = np.nan  # never seen: stays unknown (NaN) in the estimate
    h.send_points(z0, stamp(0), frame_id="some_camera")
    msg = h.wait_estimates(1)[0]
    assert msg.header.frame_id == "some_camera"
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == divmod(stamp(0), 10**9)
    assert [f.name for f in msg.fields] == list(OUTPUT_FIELDS)
    assert all(f.datatype == PointField.FLOAT32 and f.count == 1 for f in msg.fields)
    assert [f.offset for f in msg.fields] == [0, 4, 8, 12, 16, 20]
    out = h.output(0)
    np.testing.assert_array_equal(out[:, :3], z0.astype(np.float32))
    np.testing.assert_array_equal(np.isnan(out[:, 3:]).any(axis=1), np.arange(N) == 7)
    assert np.all(out[np.arange(N) != 7, 3:] == np.float32(FilterConfig().initial_covariance))


def test_occluded_landmark_is_predicted_and_published(harness):
    h, oracle = harness("ukf"), Oracle("ukf")
    z0, z1, z2 = landmarks(0), landmarks(1), landmarks(2)
    z1[3] = np.nan
    expected = [oracle.process(z, stamp(k)) for k, z in enumerate((z0, z1, z2))]
    for k, z in enumerate((z0, z1, z2)):
        h.send_points(z, stamp(k))
    for k in range(3):
        np.testing.assert_array_equal(h.output(k), expected[k])
    occluded = h.output(1)[3]
    assert np.all(np.isfinite(occluded))
    np.testing.assert_array_equal(occluded[:3], h.output(0)[3, :3])  # random walk: prediction = x
    assert np.all(occluded[3:] > h.output(0)[3, 3:])  # P grew by Q, no update


def malformed_clouds() -> dict[str, PointCloud2]:
    """One message for each kind of defect of docs/DESIGN.md › Message semantics."""

    def good(count: int = N) -> PointCloud2:
        return landmarks_to_cloud(landmarks(5)[:count], stamp(5), "camera_optical_frame")

    def fields(datatypes: dict[str, int]) -> list[PointField]:
        return [
            PointField(
                name=n, offset=4 * i, datatype=datatypes.get(n, PointField.FLOAT32), count=1
            )
            for i, n in enumerate("xyz")
            if datatypes.get(n, PointField.FLOAT32) is not None
        ]

    missing = good()
    missing.fields = fields({"z": None})
    float64 = good()
    float64.fields = fields({"x": PointField.FLOAT64})
    short = good()
    short.data = bytes(short.data)[:-4]
    inf = good()
    values = np.frombuffer(bytes(inf.data), "<f4").copy()
    values[10] = np.inf
    inf.data = values.tobytes()
    return {
        "missing_field": missing,
        "float64_x": float64,
        "wrong_length": short,
        "wrong_count": good(N - 1),
        "inf": inf,
    }


def test_malformed_messages_rejected_counted_state_unchanged(harness):
    h, oracle = harness("ukf"), Oracle("ukf")
    z0, z1, z2 = landmarks(0), landmarks(1), landmarks(2)
    expected = [oracle.process(z, stamp(k)) for k, z in enumerate((z0, z1, z2))]
    h.send_points(z0, stamp(0))
    h.send_points(z1, stamp(1))
    bad = malformed_clouds()
    for msg in bad.values():
        h.send(msg)
    h.send_points(z2, stamp(2))
    h.wait_estimates(3)
    np.testing.assert_array_equal(h.output(2), expected[2])  # as if the bad ones never came
    diagnostics = h.wait_diagnostics(received=3 + len(bad))
    assert diagnostics["rejected"] == str(len(bad))
    assert diagnostics["updated"] == "2" and diagnostics["initialized"] == "1"
    assert len(h.estimates) == 3
    warned = [s for s in h.diagnostics if s.level == DiagnosticStatus.WARN]
    assert warned and "rejected" in warned[0].message


def test_stale_stamps_dropped_and_counted(harness):
    h, oracle = harness("ekf"), Oracle("ekf")
    sequence = [
        (landmarks(0), stamp(0)),
        (landmarks(1), stamp(1)),
        (landmarks(2), stamp(1)),
        (landmarks(3), stamp(0.5)),
        (landmarks(4), stamp(2)),
    ]
    expected = [out for z, s in sequence if (out := oracle.process(z, s)) is not None]
    assert len(expected) == 3
    for z, s in sequence:
        h.send_points(z, s)
    h.wait_estimates(3)
    stamps = [(m.header.stamp.sec, m.header.stamp.nanosec) for m in h.estimates]
    assert stamps == [divmod(s, 10**9) for s in (stamp(0), stamp(1), stamp(2))]
    np.testing.assert_array_equal(h.output(2), expected[2])
    diagnostics = h.wait_diagnostics(received=5)
    assert diagnostics["dropped_stale"] == "2" and diagnostics["rejected"] == "0"
    assert diagnostics["level"] == DiagnosticStatus.OK


def test_backward_jump_beyond_reset_jump_resets(harness):
    h = harness("ukf", reset_jump_s=1.0)
    h.send_points(landmarks(0), stamp(0))
    h.send_points(landmarks(1), stamp(1))
    z = landmarks(2)
    h.send_points(z, stamp(1) - 2 * 10**9)
    np.testing.assert_array_equal(h.output(2)[:, :3], z.astype(np.float32))  # re-initialised
    assert h.wait_diagnostics(received=3)["reset"] == "1"


def test_reset_service_reinitialises(harness):
    h = harness("ukf")
    h.send_points(landmarks(0), stamp(0))
    h.send_points(landmarks(1), stamp(1))
    h.wait_estimates(2)
    client = h.client.create_client(Trigger, "/ukf_node/reset")
    assert client.wait_for_service(timeout_sec=5.0)
    response = h.call(client.call_async(Trigger.Request()))
    assert response.success
    z = landmarks(2)
    h.send_points(z, stamp(2))
    np.testing.assert_array_equal(h.output(2)[:, :3], z.astype(np.float32))
    assert h.wait_diagnostics(received=3)["initialized"] == "2"


# -- parameters -----------------------------------------------------------------------------------


def test_live_noise_change_takes_effect(harness):
    h = harness("ukf")
    changed = FilterConfig(measurement_noise_std=0.01, velocity_noise_std=0.2)
    oracle, unchanged = Oracle("ukf"), Oracle("ukf")
    zs = [landmarks(k) for k in range(3)]
    for k, z in enumerate(zs[:2]):
        oracle.process(z, stamp(k))
        unchanged.process(z, stamp(k))
        h.send_points(z, stamp(k))
    h.wait_estimates(2)
    params = AsyncParameterClient(h.client, "ukf_node")
    assert params.wait_for_services(timeout_sec=5.0)
    result = h.call(
        params.set_parameters(
            [
                Parameter("measurement_noise_std", value=0.01),
                Parameter("velocity_noise_std", value=0.2),
            ]
        )
    )
    assert all(r.successful for r in result.results)
    oracle.tracker.filter.set_config(changed)
    h.send_points(zs[2], stamp(2))
    np.testing.assert_array_equal(h.output(2), oracle.process(zs[2], stamp(2)))
    assert not np.array_equal(h.output(2), unchanged.process(zs[2], stamp(2)))


@pytest.mark.parametrize(
    "params, reason",
    [
        ([Parameter("measurement_noise_std", value=-0.001)], "out of range"),
        ([Parameter("ukf.alpha", value=1.5)], "out of range"),
        ([Parameter("measurement_noise_std", value=float("nan"))], "out of range"),
        ([Parameter("model", value="static")], "read-only"),
        ([Parameter("qos_depth", value=5)], "read-only"),
        ([Parameter("measurement_noise_std", value=1)], "type"),
    ],
)
def test_runtime_rejection_with_reason(harness, params, reason):
    h = harness("ukf")
    client = AsyncParameterClient(h.client, "ukf_node")
    assert client.wait_for_services(timeout_sec=5.0)
    result = h.call(client.set_parameters(params)).results[0]
    assert not result.successful and reason in result.reason.lower()


def test_runtime_rejects_invalid_combination(harness):
    h = harness("ekf", process_noise_std=0.0)
    result = h.node.set_parameters([Parameter("measurement_noise_std", value=0.0)])[0]
    assert not result.successful and "cannot both be 0" in result.reason
    assert (
        h.node.tracker.filter.config.measurement_noise_std == FilterConfig().measurement_noise_std
    )


@pytest.mark.parametrize(
    "preset, params, words",
    [
        ("ukf", {"measurement_noise_std": -1.0}, ["measurement_noise_std", "[0.0, 1.0]"]),
        ("ukf", {"ukf__alpha": 0.0}, ["ukf.alpha", "[1e-06, 1.0]"]),
        ("ukf", {"model": "constant_acceleration"}, ["model", "'random_walk'"]),
        ("ukf", {"implementation": "gpu"}, ["implementation", "'fast'"]),
        ("ekf", {"n_landmarks": 0}, ["n_landmarks", "[1, 100000]"]),
        ("ekf", {"qos_reliability": "sometimes"}, ["qos_reliability", "'best_effort'"]),
        ("ekf", {"qos_depth": 0}, ["qos_depth"]),
        ("ekf", {"reset_jump_s": 0.0}, ["reset_jump_s"]),
        ("ekf", {"dt": -0.1}, ["dt", "[0.0, 10.0]"]),
        (
            "ekf",
            {"measurement_noise_std": 0.0, "process_noise_std": 0.0},
            ["measurement_noise_std", "process_noise_std"],
        ),
        ("ekf", {"filter_type": "ukf"}, ["filter_type", "filter_node"]),
        (None, {"filter_type": "pf"}, ["filter_type", "'ekf', 'ukf'"]),
        ("ekf", {"initial_covariance": 1}, ["initial_covariance", "DOUBLE"]),
    ],
)
def test_startup_validation(ros_context, preset, params, words):
    assert_one_line_startup_error(ros_context, preset, params, words)


def assert_one_line_startup_error(
    context, preset: str | None, params: dict, words: list[str]
) -> None:
    """FilterNode(preset) with ``params`` (``__`` for ``.`` in names) refuses to start with one
    line that holds every one of ``words``."""
    overrides = [Parameter(name.replace("__", "."), value=value) for name, value in params.items()]
    with pytest.raises(StartupError) as error:
        FilterNode(preset, "filter_node", context=context, parameter_overrides=overrides)
    message = str(error.value)
    assert "\n" not in message
    for word in words:
        assert word in message, (word, message)


def test_descriptors_document_every_parameter(harness):
    node = harness("ukf").node
    names = [
        "filter_type",
        "model",
        "implementation",
        "measurement_noise_std",
        "process_noise_std",
        "velocity_noise_std",
        "initial_covariance",
        "dt",
        "ukf.alpha",
        "ukf.beta",
        "ukf.kappa",
        "acceleration_noise_std",
        "ukf.sqrt_floor",
        "reset_jump_s",
        "n_landmarks",
        "qos_reliability",
        "qos_depth",
    ]
    descriptors = dict(zip(names, node.describe_parameters(names)))
    read_only = {
        "filter_type",
        "model",
        "implementation",
        "n_landmarks",
        "qos_reliability",
        "qos_depth",
    }
    for name, descriptor in descriptors.items():
        assert descriptor.description, name
        assert descriptor.read_only == (name in read_only), name
        if descriptor.type == ParameterType.PARAMETER_DOUBLE:
            assert descriptor.floating_point_range, name
    for name in (
        "measurement_noise_std",
        "process_noise_std",
        "initial_covariance",
        "ukf.sqrt_floor",
    ):
        assert " m" in descriptors[name].description, name
    assert "m/s" in descriptors["velocity_noise_std"].description
    assert node.get_parameter("filter_type").value == "ukf"
    assert node.get_parameter("model").value == "random_walk"
    assert node.get_parameter("ukf.alpha").value == 1.0e-3


def test_diagnostics_report_rates_latency_and_identity(harness):
    h = harness("ukf")
    for k in range(5):
        h.send_points(landmarks(k), stamp(k))
    values = h.wait_diagnostics(received=5)
    assert values["level"] == DiagnosticStatus.OK
    assert (values["filter_type"], values["model"], values["implementation"]) == (
        "ukf",
        "random_walk",
        "fast",
    )
    for key in (
        "input_rate_hz",
        "latency_mean_ms",
        "latency_max_ms",
        "mean_nis",
        "sqrt_fallbacks",
        "dropped_stale",
        "reset",
        "updated",
        "initialized",
        "rejected",
    ):
        assert key in values, key
    assert int(values["updated"]) == 4
    assert int(values["filtered_subscribers"]) >= 1  # the harness's client (and see below)


def test_diagnostics_count_the_subscribers_our_filtered_writer_matched(harness):
    """Counted relative to the start: a participant SIGKILLed by an earlier test in a reused domain
    stays matched until its lease runs out."""
    h = harness("ekf")
    publisher = h.node.estimate_pub
    before = publisher.get_subscription_count()

    def reported(k: int) -> str:
        h.diagnostics.clear()
        h.send_points(landmarks(k), stamp(k))
        return h.wait_diagnostics(received=k + 1)["filtered_subscribers"]

    extra = [
        h.client.create_subscription(PointCloud2, "landmarks/filtered", lambda _: None, 10)
        for _ in range(2)
    ]
    spin_until(
        h.executor, lambda: publisher.get_subscription_count() == before + 2, what="matching"
    )
    assert reported(0) == str(before + 2)
    for subscription in extra:
        h.client.destroy_subscription(subscription)
    spin_until(h.executor, lambda: publisher.get_subscription_count() == before, what="unmatching")
    assert reported(1) == str(before)


# -- input checks ---------------------------------------------------------------------------------


def test_an_absurd_finite_coordinate_is_rejected_and_counted_like_a_malformed_message(harness):
    h = harness()
    oracle = Oracle()
    absurd = landmarks(1)
    absurd[5, 0] = 3.0e38  # finite in float32, no camera sees it
    h.send_points(landmarks(0), stamp(0))
    h.send_points(absurd, stamp(1))
    h.send_points(landmarks(2), stamp(2))
    expected = [oracle.process(landmarks(k), stamp(k)) for k in (0, 2)]
    np.testing.assert_array_equal(h.output(1), expected[1])  # frame 1 left no trace
    values = h.wait_diagnostics(received=3)
    assert values["rejected"] == "1" and values["updated"] == "1"
    assert "max_abs_coordinate_m" in h.node.last_rejection


@pytest.mark.parametrize("rule, published", [("warn", 3), ("reject", 2)])
def test_a_measurement_in_another_frame_is_warned_or_rejected(harness, rule, published):
    h = harness(frame_check=rule)
    h.send_points(landmarks(0), stamp(0))
    h.send_points(landmarks(1), stamp(1), frame_id="")
    h.send_points(landmarks(2), stamp(2))
    values = h.wait_diagnostics(received=3)
    h.wait_estimates(published)
    assert [e.header.frame_id for e in h.estimates] == (
        ["camera_optical_frame", "", "camera_optical_frame"]
        if rule == "warn"
        else ["camera_optical_frame"] * 2
    )
    assert (values["frame_mismatches"], values["rejected"]) == (
        ("1", "0") if rule == "warn" else ("0", "1")
    )


# -- profile ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "overrides, cli_args, profile, model",
    [
        ({}, [], "paper", "random_walk"),
        ({"face_id_source": "namespace"}, [], "real_faces", "constant_velocity"),
        (
            {},
            ["--ros-args", "-r", "landmarks/measured:=/humans/faces/f1/landmarks/measured"],
            "real_faces",
            "constant_velocity",
        ),
        ({"face_id_source": "namespace", "model": "random_walk"}, [], "real_faces", "random_walk"),
        ({"face_id_source": "namespace", "profile": "paper"}, [], "paper", "random_walk"),
        ({"profile": "real_faces"}, [], "real_faces", "constant_velocity"),
    ],
)
def test_profile_auto_follows_the_input_and_the_user_s_value_wins(
    ros_context, overrides, cli_args, profile, model
):
    from face_filter.pipeline.profiles import PROFILES

    params = [Parameter(k, value=v) for k, v in overrides.items()]
    node = FilterNode(
        "ukf", "ukf_node", context=ros_context, parameter_overrides=params, cli_args=cli_args
    )
    try:
        assert node.profile.name == profile
        assert node.settings.model == model
        # the declared value is the one in force (ros2 param get shows it)
        assert node.get_parameter("model").value == model
        sigma_a = PROFILES[profile]["landmarks"].get("acceleration_noise_std", 1.0)
        assert node.settings.config.acceleration_noise_std == sigma_a
    finally:
        node.destroy_node()
