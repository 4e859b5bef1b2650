"""A ground truth with real-sized noise: the astronaut sequence turned and damaged as a camera
would (``face_filter.detector.astronaut --degrade``), the filters scored against the known motion.

    .venv/bin/python -m bench.real_video.astronaut_degraded [--out docs/results/data]
        [--degrade real|mild] [--detections NPZ]

Needs the detector environment (``make detector``). The detections go into a bag as ``face-filter
detect`` writes it (upna54, default intrinsics, a face id held over the exit so one track covers
the sequence), each filter runs through replay's code on the bag's ``/humans/faces/f00000/...``
topic (so ``auto`` picks the ``real_faces`` profile for the default), and the estimates are
projected back to pixels. Scored on the frames F where the whole face is in view, away from the
exit and return (frames < 180 or ≥ 275), and where the detector and every filter have a value.
With e_{n,c}(t) = estimate − truth of landmark n, coordinate c (u or v), px, and ⟨·⟩ the mean
over t ∈ F (:func:`decompose`):

    MSE = mean_n Σ_c ⟨e²⟩ = bias² + variance part,
    bias² = mean_n Σ_c ⟨e⟩²,   variance part = mean_n Σ_c ⟨(e − ⟨e⟩)²⟩,

the standard split per landmark coordinate over time (the bias is a constant per-landmark
offset, which no temporal filter can remove). The variance part is split once more into its
slow and fast parts (:func:`slow_fast`): e − ⟨e⟩ low-passed by a centred 9-frame moving mean
(0.3 s, first zero at 3.3 Hz) and the rest. The white part σ̂ is
:func:`~bench.real_video.white_noise.white_noise_px`, the estimator used on the real clips;
white noise of σ̂ per coordinate adds 2σ̂² px² to the variance part, so 2σ̂²/variance bounds what
any temporal filter could remove. Issue #23's target: the default filter's variance part ≤ 0.5 ×
the detector's, and its MSE never above the detector's.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from bench.real_video.white_noise import white_noise_px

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


SLOW_WINDOW = 9  # frames: the centred moving mean of slow_fast


def decompose(error: np.ndarray) -> dict:
    """MSE, bias² and variance part, px², of (F, N, 2) errors over the F frames (the module
    docstring's equations; each computed on its own, so that they add up is a check)."""
    mean = error.mean(axis=0)
    return {
        "mse_px2": float(np.mean(np.sum(error**2, axis=-1))),
        "bias2_px2": float(np.mean(np.sum(mean**2, axis=-1))),
        "variance_px2": float(np.mean(np.sum((error - mean) ** 2, axis=(0, -1)) / len(error))),
    }


def longest_run(frames: np.ndarray) -> slice:
    """The longest run of consecutive True in ``frames``."""
    best, start = slice(0, 0), None
    for k, on in enumerate([*frames.tolist(), False]):
        if on and start is None:
            start = k
        elif not on and start is not None:
            if k - start > best.stop - best.start:
                best = slice(start, k)
            start = None
    return best


def slow_fast(error: np.ndarray) -> dict:
    """The variance part of (T, N, 2) consecutive-frame errors split into its slow part (the
    demeaned error's centred SLOW_WINDOW-frame moving mean) and its fast part (the rest), px²,
    each as mean_n Σ_c of the mean square over the frames where the window fits."""
    centred = error - error.mean(axis=0)
    kernel = np.ones(SLOW_WINDOW) / SLOW_WINDOW
    flat = centred.reshape(len(error), -1)
    slow = np.stack([np.convolve(x, kernel, mode="valid") for x in flat.T], axis=1)
    half = SLOW_WINDOW // 2
    fast = flat[half : len(error) - half] - slow
    n_landmarks = error.shape[1]
    return {
        "slow_px2": float(np.sum(np.mean(slow**2, axis=0)) / n_landmarks),
        "fast_px2": float(np.sum(np.mean(fast**2, axis=0)) / n_landmarks),
    }


def score(estimate: np.ndarray, truth: np.ndarray, frames: np.ndarray) -> dict:
    """:func:`decompose` over ``frames``, :func:`slow_fast` over their longest run, and the
    white part σ̂ px of the error (``white_px``) and of the estimate itself (``white_raw_px``,
    as measured on the real clips, motion included) over triples of scored frames."""
    error = estimate - truth
    masked = np.where(frames[:, None, None], error, np.nan)
    return {
        **decompose(error[frames]),
        **slow_fast(error[longest_run(frames)]),
        "white_px": white_noise_px(masked),
        "white_raw_px": white_noise_px(np.where(frames[:, None, None], estimate, np.nan)),
    }


def detections_npz(work: Path, level: str) -> Path:
    """Run the detector environment on the degraded sequence; the .npz it writes."""
    from face_filter.detector.command import default_detector_python

    npz = work / "astronaut_degraded.npz"
    command = [str(default_detector_python()), "-m", "face_filter.detector.astronaut"]
    subprocess.run([*command, "--out", str(npz), "--degrade", level], check=True, timeout=1800)
    return npz


def filter_estimates(npz: Path, filters: dict, work: Path) -> tuple:
    """(truth (T, 54, 2) px, scored frames (T,), {name: (T, 54, 2) px estimates, NaN = none})
    of the detections in ``npz``: "detector (raw)" and each of ``filters`` (name -> (kind,
    parameter values)) through replay's code; scored = in view, away from the exit and return,
    and with a value in every estimate."""
    from face_filter.core.layouts import UPNA54
    from face_filter.detector.astronaut import EXIT_START
    from face_filter.detector.command import BagSettings, face_topic, write_detection_bag
    from face_filter.detector.geometry import Intrinsics, project
    from face_filter.detector.mesh import load_detections
    from face_filter.io.bag import iter_bag_messages
    from face_filter.io.pointcloud import cloud_to_points
    from face_filter.io.pointcloud_cdr import parse_pointcloud2
    from face_filter.tools.replay import default_node_name, replay_bag, replay_settings

    detections = load_detections(npz)
    with np.load(npz) as data:
        truth = data["truth_px"][:, list(UPNA54.indices)]
        frames = data["in_view"].copy()
    n = detections.stamps_ns.size
    camera = Intrinsics.default(detections.width, detections.height)
    bag = work / "bag"
    write_detection_bag(bag, [detections], [camera], BagSettings(UPNA54, max_missed=90))
    frames[EXIT_START:275] = False
    raw = np.full((n, UPNA54.n_landmarks, 2), np.nan)
    raw[detections.det_frame] = UPNA54.take(detections.det_points[:, :, :2])
    estimates = {"detector (raw)": raw}
    frame_of = {int(s): k for k, s in enumerate(detections.stamps_ns)}
    measured = face_topic("f00000", "landmarks/measured")
    for k, (name, (kind, values)) in enumerate(filters.items()):
        settings = replay_settings(
            kind, values, default_node_name(kind), warn=None, measured_topic=measured
        )
        out = work / f"filter{k}"
        replay_bag(bag, out, settings, measured, "/landmarks/filtered", warn=None)
        estimate = np.full_like(raw, np.nan)
        for message in iter_bag_messages(out, ["/landmarks/filtered"]):
            cloud = parse_pointcloud2(message.data)
            stamp = cloud.header.stamp.sec * 1_000_000_000 + cloud.header.stamp.nanosec
            estimate[frame_of[stamp]] = project(cloud_to_points(cloud), camera)
        estimates[name] = estimate
    for estimate in estimates.values():
        frames &= np.isfinite(estimate).all(axis=(1, 2))
    return truth, frames, estimates


def main(argv: list[str] | None = None) -> int:
    from face_filter.detector.astronaut import DEFAULT_DEGRADATION, DEGRADATIONS

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("out/astronaut_degraded"))
    p.add_argument("--degrade", choices=sorted(DEGRADATIONS), default=DEFAULT_DEGRADATION)
    p.add_argument("--detections", type=Path, help="an .npz already written by --degrade")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="astronaut_") as tmp:
        work = Path(tmp)
        npz = args.detections or detections_npz(work, args.degrade)
        truth, frames, estimates = filter_estimates(npz, FILTERS, work)
    rows = {name: score(estimate, truth, frames) for name, estimate in estimates.items()}
    base = rows["detector (raw)"]
    print(
        "| | MSE px² | bias² px² | variance part px² | × detector's | slow px² | fast px² "
        "| white σ̂ px (of e) | 2σ̂²/variance | σ̂ of u px |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, r in rows.items():
        ratio = r["variance_px2"] / base["variance_px2"]
        share = 2 * r["white_px"] ** 2 / r["variance_px2"]
        print(
            f"| {name} | {r['mse_px2']:.3f} | {r['bias2_px2']:.3f} | {r['variance_px2']:.3f} | "
            f"{ratio:.2f} | {r['slow_px2']:.3f} | {r['fast_px2']:.3f} | {r['white_px']:.3f} | "
            f"{share:.2f} | {r['white_raw_px']:.3f} |"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    result = {"degradation": args.degrade, "scored_frames": int(frames.sum()), "rows": rows}
    name = "astronaut_degraded.json" if args.degrade == DEFAULT_DEGRADATION else None
    name = name or f"astronaut_degraded_{args.degrade}.json"
    (args.out / name).write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
