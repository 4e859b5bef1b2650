"""The paper experiment's inner loop: batched trackers vs one ``LandmarkStep`` per sequence.

    nice .venv/bin/python -m bench.reproduction.experiment_step_cost [--users 1] [--videos 1,2]
        [--realizations 20] [--rounds 5]

Per round, interleaved (batched, then steps, so both see the same load), for the stochastic
case's EKF and UKF over the chosen videos × realizations (the default frames of each video):

- ``batched``: ``research.paper._run_group``, what ``face-filter experiment`` runs: the
  measurements (V, R, T, N, 3) drawn, then ``run_filter_sequence`` with videos × realizations as
  one batch of the fast filters, and the per-frame MSE;
- ``steps``: the same measurements, one :class:`~face_filter.pipeline.landmark_step.LandmarkStep`
  per (video, realization) built from the node's parameters, each frame as a node gets it: the
  measurement's PointCloud2 CDR, parsed, ``step.process``, the estimate read back from its CDR,
  then the same MSE;
- ``sequences``: the same trackers as ``batched`` (``run_filter_sequence``, no messages) but one
  (video, realization) at a time, which splits the steps' cost into the batching lost and the
  messages' encoding, parsing and decoding.

Reports each path's wall time per round, the ratio steps / batched (median, min, max over rounds,
``bench.common.ratio_summary``), and the largest relative difference of the two paths' MSE
against the batched path fed float32-rounded measurements (the steps carry float32 messages:
0 when both run the same filter) and against the experiment's float64 batched numbers.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from bench.common import log, machine, main_for, ratio_summary
from face_filter.cli_args import parse_range
from face_filter.core.metrics import mse_mm2
from face_filter.core.tracker import frame_stamps_ns
from face_filter.data.noise import gaussian_measurements
from face_filter.data.sequence import ground_truth_m, open_database
from face_filter.io.pointcloud import cloud_to_points
from face_filter.io.pointcloud_cdr import float32_cloud_cdr, parse_pointcloud2
from face_filter.pipeline.landmark_step import OUTPUT_TOPIC, LandmarkStep
from face_filter.pipeline.landmarks import landmark_settings
from face_filter.research.paper import (
    ExperimentResult,
    _run_group,
    default_case_setup,
    run_filter_sequence,
)

FILTERS = ("ekf", "ukf")
SEED = 0
WANTED = frozenset({OUTPUT_TOPIC})
XYZ_FIELDS = ("x", "y", "z")


def step_settings(kind: str, setup, n_landmarks: int):
    """The node parameters of ``setup``'s filter; the settings' config is checked equal to it."""
    config = setup.filter_config
    settings = landmark_settings(
        {
            "filter_type": kind,
            "model": config.model,
            "measurement_noise_std": config.measurement_noise_std,
            "process_noise_std": config.process_noise_std,
            "velocity_noise_std": config.velocity_noise_std,
            "n_landmarks": n_landmarks,
        }
    )
    assert settings.config == config, (settings.config, config)
    return settings


def steps_mse(kind: str, setup, z: np.ndarray, truth: np.ndarray, stamps: np.ndarray):
    """Per-frame MSE (V, R, T) of ``z`` (V, R, T, N, 3) through one LandmarkStep per sequence."""
    n_videos, n_real, n_frames, n_points = z.shape[:4]
    settings = step_settings(kind, setup, n_points)
    estimates = np.empty_like(z)
    buffer = np.empty((n_points, 3), dtype="<f4")
    for v in range(n_videos):
        for r in range(n_real):
            step = LandmarkStep.build(settings)
            for k in range(n_frames):
                buffer[:] = z[v, r, k]
                sec, nanosec = divmod(int(stamps[k]), 1_000_000_000)
                cdr = float32_cloud_cdr(buffer, XYZ_FIELDS, sec, nanosec, "camera")
                result = step.process(parse_pointcloud2(cdr), WANTED)
                estimates[v, r, k] = cloud_to_points(
                    parse_pointcloud2(result.payload(OUTPUT_TOPIC))
                )
    return mse_mm2(estimates, truth[:, None])


def run(users: str, videos: str, realizations: int, rounds: int) -> dict:
    setup = default_case_setup("stochastic")
    db = open_database()
    (user,) = parse_range(users)
    group = parse_range(videos)
    truths = {v: ground_truth_m(db, user, v) for v in group}
    truth = np.stack([truths[v] for v in group])
    stamps = frame_stamps_ns(truth.shape[1], 30.0)
    chunk = range(realizations)
    z = np.stack(
        [
            gaussian_measurements(truths[v], setup.data_noise_std_m, SEED, user, v, chunk)
            for v in group
        ]
    )
    times = {"batched": [], "sequences": [], "steps": []}
    for index in range(rounds):
        started = time.perf_counter()
        result = ExperimentResult(setup)
        options = {"implementation": "fast", "fps": 30.0, "dt_s": 0.0, "example_video": group[0]}
        _run_group(result, setup, user, group, truths, realizations, SEED, FILTERS, **options)
        times["batched"].append(time.perf_counter() - started)
        started = time.perf_counter()
        for kind in FILTERS:
            for v in range(len(group)):
                for r in range(realizations):
                    estimates = run_filter_sequence(kind, setup.filter_config, z[v, r], stamps)
                    mse_mm2(estimates, truth[v])
        times["sequences"].append(time.perf_counter() - started)
        started = time.perf_counter()
        stepped = {kind: steps_mse(kind, setup, z, truth, stamps) for kind in FILTERS}
        times["steps"].append(time.perf_counter() - started)
        last = {path: seconds[-1] for path, seconds in times.items()}
        log(f"round {index}: " + ", ".join(f"{path} {t:.3f} s" for path, t in last.items()))
    check = {}
    for kind in FILTERS:
        est32 = run_filter_sequence(kind, setup.filter_config, z, stamps, float32_messages=True)
        batched = np.stack([result.frame_mse[(kind, user, v)] for v in group])  # (V, T)
        same_inputs = _max_relative(stepped[kind], mse_mm2(est32, truth[:, None]))
        check[kind] = {  # as text: the JSON's floats are rounded to 4 digits
            "steps_vs_float32_batched": f"{same_inputs:.2e}",
            "steps_vs_batched": f"{_max_relative(stepped[kind].mean(axis=1), batched):.2e}",
        }
    return {
        "machine": machine(),
        "configuration": {
            "case": "stochastic",
            "filters": FILTERS,
            "user": user,
            "videos": group,
            "realizations": realizations,
            "frames": int(truth.shape[1]),
            "landmarks": int(truth.shape[2]),
            "messages_per_round": len(FILTERS) * len(group) * realizations * int(truth.shape[1]),
        },
        "seconds": times,
        "steps_over_batched": ratio_summary(times["steps"], times["batched"]),
        "sequences_over_batched": ratio_summary(times["sequences"], times["batched"]),
        "steps_over_sequences": ratio_summary(times["steps"], times["sequences"]),
        "us_per_message": {
            path: 1e6
            * float(np.median(t))
            / (len(FILTERS) * len(group) * realizations * len(stamps))
            for path, t in times.items()
        },
        "mse_relative_difference": check,
    }


def _max_relative(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b) / np.abs(b)))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--users", default="1")
    parser.add_argument("--videos", default="1,2")
    parser.add_argument("--realizations", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=5)
    return parser


if __name__ == "__main__":
    main_for(run, build_parser)
