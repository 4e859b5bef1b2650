"""The axis-separable fast filters on m × m axis blocks: ``BatchedFilter`` (state xa
(..., N, 3, m), covariance Pa (..., N, 3, m, m)), its EKF and its UKF. ``scalar`` has the
closed-form paths that ``make_filter`` builds; these remain the general m × m form they are tested
against."""

from __future__ import annotations

import numpy as np

from face_filter.core.filters.base import (
    LandmarkFilter,
    axis_weights,
    landmark_nis,
    psd_sqrt_lower,
    small_cholesky,
    small_matmul,
)
from face_filter.core.filters.models import MEASUREMENT_DIM, FilterConfig


class BatchedFilter(LandmarkFilter):
    """Axis-separable fast filters: one small filter per coordinate of every landmark.

    Every model is axis-separable (``models.LandmarkModel``), so the landmark block of x, y, z is
    three independent copies of an m-dimensional axis filter (m = 1, or 2 with velocity). The
    state is kept as xa (..., N, 3, m) and Pa (..., N, 3, m, m); ``x`` and ``P`` expose the
    equivalent per-landmark blocks (..., N, d) and (..., N, d, d) with P_b = ⊕_axes Pa. The
    measurement of one coordinate is the scalar s_0 with variance r, so S is a scalar and no
    matrix is inverted.

    ``shared_covariance``: P⁻, S, K and P of a linear Kalman filter never depend on the data, only
    on P0, Q, R and which landmarks were updated. While every landmark of every batch element has
    been initialised together and updated at every step, all their Pa are equal, so one Pa of
    shape (1, …, 1, m, m) stands for all of them and every covariance operation costs O(1)
    instead of O(batch · N). The first masked, rescaled (``r_scale``) or partial update, partial
    initialisation or per-landmark ``scale_covariance`` expands Pa to its full shape for good
    (until ``reset``). The per-element arithmetic is the same, so the results are too
    (``test_filters_equivalence``). Off by default: the wrappers that edit Pa by index
    (``core.filters.hybrid``, ``core.filters.smoother``) expect the full shape.
    """

    def __init__(
        self,
        config: FilterConfig,
        n_landmarks: int,
        batch_shape: tuple[int, ...] = (),
        shared_covariance: bool = False,
    ) -> None:
        self.shared_covariance = bool(shared_covariance)
        super().__init__(config, n_landmarks, batch_shape)

    @property
    def _full_covariance_shape(self) -> tuple[int, ...]:
        return self.batch_shape + (self.n_landmarks, MEASUREMENT_DIM) + (self.model.axis_dim,) * 2

    def _reset_state(self) -> None:
        full = self._full_covariance_shape
        self.xa = np.zeros(full[:-1])
        shape = (1,) * (len(full) - 2) + full[-2:] if self.shared_covariance else full
        self.Pa = np.broadcast_to(self.model.axis_initial_covariance(), shape).copy()

    @property
    def _covariance_is_shared(self) -> bool:
        """One Pa stands for every landmark coordinate (its shape is not the full one)."""
        return self.Pa.shape != self._full_covariance_shape

    def _covariances_diverge(self) -> None:
        """Give every landmark coordinate its own Pa (a no-op once they have one)."""
        if self._covariance_is_shared:
            self.Pa = np.broadcast_to(self.Pa, self._full_covariance_shape).copy()

    @property
    def _axis_variance(self) -> np.ndarray | np.float64:
        """p = Pa[..., 0, 0] of the one-state axes: a numpy scalar while one Pa is shared (each
        operation on it then costs a fraction of an array's; same IEEE arithmetic)."""
        return self.Pa.reshape(-1)[0] if self._covariance_is_shared else self.Pa[..., 0, 0]

    @property
    def _covariance_multiplicity(self) -> int:
        """How many landmark coordinates each stored Pa block stands for."""
        return int(np.prod(self._full_covariance_shape[:-2])) // int(np.prod(self.Pa.shape[:-2]))

    @property
    def x(self) -> np.ndarray:
        """Per-landmark states (..., N, d), ordered [x, y, z, v_x, v_y, v_z]."""
        return np.swapaxes(self.xa, -1, -2).reshape(self.xa.shape[:-2] + (self.state_dim,))

    @property
    def P(self) -> np.ndarray:
        """Per-landmark covariance blocks (..., N, d, d): P_b[3j+a, 3k+b] = δ_ab Pa[a, j, k]."""
        m = self.model.axis_dim
        Pa = np.broadcast_to(self.Pa, self._full_covariance_shape)
        blocks = np.einsum("...ajk,ab->...jakb", Pa, np.eye(MEASUREMENT_DIM))
        return blocks.reshape(Pa.shape[:-3] + (3 * m, 3 * m))

    @property
    def positions(self) -> np.ndarray:
        if self.initialized.all():
            return self.xa[..., 0].copy()
        return np.where(self.initialized[..., None], self.xa[..., 0], np.nan)

    @property
    def position_variances(self) -> np.ndarray:
        return np.where(
            self.initialized[..., None],
            np.broadcast_to(self.Pa[..., 0, 0], self.xa.shape[:-1]),
            np.nan,
        )

    def _initialize_landmarks(self, z: np.ndarray, new: np.ndarray) -> None:
        if np.any(new):
            self.xa[new] = 0.0
            self.xa[new, :, 0] = z[new]
            if self._covariance_is_shared and new.all():
                self.Pa[...] = self.model.axis_initial_covariance()
            else:
                self._covariances_diverge()
                self.Pa[new] = self.model.axis_initial_covariance()
            self.initialized |= new
            self._on_state_overwritten()

    def _on_state_overwritten(self) -> None:
        """Hook: a subclass caching anything derived from (x, P) drops it here."""

    def scale_covariance(self, factor: np.ndarray) -> None:
        """P⁻ ← φ P⁻ for each landmark, φ (..., N) ≥ 1: the fading-memory inflation that the
        adaptive Q of ``core.robust.robust_filter`` applies between predict and update."""
        self._covariances_diverge()
        self.Pa = self.Pa * np.asarray(factor, dtype=float)[..., None, None, None]
        self._on_state_overwritten()

    def _commit(self, tracked: np.ndarray, xa_new: np.ndarray, Pa_new: np.ndarray) -> None:
        """Keep the corrected blocks of tracked landmarks, the prior blocks elsewhere."""
        if tracked.all():
            self.xa, self.Pa = xa_new, Pa_new
            return
        self.xa = np.where(tracked[..., None, None], xa_new, self.xa)
        self.Pa = np.where(tracked[..., None, None, None], Pa_new, self.Pa)

    def _commit_scalar(self, tracked: np.ndarray, x_new: np.ndarray, p_new: np.ndarray) -> None:
        """x, p ← corrected values where tracked (all of them, in the common case)."""
        if tracked.all():
            self.xa[..., 0], self.Pa[..., 0, 0] = x_new, p_new
        else:
            self.xa[..., 0] = np.where(tracked[..., None], x_new, self.xa[..., 0])
            self.Pa[..., 0, 0] = np.where(tracked[..., None], p_new, self.Pa[..., 0, 0])

    def _transition(self, sa: np.ndarray, dt_s: float) -> np.ndarray:
        """F_a s for stacked axis states (..., m); the identity is skipped."""
        if self.model.axis_dim == 1 and self.model.axis_transition(dt_s)[0, 0] == 1.0:
            return sa
        return sa @ self.model.axis_transition(dt_s).T


class BatchedEKF(BatchedFilter):
    """EKF (paper, EKF steps 1–5) on every coordinate's axis block.

    predict:  x⁻ = F x,   P⁻ = F P Fᵀ + Q
    update:   S = H P⁻ Hᵀ + r = P⁻_00 + r,   K = P⁻ Hᵀ / S,   x = x⁻ + K (z − x⁻_0),
              P = (I − K H) P⁻ (I − K H)ᵀ + r K Kᵀ  (Joseph form, as filterpy; it equals the
              paper's (I − K H) P⁻ in exact arithmetic and stays symmetric in floating point).
    """

    kind = "ekf"

    def predict(self, dt_s: float) -> None:
        F = self.model.axis_transition(dt_s)
        self.xa = self._transition(self.xa, dt_s)
        if self.model.axis_dim > 1:
            self.Pa = small_matmul(small_matmul(F, self.Pa), F.T)
        self.Pa = self.Pa + self.model.axis_process_covariance(dt_s)

    def _correct(self, z: np.ndarray, tracked: np.ndarray) -> np.ndarray:
        r = self._measurement_variance()
        y = z - self.xa[..., 0]
        S = self.Pa[..., 0, 0] + r
        K = self.Pa[..., :, 0] / S[..., None]
        xa_new = self.xa + K * y[..., None]
        I_KH = np.eye(self.model.axis_dim) - K[..., :, None] * np.eye(self.model.axis_dim)[0]
        Pa_new = (
            small_matmul(small_matmul(I_KH, self.Pa), np.swapaxes(I_KH, -1, -2))
            + np.asarray(r)[..., None, None] * K[..., :, None] * K[..., None, :]
        )
        self._commit(tracked, xa_new, Pa_new)
        return landmark_nis(y, S, tracked)


class BatchedUKF(BatchedFilter):
    """UKF (paper, UKF steps 1–6) with Merwe scaled sigma points, per landmark (n = d = 3m).

    sigma points   χ_0 = s,  χ_i = s ± (√((n+λ)(P + εI)))_i,  ε = sqrt_floor
    predict        χ_f = f(χ);  s⁻ = Σ W^(m) χ_f;  P⁻ = Σ W^(c)(χ_f − s⁻)(χ_f − s⁻)ᵀ + Q;
                   then the sigma points are redrawn from (s⁻, P⁻), as filterpy 2.0 does, so the
                   update sees Q
    update         Z = h(χ);  ẑ = Σ W^(m) Z;  S = Σ W^(c)(Z − ẑ)(Z − ẑ)ᵀ + R;
                   P_xz = Σ W^(c)(χ − s⁻)(Z − ẑ)ᵀ;  K = P_xz S⁻¹;  s = s⁻ + K(z − ẑ);  P = P⁻ − K S
                   Kᵀ, computed in Joseph form (I − K H) P⁻ (I − K H)ᵀ + K R Kᵀ (h is linear),
                   which differs by O(sqrt_floor) and stays positive semidefinite (see
                   ``_correct``)

    Two exact rewrites make it fast and accurate:
    - per coordinate: a landmark's 2d + 1 sigma points each move one coordinate, so each
      coordinate's sums need only its own 2m points and the central one, with the folded
      weights of ``axis_weights`` (the same sums without their exact zeros); S is then diagonal;
    - deviation form: the points are held as χ = c + D (centre c, deviations D) and, f and h being
      linear here, mapped as f(χ) = f(c) + F D. Sums run over D, which never rounds the tiny
      offsets (α√(nP) ≈ 10⁻⁶ m at α = 10⁻³) onto 0.6 m coordinates.
    For these linear models it equals filterpy's full-state UKF (n = 3N·m) to rounding
    (``test_filters_equivalence``).
    """

    kind = "ukf"

    def _reset_state(self) -> None:
        super()._reset_state()
        self._set_weights()

    def set_config(self, config: FilterConfig) -> None:
        super().set_config(config)
        self._set_weights()

    def _set_weights(self) -> None:
        c = self.config
        self._Wm, self._Wc, self._spread = axis_weights(
            self.state_dim, self.model.axis_dim, c.alpha, c.beta, c.kappa
        )
        self._deviations = None

    def _on_state_overwritten(self) -> None:
        self._deviations = None

    def _scaled_sqrt(self, Pa: np.ndarray) -> np.ndarray:
        """L with L Lᵀ = (n+λ)(P + εI); blocks where Cholesky fails use ``psd_sqrt_lower``'s
        eigenvalue clipping (counted in ``sqrt_fallbacks``)."""
        A = self._spread * (Pa + self.config.sqrt_floor * np.eye(self.model.axis_dim))
        L = small_cholesky(A)
        failed = np.isnan(L).any(axis=(-1, -2))
        if np.any(failed):
            L[failed], _ = psd_sqrt_lower(A[failed], self._spread * self.config.sqrt_floor)
            self.sqrt_fallbacks += int(failed.sum()) * self._covariance_multiplicity
        return L

    def sigma_deviations(self, Pa: np.ndarray) -> np.ndarray:
        """D (2m+1, ..., m) = [0, +L_k (k = 1…m), −L_k]: sigma points minus their centre, with
        the sigma index first so that every weighted sum is a contiguous dot product."""
        columns = np.moveaxis(self._scaled_sqrt(Pa), -1, 0)  # columns[k] = L[..., :, k]
        return np.concatenate([np.zeros_like(columns[:1]), columns, -columns], axis=0)

    def _weighted_outer(self, da: np.ndarray, db: np.ndarray) -> np.ndarray:
        """Σ W^(c)_i (a_i − ā)(b_i − b̄)ᵀ for centred a (2m+1, ..., p), b (2m+1, ..., q)."""
        out = np.empty(da.shape[1:-1] + (da.shape[-1], db.shape[-1]))
        for i in range(da.shape[-1]):  # p, q <= 2
            for j in range(db.shape[-1]):
                out[..., i, j] = np.tensordot(self._Wc, da[..., i] * db[..., j], axes=1)
        return out

    def _unscented(self, D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean offset Σ W^(m) D and the centred deviations D − that offset."""
        offset = np.tensordot(self._Wm, D, axes=1)
        return offset, D - offset

    def predict(self, dt_s: float) -> None:
        D_f = self._transition(self.sigma_deviations(self.Pa), dt_s)
        offset, centred = self._unscented(D_f)
        self.xa = self._transition(self.xa, dt_s) + offset
        self.Pa = self._weighted_outer(centred, centred) + self.model.axis_process_covariance(dt_s)
        self._deviations = self.sigma_deviations(self.Pa)

    def _correct(self, z: np.ndarray, tracked: np.ndarray) -> np.ndarray:
        D = self._deviations if self._deviations is not None else self.sigma_deviations(self.Pa)
        offset, centred = self._unscented(D)
        offset_z, centred_z = offset[..., :1], centred[..., :1]  # h: the position
        r = self._measurement_variance()
        S = self._weighted_outer(centred_z, centred_z)[..., 0, 0] + r
        P_sz = self._weighted_outer(centred, centred_z)[..., 0]
        K = P_sz / S[..., None]
        y = z - (self.xa[..., 0] + offset_z[..., 0])
        xa_new = self.xa + K * y[..., None]
        # P = P⁻ − K S Kᵀ in Joseph form with the UKF's own gain (h is linear, H = [1, 0]):
        # (I − K H) P⁻ (I − K H)ᵀ + r K Kᵀ. Equal up to the floor's O(ε) terms, but a sum of
        # positive semidefinite terms: P⁻ − K S Kᵀ cancels catastrophically once P⁻_00/r ≳ 1e15
        # (after long occlusions at Q/R = 1e6, test_numerics) and left P indefinite. Then
        # symmetrised: the products round differently in [i, j] and [j, i].
        I_KH = np.eye(self.model.axis_dim) - K[..., :, None] * np.eye(self.model.axis_dim)[0]
        Pa_new = (
            small_matmul(small_matmul(I_KH, self.Pa), np.swapaxes(I_KH, -1, -2))
            + np.asarray(r)[..., None, None] * K[..., :, None] * K[..., None, :]
        )
        Pa_new = 0.5 * (Pa_new + np.swapaxes(Pa_new, -1, -2))
        self._commit(tracked, xa_new, Pa_new)
        self._deviations = None
        return landmark_nis(y, S, tracked)
