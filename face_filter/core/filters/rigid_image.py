"""Image coordinates of a rigid head plus a slow deformation (``image_model: rigid_offsets``).

The landmarks of a face move together: a head is a rigid body carrying a shape that changes
slowly (expressions), landmarks = pose ∘ (face + slowly varying per-landmark offsets). In the
normalised image coordinates a_i = x_i / z_i, b_i = y_i / z_i of
:mod:`face_filter.core.filters.image_depth`, a small 6-DoF motion (rotation ω, translation t)
of a rigid point at depth Z_i moves its image by the point's interaction matrix (the image
Jacobian of visual servoing),

    δa_i = −a_i b_i ω_x + (1 + a_i²) ω_y − b_i ω_z + (t_x − a_i t_z) / Z_i,
    δb_i = −(1 + b_i²) ω_x + a_i b_i ω_y + a_i ω_z + (t_y − b_i t_z) / Z_i,

so every rigid motion of the 2N image coordinates lies in the span of the six columns
B (2N × 6) evaluated at the current estimate; the rest of a motion is deformation.
:class:`RigidOffsetChannels` is one constant-velocity Kalman filter of the 2N coordinates whose
white acceleration has spectral density σ_rig² on the rigid span and σ_def² (≪ σ_rig²) on its
complement (the per-landmark offsets' slow change):

    Q = (σ_rig² Π + σ_def² (I − Π)) ⊗ [[Δt³/3, Δt²/2], [Δt²/2, Δt]],   Π = Q_B Q_Bᵀ,

with Q_B the orthonormal basis of B's span (QR) and measurement noise r I. Its covariance stays
of the form α Π + β (I − Π) per [p, v] entry, so the filter is exactly two scalar
constant-velocity filters, one per subspace: the innovation y is split into Π y and (I − Π) y
and each is corrected with its own gain. The 6-DoF motion is followed as closely as a
per-landmark filter with σ_rig would, while the detector's noise, of which a share 6 / 2N only
lies in the rigid span when it is independent per landmark, is averaged with the slow σ_def.
Π is re-evaluated every frame on the predicted estimate (the span turns with the face); the
covariance form is exact for a fixed span and kept as the approximation of a slowly turning one.

The per-channel marginals exposed (p, v, P00, P01, P11, like
:class:`~face_filter.core.filters.image_depth.ConstantVelocityChannels`) are those of the two
scalar filters mixed by each coordinate's rigid share π_i = Π_ii: P_i = π_i P_rig + (1 − π_i)
P_def.
"""

from __future__ import annotations

import numpy as np

RIGID_DOF = 6


def rigid_basis(a: np.ndarray, b: np.ndarray, inverse_depth: np.ndarray) -> np.ndarray:
    """B (2N, 6): the interaction-matrix columns of the module docstring for normalised image
    coordinates (a, b) (N,) at inverse depths 1 / Z_i (N,), rows a_0 … a_{N−1}, b_0 … b_{N−1};
    the translation columns scaled by the mean depth, which leaves their span unchanged."""
    w = inverse_depth / np.mean(inverse_depth)
    top = np.stack([-a * b, 1 + a * a, -b, w, np.zeros_like(a), -a * w], axis=-1)
    bottom = np.stack([-(1 + b * b), a * b, a, np.zeros_like(a), w, -b * w], axis=-1)
    return np.concatenate([top, bottom], axis=0)


class _ScalarCV:
    """The covariance [[P00, P01], [P01, P11]] of a constant-velocity filter shared by the
    channels of one subspace."""

    def __init__(self) -> None:
        self.P00 = self.P01 = self.P11 = 0.0

    def set(self, r: float, velocity_var: float) -> None:
        self.P00, self.P01, self.P11 = float(r), 0.0, float(velocity_var)

    def predict(self, dt: float, q: float) -> None:
        P00 = self.P00 + 2 * dt * self.P01 + dt * dt * self.P11 + q * dt**3 / 3
        P01 = self.P01 + dt * self.P11 + q * dt * dt / 2
        self.P00, self.P01, self.P11 = P00, P01, self.P11 + q * dt

    def gains(self, r: float) -> tuple[float, float, float]:
        """(k0, k1, S) of a measurement of variance r, and the covariance corrected by it."""
        S = self.P00 + r
        k0, k1 = self.P00 / S, self.P01 / S
        P00, P01, P11 = self.P00, self.P01, self.P11
        self.P00, self.P01, self.P11 = P00 - k0 * P00, P01 - k0 * P01, P11 - k1 * P01
        return k0, k1, S


class RigidOffsetChannels:
    """The 2N image coordinates of N landmarks as a rigid head plus slow offsets (module
    docstring). Interface of ``ConstantVelocityChannels`` (start, predict, update, and the
    arrays p, v, P00, P01, P11, started), except that :meth:`predict` takes both spectral
    densities and :meth:`update` the rigid span's inverse depths."""

    def __init__(self, channels: int) -> None:
        if channels % 2:
            raise ValueError(f"channels must be 2N (a then b), got {channels}")
        self.n = channels // 2
        self.p = np.zeros(channels)
        self.v = np.zeros(channels)
        self.started = np.zeros(channels, dtype=bool)
        self.rigid, self.deform = _ScalarCV(), _ScalarCV()
        self.share = np.full(channels, RIGID_DOF / channels)  # π_i, the last span's

    @property
    def P00(self) -> np.ndarray:
        return self.share * self.rigid.P00 + (1 - self.share) * self.deform.P00

    @property
    def P01(self) -> np.ndarray:
        return self.share * self.rigid.P01 + (1 - self.share) * self.deform.P01

    @property
    def P11(self) -> np.ndarray:
        return self.share * self.rigid.P11 + (1 - self.share) * self.deform.P11

    def start(self, which: np.ndarray, m: np.ndarray, r: float, velocity_var: float) -> None:
        """p = m, v = 0 for the channels ``which``; the covariances restart at diag(r,
        velocity_var) when no channel had started (later channels join the shared ones)."""
        if not which.any():
            return
        if not self.started.any():
            self.rigid.set(r, velocity_var)
            self.deform.set(r, velocity_var)
        self.p = np.where(which, m, self.p)
        self.v = np.where(which, 0.0, self.v)
        self.started |= which

    def predict(self, dt: float, q_rigid: float, q_deform: float) -> None:
        self.p = self.p + dt * self.v
        self.rigid.predict(dt, q_rigid)
        self.deform.predict(dt, q_deform)

    def update(
        self, m: np.ndarray, r: float, which: np.ndarray, inverse_depth: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Correct the channels ``which`` (both coordinates of a landmark, or neither) with m
        (variance r each); (innovation, its per-channel variance S = π P_rig + (1 − π) P_def
        + r). The span Π is that of the landmarks corrected; with fewer than 4 of them (8
        coordinates) everything is treated as rigid."""
        which = which & self.started
        y = np.where(which, np.where(which, m, 0.0) - self.p, 0.0)
        rows = np.flatnonzero(which)
        projection = np.zeros_like(y)
        share = np.ones_like(y)
        if rows.size >= 8:
            landmarks = rows[rows < self.n]
            a, b = self.p[landmarks], self.p[landmarks + self.n]
            basis = rigid_basis(a, b, inverse_depth[landmarks])
            q, _ = np.linalg.qr(basis)
            local = np.concatenate([landmarks, landmarks + self.n])
            projection[local] = q @ (q.T @ y[local])
            share = np.full_like(y, RIGID_DOF / y.size)
            share[local] = np.sum(q * q, axis=1)
        else:
            projection = y.copy()
        S = share * self.rigid.P00 + (1 - share) * self.deform.P00 + r
        if rows.size:
            self.share = share
            kr0, kr1, _ = self.rigid.gains(r)
            kd0, kd1, _ = self.deform.gains(r)
            if rows.size < 8:
                kd0, kd1 = kr0, kr1
            rest = y - projection
            self.p = self.p + kr0 * projection + kd0 * rest
            self.v = self.v + kr1 * projection + kd1 * rest
        return np.where(which, y, np.nan), S
