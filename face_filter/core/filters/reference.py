"""Reference filters: filterpy's full-state EKF and UKF over all 3N (or 6N) coordinates.

These are the paper's filters taken literally — one state vector of n = N·d coordinates, one
n×n covariance, Merwe sigma points with n = 162 for 54 static landmarks — built on filterpy's
``ExtendedKalmanFilter`` and ``UnscentedKalmanFilter``. They are slow (O(n³) a step) and serve as
the oracle the fast block filters are tested against. Occluded landmarks are left out of the
measurement vector (z, h and R shrink to the visible rows).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
from filterpy.kalman import ExtendedKalmanFilter, MerweScaledSigmaPoints, UnscentedKalmanFilter

from face_filter.core.filters.base import (
    LandmarkFilter,
    centered_weighted_mean,
    merwe_weights,
    psd_sqrt_lower,
)
from face_filter.core.filters.models import MEASUREMENT_DIM, FilterConfig


def block_diag_repeat(block: np.ndarray, count: int) -> np.ndarray:
    """I_count ⊗ block: the full-state matrix of a per-landmark block."""
    return np.kron(np.eye(count), block)


class FullStateFilter(LandmarkFilter):
    """Shared full-state plumbing: the filterpy object holds x (n,) and P (n, n)."""

    def _reset_state(self) -> None:
        self._kf = self._build_filterpy()
        self._kf.x = np.zeros(self.n_landmarks * self.state_dim)
        self._kf.P = block_diag_repeat(self.model.initial_covariance(), self.n_landmarks)

    def _build_filterpy(self):
        raise NotImplementedError

    @property
    def x(self) -> np.ndarray:
        """State as per-landmark blocks (N, d), a view of filterpy's x."""
        return self._kf.x.reshape(self.n_landmarks, self.state_dim)

    @property
    def P(self) -> np.ndarray:
        """The diagonal blocks (N, d, d) of filterpy's full P (the off-diagonal blocks stay 0)."""
        d, n = self.state_dim, self.n_landmarks
        P4 = self._kf.P.reshape(n, d, n, d)
        idx = np.arange(n)
        return P4[idx, :, idx, :]

    @property
    def full_covariance(self) -> np.ndarray:
        """filterpy's full n×n covariance."""
        return self._kf.P

    def _state_indices(self, landmarks: np.ndarray) -> np.ndarray:
        """Indices into the full state of the d states of the given landmarks."""
        return (
            np.flatnonzero(landmarks)[:, None] * self.state_dim + np.arange(self.state_dim)
        ).ravel()

    def _position_indices(self, landmarks: np.ndarray) -> np.ndarray:
        """Indices into the full state of the (x, y, z) of the given landmarks."""
        return (
            np.flatnonzero(landmarks)[:, None] * self.state_dim + np.arange(MEASUREMENT_DIM)
        ).ravel()

    def _initialize_landmarks(self, z: np.ndarray, new: np.ndarray) -> None:
        if not np.any(new):
            return
        idx = self._state_indices(new)
        self._kf.x[idx] = self.model.initial_state(z[new]).ravel()
        self._kf.P[idx, :] = 0.0
        self._kf.P[:, idx] = 0.0
        self._kf.P[np.ix_(idx, idx)] = block_diag_repeat(
            self.model.initial_covariance(), int(new.sum())
        )
        self.initialized |= new
        self._on_state_overwritten()

    def _on_state_overwritten(self) -> None:
        """Hook for cached sigma points."""

    def _nis(self, y: np.ndarray, S: np.ndarray, tracked: np.ndarray) -> np.ndarray:
        """Per-landmark y_iᵀ S_ii⁻¹ y_i from the stacked innovation and its covariance."""
        nis = np.full(self.n_landmarks, np.nan)
        for k, i in enumerate(np.flatnonzero(tracked)):
            rows = slice(3 * k, 3 * k + 3)
            nis[i] = y[rows] @ np.linalg.solve(S[rows, rows], y[rows])
        return nis


class ReferenceEKF(FullStateFilter):
    """filterpy ``ExtendedKalmanFilter`` over the full state (paper, EKF steps 1–5; filterpy
    updates P in Joseph form)."""

    kind = "ekf"

    def _build_filterpy(self) -> ExtendedKalmanFilter:
        n = self.n_landmarks * self.state_dim
        return ExtendedKalmanFilter(dim_x=n, dim_z=self.n_landmarks * MEASUREMENT_DIM)

    def predict(self, dt_s: float) -> None:
        self._kf.F = block_diag_repeat(self.model.transition_matrix(dt_s), self.n_landmarks)
        self._kf.Q = block_diag_repeat(self.model.process_covariance(dt_s), self.n_landmarks)
        self._kf.predict()

    def _correct(self, z: np.ndarray, tracked: np.ndarray) -> np.ndarray:
        if not np.any(tracked):
            return np.full(self.n_landmarks, np.nan)
        rows = self._position_indices(tracked)
        H = np.eye(self.n_landmarks * self.state_dim)[rows]
        R = np.diag(
            np.broadcast_to(self._measurement_variance(), (self.n_landmarks, 3))[tracked].ravel()
        )
        self._kf.update(z[tracked].ravel(), HJacobian=lambda _x: H, Hx=lambda x: H @ x, R=R)
        return self._nis(self._kf.y, self._kf.S, tracked)


class ReferenceUKF(FullStateFilter):
    """filterpy ``UnscentedKalmanFilter`` with ``MerweScaledSigmaPoints(n = N·d, α, β, κ)``.

    The square root is taken of (n+λ)(P + εI), ε = sqrt_floor, with the same eigen-clipping
    fallback as the fast path (``base.psd_sqrt_lower``). The means use filterpy's
    ``x_mean_fn``/``z_mean_fn`` hooks with ``centered_weighted_mean``; ``plain_mean=True`` keeps
    filterpy's own Σ W χ, whose cancellation at α = 10⁻³ docs/results/REPRODUCTION.md measures.
    """

    kind = "ukf"

    def __init__(self, config: FilterConfig, n_landmarks: int, plain_mean: bool = False) -> None:
        self._mean_fn = None if plain_mean else centered_weighted_mean
        super().__init__(config, n_landmarks)

    def _build_filterpy(self) -> UnscentedKalmanFilter:
        c = self.config
        n = self.n_landmarks * self.state_dim
        self._spread = merwe_weights(n, c.alpha, c.beta, c.kappa)[2]
        points = MerweScaledSigmaPoints(
            n, alpha=c.alpha, beta=c.beta, kappa=c.kappa, sqrt_method=self._upper_sqrt
        )
        self._fresh_sigmas = False
        return UnscentedKalmanFilter(
            dim_x=n,
            dim_z=self.n_landmarks * MEASUREMENT_DIM,
            dt=0.0,
            hx=None,
            fx=self._fx,
            points=points,
            x_mean_fn=self._mean_fn,
            z_mean_fn=self._mean_fn,
        )

    def _upper_sqrt(self, A: np.ndarray) -> np.ndarray:
        """filterpy's sqrt_method: U with UᵀU = A + (n+λ)εI (rows of U are the sigma offsets)."""
        floor = self._spread * self.config.sqrt_floor
        try:
            return scipy.linalg.cholesky(A + floor * np.eye(len(A)))
        except np.linalg.LinAlgError:
            L, _ = psd_sqrt_lower(A, floor)
            self.sqrt_fallbacks += 1
            return L.T

    def _fx(self, x: np.ndarray, dt: float) -> np.ndarray:
        """f applied landmark by landmark to one full-state sigma point."""
        return self.model.f(x.reshape(self.n_landmarks, self.state_dim), dt).ravel()

    def set_config(self, config: FilterConfig) -> None:
        x, P = self._kf.x.copy(), self._kf.P.copy()
        super().set_config(config)
        self._kf = self._build_filterpy()
        self._kf.x, self._kf.P = x, P

    def _on_state_overwritten(self) -> None:
        self._fresh_sigmas = False

    def predict(self, dt_s: float) -> None:
        self._kf.Q = block_diag_repeat(self.model.process_covariance(dt_s), self.n_landmarks)
        self._kf.predict(dt=dt_s)
        self._fresh_sigmas = True

    def _correct(self, z: np.ndarray, tracked: np.ndarray) -> np.ndarray:
        if not np.any(tracked):
            return np.full(self.n_landmarks, np.nan)
        if not self._fresh_sigmas:
            self._kf.sigmas_f = self._kf.points_fn.sigma_points(self._kf.x, self._kf.P)
        rows = self._position_indices(tracked)
        R = np.diag(
            np.broadcast_to(self._measurement_variance(), (self.n_landmarks, 3))[tracked].ravel()
        )
        self._kf.update(z[tracked].ravel(), R=R, hx=lambda x: x[rows])
        self._fresh_sigmas = False
        return self._nis(self._kf.y, self._kf.S, tracked)


REFERENCE_FILTERS = {"ekf": ReferenceEKF, "ukf": ReferenceUKF}
