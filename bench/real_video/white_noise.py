"""The robust frame-to-frame white-noise estimate of landmark tracks (no ROS imports).

With Δ²u_t = u_{t+1} − 2u_t + u_{t−1} over three consecutive frames, white noise of σ gives
var(Δ²u) = 6σ², so σ̂ = 1.4826 · MAD(Δ²u) / √6 per coordinate, median over the coordinates.
Motion adds to Δ²u: on raw detections it is an upper bound on the noise.
"""

from __future__ import annotations

import numpy as np

MAD_TO_SIGMA = 1.4826


def white_noise_px(pixels: np.ndarray) -> float:
    """σ̂ of the module docstring from (T, N, 2) pixels (NaN = not detected; a triple with any
    NaN coordinate is dropped)."""
    d2 = pixels[2:] - 2 * pixels[1:-1] + pixels[:-2]
    d2 = d2.reshape(d2.shape[0], -1)
    d2 = d2[np.isfinite(d2).all(axis=1)]
    mad = np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0)
    return float(np.median(MAD_TO_SIGMA * mad / np.sqrt(6.0)))
