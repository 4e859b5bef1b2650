"""pipeline.evaluation.EvaluationStep: the evaluator node's logic without rclpy: matches by stamp
in either arrival order, MSE in mm², the evaluation/mse bytes, rejections and the summary."""

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.serialization import deserialize_message, serialize_message

from face_filter.io.pointcloud import landmarks_to_cloud
from face_filter.pipeline.evaluation import EvaluationStep

TRUTH, ESTIMATE, MSE = "/landmarks/ground_truth", "/landmarks/filtered", "/evaluation/mse"
N = 54


def cloud(points: np.ndarray, stamp_ns: int, frame: str = "cam") -> bytes:
    return bytes(serialize_message(landmarks_to_cloud(points, stamp_ns, frame)))


def test_matches_in_either_order_score_in_mm2_and_say_so_in_evaluation_mse():
    rng = np.random.default_rng(0)
    truth = [rng.normal(0.0, 0.05, (N, 3)) + [0, 0, 0.6] for _ in range(3)]
    step = EvaluationStep(TRUTH, [ESTIMATE], 10, MSE, "evaluator_node")
    assert step.process(TRUTH, cloud(truth[0], 10, "optical")).scores == ()
    # 2 mm off on x (float32 messages: the error is 2 mm to ~1e-7 relative): MSE = 4/3 mm²
    first = step.process(ESTIMATE, cloud(truth[0] + [0.002, 0, 0], 10))
    early = step.process(ESTIMATE, cloud(truth[1], 20))  # before its ground truth
    assert early.scores == ()
    late = step.process(TRUTH, cloud(truth[1], 20, "optical"))
    (score,) = first.scores
    assert (score.topic, score.stamp_ns, score.frame) == (ESTIMATE, 10, 0)
    assert score.mse_mm2 == pytest.approx(4 / 3, rel=1e-4)
    assert score.csv_row == f"{ESTIMATE},10,0,{score.mse_mm2!r}\n"
    assert [(s.frame, s.mse_mm2) for s in late.scores] == [(1, 0.0)]
    (output,) = first.outputs
    assert (output.topic, output.stamp_ns) == (MSE, 10)
    (status,) = deserialize_message(output.payload, DiagnosticArray).status
    values = {kv.key: kv.value for kv in status.values}
    assert (status.name, status.hardware_id, status.message) == (
        ESTIMATE,
        "evaluator_node",
        "frame 0",
    )
    assert float(values["mse_mm2"]) == score.mse_mm2 and values["stamp_ns"] == "10"
    assert float(values["rmse_mm"]) == pytest.approx(np.sqrt(score.mse_mm2), rel=1e-15)
    header = deserialize_message(late.outputs[0].payload, DiagnosticArray).header
    assert (header.frame_id, header.stamp.nanosec) == ("optical", 20)


def test_rejections_are_counted_and_the_summary_has_every_score():
    step = EvaluationStep(TRUTH, [ESTIMATE], 10, MSE, "evaluator_node")
    points = np.zeros((N, 3)) + [0, 0, 0.6]
    step.process(TRUTH, cloud(points, 10))
    short = step.process(ESTIMATE, cloud(points[:-1], 10))
    assert short.scores == () and "53 points, ground truth has 54" in short.rejection
    assert "rejected message" in step.process(ESTIMATE, b"\x00\x01\x00\x00").rejection
    step.process(ESTIMATE, cloud(points + [0.001, 0, 0], 10))
    summary = step.summary()
    assert summary["ground_truth"] == {
        "topic": TRUTH,
        "frames": 1,
        "received": 1,
        "rejected": 0,
        "evicted": 0,
    }
    topic = summary["topics"][ESTIMATE]
    assert (topic["received"], topic["rejected"], topic["evicted_unmatched"]) == (3, 2, 0)
    assert topic["frames"] == 1 and topic["median_mse_mm2"] == pytest.approx(1 / 3, rel=1e-4)
