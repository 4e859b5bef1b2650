"""Rauch–Tung–Striebel smoothers of the landmark filters: whole sequences (RTS) and a fixed lag.

Forward: a fast Kalman filter (``BatchedEKF``/``ScalarAxisEKF``, optionally wrapped in
``robust.RobustFilter`` so gated outliers stay out of the labels) keeps, per step k, the filtered
(x_k, P_k) and predicted (x⁻_{k+1}, P⁻_{k+1}) axis blocks (:func:`forward_pass`). Backward, per
coordinate axis block, for k = j−1 … 0 from x^s_j = x_j:

    C_k = P_k F_kᵀ (P⁻_{k+1})⁻¹
    x^s_k = x_k + C_k (x^s_{k+1} − x⁻_{k+1})
    P^s_k = P_k + C_k (P^s_{k+1} − P⁻_{k+1}) C_kᵀ

- :func:`rts_smooth`: j = T−1, every frame smoothed with the whole sequence, x_{k|T−1}
  (filterpy ``KalmanFilter.rts_smoother``, which ``test_smoother`` checks it against).
- :func:`fixed_lag_smooth`: frame k smoothed with the L frames after it, x_{k|min(k+L, T−1)}:
  the same recursion from j = min(k+L, T−1) down to k, restarted for every k (RTS over a sliding
  window of L frames; O(T·L) backward steps, each vectorised over the landmarks). It is what a
  live node could publish L frames late; L = 0 is the filter, L ≥ T−1 is the RTS.

A landmark is NaN at the frames before it was first seen. Memory: 2·T·(…)·N·3·m(1+m) floats.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from face_filter.core.filters.base import small_matmul


def _axis_blocks(filt) -> tuple[np.ndarray, np.ndarray]:
    inner = getattr(filt, "inner", filt)
    return inner.xa.copy(), inner.Pa.copy()


def _inverse(A: np.ndarray) -> np.ndarray:
    """Inverse of stacked (…, m, m) blocks, closed form for m = 1, 2."""
    if A.shape[-1] == 1:
        return 1.0 / A
    if A.shape[-1] == 2:
        det = A[..., 0, 0] * A[..., 1, 1] - A[..., 0, 1] * A[..., 1, 0]
        inv = np.stack(
            [
                np.stack([A[..., 1, 1], -A[..., 0, 1]], -1),
                np.stack([-A[..., 1, 0], A[..., 0, 0]], -1),
            ],
            -2,
        )
        return inv / det[..., None, None]
    return np.linalg.inv(A)


@dataclass
class ForwardPass:
    """What the filter left at each frame k: filtered ``xf[k]``, ``Pf[k]``, predicted ``xp[k]``,
    ``Pp[k]`` (axis blocks; index 0 of the predicted lists is unused), the transitions
    ``F[k]`` from k to k+1, and ``seen`` (…, T, N): the landmark has been initialised."""

    xf: list
    Pf: list
    xp: list
    Pp: list
    F: list
    seen: np.ndarray


def forward_pass(filt, measurements_m: np.ndarray, dt_s: np.ndarray) -> ForwardPass:
    """Run ``filt`` (built for batch (…)) over z (…, T, N, 3) m with Δt_k (T−1,) s, keeping the
    axis blocks the backward pass needs."""
    z = np.asarray(measurements_m, dtype=float)
    n_frames = z.shape[-3]
    model = getattr(filt, "inner", filt).model
    filt.initialize(z[..., 0, :, :])
    xf, Pf = [None] * n_frames, [None] * n_frames
    xp, Pp = [None] * n_frames, [None] * n_frames
    seen = np.empty(z.shape[:-1], dtype=bool)
    xf[0], Pf[0] = _axis_blocks(filt)
    seen[..., 0, :] = filt.initialized
    for k in range(1, n_frames):
        filt.predict(float(dt_s[k - 1]))
        xp[k], Pp[k] = _axis_blocks(filt)
        filt.update(z[..., k, :, :])
        xf[k], Pf[k] = _axis_blocks(filt)
        seen[..., k, :] = filt.initialized
    F = [model.axis_transition(float(dt)) for dt in dt_s]
    return ForwardPass(xf, Pf, xp, Pp, F, seen)


def _gain(fw: ForwardPass, k: int) -> np.ndarray:
    """C_k = P_k F_kᵀ (P⁻_{k+1})⁻¹ (module docstring)."""
    Pf = fw.Pf[k]
    return small_matmul(
        small_matmul(Pf, np.broadcast_to(fw.F[k].T, Pf.shape)), _inverse(fw.Pp[k + 1])
    )


def _backward_step(fw: ForwardPass, k: int, xs: np.ndarray, Ps: np.ndarray, C=None):
    """(x^s_k, P^s_k) from (x^s_{k+1}, P^s_{k+1}) (module docstring); ``C`` = C_k if known."""
    C = _gain(fw, k) if C is None else C
    xs = fw.xf[k] + np.einsum("...ij,...j->...i", C, xs - fw.xp[k + 1])
    Ps = fw.Pf[k] + small_matmul(small_matmul(C, Ps - fw.Pp[k + 1]), np.swapaxes(C, -1, -2))
    return xs, Ps


def _masked(fw: ForwardPass, out_x: np.ndarray, out_p: np.ndarray):
    hidden = ~fw.seen[..., None]
    return np.where(hidden, np.nan, out_x), np.where(hidden, np.nan, out_p)


def rts_smooth(
    filt, measurements_m: np.ndarray, dt_s: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Smooth z (…, T, N, 3) m with Δt_k (T−1,) s through the fast filter ``filt`` (built for
    batch (…)). Returns smoothed positions (…, T, N, 3) m and their variances (…, T, N, 3) m²."""
    z = np.asarray(measurements_m, dtype=float)
    fw = forward_pass(filt, z, dt_s)
    out_x, out_p = np.empty(z.shape), np.empty(z.shape)
    xs, Ps = fw.xf[-1], fw.Pf[-1]
    out_x[..., -1, :, :], out_p[..., -1, :, :] = xs[..., 0], Ps[..., 0, 0]
    for k in range(z.shape[-3] - 2, -1, -1):
        xs, Ps = _backward_step(fw, k, xs, Ps)
        out_x[..., k, :, :], out_p[..., k, :, :] = xs[..., 0], Ps[..., 0, 0]
    return _masked(fw, out_x, out_p)


def fixed_lag_smooth(
    filt, measurements_m: np.ndarray, dt_s: np.ndarray, lag_frames: int
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`rts_smooth`'s outputs with frame k smoothed over frames k … k+L only (module
    docstring); ``lag_frames`` L ≥ 0."""
    if lag_frames < 0:
        raise ValueError(f"the fixed lag must be >= 0 frames, got {lag_frames}")
    z = np.asarray(measurements_m, dtype=float)
    fw = forward_pass(filt, z, dt_s)
    n_frames = z.shape[-3]
    gains = [_gain(fw, k) for k in range(n_frames - 1)]  # each C_k serves up to L windows
    out_x, out_p = np.empty(z.shape), np.empty(z.shape)
    for k in range(n_frames):
        j = min(k + lag_frames, n_frames - 1)
        xs, Ps = fw.xf[j], fw.Pf[j]
        for i in range(j - 1, k - 1, -1):
            xs, Ps = _backward_step(fw, i, xs, Ps, gains[i])
        out_x[..., k, :, :], out_p[..., k, :, :] = xs[..., 0], Ps[..., 0, 0]
    return _masked(fw, out_x, out_p)
