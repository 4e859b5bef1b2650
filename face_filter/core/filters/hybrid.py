"""The paper's proposed hybrid: the EKF step on noisy frames, the UKF step on smooth ones.

Both fast filters hold the same state. Each frame, per batch element (one face), the prior's
mean normalised innovation squared per degree of freedom

    ν̄ = (1 / 3|J|) Σ_{j ∈ J} y_jᵀ S_j⁻¹ y_j    (J: the tracked, visible landmarks; E[ν̄] = 1 when
                                                 the filter is consistent)

chooses the step with hysteresis: from UKF ("smooth") to EKF when ν̄ > ``switch_to_ekf_nis``, back
to UKF when ν̄ < ``switch_to_ukf_nis`` (< the first). Both filters update, the chosen one's (x, P)
is copied into the other, so the next frame starts from one state. The decision uses frame k's own
prior innovation (available before the update), so it is causal. With the linear models here the
two steps agree to ~1e-9 relative (docs/results/REPRODUCTION.md), so the hybrid cannot beat either;
it is built so that a nonlinear model could use it.

It takes the two hooks of the fast filters, so ``core.robust.robust_filter.RobustFilter`` can wrap
it (the
node's gating, Huber and adaptive parameters with ``filter_type: hybrid``): ``update(z, mask,
r_scale)`` scales each landmark's R in both steps and in ν̄ (S_j = P⁻_j + r·s_j), and
``scale_covariance`` / ``reinitialize_landmarks`` act on both filters. ``ukf_steps`` / ``steps``
count the face-frames updated in UKF mode / in all, ``switches`` the mode changes, since
construction (``reset`` keeps them).
"""

from __future__ import annotations

import numpy as np

from face_filter.core.filters import make_filter
from face_filter.core.filters.base import CorrectableFilter, visible_landmarks
from face_filter.core.filters.models import FilterConfig, LandmarkModel

EKF_MODE, UKF_MODE = 0, 1
SWITCH_TO_EKF_NIS, SWITCH_TO_UKF_NIS = 2.0, 1.3  # the default hysteresis band of ν̄


class HybridFilter(CorrectableFilter):
    """EKF/UKF switching on ν̄ with hysteresis (module docstring); the ``CorrectableFilter`` API."""

    kind = "hybrid"

    def __init__(
        self,
        config: FilterConfig,
        n_landmarks: int,
        batch_shape: tuple[int, ...] = (),
        switch_to_ekf_nis: float = SWITCH_TO_EKF_NIS,
        switch_to_ukf_nis: float = SWITCH_TO_UKF_NIS,
    ) -> None:
        self.ekf = make_filter("ekf", config, n_landmarks, "fast", batch_shape)
        self.ukf = make_filter("ukf", config, n_landmarks, "fast", batch_shape)
        self.set_thresholds(switch_to_ekf_nis, switch_to_ukf_nis)
        self.steps = 0
        self.ukf_steps = 0
        self.switches = 0
        self.reset()

    def set_thresholds(self, switch_to_ekf_nis: float, switch_to_ukf_nis: float) -> None:
        """The hysteresis band (live: the next update uses it); ValueError unless
        0 < low < high."""
        if not 0 < switch_to_ukf_nis < switch_to_ekf_nis:
            raise ValueError(
                "need 0 < switch_to_ukf_nis < switch_to_ekf_nis (the hysteresis band)"
            )
        self.high, self.low = float(switch_to_ekf_nis), float(switch_to_ukf_nis)

    # -- the ``CorrectableFilter`` API: the state both filters share, read from the EKF ---------
    @property
    def config(self) -> FilterConfig:
        return self.ekf.config

    @property
    def n_landmarks(self) -> int:
        return self.ekf.n_landmarks

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return self.ekf.batch_shape

    @property
    def model(self) -> LandmarkModel:
        return self.ekf.model

    @property
    def initialized(self) -> np.ndarray:
        return self.ekf.initialized

    @property
    def positions(self) -> np.ndarray:
        return self.ekf.positions

    @property
    def position_variances(self) -> np.ndarray:
        return self.ekf.position_variances

    @property
    def x(self) -> np.ndarray:
        return self.ekf.x

    @property
    def P(self) -> np.ndarray:
        return self.ekf.P

    @property
    def sqrt_fallbacks(self) -> int:
        """The UKF's (the EKF takes no square roots)."""
        return self.ukf.sqrt_fallbacks

    def set_config(self, config: FilterConfig) -> None:
        self.ekf.set_config(config)
        self.ukf.set_config(config)

    def reset(self) -> None:
        """Forget the state; start in the UKF ("smooth") mode (the counters are kept)."""
        self.ekf.reset()
        self.ukf.reset()
        self.mode = np.full(self.ekf.batch_shape, UKF_MODE)

    def initialize(self, z: np.ndarray, mask: np.ndarray | None = None) -> None:
        self.reset()
        self.ekf.initialize(z, mask)
        self.ukf.initialize(z, mask)

    def predict(self, dt_s: float) -> None:
        self.ekf.predict(dt_s)
        self.ukf.predict(dt_s)

    def mean_nis_per_dof(
        self, z: np.ndarray, mask: np.ndarray | None = None, r_scale: np.ndarray | None = None
    ) -> np.ndarray:
        """ν̄ of the prior (module docstring), (...); NaN when no landmark is tracked."""
        r = self.ekf.model.measurement_variance()
        if r_scale is not None:
            r = r * np.asarray(r_scale, dtype=float)[..., None]
        d2 = np.sum((z - self.positions) ** 2 / (self.position_variances + r), axis=-1)
        used = visible_landmarks(z, mask) & self.initialized
        count = used.sum(axis=-1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(
                count > 0, np.where(used, d2, 0.0).sum(axis=-1) / (3.0 * count), np.nan
            )

    def update(
        self, z: np.ndarray, mask: np.ndarray | None = None, r_scale: np.ndarray | None = None
    ) -> np.ndarray:
        """Switch on ν̄, update both (R scaled by ``r_scale`` (..., N) if given), keep the chosen
        step's state in both. Returns its NIS."""
        z = np.asarray(z, dtype=float)
        nu = self.mean_nis_per_dof(z, mask, r_scale)
        new_mode = np.where(nu > self.high, EKF_MODE, np.where(nu < self.low, UKF_MODE, self.mode))
        self.switches += int(np.sum(new_mode != self.mode))
        self.mode = new_mode
        self.steps += int(self.mode.size)
        self.ukf_steps += int(np.sum(self.mode == UKF_MODE))
        nis_e, nis_u = self.ekf.update(z, mask, r_scale), self.ukf.update(z, mask, r_scale)
        use_ukf = (self.mode == UKF_MODE)[..., None]
        self._synchronise(use_ukf)
        return np.where(use_ukf, nis_u, nis_e)

    def reinitialize_landmarks(self, z: np.ndarray, which: np.ndarray) -> None:
        """x = [z, 0], P = P0 for the visible landmarks in ``which``, in both filters."""
        self.ekf.reinitialize_landmarks(z, which)
        self.ukf.reinitialize_landmarks(z, which)

    def scale_covariance(self, factor: np.ndarray) -> None:
        """P⁻ ← φ P⁻ per landmark in both filters (the adaptive Q of
        ``core.robust.robust_filter``)."""
        self.ekf.scale_covariance(factor)
        self.ukf.scale_covariance(factor)

    def _synchronise(self, use_ukf: np.ndarray) -> None:
        """x, P ← the chosen filter's, in both filters."""
        xa = np.where(use_ukf[..., None, None], self.ukf.xa, self.ekf.xa)
        Pa = np.where(use_ukf[..., None, None, None], self.ukf.Pa, self.ekf.Pa)
        for f in (self.ekf, self.ukf):
            f.xa, f.Pa = xa.copy(), Pa.copy()
            f.initialized = self.ekf.initialized | self.ukf.initialized
            f._on_state_overwritten()
