"""Is a short track's lag the smoother's or the lag metric's? Per face of annotate's inputs.

For every face of a bag (``face-filter detect``'s, or annotate's ``bag/``) with at least 3
frames, the landmark RTS of ``face-filter annotate`` (``tools.annotate_smoothing``, the
``real_faces`` settings) and:

- ``lag_ms``: summary.json's lag of the estimate x̂ against the raw landmarks z;
- ``reversed_ms`` and ``reversed_max_mm``: the same RTS run on the time-reversed track, reversed
  back: a smoother without a lag of its own gives the same estimate (it is symmetric in time but
  for its initial prior), so the same lag;
- ``zero_lag_ms`` (mean ± sd over ``--draws``): the metric on data of known zero lag with this
  face's motion and noise: x̂ as the truth, plus the face's residuals z − x̂ resampled with
  replacement, smoothed again and read by the same metric. Its mean is what the metric reads on
  a track of this shape and length when nothing lags; its sd, how finely it resolves a lag.

    .venv/bin/python -m bench.real_video.annotate_lag_noise BAG... [--draws 40] [--json F]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from face_filter.outputs import write_json
from face_filter.tools.annotate_input import read_recording
from face_filter.tools.annotate_smoothing import (
    pearson_lag_frames,
    real_face_settings,
    smooth_landmarks,
)


def face_lag_noise(z: np.ndarray, dt: np.ndarray, period_ms: float, draws: int, seed: int = 24):
    """The readings of the module docstring for one face track z (T, N, 3) m."""
    settings, _ = real_face_settings()
    x, _ = smooth_landmarks(z, dt, "rts", 0, settings)
    xr, _ = smooth_landmarks(z[::-1].copy(), dt[::-1].copy(), "rts", 0, settings)
    xr = xr[::-1]
    residuals = z - x
    rng = np.random.default_rng(seed)
    zero = []
    for _ in range(draws):
        synthetic = x + residuals[rng.integers(0, z.shape[0], z.shape[0])]
        again, _ = smooth_landmarks(synthetic, dt, "rts", 0, settings)
        zero.append(pearson_lag_frames(again, synthetic) * period_ms)
    return {
        "frames": int(z.shape[0]),
        "lag_ms": pearson_lag_frames(x, z) * period_ms,
        "reversed_ms": pearson_lag_frames(xr, z) * period_ms,
        "reversed_max_mm": float(np.nanmax(np.abs(x - xr)) * 1e3),
        "zero_lag_mean_ms": float(np.nanmean(zero)),
        "zero_lag_sd_ms": float(np.nanstd(zero)),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("bags", nargs="+", type=Path)
    p.add_argument("--draws", type=int, default=40)
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    results = {}
    for bag in args.bags:
        recording = read_recording(bag, bag.name)
        period_ms = float(np.median(np.diff(recording.stamps_ns))) / 1e6
        for face_id, face in recording.faces.items():
            seen = np.flatnonzero(face.detected)
            if seen.size < 3:
                continue
            span = slice(seen[0], seen[-1] + 1)
            dt = np.diff(recording.stamps_ns[span]) / 1e9
            r = face_lag_noise(face.z_m[span], dt, period_ms, args.draws)
            results[f"{bag.name} {face_id}"] = r
            print(
                f"{bag.name} {face_id} ({r['frames']} frames): lag {r['lag_ms']:+.2f} ms, "
                f"time-reversed RTS {r['reversed_ms']:+.2f} ms (estimates within "
                f"{r['reversed_max_mm']:.2f} mm); the metric on zero-lag data like it "
                f"{r['zero_lag_mean_ms']:+.2f} ± {r['zero_lag_sd_ms']:.2f} ms"
            )
    if args.json:
        write_json(args.json, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
