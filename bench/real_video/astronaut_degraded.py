"""A ground truth with real-sized noise: the astronaut sequence turned and damaged as a camera
would (``face_filter.detector.astronaut --degrade``), the filters scored against the known motion.

    .venv/bin/python -m bench.real_video.astronaut_degraded [--out docs/results/data]

Needs the detector environment (``make detector``). The detections go into a bag as ``face-filter
detect`` writes it (upna54, default intrinsics, a face id held over the exit so one track covers
the sequence), each filter runs through replay's code on the bag's ``/humans/faces/f00000/...``
topic (so ``auto`` picks the ``real_faces`` profile for the default), and the estimates are
projected back to pixels. Scored on the frames where the whole face is in view and away from the
exit and return (frames < 180 or ≥ 275), per landmark: **MSE** px² against the truth, and its
**variance part**, the mean over landmarks of the error's variance over time (MSE = bias² +
variance; the bias is the detector's per-landmark offset, which no temporal filter can remove).
Issue #23's target: the default filter's variance part ≤ 0.5 × the detector's, and its MSE never
above the detector's.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

FILTERS = {
    "default (replay --filter ukf, profile real_faces)": ("ukf", {}),
    "paper default (ekf random_walk)": ("ekf", {"profile": "paper"}),
    "ekf constant_velocity (paper profile)": (
        "ekf",
        {"profile": "paper", "model": "constant_velocity"},
    ),
    "one_euro tuned (0.3 Hz, beta 100)": (
        "one_euro",
        {"one_euro.min_cutoff": 0.3, "one_euro.beta": 100.0},
    ),
}


def detect(out: Path) -> Path:
    from face_filter.detector.command import default_detector_python

    npz = out / "astronaut_degraded.npz"
    command = [str(default_detector_python()), "-m", "face_filter.detector.astronaut"]
    subprocess.run([*command, "--out", str(npz), "--degrade"], check=True, timeout=1800)
    return npz


def score(estimate: np.ndarray, truth: np.ndarray, frames: np.ndarray) -> dict:
    """MSE, its variance part and bias², px², over ``frames``; and the error's white part σ̂ px,
    1.4826 · MAD(Δ²e) / √6 over triples of scored frames (what a temporal filter can remove;
    the rest of the variance is slow, e.g. a pose-dependent detector bias)."""
    error = (estimate - truth)[frames]  # (F, N, 2)
    mse = float(np.mean(np.sum(error**2, axis=-1)))
    variance = float(np.mean(np.sum(error.var(axis=0), axis=-1)))
    e = estimate - truth
    triple = frames[2:] & frames[1:-1] & frames[:-2]
    d2 = (e[2:] - 2 * e[1:-1] + e[:-2])[triple]
    white = float(1.4826 * np.median(np.abs(d2 - np.median(d2, axis=0))) / np.sqrt(6))
    return {
        "mse_px2": mse,
        "variance_px2": variance,
        "bias2_px2": mse - variance,
        "white_px": white,
    }


def main(argv: list[str] | None = None) -> int:
    from face_filter.core.layouts import UPNA54
    from face_filter.detector.astronaut import EXIT_START
    from face_filter.detector.command import BagSettings, face_topic, write_detection_bag
    from face_filter.detector.geometry import Intrinsics, project
    from face_filter.detector.mesh import load_detections
    from face_filter.io.bag import iter_bag_messages
    from face_filter.io.pointcloud import cloud_to_points
    from face_filter.io.pointcloud_cdr import parse_pointcloud2
    from face_filter.tools.replay import default_node_name, replay_bag, replay_settings

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("out/astronaut_degraded"))
    p.add_argument("--detections", type=Path, help="an .npz already written by --degrade")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="astronaut_") as tmp:
        work = Path(tmp)
        npz = args.detections or detect(work)
        detections = load_detections(npz)
        with np.load(npz) as data:
            extra = {key: data[key] for key in ("truth_px", "in_view")}
        n = detections.stamps_ns.size
        camera = Intrinsics.default(detections.width, detections.height)
        bag = work / "bag"
        write_detection_bag(bag, [detections], [camera], BagSettings(UPNA54, max_missed=90))
        truth = extra["truth_px"][:, list(UPNA54.indices)]
        frames = extra["in_view"].copy()
        frames[EXIT_START:275] = False
        raw = np.full((n, UPNA54.n_landmarks, 2), np.nan)
        raw[detections.det_frame] = UPNA54.take(detections.det_points[:, :, :2])
        frames &= np.isfinite(raw).all(axis=(1, 2))
        frame_of = {int(s): k for k, s in enumerate(detections.stamps_ns)}
        rows = {"detector (raw)": score(raw, truth, frames)}
        measured = face_topic("f00000", "landmarks/measured")
        for name, (kind, values) in FILTERS.items():
            settings = replay_settings(
                kind, values, default_node_name(kind), warn=None, measured_topic=measured
            )
            out = work / name.split()[0]
            replay_bag(bag, out, settings, measured, "/landmarks/filtered", warn=None)
            estimate = np.full_like(raw, np.nan)
            for message in iter_bag_messages(out, ["/landmarks/filtered"]):
                cloud = parse_pointcloud2(message.data)
                stamp = cloud.header.stamp.sec * 1_000_000_000 + cloud.header.stamp.nanosec
                estimate[frame_of[stamp]] = project(cloud_to_points(cloud), camera)
            rows[name] = {"profile": settings.profile.name, **score(estimate, truth, frames)}
    base = rows["detector (raw)"]
    print(
        "| | MSE px² | variance part px² | × detector's | bias² px² | white σ̂ px | × detector's |"
    )
    print("|---|---|---|---|---|---|---|")
    for name, r in rows.items():
        ratio = r["variance_px2"] / base["variance_px2"]
        white = r["white_px"] / base["white_px"]
        print(
            f"| {name} | {r['mse_px2']:.3f} | {r['variance_px2']:.3f} | {ratio:.2f} | "
            f"{r['bias2_px2']:.3f} | {r['white_px']:.3f} | {white:.2f} |"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    result = {"scored_frames": int(frames.sum()), "rows": rows}
    (args.out / "astronaut_degraded.json").write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
