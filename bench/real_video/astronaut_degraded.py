"""A ground truth with real-sized noise: the astronaut sequence turned and damaged as a camera
would (``face_filter.detector.astronaut --degrade``), the filters scored against the known motion.

    .venv/bin/python -m bench.real_video.astronaut_degraded [--out docs/results/data]
        [--degrade LEVEL] [--seeds N] [--detections NPZ...]

Needs the detector environment (``make detector``). The detections go into a bag as ``face-filter
detect`` writes it (upna54, default intrinsics, ``max_missed`` 90 so that a face id can be held
over the exit; the association may still open a second id when the face returns), each filter
runs through replay's code on each of the bag's ``/humans/faces/<id>/landmarks/measured``
topics (so ``auto`` picks the ``real_faces`` profile for the default), each frame taking the
estimate of the id that measured it, and the estimates are projected back to pixels. Scored on
the frames F where the whole face is in view, away from the exit and return (frames < 180 or
≥ 275), and where the detector and every filter have a value.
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
any temporal filter could remove.

That split over time counts as "variance" every error that changes with time, and on this
fixture most of it does not come from the camera's noise: the detector's error is, for the most
part, a function of the frame's geometry (where MediaPipe puts its 3D face model's points on a
turned, blurred planar photograph), the same in every render of it. So the bench also renders
the same motion ``--seeds`` times with independent sensor noise (seeds 23, 24, …) and takes the
standard bias–variance decomposition of an estimator at each instant over the noise's
realisations s = 1…S (:func:`ensemble_decompose`): with m = ⟨e⟩_s per frame, landmark and
coordinate,

    MSE = ⟨e²⟩ = bias² + variance,   variance = mean_{t,n} Σ_c Σ_s (e − m)² / (S − 1),
    bias² = mean_{t,n} Σ_c m² − variance / S = constant + pose-dependent,

the constant part the per-landmark mean over time of m (what the split over time calls bias²),
the pose-dependent part the rest (m's change with the motion: identical in every render, so
no filter of the detections can tell it from the motion). The variance is the part a temporal
filter can act on. Issue #23's target: the default filter's variance ≤ 0.5 × the detector's,
and its MSE never above the detector's.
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
    "image_depth per_landmark (the previous default)": (
        "ukf",
        {
            "image_depth.image_model": "per_landmark",
            "image_depth.image_acceleration_std": 0.5,
            "image_depth.depth_acceleration_std": 0.2,
        },
    ),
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
FIRST_SEED, DEFAULT_SEEDS = 23, 8


def decompose(error: np.ndarray) -> dict:
    """MSE, bias² and variance part, px², of (F, N, 2) errors over the F frames (the module
    docstring's equations; each computed on its own, so that they add up is a check)."""
    mean = error.mean(axis=0)
    return {
        "mse_px2": float(np.mean(np.sum(error**2, axis=-1))),
        "bias2_px2": float(np.mean(np.sum(mean**2, axis=-1))),
        "variance_px2": float(np.mean(np.sum((error - mean) ** 2, axis=(0, -1)) / len(error))),
    }


def ensemble_decompose(errors: np.ndarray) -> dict:
    """MSE, bias² (constant and pose-dependent) and variance, px², of (S, F, N, 2) errors of S
    renders of the same F frames (the module docstring's equations; MSE = bias² + variance
    exactly, the variance unbiased)."""
    S = errors.shape[0]
    if S < 2:
        raise ValueError(f"the ensemble needs at least 2 renders, got {S}")
    m = errors.mean(axis=0)
    variance = float(np.mean(np.sum(np.sum((errors - m) ** 2, axis=0) / (S - 1), axis=-1)))
    bias2 = float(np.mean(np.sum(m**2, axis=-1))) - variance / S
    constant = float(np.mean(np.sum(m.mean(axis=0) ** 2, axis=-1)))
    return {
        "ens_mse_px2": float(np.mean(np.sum(errors**2, axis=-1))),
        "ens_bias2_px2": bias2,
        "ens_bias2_constant_px2": constant,
        "ens_bias2_pose_px2": bias2 - constant,
        "ens_variance_px2": variance,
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


def detections_npz(work: Path, level: str, seed: int = FIRST_SEED) -> Path:
    """Run the detector environment on the degraded sequence (sensor noise ``seed``); the .npz
    it writes."""
    from face_filter.detector.command import default_detector_python

    npz = work / f"astronaut_degraded_{seed}.npz"
    command = [str(default_detector_python()), "-m", "face_filter.detector.astronaut"]
    command += ["--out", str(npz), "--degrade", level, "--seed", str(seed)]
    subprocess.run(command, check=True, timeout=1800)
    return npz


def filter_estimates(npz: Path, filters: dict, work: Path) -> tuple:
    """(truth (T, 54, 2) px, scored frames (T,), {name: (T, 54, 2) px estimates, NaN = none})
    of the detections in ``npz``: "detector (raw)" and each of ``filters`` (name -> (kind,
    parameter values)) through replay's code; scored = in view, away from the exit and return,
    and with a value in every estimate."""
    from face_filter.core.layouts import UPNA54
    from face_filter.detector.astronaut import EXIT_START
    from face_filter.detector.command import BagSettings, write_detection_bag
    from face_filter.detector.geometry import Intrinsics, project
    from face_filter.detector.mesh import load_detections
    from face_filter.io.bag import bag_topic_info, iter_bag_messages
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
    # one filter per face id, as a node runs them: the association may open a new id when the
    # face returns from the exit; each frame takes the estimate of the id that measured it
    topics = [t for t in bag_topic_info(bag) if t.endswith("/landmarks/measured")]
    seen = {t: np.zeros(n, dtype=bool) for t in topics}
    for message in iter_bag_messages(bag, topics):
        cloud = parse_pointcloud2(message.data)
        stamp = cloud.header.stamp.sec * 1_000_000_000 + cloud.header.stamp.nanosec
        seen[message.topic][frame_of[stamp]] = np.isfinite(cloud_to_points(cloud)).all()
    for k, (name, (kind, values)) in enumerate(filters.items()):
        estimate = np.full_like(raw, np.nan)
        for j, measured in enumerate(topics):
            settings = replay_settings(
                kind, values, default_node_name(kind), warn=None, measured_topic=measured
            )
            out = work / f"filter{k}_{j}"
            replay_bag(bag, out, settings, measured, "/landmarks/filtered", warn=None)
            for message in iter_bag_messages(out, ["/landmarks/filtered"]):
                cloud = parse_pointcloud2(message.data)
                stamp = cloud.header.stamp.sec * 1_000_000_000 + cloud.header.stamp.nanosec
                if seen[measured][frame_of[stamp]]:
                    estimate[frame_of[stamp]] = project(cloud_to_points(cloud), camera)
        estimates[name] = estimate
    for estimate in estimates.values():
        frames &= np.isfinite(estimate).all(axis=(1, 2))
    return truth, frames, estimates


def ensemble(npzs: list[Path], work: Path) -> tuple[dict, int]:
    """Each estimate's row: :func:`score` on the first render, :func:`ensemble_decompose` over
    all of them, on the frames scored in every render; and how many frames those are."""
    runs = []
    for k, npz in enumerate(npzs):
        (work / f"render{k}").mkdir()
        runs.append(filter_estimates(npz, FILTERS, work / f"render{k}"))
    truth = runs[0][0]
    for other, _, _ in runs[1:]:
        if not np.array_equal(other, truth):
            raise ValueError("the renders do not share one motion: not an ensemble")
    frames = np.logical_and.reduce([f for _, f, _ in runs])
    rows = {}
    for name, first in runs[0][2].items():
        row = score(first, truth, frames)
        if len(runs) > 1:
            errors = np.stack([est[name][frames] - truth[frames] for _, _, est in runs])
            row.update(ensemble_decompose(errors))
        rows[name] = row
    return rows, int(frames.sum())


def print_tables(rows: dict) -> None:
    """The Markdown tables of docs/results/REAL_VIDEO.md (the ensemble's when there is one)."""
    base = rows["detector (raw)"]
    if "ens_variance_px2" in base:
        print("| | MSE px² | bias² const px² | bias² pose px² | variance px² | × detector's |")
        print("|---|---|---|---|---|---|")
        for name, r in rows.items():
            ratio = r["ens_variance_px2"] / base["ens_variance_px2"]
            print(
                f"| {name} | {r['ens_mse_px2']:.3f} | {r['ens_bias2_constant_px2']:.3f} | "
                f"{r['ens_bias2_pose_px2']:.3f} | {r['ens_variance_px2']:.3f} | {ratio:.2f} |"
            )
        print()
    print(
        "| | MSE px² | bias² px² | spread over time px² | × detector's | slow px² | fast px² "
        "| white σ̂ px (of e) | 2σ̂²/spread | σ̂ of u px |"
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


def main(argv: list[str] | None = None) -> int:
    from face_filter.detector.astronaut import DEFAULT_DEGRADATION, DEGRADATIONS

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("out/astronaut_degraded"))
    p.add_argument("--degrade", choices=sorted(DEGRADATIONS), default=DEFAULT_DEGRADATION)
    p.add_argument(
        "--seeds",
        type=int,
        default=DEFAULT_SEEDS,
        help=f"renders with independent sensor noise (seeds {FIRST_SEED}, {FIRST_SEED + 1}, "
        f"...) for the bias-variance decomposition; 1: the split over time only "
        f"(default {DEFAULT_SEEDS})",
    )
    p.add_argument(
        "--detections", type=Path, nargs="+", help=".npz files already written by --degrade"
    )
    args = p.parse_args(argv)
    if args.seeds < 1:
        p.error(f"--seeds: must be >= 1, got {args.seeds}")
    with tempfile.TemporaryDirectory(prefix="astronaut_") as tmp:
        work = Path(tmp)
        npzs = args.detections or [
            detections_npz(work, args.degrade, FIRST_SEED + k) for k in range(args.seeds)
        ]
        rows, scored = ensemble(npzs, work)
    print_tables(rows)
    args.out.mkdir(parents=True, exist_ok=True)
    result = {
        "degradation": args.degrade,
        "renders": len(npzs),
        "scored_frames": scored,
        "rows": rows,
    }
    name = "astronaut_degraded.json" if args.degrade == DEFAULT_DEGRADATION else None
    name = name or f"astronaut_degraded_{args.degrade}.json"
    (args.out / name).write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
