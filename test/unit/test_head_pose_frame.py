"""pipeline.head_pose.process_frame: a camera frame's faces in one batched step give, message
for message, the bytes and messages of each face's own step (online == offline), and the outputs
a node does not want are not built while the state stays the same."""

import numpy as np
import pytest
from std_msgs.msg import Header

from face_filter.core.pose import compiled as pose_compiled
from face_filter.data.face_model import synthetic_face_model
from face_filter.io.pointcloud import landmarks_to_cloud
from face_filter.io.pointcloud_cdr import parse_pointcloud2
from face_filter.pipeline.head_pose import (
    HeadPoseStep,
    Wanted,
    head_pose_settings,
    process_frame,
)

pytestmark = pytest.mark.skipif(not pose_compiled.available(), reason="numba does not import")

MODEL_M = synthetic_face_model(1) / 1000.0
FACES, FRAMES = 4, 12


def cloud(points: np.ndarray, stamp_ns: int):
    from rclpy.serialization import serialize_message

    msg = landmarks_to_cloud(points, 0, "cam")
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    return parse_pointcloud2(bytes(serialize_message(msg)))


def frames(seed: int = 3) -> list[list]:
    """FRAMES camera frames of FACES faces (None: the face is absent from that frame): face 1
    starts at frame 3, face 2 misses frame 6 (a longer Δt), face 3 has a landmark hidden."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(FRAMES):
        stamp = 1_000_000_000 + k * 33_333_333
        row = []
        for f in range(FACES):
            if (f == 1 and k < 3) or (f == 2 and k == 6):
                row.append(None)
                continue
            points = MODEL_M + [0.1 * f, 0.0, 0.6 + 0.001 * k]
            points = points + rng.normal(scale=1e-3, size=points.shape)
            if f == 3:
                points[5] = np.nan
            row.append(cloud(points, stamp))
        out.append(row)
    return out


def steps(kind: str) -> list[HeadPoseStep]:
    settings = head_pose_settings({"filter_type": kind, "n_landmarks": len(MODEL_M)})
    return [HeadPoseStep(settings, MODEL_M, None, f"face_{f}") for f in range(FACES)]


def encoded(output) -> tuple:
    """What a node publishes of an output: landmarks CDR bytes and the messages (compared by
    value: rclpy's serializer leaves padding bytes unset)."""
    return (
        output.outcome.status if output.outcome else None,
        output.landmarks,
        output.pose,
        output.transform,
        output.frames,
    )


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_a_batched_frame_equals_each_face_stepped_alone(kind, monkeypatch):
    monkeypatch.delenv(pose_compiled.KERNEL_ENV, raising=False)  # the compiled filters batch
    calls = []
    batched = pose_compiled.step_filters
    monkeypatch.setattr(
        pose_compiled, "step_filters", lambda *a: calls.append(len(a[0])) or batched(*a)
    )
    alone, together = steps(kind), steps(kind)
    for row in frames():
        present = [(f, msg) for f, msg in enumerate(row) if msg is not None]
        expected = [encoded(alone[f].process(msg)) for f, msg in present]
        items = [(together[f], together[f].measure(msg)) for f, msg in present]
        assert [encoded(o) for o in process_frame(items)] == expected
    # frames 1-2: faces 0, 2, 3 together; from 4 on all that share a Δt (face 2 after its gap
    # steps alone at frame 7)
    assert calls[:2] == [3, 3] and max(calls) == FACES and 3 in calls[5:]
    for a, b in zip(alone, together):
        np.testing.assert_array_equal(a.tracker.filter.P, b.tracker.filter.P)
        assert a.tracker.counts == b.tracker.counts


def test_outputs_not_wanted_are_not_built_and_the_state_is_the_same():
    full, lean = steps("ekf"), steps("ekf")
    nothing = Wanted(False, False, False, False, False)
    for row in frames():
        present = [(f, msg) for f, msg in enumerate(row) if msg is not None]
        for f, msg in present:
            full[f].process(msg)
        items = [(lean[f], lean[f].measure(msg)) for f, msg in present]
        for output in process_frame(items, [nothing] * len(items)):
            assert output.landmarks is output.pose is output.transform is output.frames is None
            assert output.outcome is not None
    for a, b in zip(full, lean):
        np.testing.assert_array_equal(a.tracker.filter.P, b.tracker.filter.P)
    only_pose = Wanted(landmarks=False, pose=True, transform=False, frames=False)
    later = cloud(MODEL_M + [0.0, 0.0, 0.6], 1_000_000_000 + FRAMES * 33_333_333)
    output = full[0].process(later, only_pose)
    assert output.pose is not None and output.landmarks is None and output.transform is None
    assert output.has_pose and isinstance(output.pose.header, Header)
