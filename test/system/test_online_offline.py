"""The ROS pipeline (``run_demo``: publisher → ekf_node, ukf_node → evaluator, separate processes)
scores every frame exactly as the offline experiment does for the same seed and parameters.

- float64 offline (``run_filter_sequence``) vs the pipeline, whose messages carry float32: ≤ 1e-3
  relative per frame;
- offline fed the same float32-rounded measurements and truth (``float32_messages=True``): ≤ 1e-9.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import yaml
from ros_env import reserved_domain_id
from rosbags.highlevel import AnyReader

from face_filter.core.filters.models import FilterConfig
from face_filter.core.metrics import mse_mm2
from face_filter.core.tracker import frame_stamps_ns
from face_filter.data.noise import gaussian_measurements
from face_filter.data.sequence import ground_truth_m, open_database
from face_filter.research.paper import run_filter_sequence
from face_filter.tools.demo import run_demo

SEED = 11
SIGMA_M = 0.001
TOPICS = {"ekf": "/landmarks/filtered_ekf", "ukf": "/landmarks/filtered_ukf"}
MEASURED = "/landmarks/measured"


@pytest.fixture(scope="module")
def demo(tmp_path_factory) -> tuple[dict, Path, list[str]]:
    """One pipeline run at rate_scale 0 (as fast as acknowledged delivery allows)."""
    out = tmp_path_factory.mktemp("demo")
    printed: list[str] = []
    with reserved_domain_id() as domain_id:
        summary = run_demo(
            out,
            rate_scale=0.0,
            seed=SEED,
            measurement_noise_std=SIGMA_M,
            domain_id=domain_id,
            echo=printed.append,
        )
    return summary, out, printed


@pytest.fixture(scope="module")
def offline() -> dict[str, np.ndarray]:
    truth = ground_truth_m(open_database(), 1, 1)
    measured = gaussian_measurements(truth, SIGMA_M, SEED, 1, 1, [0])
    return {"truth": truth, "measured": measured}


def online_mse(out: Path, topic: str) -> tuple[np.ndarray, np.ndarray]:
    """(stamps_ns, mse_mm2) of one topic from the evaluator's mse.csv, ordered by frame."""
    with (out / "mse.csv").open() as stream:
        rows = sorted(
            (int(r["frame"]), int(r["stamp_ns"]), float(r["mse_mm2"]))
            for r in csv.DictReader(stream)
            if r["topic"] == topic
        )
    frames = [f for f, _, _ in rows]
    assert frames == list(range(len(frames)))
    return np.array([s for _, s, _ in rows], dtype=np.int64), np.array([m for _, _, m in rows])


def max_relative(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b) / np.abs(b)))


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_online_equals_offline(demo, offline, kind):
    _, out, _ = demo
    stamps, online = online_mse(out, TOPICS[kind])
    truth = offline["truth"]
    assert len(online) == truth.shape[0]  # no frame lost
    np.testing.assert_array_equal(stamps, frame_stamps_ns(len(stamps), 30.0, int(stamps[0])))
    config = FilterConfig(measurement_noise_std=SIGMA_M)
    estimates = run_filter_sequence(kind, config, offline["measured"], stamps)[0]
    assert max_relative(online, mse_mm2(estimates, truth)) <= 1e-3
    estimates32 = run_filter_sequence(
        kind, config, offline["measured"], stamps, float32_messages=True
    )[0]
    truth32 = truth.astype(np.float32).astype(float)
    assert max_relative(online, mse_mm2(estimates32, truth32)) <= 1e-9


def test_raw_measurement_scored_like_offline(demo, offline):
    _, out, _ = demo
    _, online = online_mse(out, MEASURED)
    measured32 = offline["measured"][0].astype(np.float32).astype(float)
    truth32 = offline["truth"].astype(np.float32).astype(float)
    assert max_relative(online, mse_mm2(measured32, truth32)) <= 1e-9
    assert max_relative(online, mse_mm2(offline["measured"][0], offline["truth"])) <= 1e-3


def test_demo_outputs_table_bag_and_figure(demo, offline):
    summary, out, printed = demo
    n_frames = offline["truth"].shape[0]
    table = printed[-1]
    assert table == summary["table"]
    for label in ("EKF", "UKF", "raw measured"):
        assert any(
            line.startswith(label) and f" {n_frames} " in line for line in table.splitlines()
        )
    for topic in (*TOPICS.values(), MEASURED):
        assert summary["topics"][topic]["frames"] == n_frames
    assert Path(summary["figure"]).stat().st_size > 10_000
    metadata = yaml.safe_load((out / "bag" / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"
    ]
    counts = {
        t["topic_metadata"]["name"]: t["message_count"]
        for t in metadata["topics_with_message_count"]
    }
    assert counts == {
        "/landmarks/ground_truth": n_frames,
        MEASURED: n_frames,
        **dict.fromkeys(TOPICS.values(), n_frames),
        "/evaluation/mse": 3 * n_frames,
    }
    with AnyReader([out / "bag"]) as reader:
        assert sum(1 for _ in reader.messages()) == sum(counts.values())
