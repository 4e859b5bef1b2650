"""How much of MediaPipe's image jitter is a motion of the whole face, and what the rigid head
plus slow offsets (``image_depth.image_model rigid_offsets``) does to expressions.

    .venv/bin/python -m bench.real_video.rigid_share BAG... [--sigma-def 0.2 0.1 0.05 ...]

Each BAG is a ``face-filter detect`` bag (the face seen in most frames, as
:func:`bench.real_video.frontier.read_clip` reads it). Per clip:

- the **rigid share** of the raw image jitter: with m_t the 2N normalised image coordinates
  (x/z, y/z) and Π_t the projection on the span of a small 6-DoF motion of the points at frame t
  (:func:`face_filter.core.filters.rigid_image.rigid_basis`, depths = the measured z),
  Σ_t |Π_t Δ²m_t|² / Σ_t |Δ²m_t|²; and the common shift's share alone (the mean of a and of b).
  For noise independent per landmark they would be 6 / 2N and 2 / 2N;
- for the per-landmark model and ``rigid_offsets`` at each σ_def: J, J_px, the lag (the
  frontier's :func:`~bench.real_video.frontier.score`) and the **expression lag** and jitter:
  the Pearson lag and J of the similarity-aligned shape (each frame's image points
  Procrustes-aligned, scale + rotation + shift, to the clip's mean raw shape; what is left is
  expression and out-of-plane turn) of the estimate against the raw's.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from bench.real_video.frontier import jitter, read_clip, run, score
from face_filter.core.filters.rigid_image import rigid_basis
from face_filter.tools.annotate_smoothing import pearson_lag_frames

DEFAULT_SIGMA_DEF = (0.2, 0.1, 0.05, 0.03, 0.01)


def image(points: np.ndarray) -> np.ndarray:
    """(T, N, 3) m -> (T, N, 2) normalised image coordinates x/z, y/z."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return points[..., :2] / points[..., 2:3]


def rigid_shares(points: np.ndarray) -> tuple[float, float]:
    """(6-DoF span's share, common shift's share) of the raw Δ² power (module docstring), over
    the frame triples where every point is measured."""
    ab = image(points)
    n = ab.shape[1]
    m = np.concatenate([ab[..., 0], ab[..., 1]], axis=-1)
    d2 = m[2:] - 2 * m[1:-1] + m[:-2]
    total = rigid = shift = 0.0
    for t, y in enumerate(d2):
        if not (np.isfinite(y).all() and np.isfinite(points[t + 1]).all()):
            continue
        a, b = ab[t + 1, :, 0], ab[t + 1, :, 1]
        q, _ = np.linalg.qr(rigid_basis(a, b, 1.0 / points[t + 1, :, 2]))
        total += float(y @ y)
        rigid += float(np.sum((q.T @ y) ** 2))
        shift += n * (y[:n].mean() ** 2 + y[n:].mean() ** 2)
    return rigid / total, shift / total


def aligned_shape(ab: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Each frame's (N, 2) points similarity-aligned to ``reference`` less it (NaN frames
    stay NaN): the expression and out-of-plane part of the shape."""
    out = np.full(ab.shape, np.nan)
    ref = reference - reference.mean(axis=0)
    for t, x in enumerate(ab):
        if not np.isfinite(x).all():
            continue
        xc = x - x.mean(axis=0)
        u, s, vt = np.linalg.svd(xc.T @ ref)
        rotation = u @ vt
        out[t] = (s.sum() / np.sum(xc**2)) * xc @ rotation - ref
    return out


def expression_scores(est: np.ndarray, raw: np.ndarray, period_s: float) -> dict:
    """The expression lag (ms) and jitter (× raw) of the module docstring."""
    ab_raw = image(raw)
    seen = np.isfinite(ab_raw).all(axis=(1, 2))
    reference = ab_raw[seen].mean(axis=0)
    shape_raw = aligned_shape(ab_raw, reference)
    shape_est = aligned_shape(image(np.where(np.isfinite(raw), est, np.nan)), reference)
    return {
        "expression_lag_ms": pearson_lag_frames(shape_est, shape_raw) * period_s * 1e3,
        "expression_J": jitter(shape_est, shape_raw),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("bags", nargs="+", type=Path, help="face-filter detect bags")
    p.add_argument("--sigma-def", type=float, nargs="+", default=list(DEFAULT_SIGMA_DEF))
    args = p.parse_args(argv)
    settings = {"per_landmark": {"image_depth.image_model": "per_landmark"}}
    for s in args.sigma_def:
        settings[f"rigid_offsets σ_def {s:g}"] = {
            "image_depth.image_model": "rigid_offsets",
            "image_depth.deformation_acceleration_std": s,
        }
    for bag in args.bags:
        clip = read_clip(bag)
        period = float(np.median(np.diff(clip["stamps"]))) / 1e9
        rigid, shift = rigid_shares(clip["z"])
        n = clip["z"].shape[1]
        print(
            f"\n**{bag.name}**: raw image Δ² power in the 6-DoF span {rigid:.2f}, common shift "
            f"{shift:.2f} (independent per landmark: {6 / (2 * n):.3f}, {2 / (2 * n):.3f})\n"
        )
        print("| model | J | J_px | lag ms | expression lag ms | expression J |")
        print("|---|---|---|---|---|---|")
        for name, values in settings.items():
            est = run("ukf", {"coordinates": "image_depth", **values}, 0, clip)
            r = score(est, clip["z"], period, clip["K"], 0)
            e = expression_scores(est, clip["z"], period)
            print(
                f"| {name} | {r['J']:.3f} | {r['J_px']:.3f} | {r['lag_ms']:.1f} | "
                f"{e['expression_lag_ms']:.1f} | {e['expression_J']:.3f} |"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
