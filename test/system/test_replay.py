"""`face-filter replay`: parameter files read as rcl reads them, estimates equal to a direct
tracker run and, byte for byte, to what a live ukf_node publishes for the same bag."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from mcap.writer import Writer as McapWriter
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from ros_env import spin_until, wait_until_matched_by
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Float64MultiArray

from face_filter.cli import main
from face_filter.core.filters import make_filter
from face_filter.core.filters.models import FilterConfig
from face_filter.core.filters.one_euro import OneEuroConfig
from face_filter.core.tracker import LandmarkTracker
from face_filter.io.bag import (
    MessageSchema,
    Rosbag2Writer,
    bag_topic_info,
    bag_topics,
    iter_bag_messages,
    ros2msg_definition,
)
from face_filter.io.pointcloud import cloud_stamp_ns, cloud_to_points, landmarks_to_cloud
from face_filter.nodes.common import landmark_qos
from face_filter.tools.replay import read_params_file, replay_bag, replay_settings

N = 54
T0_NS = 1_700_000_000_000_000_000
FRAME_NS = 33_333_333
CLOUD, ARRAY = "sensor_msgs/msg/PointCloud2", "std_msgs/msg/Float64MultiArray"
MEASURED, FILTERED, OTHER = "/landmarks/measured", "/landmarks/filtered", "/evaluation/mse"
FIELDS = ("x", "y", "z", "var_x", "var_y", "var_z")
REPO_CONFIG = Path(__file__).resolve().parents[2] / "config" / "face_filter.yaml"
PARAMS = """\
/**:
  ros__parameters:
    measurement_noise_std: 0.002
    ukf:
      alpha: 0.5
      kappa: 1.0
    use_sim_time: false
publisher_node:
  ros__parameters:
    fps: 30.0
ukf_node:
  ros__parameters:
    ukf.beta: 3.0
    process_noise_std: 0.001
"""


def _measurement_stamps_ns() -> list[int]:
    """30 frames, then a repeated stamp (dropped as stale), then a jump back of 2 s (a reset)."""
    stamps = [T0_NS + k * FRAME_NS for k in range(30)]
    return stamps + [stamps[-1], stamps[-1] - 2_000_000_000, stamps[-1] - 2_000_000_000 + FRAME_NS]


def _input_messages() -> list[tuple[str, str, int, bytes]]:
    """Measurements (one landmark occluded in each; message 5 malformed) and an unrelated topic."""
    rng = np.random.default_rng(11)
    base = rng.normal(0.0, 0.05, (N, 3)) + [0.0, 0.0, 0.6]
    messages = []
    for k, stamp_ns in enumerate(_measurement_stamps_ns()):
        z = base + 0.001 * k + rng.normal(0.0, 0.002, (N, 3))
        z[k % N] = np.nan
        cloud = landmarks_to_cloud(z[:-1] if k == 5 else z, stamp_ns, "camera_optical_frame")
        log_ns = T0_NS + k * FRAME_NS + 500_000
        messages.append((MEASURED, CLOUD, log_ns, serialize_message(cloud)))
        messages.append(
            (OTHER, ARRAY, log_ns + 1, serialize_message(Float64MultiArray(data=[k / 3])))
        )
    return messages


@pytest.fixture
def input_bag(tmp_path) -> Path:
    with Rosbag2Writer(tmp_path / "input") as writer:
        writer.add_topic(MEASURED, CLOUD)
        writer.add_topic(OTHER, ARRAY)
        for topic, _, log_ns, data in _input_messages():
            writer.write(topic, data, log_ns)
    return tmp_path / "input"


@pytest.fixture
def params_file(tmp_path) -> Path:
    path = tmp_path / "params.yaml"
    path.write_text(PARAMS)
    return path


def _replayed(bag: Path, out: Path, params_file: Path | None = None) -> list[PointCloud2]:
    values = read_params_file(params_file, "ukf_node") if params_file else {}
    replay_bag(bag, out, replay_settings("ukf", values, "ukf_node"))
    return [deserialize_message(m.data, PointCloud2) for m in iter_bag_messages(out, [FILTERED])]


# -- parameter files ------------------------------------------------------------------------------


def test_params_file_resolution_matches_rcl(tmp_path, ros_env):
    """The same file through rcl (a node's parameter overrides) and through read_params_file."""
    path = tmp_path / "p.yaml"
    path.write_text(
        PARAMS
        + """\
face:
  ukf_node:
    ros__parameters:
      dt: 9.0
/**/ukf_node:
  ros__parameters:
    text: 'yes'
    flag: on
    octal: 010
    hex: 0x1F
    exp: 1e-3
    word: hello
    list: [a, b]
/*:
  ros__parameters:
    measurement_noise_std: 0.003
"""
    )
    context = Context()
    rclpy.init(
        args=["--ros-args", "--params-file", str(path)],
        context=context,
        domain_id=int(ros_env["ROS_DOMAIN_ID"]),
    )
    try:
        node = Node("ukf_node", context=context)
        expected = {name: p.value for name, p in node._parameter_overrides.items()}
        node.destroy_node()
    finally:
        context.try_shutdown()
    assert read_params_file(path, "ukf_node") == expected
    assert expected["measurement_noise_std"] == 0.003 and "dt" not in expected
    assert expected["text"] == "yes" and expected["flag"] is True and expected["octal"] == 8
    assert read_params_file(path, "/face/ukf_node")["dt"] == 9.0


def test_settings_take_defaults_then_the_file(params_file):
    settings = replay_settings("ukf", read_params_file(params_file, "ukf_node"), "ukf_node")
    assert settings.config == FilterConfig(
        measurement_noise_std=0.002, process_noise_std=0.001, alpha=0.5, beta=3.0, kappa=1.0
    )
    assert (settings.n_landmarks, settings.settings.timing.dt_s, settings.implementation) == (
        54,
        0.0,
        "fast",
    )


def test_the_repository_config_gives_the_node_defaults():
    """config/face_filter.yaml's ukf_node and /** sections are the node's defaults."""
    settings = replay_settings("ukf", read_params_file(REPO_CONFIG, "ukf_node"), "ukf_node")
    assert settings == replay_settings("ukf", {}, "ukf_node")


def test_undeclared_names_and_a_misspelt_node_key_are_one_line_warnings(tmp_path):
    """As the node: a name the node does not declare is ignored (one warning line), and a file
    with no entry for the node says so."""
    path = tmp_path / "typo.yaml"
    path.write_text("ukf_nod:\n  ros__parameters:\n    dt: 0.5\n")
    warnings: list[str] = []
    values = read_params_file(path, "ukf_node", warnings.append)
    assert values == {} and len(warnings) == 1 and "no entry for /ukf_node" in warnings[0]
    settings = replay_settings("ukf", {"ukf.alfa": 0.1, "video": 2}, "ukf_node", warnings.append)
    assert settings == replay_settings("ukf", {}, "ukf_node")
    assert "ignored parameter(s) ukf.alfa, video" in warnings[1] and "\n" not in warnings[1]


@pytest.mark.parametrize(
    "values, message",
    [
        ({"ukf.alpha": 1}, "invalid parameter 'ukf.alpha' = 1: must be a float"),
        ({"qos_depth": 0}, "invalid parameter 'qos_depth' = 0: must be an integer in [1, 100000]"),
        ({"model": "spline"}, "invalid parameter 'model' = 'spline'"),
        ({"filter_type": "ekf"}, "invalid parameter 'filter_type' = 'ekf'"),
        ({"measurement_noise_std": 0.0, "process_noise_std": 0.0}, "cannot both be 0"),
    ],
)
def test_bad_parameters_are_errors_naming_them(values, message):
    with pytest.raises(ValueError) as excinfo:
        replay_settings("ukf", values, "ukf_node")
    assert message in str(excinfo.value)


# -- replay ---------------------------------------------------------------------------------------


def test_replay_copies_the_input_and_equals_a_direct_tracker_run(tmp_path, input_bag, params_file):
    estimates = _replayed(input_bag, tmp_path / "out", params_file)
    settings = replay_settings("ukf", read_params_file(params_file, "ukf_node"), "ukf_node")
    tracker = LandmarkTracker(make_filter("ukf", settings.config, N))
    expected = []
    measurements = [
        deserialize_message(data, PointCloud2)
        for topic, _, _, data in _input_messages()
        if topic == MEASURED
    ]
    for msg in measurements:
        if (
            msg.width == N
            and tracker.process(cloud_to_points(msg), cloud_stamp_ns(msg)).has_estimate
        ):
            filt = tracker.filter
            expected.append(
                (
                    msg.header,
                    np.hstack([filt.positions, filt.position_variances]).astype(np.float32),
                )
            )
    assert (
        len(estimates) == len(expected) == len(_measurement_stamps_ns()) - 2
    )  # malformed and stale
    for estimate, (header, values) in zip(estimates, expected):
        assert estimate.header == header
        np.testing.assert_array_equal(cloud_to_points(estimate, FIELDS).astype(np.float32), values)

    out = list(iter_bag_messages(tmp_path / "out"))
    assert [m for m in out if m.topic != FILTERED] == list(iter_bag_messages(input_bag))
    measured_log_ns = {
        cloud_stamp_ns(deserialize_message(m.data, PointCloud2)): m.log_time_ns
        for m in reversed(out)
        if m.topic == MEASURED
    }
    assert all(
        m.log_time_ns == measured_log_ns[cloud_stamp_ns(deserialize_message(m.data, PointCloud2))]
        for m in out
        if m.topic == FILTERED
    )


def test_cli_errors_are_one_line(tmp_path, input_bag, params_file, capsys):
    base = ["replay", str(input_bag), "--filter", "ukf", "--out"]
    assert main([*base, str(tmp_path / "a"), "--measured-topic", "/nope"]) == 2
    assert main([*base, str(tmp_path / "b"), "--output-topic", OTHER]) == 2
    assert main([*base, str(input_bag)]) == 2
    assert main([*base, str(tmp_path / "c"), "--params-file", str(tmp_path / "missing.yaml")]) == 2
    with pytest.raises(SystemExit) as bad_output:
        main([*base, str(tmp_path / "d"), "--output-topic", "bad topic"])
    with pytest.raises(SystemExit) as bad_measured:
        main([*base, str(tmp_path / "e"), "--measured-topic", "landmarks//measured"])
    assert bad_output.value.code == bad_measured.value.code == 2
    errors = capsys.readouterr().err.strip().splitlines()
    assert len(errors) == 6 and all(
        line.startswith("face-filter replay: error: ") for line in errors
    )
    assert "/nope is not in the bag" in errors[0] and "already has /evaluation/mse" in errors[1]
    assert "exists" in errors[2] and "cannot read parameter file" in errors[3]
    assert errors[4].startswith(
        "face-filter replay: error: argument --output-topic: expected a ROS topic name, got "
        "'bad topic': topic name must not contain characters other than alphanumerics"
    )
    assert "--measured-topic: expected a ROS topic name, got 'landmarks//measured'" in errors[5]
    assert not any((tmp_path / name).exists() for name in "abcde")


def test_a_replay_that_fails_midway_leaves_no_out_folder(tmp_path, input_bag, monkeypatch):
    import face_filter.tools.replay as replay

    real_filter_one, calls = replay._filter_one, []

    def fail_on_the_fifth(*args):
        calls.append(1)
        if len(calls) == 5:
            raise OSError(28, "No space left on device")
        return real_filter_one(*args)

    monkeypatch.setattr(replay, "_filter_one", fail_on_the_fifth)
    out = tmp_path / "runs" / "out"
    with pytest.raises(OSError, match="No space left"):
        replay_bag(input_bag, out, replay_settings("ukf", {}, "ukf_node"))
    assert list((tmp_path / "runs").iterdir()) == []


def test_a_relative_measured_topic_is_the_absolute_one(tmp_path, input_bag):
    argv = ["replay", str(input_bag), "--filter", "ukf", "--measured-topic"]
    assert main([*argv, MEASURED.lstrip("/"), "--out", str(tmp_path / "relative")]) == 0
    assert main([*argv, MEASURED, "--out", str(tmp_path / "absolute")]) == 0
    topics = bag_topics(tmp_path / "relative")
    assert topics == bag_topics(tmp_path / "absolute") and topics[FILTERED][1] > 0


def test_replay_equals_the_live_ukf_node_byte_for_byte(
    tmp_path, input_bag, params_file, ros_env, launch
):
    """The bag's measurement bytes published to a ukf_node subprocess started with the same
    parameter file: every estimate it publishes equals replay's, header, layout and data bytes."""
    replayed = _replayed(input_bag, tmp_path / "out", params_file)
    live = _live_estimates(launch, ros_env, "ukf_node", params_file, input_bag, len(replayed))
    assert len(live) == len(replayed)
    _assert_same_estimates(live, replayed)


def _live_estimates(
    launch, ros_env, executable: str, params_file: Path, input_bag: Path, count: int
) -> list:
    """The estimates a live node, started with ``params_file``, publishes for the bag's
    measurements."""
    node = launch(executable, "--ros-args", "--params-file", str(params_file))
    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env["ROS_DOMAIN_ID"]))
    try:
        live = _play_through_node(
            context, executable, [m.data for m in iter_bag_messages(input_bag, [MEASURED])], count
        )
    finally:
        context.try_shutdown()
    assert node.proc.poll() is None, node.stderr()
    return live


def _assert_same_estimates(live: list, replayed: list) -> None:
    """Header, layout and data bytes equal, message by message."""
    for got, want in zip(live, replayed):
        assert (got.header, got.fields, got.point_step, got.width, got.is_dense) == (
            want.header,
            want.fields,
            want.point_step,
            want.width,
            want.is_dense,
        )
        assert bytes(got.data) == bytes(want.data)


FILTER_NODE_PARAMS = {
    "hybrid": """\
/**:
  ros__parameters:
    measurement_noise_std: 0.002
filter_node:
  ros__parameters:
    filter_type: hybrid
    measurement_noise_std: 0.001     # overconfident for the 2 mm noise: the band and the gate act
    model: constant_velocity
    acceleration_noise_std: 0.25
    gating:
      probability: 0.9999
      reacquire_frames: 2
    robust: {huber_k: 1.5}
    hybrid:
      switch_to_ekf_nis: 1.5
      switch_to_ukf_nis: 1.1
""",
    "one_euro": """\
filter_node:
  ros__parameters:
    filter_type: one_euro
    one_euro:
      min_cutoff: 0.5
      beta: 60.0
      d_cutoff: 1.0
      scale_by_face_size: true
""",
}


@pytest.mark.parametrize("filter_type", list(FILTER_NODE_PARAMS))
def test_replay_equals_the_live_filter_node_byte_for_byte(
    tmp_path, input_bag, filter_type, ros_env, launch
):
    """filter_node with filter_type hybrid (gated, Huber, a band) or one_euro (tuned): replay's
    estimates are its bytes, including the NaN variances of One Euro."""
    path = tmp_path / "params.yaml"
    path.write_text(FILTER_NODE_PARAMS[filter_type])
    settings = replay_settings(filter_type, read_params_file(path, "filter_node"), "filter_node")
    tracker = settings.make_step().tracker
    for msg in (
        deserialize_message(data, PointCloud2)
        for topic, _, _, data in _input_messages()
        if topic == MEASURED
    ):
        if msg.width == N:
            tracker.process(cloud_to_points(msg), cloud_stamp_ns(msg))
    if (
        filter_type == "hybrid"
    ):  # the options act: gated landmark-updates, restarts, EKF/UKF switches
        assert (
            tracker.filter.gated_total,
            tracker.filter.restarted_total,
            tracker.filter.inner.switches,
        ) == (96, 3, 2)
    else:
        assert tracker.filter.config == OneEuroConfig(0.5, 60.0, 1.0, True)
    replay_bag(input_bag, tmp_path / "out", settings)
    replayed = [
        deserialize_message(m.data, PointCloud2)
        for m in iter_bag_messages(tmp_path / "out", [FILTERED])
    ]
    live = _live_estimates(launch, ros_env, "filter_node", path, input_bag, len(replayed))
    assert len(live) == len(replayed) == len(_measurement_stamps_ns()) - 2
    _assert_same_estimates(live, replayed)
    variances = cloud_to_points(replayed[-1], FIELDS)[:, 3:]
    assert np.isnan(variances).all() == (filter_type == "one_euro")


def test_replay_cli_takes_the_new_filter_types(tmp_path, input_bag, capsys):
    path = tmp_path / "params.yaml"
    path.write_text(FILTER_NODE_PARAMS["one_euro"])
    assert (
        main(
            [
                "replay",
                str(input_bag),
                "--filter",
                "one_euro",
                "--params-file",
                str(path),
                "--out",
                str(tmp_path / "out"),
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "replay",
                str(input_bag),
                "--filter",
                "hybrid",
                "--params-file",
                str(path),
                "--out",
                str(tmp_path / "out2"),
            ]
        )
        == 2
    )
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert "filter_type" in error and "'one_euro'" in error  # the file says one_euro


def _play_through_node(
    context: Context, node_name: str, measurements: list[bytes], expected: int
) -> list[PointCloud2]:
    """Publish raw CDR measurements (reliable, depth 100) and collect the estimates of
    ``node_name``."""
    client = Node("replay_test_player", context=context)
    qos = landmark_qos("reliable", 100)
    publisher = client.create_publisher(PointCloud2, "landmarks/measured", qos)
    received: list[PointCloud2] = []
    client.create_subscription(PointCloud2, "landmarks/filtered", received.append, qos)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(client)
    spin_until(
        executor, lambda: publisher.get_subscription_count() >= 1, timeout_s=30.0, what=node_name
    )
    wait_until_matched_by(executor, client, node_name)
    for data in measurements:
        publisher.publish(data)
    assert publisher.wait_for_all_acked(Duration(seconds=20)), "measurements not acknowledged"
    spin_until(
        executor, lambda: len(received) >= expected, timeout_s=30.0, what=f"{expected} estimates"
    )
    executor.shutdown()
    client.destroy_node()
    return received


def test_replay_copies_topics_of_types_not_installed_here(tmp_path):
    """A recorded type this machine has no .msg for keeps its schema, hash and bytes."""
    source = tmp_path / "custom.mcap"
    measurements = [
        (data, log_ns) for topic, _, log_ns, data in _input_messages()[:6] if topic == MEASURED
    ]
    with source.open("wb") as stream:
        writer = McapWriter(stream)
        writer.start(profile="ros2")
        cloud_schema = writer.register_schema(CLOUD, "ros2msg", ros2msg_definition(CLOUD).encode())
        custom_schema = writer.register_schema("my_pkg/msg/Custom", "ros2msg", b"int32 a\n")
        cloud = writer.register_channel(MEASURED, "cdr", cloud_schema)
        custom = writer.register_channel(
            "/custom", "cdr", custom_schema, {"topic_type_hash": "RIHS01_ab"}
        )
        for data, log_ns in measurements:
            writer.add_message(cloud, log_ns, data, log_ns)
            writer.add_message(custom, log_ns + 1, b"\x00\x01\x00\x00\x07\x00\x00\x00", log_ns + 1)
        writer.finish()
    replay_bag(source, tmp_path / "out", replay_settings("ukf", [], "ukf_node"))
    info = bag_topic_info(tmp_path / "out")
    assert info["/custom"].schema == MessageSchema("ros2msg", b"int32 a\n")
    assert info["/custom"].type_hash == "RIHS01_ab" and info["/custom"].message_count == 3
    assert [m for m in iter_bag_messages(tmp_path / "out") if m.topic != FILTERED] == list(
        iter_bag_messages(source)
    )


def test_node_and_replay_warn_alike_on_a_misspelt_node_key_and_an_undeclared_name(
    tmp_path, launch
):
    """Both ignore what the node does not declare and say so in one line each."""
    typo = tmp_path / "typo.yaml"
    typo.write_text("ukf_nod:\n  ros__parameters:\n    dt: 0.5\n")
    extra = tmp_path / "extra.yaml"
    extra.write_text("ukf_node:\n  ros__parameters:\n    ukf.alfa: 0.1\n")
    node = launch(
        "ukf_node", "--ros-args", "--params-file", str(typo), "--params-file", str(extra)
    )
    deadline = time.monotonic() + 30.0
    while "ukf filter on" not in node.stderr() and time.monotonic() < deadline:
        time.sleep(0.1)
    node_warnings = [line for line in node.stderr().splitlines() if "WARN" in line]
    replay_warnings: list[str] = []
    values = read_params_file(typo, "ukf_node", replay_warnings.append)
    values |= read_params_file(extra, "ukf_node", replay_warnings.append)
    replay_settings("ukf", values, "ukf_node", replay_warnings.append)
    assert len(node_warnings) == len(replay_warnings) == 2, (node_warnings, replay_warnings)
    assert "ignored parameter(s) ukf.alfa" in node_warnings[0] + node_warnings[1]
    assert f"{typo} has no entry for /ukf_node" in node_warnings[0] + node_warnings[1]
    assert "ignored parameter(s) ukf.alfa" in replay_warnings[1]
    assert f"{typo} has no entry for /ukf_node" in replay_warnings[0]


# -- replay as a tool: no file needed, -p, CameraInfo, the summary ------------------------------


def _estimates(out: Path) -> np.ndarray:
    clouds = [deserialize_message(m.data, PointCloud2) for m in iter_bag_messages(out, [FILTERED])]
    return np.stack([cloud_to_points(c, ("x", "y", "z")) for c in clouds])


@pytest.mark.parametrize(
    "kind, model", [("one_euro", "low-pass, min_cutoff 1 Hz, beta 0"), ("hybrid", "random_walk")]
)
def test_every_filter_replays_without_a_params_file_and_names_its_own_model(
    tmp_path, input_bag, capsys, kind, model
):
    args = ["replay", str(input_bag), "--filter", kind, "--out"]
    assert main([*args, str(tmp_path / kind)]) == 0
    summary = capsys.readouterr().out.splitlines()
    assert (
        summary[0] == "face-filter replay: profile paper (auto: /landmarks/measured is not under "
        "/humans/faces)"
    )
    assert summary[-2].startswith(f"{kind} ({model}, fast, profile paper): 33 measurements")
    # the filter named ran: One Euro at its defaults is another estimate than the EKF's
    assert main(["replay", str(input_bag), "--filter", "ekf", "--out", str(tmp_path / "ekf")]) == 0
    mine, ekf = _estimates(tmp_path / kind), _estimates(tmp_path / "ekf")
    assert mine.shape == ekf.shape
    if kind == "one_euro":
        assert np.nanmax(np.abs(mine - ekf)) > 1e-4  # 0.1 mm: far above float32 rounding


def test_dash_p_sets_parameters_as_a_file_does(tmp_path, input_bag, capsys):
    path = tmp_path / "cv.yaml"
    path.write_text(
        "ukf_node:\n  ros__parameters:\n    model: constant_velocity\n"
        "    acceleration_noise_std: 0.3\n"
    )
    base = ["replay", str(input_bag), "--filter", "ukf", "--out"]
    assert main([*base, str(tmp_path / "file"), "--params-file", str(path)]) == 0
    rules = ["-p", "model:=constant_velocity", "-p", "acceleration_noise_std:=0.3"]
    assert main([*base, str(tmp_path / "rules"), *rules]) == 0
    out = capsys.readouterr().out
    assert out.count("ukf (constant_velocity, fast, profile paper)") == 2
    np.testing.assert_array_equal(_estimates(tmp_path / "file"), _estimates(tmp_path / "rules"))
    # one line naming -p for a rule that is not NAME:=VALUE, and for a bad value
    assert main([*base, str(tmp_path / "bad"), "-p", "model=constant_velocity"]) == 2
    assert main([*base, str(tmp_path / "bad2"), "-p", "acceleration_noise_std:=-1.0"]) == 2
    errors = capsys.readouterr().err.strip().splitlines()
    assert errors[0] == (
        "face-filter replay: error: -p 'model=constant_velocity': expected NAME:=VALUE "
        "(e.g. -p profile:=paper)"
    )
    assert errors[1].startswith(
        "face-filter replay: error: invalid parameter 'acceleration_noise_std' = -1.0"
    )
    assert not (tmp_path / "bad").exists() and not (tmp_path / "bad2").exists()


def _bag_2d(folder: Path, camera_info: bool) -> tuple[Path, tuple[float, ...]]:
    """30 frames of user 1 video 1 seen by a camera other than the synthetic database's
    (fx, fy 1.4x, principal point moved), as 2D measurements, with that camera's CameraInfo."""
    from sensor_msgs.msg import CameraInfo

    from face_filter.core.pose.models import project
    from face_filter.data.sequence import ground_truth_m, open_database
    from face_filter.io.pointcloud import pixels_to_cloud

    camera = open_database().camera()
    fx, fy = (1.4 * float(f) for f in camera.focal_length)
    cx, cy = (float(c) + d for c, d in zip(camera.principal_point, (40.0, -25.0)))
    truth_px = project(ground_truth_m(open_database(), 1, 1)[:30], [fx, fy], [cx, cy])
    with Rosbag2Writer(folder) as writer:
        writer.add_topic("/landmarks/measured_2d", CLOUD)
        if camera_info:
            writer.add_topic("/camera/camera_info", "sensor_msgs/msg/CameraInfo")
        for k, px in enumerate(truth_px):
            stamp_ns = T0_NS + k * FRAME_NS
            if camera_info:
                info = CameraInfo(width=1280, height=720)
                info.k = [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]
                writer.write("/camera/camera_info", serialize_message(info), stamp_ns)
            cloud = pixels_to_cloud(px, stamp_ns, "camera_optical_frame")
            writer.write("/landmarks/measured_2d", serialize_message(cloud), stamp_ns)
    return folder, (fx, fy, cx, cy)


def test_the_2d_pose_replay_takes_the_bag_s_camera_info_and_warns_without_one(tmp_path, capsys):
    bag, (fx, fy, cx, cy) = _bag_2d(tmp_path / "with_info", camera_info=True)
    base = ["--node-name", "head_pose_node", "--filter", "ekf", "-p", "model:=rigid_head_2d"]
    assert main(["replay", str(bag), *base, "--out", str(tmp_path / "bag_k")]) == 0
    given = [
        f"camera.{n}:={float(v)!r}" for n, v in zip(("fx", "fy", "cx", "cy"), (fx, fy, cx, cy))
    ]
    rules = [arg for rule in given for arg in ("-p", rule)]
    assert main(["replay", str(bag), *base, *rules, "--out", str(tmp_path / "given_k")]) == 0
    assert "warning" not in capsys.readouterr().err
    np.testing.assert_array_equal(_estimates(tmp_path / "bag_k"), _estimates(tmp_path / "given_k"))
    bare, _ = _bag_2d(tmp_path / "no_info", camera_info=False)
    assert main(["replay", str(bare), *base, "--out", str(tmp_path / "synthetic_k")]) == 0
    warnings = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    assert len(warnings) == 1 and "no CameraInfo" in warnings[0] and "camera.fx" in warnings[0]
    # the synthetic camera's estimate of the same pixels is another face position
    off = _estimates(tmp_path / "synthetic_k") - _estimates(tmp_path / "bag_k")
    assert np.nanmax(np.abs(off)) > 0.01  # m: a 1.4x focal length moves the face by ~0.2 m
