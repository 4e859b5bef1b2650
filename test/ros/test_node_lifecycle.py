"""The managed nodes' state machine driven through their lifecycle services (``~/change_state``,
``~/get_state``) from another rclpy node, in process (fresh Context each): filter_node,
head_pose_node and evaluator_node with ``autostart`` false (docs/DESIGN.md › Lifecycle).

Each walk: unconfigured → configure → inactive (no output publisher, no input subscription on
the graph) → activate (messages flow) → deactivate (none) → cleanup → unconfigured → shutdown →
finalized (``done`` resolves to 0). A bad parameter makes configure fail with its one line and
leaves the node unconfigured.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_env import spin_until
from sensor_msgs.msg import PointCloud2

from face_filter.data.noise import gaussian_measurements
from face_filter.data.sequence import ground_truth_m, open_database
from face_filter.io.pointcloud import cloud_to_points, landmarks_to_cloud
from face_filter.nodes.common import landmark_qos
from face_filter.nodes.evaluator import EvaluatorNode
from face_filter.nodes.filter_node import FilterNode
from face_filter.nodes.head_pose_node import HeadPoseNode
from face_filter.nodes.lifecycle import ManagedNode

T0_NS = 1_700_000_000_000_000_000
FRAME_NS = 33_333_333
QUIET_S = 0.5  # how long "no message" is watched for after a deactivate


class Managed:
    """A managed node (``autostart`` false) and a client node that drives it through its
    lifecycle services and talks to its topics."""

    def __init__(self, context, node_class, name: str, *args, **params) -> None:
        overrides = [Parameter("autostart", value=False)]
        overrides += [Parameter(k.replace("__", "."), value=v) for k, v in params.items()]
        self.node = node_class(*args, context=context, parameter_overrides=overrides)
        self.client = Node(f"{name}_lifecycle_client", context=context)
        self.change = self.client.create_client(ChangeState, f"/{name}/change_state")
        self.get = self.client.create_client(GetState, f"/{name}/get_state")
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.client)
        spin_until(
            self.executor,
            lambda: self.change.service_is_ready() and self.get.service_is_ready(),
            what="the lifecycle services",
        )

    def _call(self, client, request):
        future = client.call_async(request)
        spin_until(self.executor, future.done, what=f"{client.srv_name} to answer")
        return future.result()

    def state(self) -> str:
        return self._call(self.get, GetState.Request()).current_state.label

    def transition(self, transition_id: int) -> bool:
        request = ChangeState.Request(transition=Transition(id=transition_id))
        return self._call(self.change, request).success

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)

    def graph_has_none(self, publishers: tuple[str, ...], subscriptions: tuple[str, ...]):
        return not any(self.client.count_publishers(t) for t in publishers) and not any(
            self.client.count_subscribers(t) for t in subscriptions
        )


def _configure_to_inactive(managed: Managed, outputs: tuple[str, ...], inputs: tuple[str, ...]):
    assert managed.state() == "unconfigured"
    assert managed.graph_has_none(outputs, inputs)
    assert managed.transition(Transition.TRANSITION_CONFIGURE)
    assert managed.state() == "inactive"
    own = {e.topic_name for e in (*managed.node.publishers, *managed.node.subscriptions)}
    assert not own & {*outputs, *inputs}, own
    managed.spin_for(QUIET_S)  # what a configure had created would be on the graph by now
    assert managed.graph_has_none(outputs, inputs)


def _deactivate_to_finalized(managed: Managed, outputs, inputs, send, received) -> None:
    assert managed.transition(Transition.TRANSITION_DEACTIVATE)
    assert managed.state() == "inactive"
    spin_until(
        managed.executor,
        lambda: managed.graph_has_none(outputs, inputs),
        what="the outputs and inputs to leave the graph",
    )
    before = len(received)
    send()
    managed.spin_for(QUIET_S)
    assert len(received) == before
    assert managed.transition(Transition.TRANSITION_CLEANUP)
    assert managed.state() == "unconfigured"
    assert not managed.node.done.done()
    assert managed.transition(Transition.TRANSITION_UNCONFIGURED_SHUTDOWN)
    assert managed.state() == "finalized"
    assert managed.node.done.done() and managed.node.done.result() == 0


def cloud(k: int, points: np.ndarray) -> PointCloud2:
    return landmarks_to_cloud(points, T0_NS + k * FRAME_NS, "camera_optical_frame")


def test_filter_node_walks_the_state_machine(ros_context):
    managed = Managed(ros_context, FilterNode, "ukf_node", "ukf", "ukf_node")
    outputs, inputs = ("/landmarks/filtered", "/diagnostics"), ("/landmarks/measured",)
    qos = landmark_qos("reliable", 100)
    pub = managed.client.create_publisher(PointCloud2, "landmarks/measured", qos)
    received: list[PointCloud2] = []
    managed.client.create_subscription(PointCloud2, "landmarks/filtered", received.append, qos)
    _configure_to_inactive(managed, outputs, inputs)

    assert managed.transition(Transition.TRANSITION_ACTIVATE)
    assert managed.state() == "active"
    spin_until(
        managed.executor,
        lambda: (
            pub.get_subscription_count() >= 1
            and managed.node.estimate_pub.get_subscription_count() >= 1
        ),
        what="matching",
    )
    z = np.random.default_rng(3).normal(0.0, 0.05, (54, 3)).astype(np.float32).astype(float)
    pub.publish(cloud(0, z))
    spin_until(managed.executor, lambda: len(received) == 1, what="the first estimate")
    # the first message initialises the filter at the measurement: published as is
    np.testing.assert_array_equal(cloud_to_points(received[0]), z)

    _deactivate_to_finalized(managed, outputs, inputs, lambda: pub.publish(cloud(1, z)), received)


def test_a_bad_parameter_fails_configure_with_its_line_until_it_is_set_right(ros_context):
    managed = Managed(
        ros_context, FilterNode, "ekf_node", "ekf", "ekf_node", measurement_noise_std=-1.0
    )
    assert not managed.transition(Transition.TRANSITION_CONFIGURE)
    assert managed.state() == "unconfigured"
    line = str(managed.node.transition_error)
    assert line.startswith("invalid parameter 'measurement_noise_std'") and "\n" not in line
    assert "[0.0, 1.0]" in line
    assert not managed.node.configured and managed.node.settings is None
    # a live parameter set right replaces the refused override; configure then succeeds
    result = managed.node.set_parameters([Parameter("measurement_noise_std", value=0.002)])
    assert result[0].successful
    assert managed.transition(Transition.TRANSITION_CONFIGURE)
    assert managed.state() == "inactive"
    assert managed.node.settings.config.measurement_noise_std == 0.002


def test_a_read_only_bad_value_keeps_failing_configure(ros_context):
    managed = Managed(
        ros_context, FilterNode, "filter_node", None, "filter_node", model="rigid_head_3d"
    )
    for _ in range(2):
        assert not managed.transition(Transition.TRANSITION_CONFIGURE)
        assert managed.state() == "unconfigured"
    line = str(managed.node.transition_error)
    assert (
        line.startswith("invalid parameter 'model' = 'rigid_head_3d'") and "head_pose_node" in line
    )


def test_head_pose_node_walks_the_state_machine(ros_context):
    managed = Managed(ros_context, HeadPoseNode, "head_pose_node", "head_pose_node")
    outputs = ("/landmarks/filtered", "/head_pose", "/head_pose/transform", "/diagnostics")
    inputs = ("/landmarks/measured",)
    qos = landmark_qos("reliable", 100)
    pub = managed.client.create_publisher(PointCloud2, "landmarks/measured", qos)
    poses: list[PoseWithCovarianceStamped] = []
    managed.client.create_subscription(PoseWithCovarianceStamped, "head_pose", poses.append, qos)
    _configure_to_inactive(managed, outputs, inputs)

    assert managed.transition(Transition.TRANSITION_ACTIVATE)
    assert managed.state() == "active"
    spin_until(
        managed.executor,
        lambda: (
            pub.get_subscription_count() >= 1
            and managed.node.single.outputs["head_pose"].get_subscription_count() >= 1
        ),
        what="matching",
    )
    truth = ground_truth_m(open_database(), 1, 1)[:3]
    z = gaussian_measurements(truth, 0.001, 0, 1, 1, [0])[0]
    for k in range(2):
        pub.publish(cloud(k, z[k]))
    spin_until(managed.executor, lambda: len(poses) == 2, what="two head poses")
    # the head's position (UPNA's pose, m): 1 mm noise on 54 points moves a rigid fit by far
    # less than 10 mm; a pose not computed from these messages would be off by the 0.5 m range
    position = poses[-1].pose.pose.position
    true_m = open_database().pose(1, 1)[1, :3] / 1000.0
    assert np.linalg.norm([position.x, position.y, position.z] - true_m) < 0.01

    # deactivate and activate again: the one face keeps its filter, new entities carry frame 2
    assert managed.transition(Transition.TRANSITION_DEACTIVATE)
    assert managed.transition(Transition.TRANSITION_ACTIVATE)
    spin_until(
        managed.executor,
        lambda: (
            pub.get_subscription_count() >= 1
            and managed.node.single.outputs["head_pose"].get_subscription_count() >= 1
        ),
        what="matching again",
    )
    pub.publish(cloud(2, z[2]))
    spin_until(managed.executor, lambda: len(poses) == 3, what="a pose after re-activation")
    counts = managed.node.single.tracker.counts
    assert (counts.initialized, counts.updated) == (1, 2)  # not initialised afresh

    _deactivate_to_finalized(managed, outputs, inputs, lambda: pub.publish(cloud(3, z[2])), poses)


def test_evaluator_node_walks_the_state_machine(ros_context, tmp_path):
    out = tmp_path / "eval"
    managed = Managed(
        ros_context,
        EvaluatorNode,
        "evaluator_node",
        "evaluator_node",
        output_dir=str(out),
        estimate_topics=["landmarks/est"],
    )
    outputs = ("/evaluation/mse",)
    inputs = ("/landmarks/ground_truth", "/landmarks/measured", "/landmarks/est")
    _configure_to_inactive(managed, outputs, inputs)
    assert (out / "bag").is_dir() and (out / "mse.csv").is_file()

    qos = landmark_qos("reliable", 100)
    pubs = {t: managed.client.create_publisher(PointCloud2, t, qos) for t in inputs}
    scores: list[DiagnosticArray] = []
    managed.client.create_subscription(DiagnosticArray, "evaluation/mse", scores.append, qos)
    assert managed.transition(Transition.TRANSITION_ACTIVATE)
    assert managed.state() == "active"
    spin_until(
        managed.executor,
        lambda: (
            all(p.get_subscription_count() >= 1 for p in pubs.values())
            and managed.node.mse_pub.get_subscription_count() >= 1
        ),
        what="matching",
    )
    truth = np.zeros((54, 3))
    estimate = truth + 0.001  # 1 mm on each coordinate: MSE 1 mm² (core.metrics.mse_mm2)

    def send(k: int) -> None:
        pubs["/landmarks/ground_truth"].publish(cloud(k, truth))
        pubs["/landmarks/est"].publish(cloud(k, estimate))

    send(0)
    spin_until(managed.executor, lambda: len(scores) == 1, what="a score")
    values = {kv.key: kv.value for kv in scores[0].status[0].values}
    assert float(values["mse_mm2"]) == pytest.approx(1.0, rel=1e-6)  # 1 mm in float32

    _deactivate_to_finalized(managed, outputs, inputs, lambda: send(1), scores)
    summary = json.loads((out / "summary.json").read_text())  # written at cleanup
    assert summary["topics"]["/landmarks/est"]["received"] == 1
    assert summary["ground_truth"]["received"] == 1


def test_evaluator_configure_refuses_an_empty_output_dir_with_one_line(ros_context):
    managed = Managed(ros_context, EvaluatorNode, "evaluator_node", "evaluator_node")
    assert not managed.transition(Transition.TRANSITION_CONFIGURE)
    assert managed.state() == "unconfigured"
    line = str(managed.node.transition_error)
    assert line.startswith("invalid parameter 'output_dir' = ''") and "\n" not in line


def test_autostart_true_is_active_at_once(ros_context):
    node = FilterNode("ekf", "ekf_node", context=ros_context)
    state_id, label = node._state_machine.current_state
    assert (state_id, label) == (State.PRIMARY_STATE_ACTIVE, "active")
    assert node.estimate_pub is not None


def test_landmark_detector_node_starts_its_child_only_while_active(ros_context, tmp_path):
    from face_filter.nodes.landmark_detector_node import LandmarkDetectorNode

    video = tmp_path / "clip.mp4"
    video.write_bytes(b"not read")  # the stand-in child never opens it
    child = tmp_path / "python"
    child.write_text("#!/bin/sh\nexec sleep 60\n")
    child.chmod(0o755)
    managed = Managed(
        ros_context,
        LandmarkDetectorNode,
        "landmark_detector_node",
        source=str(video),
        detector_python=str(child),
    )
    outputs = ("/camera/camera_info", "/diagnostics")
    _configure_to_inactive(managed, outputs, ())
    assert managed.node._child is None
    assert managed.transition(Transition.TRANSITION_ACTIVATE)
    first = managed.node._child
    assert first is not None and first.poll() is None
    spin_until(
        managed.executor,
        lambda: managed.client.count_publishers("/camera/camera_info") == 1,
        what="the camera_info publisher",
    )
    assert managed.transition(Transition.TRANSITION_DEACTIVATE)
    assert first.poll() is not None  # stopped, not left running
    assert managed.transition(Transition.TRANSITION_ACTIVATE)  # a new child
    assert managed.node._child is not first and managed.node._child.poll() is None
    assert managed.transition(Transition.TRANSITION_ACTIVE_SHUTDOWN)
    assert managed.state() == "finalized" and managed.node._child.poll() is not None


class Broken(ManagedNode):
    """A managed node whose activate fails with a bug (not a StartupError)."""

    def __init__(self, **kwargs) -> None:
        self.calls: list[str] = []
        super().__init__("broken_node", (), **kwargs)

    def _configure(self) -> None:
        self.calls.append("configure")

    def _activate(self) -> None:
        self.create_publisher(PointCloud2, "broken/out", 1)
        raise ZeroDivisionError("a bug in activate")

    def _cleanup(self) -> None:
        self.calls.append("cleanup")


def test_an_exception_in_a_hook_is_an_error_that_releases_everything(ros_context):
    node = Broken(context=ros_context, parameter_overrides=[Parameter("autostart", value=False)])
    assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
    assert node.trigger_activate() == TransitionCallbackReturn.ERROR
    # rclpy's on_error: released, back to unconfigured
    assert node._state_machine.current_state[1] == "unconfigured"
    assert node.calls == ["configure", "cleanup"]
    assert not [p for p in node.publishers if p.topic_name == "/broken/out"]
    assert isinstance(node.transition_error, ZeroDivisionError)


def test_with_autostart_the_hook_s_exception_reaches_the_caller(ros_context):
    with pytest.raises(ZeroDivisionError, match="a bug in activate"):
        Broken(context=ros_context)


def test_publisher_node_plays_only_while_active(ros_context):
    from face_filter.nodes.publisher import PublisherNode

    managed = Managed(
        ros_context, PublisherNode, "publisher_node", loop=True, wait_for_subscribers=1
    )
    outputs = ("/landmarks/ground_truth", "/landmarks/measured")
    received: list[PointCloud2] = []
    qos = landmark_qos("reliable", 100)
    managed.client.create_subscription(PointCloud2, "landmarks/ground_truth", received.append, qos)
    # wait_for_subscribers counts every topic's readers
    managed.client.create_subscription(PointCloud2, "landmarks/measured", lambda _: None, qos)
    _configure_to_inactive(managed, outputs, ())
    assert managed.transition(Transition.TRANSITION_ACTIVATE)
    spin_until(managed.executor, lambda: len(received) >= 3, what="three played frames")
    truth = ground_truth_m(open_database(), 1, 1)
    np.testing.assert_allclose(cloud_to_points(received[0]), truth[0], atol=1e-7)  # float32

    _deactivate_to_finalized(managed, outputs, (), lambda: None, received)
