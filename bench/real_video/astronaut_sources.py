"""Where the degraded astronaut's detector error comes from (issue #23, item 8's definitions).

    .venv/bin/python -m bench.real_video.astronaut_sources [--seeds 8]

Needs the detector environment. Renders the sequence of ``face_filter.detector.astronaut``
without damage, with each of :data:`~face_filter.detector.astronaut.ABLATIONS` (``real``'s steps
without sensor noise) and ``--seeds`` times at ``real`` with independent sensor noise, and
scores the raw detector on the frames :mod:`bench.real_video.astronaut_degraded` scores
(in view, away from the exit and return, detected in every render). It prints:

- the spread over time (:func:`~bench.real_video.astronaut_degraded.decompose`) of each
  render: what the frames' geometry alone gives, step by step;
- the split over renders (:func:`~bench.real_video.astronaut_degraded.ensemble_decompose`);
- the noise part (e − m, the renders' mean m removed, ×√(S/(S−1))) and the pose-dependent part
  (m less its mean over time) on the longest run of frames: autocorrelation (mean over the
  coordinates), power below 1 Hz and above 5 Hz (white: 2/30 and 20/30 of it at 30 fps);
- their share in the span of a homography of the points (8 dof: the exact motion of the planar
  photograph, the turn included) and of a common shift (2 dof), per frame at the truth's points
  (independent per landmark: 8/108 and 2/108).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from bench.real_video.astronaut_degraded import (
    DEFAULT_SEEDS,
    FIRST_SEED,
    decompose,
    detections_npz,
    ensemble_decompose,
    longest_run,
)

FPS = 30.0


def raw_errors(npz: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(detector − truth (T, 54, 2) px, NaN = not detected; truth (T, 54, 2); in view (T,))."""
    from face_filter.core.layouts import UPNA54
    from face_filter.detector.mesh import load_detections

    detections = load_detections(npz)
    with np.load(npz) as data:
        truth = data["truth_px"][:, list(UPNA54.indices)]
        in_view = data["in_view"].copy()
    raw = np.full(truth.shape, np.nan)
    raw[detections.det_frame] = UPNA54.take(detections.det_points[:, :, :2])
    return raw - truth, truth, in_view


def spectrum_shares(x: np.ndarray) -> dict:
    """Lag-1…3 autocorrelation and the power below 1 Hz / above 5 Hz of (T, N, 2) demeaned
    consecutive-frame errors (summed over the coordinates)."""
    flat = (x - x.mean(axis=0)).reshape(len(x), -1)
    power = np.sum(np.abs(np.fft.rfft(flat, axis=0)) ** 2, axis=1)
    f = np.fft.rfftfreq(len(flat), 1 / FPS)
    out = {f"rho{k}": float(np.mean(flat[k:] * flat[:-k]) / np.mean(flat**2)) for k in (1, 2, 3)}
    out["below_1Hz"] = float(power[f < 1].sum() / power.sum())
    out["above_5Hz"] = float(power[f >= 5].sum() / power.sum())
    return out


def span_basis(points: np.ndarray, kind: str) -> np.ndarray:
    """(108, dof) basis of a homography's (8) or a shift's (2) first-order image motion of the
    (54, 2) points, rows u_0…u_53, v_0…v_53 (coordinates centred and scaled for conditioning)."""
    one, zero = np.ones(len(points)), np.zeros(len(points))
    if kind == "shift":
        return np.concatenate([np.stack([one, zero], -1), np.stack([zero, one], -1)])
    u, v = ((points - points.mean(axis=0)) / 100.0).T
    top = np.stack([one, zero, u, v, zero, zero, -u * u, -u * v], -1)
    bottom = np.stack([zero, one, zero, zero, u, v, -u * v, -v * v], -1)
    return np.concatenate([top, bottom])


def span_share(x: np.ndarray, truth: np.ndarray, kind: str) -> float:
    """Share of the power of (..., F, 54, 2) errors in the span at each frame's truth points."""
    total = inside = 0.0
    for t in range(x.shape[-3]):
        q, _ = np.linalg.qr(span_basis(truth[t], kind))
        y = x[..., t, :, :]
        flat = np.concatenate([y[..., 0], y[..., 1]], axis=-1)
        total += float(np.sum(flat**2))
        inside += float(np.sum((flat @ q) ** 2))
    return inside / total


def render(work: Path, level: str | None, seed: int = FIRST_SEED) -> Path:
    if level is not None:
        return detections_npz(work, level, seed)
    import subprocess

    from face_filter.detector.command import default_detector_python

    npz = work / "undamaged.npz"
    command = [str(default_detector_python()), "-m", "face_filter.detector.astronaut"]
    subprocess.run([*command, "--out", str(npz)], check=True, timeout=1800)
    return npz


def main(argv: list[str] | None = None) -> int:
    from face_filter.detector.astronaut import ABLATIONS, EXIT_START

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=DEFAULT_SEEDS, help="renders at `real` (>= 2)")
    args = p.parse_args(argv)
    if args.seeds < 2:
        p.error(f"--seeds: must be >= 2, got {args.seeds}")
    with tempfile.TemporaryDirectory(prefix="astronaut_sources_") as tmp:
        work = Path(tmp)
        levels = {"undamaged (warps only)": None, **{k: k for k in ABLATIONS}}
        steps = {name: raw_errors(render(work, level)) for name, level in levels.items()}
        seeds = [raw_errors(render(work, "real", FIRST_SEED + k))[0] for k in range(args.seeds)]
    _, truth, in_view = steps["turn"]  # the turned truth, the same as real's
    E = np.stack(seeds)
    frames = in_view.copy()
    frames[EXIT_START:275] = False
    frames &= np.isfinite(E).all(axis=(0, 2, 3))
    for error, _, _ in steps.values():
        frames &= np.isfinite(error).all(axis=(1, 2))
    print(f"{frames.sum()} scored frames\n\n| render | spread over time px² |\n|---|---|")
    for name, (error, _, _) in steps.items():
        print(f"| {name} | {decompose(error[frames])['variance_px2']:.3f} |")
    print(f"| real (seed {FIRST_SEED}) | {decompose(E[0][frames])['variance_px2']:.3f} |")
    e = E[:, frames]
    split = ensemble_decompose(e)
    print("\n" + ", ".join(f"{k} {v:.3f}" for k, v in split.items()))
    run = longest_run(frames)
    S = len(E)
    mean = E[:, run].mean(axis=0)
    noise = (E[:, run] - mean) * np.sqrt(S / (S - 1))
    for name, part in (("noise", noise[0]), ("pose-dependent", mean - mean.mean(axis=0))):
        shares = ", ".join(f"{k} {v:.3f}" for k, v in spectrum_shares(part).items())
        print(f"{name}: {shares}")
    pose = e.mean(axis=0)
    for kind in ("homography", "shift"):
        print(
            f"{kind} span: noise {span_share(e - pose, truth[frames], kind):.2f}, "
            f"pose-dependent {span_share(pose - pose.mean(0), truth[frames], kind):.2f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
