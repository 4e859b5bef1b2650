"""Landmark filters: one API, a fast batched path and (in ``reference``) the filterpy full-state path.

Every caller — the filter node, the offline experiment, replay and the benchmarks — uses the same
object:

    filt = make_filter("ukf", FilterConfig(), n_landmarks=54)
    filt.initialize(z0)          # z (..., N, 3) in metres; NaN = occluded landmark
    filt.predict(dt_s)
    nis = filt.update(z)         # per-landmark normalised innovation squared
    filt.positions, filt.position_variances, filt.x, filt.P

State and covariance are kept per landmark: x (..., N, d) and P (..., N, d, d). The leading ``...``
is a batch (realizations, videos) that the fast filters vectorise over. Because F, Q, H, R and P0
are block diagonal (``models``), the full-state filter's P stays block diagonal and the per-block
filters compute the same numbers (``test_filters_equivalence``).

Landmark bookkeeping shared by both paths:
- a landmark is *visible* in z when x, y and z are finite;
- a visible landmark never seen before is initialised, x = [z, 0], P = P0, without an update;
- a visible, initialised landmark gets the Kalman update; an occluded one is predicted only.
"""
from __future__ import annotations

import numpy as np

from face_filter.core.models import FilterConfig, LandmarkModel, make_model

FILTER_KINDS = ("ekf", "ukf")
IMPLEMENTATIONS = ("fast", "reference")


def visible_landmarks(z: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Landmarks whose x, y, z are all finite (and, if given, also set in ``mask``), (..., N)."""
    visible = np.all(np.isfinite(z), axis=-1)
    return visible if mask is None else visible & np.asarray(mask, dtype=bool)


def merwe_weights(n: int, alpha: float, beta: float, kappa: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Van der Merwe scaled sigma-point weights (paper, UKF step 2).

    λ = α²(n + κ) − n;  W^(m)_0 = λ/(n+λ),  W^(c)_0 = λ/(n+λ) + 1 − α² + β,
    W^(m)_i = W^(c)_i = 1/(2(n+λ)) for i = 1…2n.  Returns (Wm, Wc, n + λ).
    """
    lam = alpha ** 2 * (n + kappa) - n
    spread = n + lam
    Wm = np.full(2 * n + 1, 0.5 / spread)
    Wc = Wm.copy()
    Wm[0] = lam / spread
    Wc[0] = lam / spread + (1.0 - alpha ** 2 + beta)
    return Wm, Wc, spread


def centered_weighted_mean(sigmas: np.ndarray, Wm: np.ndarray) -> np.ndarray:
    """Σ_i W_i χ_i for sigma points χ (..., 2n+1, dim), summed as χ_0 + Σ_{i≥1} W_i (χ_i − χ_0).

    Equal to Σ W_i χ_i in exact arithmetic because Σ W_i = 1, but it never forms W_0 χ_0 with
    W_0 = λ/(n+λ) ≈ 1 − 1/α² (≈ −10⁶ at α = 10⁻³), whose cancellation against the other terms
    loses about log10(1/α²) digits of the mean. Its signature fits filterpy's ``x_mean_fn``.
    """
    center = sigmas[..., 0, :]
    return center + np.einsum("k,...kd->...d", Wm[1:], sigmas[..., 1:, :] - center[..., None, :])


def psd_sqrt_lower(A: np.ndarray, floor: float) -> tuple[np.ndarray, bool]:
    """A matrix square root L with L Lᵀ = A + floor·I, for stacked matrices A (..., d, d).

    Cholesky first; where it fails (A + floor·I not positive definite), the documented fallback is
    the symmetric eigen-decomposition with eigenvalues clipped at ``floor``: L = V √max(w, floor).
    Returns (L, fell_back).
    """
    eye = np.eye(A.shape[-1])
    try:
        return np.linalg.cholesky(A + floor * eye), False
    except np.linalg.LinAlgError:
        w, V = np.linalg.eigh(0.5 * (A + np.swapaxes(A, -1, -2)))
        return V * np.sqrt(np.maximum(w, floor))[..., None, :], True


class LandmarkFilter:
    """The shared API and landmark bookkeeping; subclasses implement predict and the update."""

    kind = ""

    def __init__(self, config: FilterConfig, n_landmarks: int, batch_shape: tuple[int, ...] = ()) -> None:
        if n_landmarks < 1:
            raise ValueError(f"n_landmarks must be >= 1, got {n_landmarks}")
        self.n_landmarks = int(n_landmarks)
        self.batch_shape = tuple(batch_shape)
        self.config = config
        self.model: LandmarkModel = make_model(config)
        self.sqrt_fallbacks = 0
        self.reset()

    # -- configuration ------------------------------------------------------------------------
    def set_config(self, config: FilterConfig) -> None:
        """Change noise or sigma-point parameters live; the model (state layout) cannot change."""
        if config.model != self.config.model:
            raise ValueError(f"model is fixed at {self.config.model!r}; build a new filter for {config.model!r}")
        self.config = config
        self.model = make_model(config)

    @property
    def state_dim(self) -> int:
        """d, the per-landmark state dimension."""
        return self.model.state_dim

    # -- bookkeeping ----------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget everything: no landmark is initialised."""
        self.initialized = np.zeros(self.batch_shape + (self.n_landmarks,), dtype=bool)
        self._reset_state()

    def initialize(self, z: np.ndarray, mask: np.ndarray | None = None) -> None:
        """Reset, then x = [z, 0], P = P0 for every visible landmark of z (..., N, 3)."""
        self.reset()
        self._initialize_landmarks(self._checked(z), visible_landmarks(z, mask))

    def update(self, z: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """Correct with z (..., N, 3): visible tracked landmarks get the Kalman update, visible new
        ones are initialised, occluded ones keep their prediction. Returns the per-landmark NIS
        yᵀS⁻¹y (NaN where no update happened)."""
        z = self._checked(z)
        visible = visible_landmarks(z, mask)
        tracked = visible & self.initialized
        nis = self._correct(np.where(tracked[..., None], z, 0.0), tracked)
        self._initialize_landmarks(z, visible & ~self.initialized)
        return nis

    @property
    def positions(self) -> np.ndarray:
        """Estimated landmark positions (..., N, 3), m; NaN for a landmark never seen."""
        return np.where(self.initialized[..., None], self.x[..., :3], np.nan)

    @property
    def position_variances(self) -> np.ndarray:
        """Diagonal of each landmark's position covariance (..., N, 3), m²; NaN if never seen."""
        var = np.diagonal(self.P[..., :3, :3], axis1=-2, axis2=-1)
        return np.where(self.initialized[..., None], var, np.nan)

    def _checked(self, z: np.ndarray) -> np.ndarray:
        z = np.asarray(z, dtype=float)
        expected = self.batch_shape + (self.n_landmarks, 3)
        if z.shape != expected:
            raise ValueError(f"measurement shape {z.shape} != {expected}")
        return z

    # -- implemented by each filter ---------------------------------------------------------------
    def _reset_state(self) -> None:
        raise NotImplementedError

    def _initialize_landmarks(self, z: np.ndarray, new: np.ndarray) -> None:
        raise NotImplementedError

    def _correct(self, z: np.ndarray, tracked: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def predict(self, dt_s: float) -> None:
        raise NotImplementedError


class BatchedFilter(LandmarkFilter):
    """Per-landmark blocks x (..., N, d), P (..., N, d, d), vectorised over landmarks and batch."""

    def _reset_state(self) -> None:
        d = self.state_dim
        shape = self.batch_shape + (self.n_landmarks,)
        self.x = np.zeros(shape + (d,))
        self.P = np.broadcast_to(self.model.initial_covariance(), shape + (d, d)).copy()

    def _initialize_landmarks(self, z: np.ndarray, new: np.ndarray) -> None:
        if np.any(new):
            self.x[new] = self.model.initial_state(z[new])
            self.P[new] = self.model.initial_covariance()
            self.initialized |= new
            self._on_state_overwritten()

    def _on_state_overwritten(self) -> None:
        """Hook: a subclass caching anything derived from (x, P) drops it here."""

    def _commit(self, tracked: np.ndarray, x_new: np.ndarray, P_new: np.ndarray) -> None:
        """Keep the corrected blocks of tracked landmarks, the prior blocks elsewhere."""
        self.x = np.where(tracked[..., None], x_new, self.x)
        self.P = np.where(tracked[..., None, None], P_new, self.P)


def _innovation_nis(y: np.ndarray, S_inv: np.ndarray, tracked: np.ndarray) -> np.ndarray:
    """NIS_i = y_iᵀ S_i⁻¹ y_i per landmark; NaN where not tracked."""
    nis = np.einsum("...i,...ij,...j->...", y, S_inv, y)
    return np.where(tracked, nis, np.nan)


class BatchedEKF(BatchedFilter):
    """EKF on per-landmark blocks (paper, EKF steps 1–5).

    predict:  x⁻ = f(x) = F x,   P⁻ = F P Fᵀ + Q
    update:   S = H P⁻ Hᵀ + R,   K = P⁻ Hᵀ S⁻¹,   x = x⁻ + K (z − h(x⁻)),
              P = (I − K H) P⁻ (I − K H)ᵀ + K R Kᵀ  (Joseph form, as filterpy; it equals the
              paper's (I − K H) P⁻ in exact arithmetic and stays symmetric in floating point).
    """

    kind = "ekf"

    def predict(self, dt_s: float) -> None:
        F = self.model.transition_matrix(dt_s)
        self.x = self.model.f(self.x, dt_s)
        self.P = F @ self.P @ F.T + self.model.process_covariance(dt_s)

    def _correct(self, z: np.ndarray, tracked: np.ndarray) -> np.ndarray:
        H = self.model.H
        R = self.model.measurement_covariance()
        y = z - self.model.h(self.x)
        PHt = self.P @ H.T
        S_inv = np.linalg.inv(H @ PHt + R)
        K = PHt @ S_inv
        x_new = self.x + (K @ y[..., None])[..., 0]
        I_KH = np.eye(self.state_dim) - K @ H
        P_new = I_KH @ self.P @ np.swapaxes(I_KH, -1, -2) + K @ R @ np.swapaxes(K, -1, -2)
        self._commit(tracked, x_new, P_new)
        return _innovation_nis(y, S_inv, tracked)


class BatchedUKF(BatchedFilter):
    """UKF on per-landmark blocks with Merwe scaled sigma points (paper, UKF steps 1–6).

    sigma points   χ_0 = x,  χ_i = x ± (√((n+λ)(P + εI)))_i,  n = d per landmark, ε = sqrt_floor
    predict        χ_f = f(χ);  x⁻ = Σ W^(m) χ_f;  P⁻ = Σ W^(c)(χ_f − x⁻)(χ_f − x⁻)ᵀ + Q;
                   then the sigma points are redrawn from (x⁻, P⁻), as filterpy 2.0 does, so the
                   update sees Q
    update         Z = h(χ);  ẑ = Σ W^(m) Z;  S = Σ W^(c)(Z − ẑ)(Z − ẑ)ᵀ + R;
                   P_xz = Σ W^(c)(χ − x⁻)(Z − ẑ)ᵀ;  K = P_xz S⁻¹;  x = x⁻ + K(z − ẑ);  P = P⁻ − K S Kᵀ

    The weighted means are summed as deviations from χ_0 (``centered_weighted_mean``);
    docs/REPRODUCTION.md measures what filterpy's plain Σ W^(m) χ costs at α = 10⁻³.
    """

    kind = "ukf"

    def _reset_state(self) -> None:
        super()._reset_state()
        self._Wm, self._Wc, self._spread = merwe_weights(
            self.state_dim, self.config.alpha, self.config.beta, self.config.kappa)
        self._sigmas = None

    def set_config(self, config: FilterConfig) -> None:
        super().set_config(config)
        self._Wm, self._Wc, self._spread = merwe_weights(self.state_dim, config.alpha, config.beta, config.kappa)
        self._sigmas = None

    def _on_state_overwritten(self) -> None:
        self._sigmas = None

    def sigma_points(self, x: np.ndarray, P: np.ndarray) -> np.ndarray:
        """χ (..., 2d+1, d): [x, x + L_k (k = 1…d), x − L_k], L Lᵀ = (n+λ)(P + εI)."""
        L, fell_back = psd_sqrt_lower(self._spread * P, self._spread * self.config.sqrt_floor)
        self.sqrt_fallbacks += int(fell_back)
        offsets = np.swapaxes(L, -1, -2)  # row k = column k of L
        center = x[..., None, :]
        return np.concatenate([center, center + offsets, center - offsets], axis=-2)

    def _weighted_mean(self, sigmas: np.ndarray) -> np.ndarray:
        """Σ W^(m)_i χ_i (``centered_weighted_mean``)."""
        return centered_weighted_mean(sigmas, self._Wm)

    def _weighted_cross(self, a: np.ndarray, a_mean: np.ndarray, b: np.ndarray, b_mean: np.ndarray) -> np.ndarray:
        """Σ W^(c)_i (a_i − ā)(b_i − b̄)ᵀ."""
        da = a - a_mean[..., None, :]
        db = b - b_mean[..., None, :]
        return np.swapaxes(da * self._Wc[:, None], -1, -2) @ db

    def predict(self, dt_s: float) -> None:
        sigmas_f = self.model.f(self.sigma_points(self.x, self.P), dt_s)
        self.x = self._weighted_mean(sigmas_f)
        self.P = self._weighted_cross(sigmas_f, self.x, sigmas_f, self.x) + self.model.process_covariance(dt_s)
        self._sigmas = self.sigma_points(self.x, self.P)

    def _correct(self, z: np.ndarray, tracked: np.ndarray) -> np.ndarray:
        sigmas = self._sigmas if self._sigmas is not None else self.sigma_points(self.x, self.P)
        sigmas_h = self.model.h(sigmas)
        z_pred = self._weighted_mean(sigmas_h)
        S = self._weighted_cross(sigmas_h, z_pred, sigmas_h, z_pred) + self.model.measurement_covariance()
        P_xz = self._weighted_cross(sigmas, self.x, sigmas_h, z_pred)
        S_inv = np.linalg.inv(S)
        K = P_xz @ S_inv
        y = z - z_pred
        x_new = self.x + (K @ y[..., None])[..., 0]
        P_new = self.P - K @ S @ np.swapaxes(K, -1, -2)
        self._commit(tracked, x_new, P_new)
        self._sigmas = None
        return _innovation_nis(y, S_inv, tracked)


_FAST = {"ekf": BatchedEKF, "ukf": BatchedUKF}


def make_filter(kind: str, config: FilterConfig, n_landmarks: int, implementation: str = "fast",
                batch_shape: tuple[int, ...] = ()) -> LandmarkFilter:
    """Build the filter every caller uses: ``kind`` ekf|ukf, ``implementation`` fast|reference."""
    if kind not in FILTER_KINDS:
        raise ValueError(f"filter kind must be one of {FILTER_KINDS}, got {kind!r}")
    if implementation == "fast":
        return _FAST[kind](config, n_landmarks, batch_shape)
    if implementation == "reference":
        if batch_shape:
            raise ValueError("the reference (filterpy) filters run one sequence at a time: batch_shape must be ()")
        from face_filter.core.reference import REFERENCE_FILTERS
        return REFERENCE_FILTERS[kind](config, n_landmarks)
    raise ValueError(f"implementation must be one of {IMPLEMENTATIONS}, got {implementation!r}")
