"""Parameters under hostile values.

- Start-up: for every parameter of every node, each kind of invalid value (below/above its range,
  NaN, ±Inf, the wrong type, an unknown choice) fails with one line naming the parameter and what
  it accepts: in process for every (parameter, value), and as a real executable (exit code 2,
  exactly one stderr line) for every filter-node parameter and a sample of the publisher's and
  the evaluator's, the processes started in parallel.
- Runtime: every invalid set of every live parameter is rejected with a reason and changes
  nothing; a read-only one says so.
- Fuzz: seeded random parameter requests (single and atomic, valid, edge and invalid values,
  wrong types, undeclared names) against a running ukf_node, checked against a model of rclpy's
  rules plus ``FilterConfig``; the node's parameters and its filter output follow the model.
"""

from __future__ import annotations

import math
import random
import sys
import time
from typing import Any

import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from ros_env import ros_args, spin_until
from sensor_msgs.msg import PointCloud2

from face_filter.core.filters import make_filter
from face_filter.core.filters.models import FilterConfig
from face_filter.core.tracker import LandmarkTracker
from face_filter.io.pointcloud import cloud_to_points, landmarks_to_cloud
from face_filter.nodes.common import ParamSpec, StartupError, landmark_qos
from face_filter.nodes.evaluator import EVALUATOR_SPECS, EvaluatorNode
from face_filter.nodes.filter_node import FilterNode
from face_filter.nodes.publisher import PUBLISHER_SPECS, PublisherNode
from face_filter.pipeline.landmarks import landmark_params, landmark_settings

PARAM_REL_TOL = 1e-6  # rclpy accepts a float within this relative distance of a range end
FILTER_SPECS = landmark_params("ukf")


def invalid_values(spec: ParamSpec) -> list[Any]:
    """Values the node must refuse for ``spec`` (every kind that applies to its type)."""
    default = spec.default
    if spec.choices:
        return ["bogus", "", spec.choices[0].upper() + "_", 1]
    if isinstance(default, bool):
        return ["maybe", 1]
    if isinstance(default, float):
        values: list[Any] = [math.nan, math.inf, -math.inf, 1, "1.0"]
        if spec.low is not None:
            values += [spec.low - max(abs(spec.low), 1.0) * 1e-3, spec.high * 2 + 1.0]
        return values
    if isinstance(default, int):
        values = [1.5, "3"]
        if spec.low is not None:
            values += [spec.low - 1, spec.high + 1, -(2**62)]
        return values
    if isinstance(default, list):
        return ["landmarks/filtered", [1, 2]]
    return [3, 1.5, True]


def cases(specs, node: str) -> list[tuple[str, str, Any]]:
    return [(node, spec.name, value) for spec in specs for value in invalid_values(spec)]


STARTUP_CASES = (
    cases(FILTER_SPECS, "ukf_node")
    + cases(PUBLISHER_SPECS, "publisher_node")
    + cases(EVALUATOR_SPECS, "evaluator_node")
)
SPECS = {
    "ukf_node": {s.name: s for s in FILTER_SPECS},
    "publisher_node": {s.name: s for s in PUBLISHER_SPECS},
    "evaluator_node": {s.name: s for s in EVALUATOR_SPECS},
}
# Start-up failures that a value of the right type and range still causes (the node checks
# them), with the words their one-line error must contain.
EXTRA_STARTUP_CASES = [
    ("publisher_node", "dataset", "/nonexistent/upna", ["dataset="]),
    ("publisher_node", "user", 99, ["user=99"]),
    ("publisher_node", "video", 99, ["video=99"]),
    ("publisher_node", "face_model_path", "/nonexistent/model.txt", ["face_model_path="]),
    ("evaluator_node", "output_dir", "", ["'output_dir'", "must be set"]),
    # a file, not a folder: it said "[Errno 17] File exists" (and "[Errno 20]" under a file)
    ("evaluator_node", "output_dir", sys.executable, ["'output_dir'", "is a file, not a folder"]),
    (
        "evaluator_node",
        "output_dir",
        f"{sys.executable}/out",
        ["'output_dir'", f"is under {sys.executable}, a file, not a folder"],
    ),
    # a folder that cannot hold files (procfs): it was a FileNotFoundError traceback
    ("evaluator_node", "output_dir", "/proc/1", ["'output_dir'", "cannot write /proc/1/bag"]),
    ("evaluator_node", "estimate_topics", ["bad topic!"], ["estimate_topics"]),
    ("evaluator_node", "estimate_topics", ["landmarks/measured"], ["estimate_topics", "distinct"]),
    ("evaluator_node", "measured_topic", "landmarks/ground_truth", ["measured_topic", "distinct"]),
    (
        "ukf_node",
        "ukf.alpha",
        1.0 + 0.5 * PARAM_REL_TOL,
        ["'ukf.alpha'", "a float in [1e-06, 1.0]"],
    ),  # inside rclpy's edge tolerance
    ("ukf_node", "filter_type", "ekf", ["filter_type", "filter_node"]),
]
EXTRA_WORDS = {
    (node, name, repr(value)): words for node, name, value, words in EXTRA_STARTUP_CASES
}


def build(node: str, context, overrides: list[Parameter], tmp_path) -> Node:
    if node == "ukf_node":
        return FilterNode("ukf", "ukf_node", context=context, parameter_overrides=overrides)
    if node == "publisher_node":
        return PublisherNode(context=context, parameter_overrides=overrides)
    if all(p.name != "output_dir" for p in overrides):
        overrides = [*overrides, Parameter("output_dir", value=str(tmp_path / "eval"))]
    return EvaluatorNode(context=context, parameter_overrides=overrides)


def expected_words(node: str, name: str, value: Any) -> list[str]:
    """What the one-line error must contain: the parameter's name and what it accepts."""
    return EXTRA_WORDS.get((node, name, repr(value)), [f"'{name}'", SPECS[node][name].allowed()])


@pytest.mark.parametrize(
    "node, name, value",
    STARTUP_CASES + [c[:3] for c in EXTRA_STARTUP_CASES],
    ids=lambda v: repr(v)[:30],
)
def test_every_invalid_startup_value_is_one_line_naming_the_parameter(
    ros_context, tmp_path, node, name, value
):
    with pytest.raises(StartupError) as error:
        build(node, ros_context, [Parameter(name, value=value)], tmp_path)
    message = str(error.value)
    assert "\n" not in message
    for word in expected_words(node, name, value):
        assert word in message, (word, message)


def ros_value(value: Any) -> str:
    """A value as ``-p name:=VALUE`` text that rcl parses back to the same type."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return (
            ".nan"
            if math.isnan(value)
            else ".inf"
            if value == math.inf
            else "-.inf"
            if value == -math.inf
            else repr(value)
        )
    if isinstance(value, list):
        return "[" + ", ".join(str(v) for v in value) + "]"
    if isinstance(value, str):
        return f"'{value}'" if value in ("", "3", "1.0") else value
    return str(value)


# Every filter-node parameter is started as an executable; for the publisher and the evaluator
# (whose every value is checked in process above) a string, a number and a list or bool each.
EXECUTABLE_SAMPLES = {
    "publisher_node": ("frame_id", "fps", "seed", "loop"),
    "evaluator_node": ("output_dir", "max_pending", "estimate_topics"),
}


def first_cases_per_parameter() -> list[tuple[str, str, Any]]:
    seen, chosen = set(), []
    for node, name, value in STARTUP_CASES:
        if node != "ukf_node" and name not in EXECUTABLE_SAMPLES[node]:
            continue
        if (node, name) not in seen and not isinstance(value, list):
            seen.add((node, name))
            chosen.append((node, name, value))
    return chosen


PARALLEL_STARTS = 6


def test_every_parameter_of_every_executable_exits_2_with_one_line(launch, tmp_path):
    """One real start per parameter (its first invalid value), PARALLEL_STARTS at a time."""
    chosen = first_cases_per_parameter()
    assert len(chosen) == len(FILTER_SPECS) + sum(map(len, EXECUTABLE_SAMPLES.values()))
    failures = []
    for batch_start in range(0, len(chosen), PARALLEL_STARTS):
        runs = []
        for node, name, value in chosen[batch_start : batch_start + PARALLEL_STARTS]:
            extra = (
                ["-p", f"output_dir:={tmp_path / 'eval' / name}"]
                if node == "evaluator_node" and name != "output_dir"
                else []
            )
            runs.append(
                (
                    node,
                    name,
                    value,
                    launch(node, "--ros-args", "-p", f"{name}:={ros_value(value)}", *extra),
                )
            )
        for node, name, value, proc in runs:
            code = proc.wait(timeout_s=60)
            lines = proc.stderr().strip().splitlines()
            ok = (
                code == 2
                and len(lines) == 1
                and lines[0].startswith(f"{node}: error: ")
                and all(word in lines[0] for word in expected_words(node, name, value))
            )
            if not ok:
                failures.append((node, name, value, code, lines))
    assert not failures, failures


# -- runtime -------------------------------------------------------------------------------------

LIVE = [s for s in FILTER_SPECS if not s.read_only]
READ_ONLY = [s for s in FILTER_SPECS if s.read_only]


@pytest.fixture
def ukf(ros_context):
    return FilterNode("ukf", "ukf_node", context=ros_context)


def snapshot(node: FilterNode) -> tuple:
    return (
        tuple(node.get_parameter(s.name).value for s in FILTER_SPECS),
        node.config,
        node.tracker.dt_s,
        node.tracker.reset_jump_s,
        node.tracker.max_gap_s,
    )


@pytest.mark.parametrize("spec", LIVE, ids=lambda s: s.name)
def test_every_invalid_runtime_value_is_rejected_with_a_reason_and_changes_nothing(ukf, spec):
    before = snapshot(ukf)
    for value in invalid_values(spec):
        result = ukf.set_parameters([Parameter(spec.name, value=value)])[0]
        assert not result.successful and result.reason, (spec.name, value)
        expected = "type" if not isinstance(value, float) else "out of range"
        assert expected in result.reason.lower(), (spec.name, value, result.reason)
        atomic = ukf.set_parameters_atomically(
            [Parameter("ukf.beta", value=3.0), Parameter(spec.name, value=value)]
        )
        assert not atomic.successful and atomic.reason
        assert snapshot(ukf) == before, (spec.name, value)


@pytest.mark.parametrize("spec", READ_ONLY, ids=lambda s: s.name)
def test_read_only_parameters_refuse_any_runtime_change(ukf, spec):
    value = spec.choices[-1] if spec.choices else spec.default
    result = ukf.set_parameters([Parameter(spec.name, value=value)])[0]
    assert not result.successful and "read-only" in result.reason.lower()


# (case, request: single or atomic, parameter names) -> the undeclared names the reason must name
UNDECLARED_REQUESTS = [
    ("one misspelt name", False, ["measurement_noise_sd"]),
    ("atomic, one of two undeclared", True, ["measurement_noise_std", "ukf.alhpa"]),
    ("atomic, two undeclared", True, ["nope", "ukf.nope"]),
]


@pytest.mark.parametrize(
    "atomic, names", [r[1:] for r in UNDECLARED_REQUESTS], ids=[r[0] for r in UNDECLARED_REQUESTS]
)
def test_setting_an_undeclared_parameter_names_it(ukf, ros_context, atomic, names):
    """Through the SetParameters services, as ``ros2 param set`` calls them: rclpy's reason was
    "Invalid access to undeclared parameter(s): []"."""
    from rcl_interfaces.srv import SetParameters, SetParametersAtomically

    client_node = Node("undeclared_client", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(ukf)
    executor.add_node(client_node)
    service = SetParametersAtomically if atomic else SetParameters
    suffix = "set_parameters_atomically" if atomic else "set_parameters"
    client = client_node.create_client(service, f"/ukf_node/{suffix}")
    before = snapshot(ukf)
    try:
        spin_until(executor, client.service_is_ready, what="the set_parameters service")
        request = service.Request(
            parameters=[Parameter(n, value=0.5).to_parameter_msg() for n in names]
        )
        future = client.call_async(request)
        spin_until(executor, future.done, what="the answer")
    finally:
        executor.remove_node(ukf)
        client_node.destroy_node()
    results = [future.result().result] if atomic else future.result().results
    undeclared = [n for n in names if not ukf.has_parameter(n)]
    for result in results:
        assert not result.successful
        assert result.reason.startswith("ukf_node has no parameter "), result.reason
        assert all(repr(n) in result.reason for n in undeclared), result.reason
    assert snapshot(ukf) == before


def test_runtime_combination_rule_names_both_parameters(ukf):
    assert ukf.set_parameters([Parameter("process_noise_std", value=0.0)])[0].successful
    result = ukf.set_parameters([Parameter("measurement_noise_std", value=0.0)])[0]
    assert not result.successful
    assert "measurement_noise_std" in result.reason and "process_noise_std" in result.reason
    atomic = ukf.set_parameters_atomically(
        [
            Parameter("process_noise_std", value=0.001),
            Parameter("measurement_noise_std", value=0.0),
        ]
    )
    assert atomic.successful and ukf.config.measurement_noise_std == 0.0


# -- fuzz against a live node --------------------------------------------------------------------


class ParameterModel:
    """What the node's parameters must be after each request: rclpy's type, read-only and range
    rules (edges within PARAM_REL_TOL accepted), then the node's own FilterConfig and combination
    checks (e.g. the hybrid's hysteresis band, checked whatever the filter_type)."""

    def __init__(self, **overrides: Any) -> None:
        self.specs = {s.name: s for s in FILTER_SPECS}
        self.values = {s.name: s.default for s in FILTER_SPECS}
        self.values.update(filter_type="ukf", **overrides)

    def accepts_one(self, name: str, value: Any, values: dict[str, Any]) -> bool:
        spec = self.specs.get(name)
        if spec is None or spec.read_only or type(value) is not type(spec.default):
            return False
        if spec.low is not None:
            near = any(
                math.isclose(value, edge, rel_tol=PARAM_REL_TOL) for edge in (spec.low, spec.high)
            )
            if not (near or spec.low < value < spec.high):
                return False
        return True

    def config_ok(self, values: dict[str, Any]) -> bool:
        try:
            landmark_settings(values, "ukf")
        except ValueError:
            return False
        return True

    def set(self, params: list[tuple[str, Any]]) -> list[bool]:
        results = []
        for name, value in params:
            trial = {**self.values, name: value}
            ok = self.accepts_one(name, value, self.values) and self.config_ok(trial)
            if ok:
                self.values = trial
            results.append(ok)
        return results

    def set_atomically(self, params: list[tuple[str, Any]]) -> bool:
        trial = dict(self.values)
        for name, value in params:
            if not self.accepts_one(name, value, trial):
                return False
            trial[name] = value
        if not self.config_ok(trial):
            return False
        self.values = trial
        return True

    def config(self) -> FilterConfig:
        return landmark_settings(self.values, "ukf").config


def random_value(rng: random.Random, spec: ParamSpec | None) -> Any:
    kind = rng.random()
    if spec is None or kind < 0.1:
        return rng.choice([True, 7, -3, 0.25, math.nan, "ukf", [1.0, 2.0], ["a"]])
    if spec.choices:
        return rng.choice([*spec.choices, "other"])
    if isinstance(spec.default, bool):
        return rng.choice([True, False])
    if isinstance(spec.default, float):
        low, high = spec.low, spec.high
        return rng.choice(
            [
                low,
                high,
                low * (1 - 0.5 * PARAM_REL_TOL) if low else -1e-300,
                high * (1 + 0.5 * PARAM_REL_TOL),
                high * (1 + 1e-3),
                low - 1.0,
                math.nan,
                math.inf,
                -math.inf,
                0.0,
                rng.uniform(low, min(high, low + 1.0)),
                rng.uniform(low, min(high, low + 1.0)),
                math.exp(rng.uniform(math.log(max(low, 1e-12)), math.log(high))),
                int(rng.uniform(low, high)),
            ]
        )
    if isinstance(spec.default, int):
        return rng.choice(
            [
                spec.low,
                spec.high,
                spec.low - 1,
                spec.high + 1,
                rng.randint(spec.low, spec.high),
                1.0,
            ]
        )
    return rng.choice(["x", ""])


def random_request(rng: random.Random) -> list[tuple[str, Any]]:
    names = [s.name for s in FILTER_SPECS] + ["not_declared", "ukf.gamma"]
    weights = [3 if not s.read_only else 1 for s in FILTER_SPECS] + [1, 1]
    chosen = rng.choices(names, weights, k=rng.choice([1, 1, 2, 3]))
    return [
        (name, random_value(rng, {s.name: s for s in FILTER_SPECS}.get(name))) for name in chosen
    ]


def parameter(name: str, value: Any) -> Parameter:
    if isinstance(value, list) and value and isinstance(value[0], float):
        return Parameter(name, Parameter.Type.DOUBLE_ARRAY, value)
    return Parameter(name, value=value)


FUZZ_REQUESTS = 300


def test_parameter_fuzz_against_a_live_node_follows_the_model(launch, ros_context):
    rng = random.Random(8)
    proc = launch("ukf_node", *ros_args(diagnostics_period_s=0.2))
    client = Node("parameter_fuzz", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(client)
    params = AsyncParameterClient(client, "ukf_node")
    assert params.wait_for_services(timeout_sec=20.0)
    # A service can be discovered before its response writer has matched this client's reader, and
    # the first answer is then lost: ask a harmless question until one answer comes back.
    for _ in range(20):
        future = params.get_parameters(["model"])
        deadline = time.monotonic() + 1.0
        while not future.done() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        if future.done():
            break
    assert future.done(), "ukf_node's parameter services never answered"
    qos = landmark_qos("reliable", 100)
    pub = client.create_publisher(PointCloud2, "landmarks/measured", qos)
    estimates: list[PointCloud2] = []
    client.create_subscription(PointCloud2, "landmarks/filtered", estimates.append, qos)
    spin_until(executor, lambda: pub.get_subscription_count() >= 1, what="ukf_node's subscription")

    model = ParameterModel(diagnostics_period_s=0.2)
    oracle = LandmarkTracker(make_filter("ukf", model.config(), 54))
    base = np.random.default_rng(0).normal(0.0, 0.05, (54, 3)) + [0.0, 0.0, 0.6]
    names = [s.name for s in FILTER_SPECS]
    accepted = rejected = 0
    for k in range(FUZZ_REQUESTS):
        request = random_request(rng)
        atomic = rng.random() < 0.3
        if atomic:
            future = params.set_parameters_atomically([parameter(n, v) for n, v in request])
            spin_until(executor, future.done, what="set_parameters_atomically")
            got = [future.result().result.successful]
            want = [model.set_atomically(request)]
        else:
            future = params.set_parameters([parameter(n, v) for n, v in request])
            spin_until(executor, future.done, what="set_parameters")
            got = [r.successful for r in future.result().results]
            want = model.set(request)
        assert got == want, (k, request, atomic, future.result())
        accepted += sum(got)
        rejected += len(got) - sum(got)
        oracle.filter.set_config(model.config())
        landmark_settings(model.values, "ukf").timing.apply(oracle)
        if k % 10 == 9:  # the node's parameters and its filter output follow the model
            future = params.get_parameters(names)
            spin_until(executor, future.done, what="get_parameters")
            values = [
                Parameter.from_parameter_msg(_msg(n, v)).value
                for n, v in zip(names, future.result().values)
            ]
            assert values == [model.values[n] for n in names], k
            z = base + 1e-3 * k
            stamp_ns = 10**18 + k * 33_333_333
            oracle.process(z.astype(np.float32).astype(float), stamp_ns)
            pub.publish(landmarks_to_cloud(z, stamp_ns, "cam"))
            count = len(estimates)
            spin_until(
                executor, lambda: len(estimates) > count, what=f"estimate after request {k}"
            )
            got_points = cloud_to_points(estimates[-1], ("x", "y", "z", "var_x")).astype(
                np.float32
            )
            want_points = np.hstack(
                [oracle.filter.positions, oracle.filter.position_variances[:, :1]]
            ).astype(np.float32)
            np.testing.assert_array_equal(got_points, want_points)
        assert proc.proc.poll() is None, proc.stderr()
    assert accepted > 30 and rejected > 30  # both paths exercised
    assert proc.stop() == 0


def _msg(name, value):
    from rcl_interfaces.msg import Parameter as ParameterMsg

    return ParameterMsg(name=name, value=value)
