"""Shared pieces of the landmark filters: the API (``LandmarkFilterAPI``), the landmark
bookkeeping (``LandmarkFilter``) and the numerical helpers of the fast and reference paths.

Every caller — the filter node, the offline experiment, replay and the benchmarks — uses the same
object (``face_filter.core.filters.make_filter``)::

    filt = make_filter("ukf", FilterConfig(), n_landmarks=54)
    filt.initialize(z0)          # z (..., N, 3) in metres; NaN = occluded landmark
    filt.predict(dt_s)
    nis = filt.update(z)         # per-landmark normalised innovation squared
    filt.positions, filt.position_variances, filt.x, filt.P

State and covariance read as per-landmark blocks: x (..., N, d) and P (..., N, d, d). The leading
``...`` is a batch (realizations, videos) that the fast filters vectorise over. Because F, Q, H, R
and P0 are block diagonal and axis-separable (``models``), the full-state filter's P stays block
diagonal and the fast per-coordinate filters compute the same numbers
(``test_filters_equivalence``).

Landmark bookkeeping shared by every path:
- a landmark is *visible* in z when x, y and z are finite;
- a visible landmark never seen before is initialised, x = [z, 0], P = P0, without an update;
- a visible, initialised landmark gets the Kalman update; an occluded one is predicted only.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from face_filter.core.filters.models import FilterConfig, LandmarkModel, make_model


def visible_landmarks(z: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Landmarks whose x, y, z are all finite (and, if given, also set in ``mask``), (..., N)."""
    finite = np.isfinite(z)
    visible = (
        finite[..., 0] & finite[..., 1] & finite[..., 2]
    )  # = finite.all(-1), written out: the reduction is slower (bench/analysis.md)
    return visible if mask is None else visible & np.asarray(mask, dtype=bool)


def merwe_weights(
    n: int, alpha: float, beta: float, kappa: float
) -> tuple[np.ndarray, np.ndarray, float]:
    """Van der Merwe scaled sigma-point weights (paper, UKF step 2).

    λ = α²(n + κ) − n;  W^(m)_0 = λ/(n+λ),  W^(c)_0 = λ/(n+λ) + 1 − α² + β,
    W^(m)_i = W^(c)_i = 1/(2(n+λ)) for i = 1…2n.  Returns (Wm, Wc, n + λ).
    """
    lam = alpha**2 * (n + kappa) - n
    spread = n + lam
    Wm = np.full(2 * n + 1, 0.5 / spread)
    Wc = Wm.copy()
    Wm[0] = lam / spread
    Wc[0] = lam / spread + (1.0 - alpha**2 + beta)
    return Wm, Wc, spread


def axis_weights(
    n: int, m: int, alpha: float, beta: float, kappa: float
) -> tuple[np.ndarray, np.ndarray, float]:
    """Merwe weights of an n-dimensional UKF seen from one m-dimensional separable sub-block:
    [W_0 + 2(n − m) W_1, W_1 × 2m] for both W^(m) and W^(c); the spread n + λ is unchanged."""
    Wm, Wc, spread = merwe_weights(n, alpha, beta, kappa)
    others = 2 * (n - m)
    fold = lambda W: np.concatenate([[W[0] + others * W[1]], W[1 : 2 * m + 1]])  # noqa: E731
    return fold(Wm), fold(Wc), spread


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


@runtime_checkable
class LandmarkFilterAPI(Protocol):
    """What ``tracker.LandmarkTracker``, the filter node, the experiments and the wrappers use of a
    landmark filter: ``LandmarkFilter`` and the wrappers (``robust.RobustFilter``,
    ``hybrid.HybridFilter``, ``one_euro.OneEuroLandmarks``) all implement it.

    Arrays: z (..., N, 3) m with NaN rows for occluded landmarks, the leading ``...`` being
    ``batch_shape``; ``mask`` (..., N) bool (False: treat as occluded).
    """

    kind: str
    n_landmarks: int
    batch_shape: tuple[int, ...]
    initialized: np.ndarray
    """(..., N) bool: the landmark has been seen (and initialised)."""
    sqrt_fallbacks: int
    """Matrix square roots that took the eigenvalue-clipping fallback (0 without square roots)."""
    config: Any
    """The live configuration (``FilterConfig``, or ``one_euro.OneEuroConfig``)."""

    def set_config(self, config) -> None:
        """Change noise or smoothing parameters live, keeping the state."""

    def reset(self) -> None:
        """Forget every landmark."""

    def initialize(self, z: np.ndarray, mask: np.ndarray | None = None) -> None:
        """Reset, then start every visible landmark of z."""

    def predict(self, dt_s: float) -> None:
        """Advance by Δt = ``dt_s`` seconds."""

    def update(self, z: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """Correct with z; returns the per-landmark NIS (..., N), NaN where no update happened."""

    @property
    def positions(self) -> np.ndarray:
        """Estimated positions (..., N, 3) m; NaN for a landmark never seen."""

    @property
    def position_variances(self) -> np.ndarray:
        """Diagonal of each position covariance (..., N, 3) m²; NaN if unknown."""

    @property
    def x(self) -> np.ndarray:
        """Per-landmark states (..., N, d)."""

    @property
    def P(self) -> np.ndarray:
        """Per-landmark covariance blocks (..., N, d, d)."""


@runtime_checkable
class CorrectableFilter(LandmarkFilterAPI, Protocol):
    """A ``LandmarkFilterAPI`` with the hooks that ``robust.RobustFilter`` drives: the model's
    measurement variance, a per-landmark R scale in ``update``, the fading-memory inflation of
    P⁻ and the restart of chosen landmarks. ``LandmarkFilter`` (fast path) and
    ``hybrid.HybridFilter`` implement it."""

    @property
    def model(self) -> LandmarkModel:
        """The per-landmark model (``models.LandmarkModel``)."""

    def update(
        self, z: np.ndarray, mask: np.ndarray | None = None, r_scale: np.ndarray | None = None
    ) -> np.ndarray:
        """As ``LandmarkFilterAPI.update``; ``r_scale`` (..., N) > 0 scales each landmark's R."""

    def scale_covariance(self, factor: np.ndarray) -> None:
        """P⁻ ← φ P⁻ per landmark, φ (..., N) ≥ 1."""

    def reinitialize_landmarks(self, z: np.ndarray, which: np.ndarray) -> None:
        """x = [z, 0], P = P0 for the visible landmarks in ``which`` (..., N)."""


class LandmarkFilter:
    """The shared API and landmark bookkeeping; subclasses implement predict and the update."""

    kind = ""

    def __init__(
        self, config: FilterConfig, n_landmarks: int, batch_shape: tuple[int, ...] = ()
    ) -> None:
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
            raise ValueError(
                f"model is fixed at {self.config.model!r}; build a new filter for {config.model!r}"
            )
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

    def update(
        self, z: np.ndarray, mask: np.ndarray | None = None, r_scale: np.ndarray | None = None
    ) -> np.ndarray:
        """Correct with z (..., N, 3): visible tracked landmarks get the Kalman update, visible new
        ones are initialised, occluded ones keep their prediction. ``r_scale`` (..., N), finite and
        > 0, scales each landmark's R = σ_m² I for this update only (the robust and adaptive
        updates of ``core.robust.robust_filter``; None = 1). Returns the per-landmark NIS yᵀS⁻¹y
        (NaN where no
        update happened)."""
        z = self._checked(z)
        visible = visible_landmarks(z, mask)
        tracked = visible & self.initialized
        self._r_scale = None if r_scale is None else np.asarray(r_scale, dtype=float)[..., None]
        if r_scale is not None or not tracked.all():
            self._covariances_diverge()
        try:
            if tracked.all():  # the common case: nothing to mask
                return self._correct(z, tracked)
            nis = self._correct(np.where(tracked[..., None], z, 0.0), tracked)
        finally:
            self._r_scale = None
        self._initialize_landmarks(z, visible & ~self.initialized)
        return nis

    def _measurement_variance(self) -> float | np.ndarray:
        """r = σ_m² (m²), times this update's ``r_scale`` (then shaped (..., N, 1)) if one is
        set."""
        r = self.model.measurement_variance()
        return r if getattr(self, "_r_scale", None) is None else r * self._r_scale

    def reinitialize_landmarks(self, z: np.ndarray, which: np.ndarray) -> None:
        """x = [z, 0], P = P0 for the visible landmarks in ``which`` (..., N): their tracks restart
        (the gate's reacquisition, ``core.robust.robust_filter``)."""
        z = self._checked(z)
        self._initialize_landmarks(z, np.asarray(which, dtype=bool) & visible_landmarks(z))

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
    def _covariances_diverge(self) -> None:
        """Hook: the next update treats landmarks differently (a mask or a per-landmark R)."""

    def _reset_state(self) -> None:
        raise NotImplementedError

    def _initialize_landmarks(self, z: np.ndarray, new: np.ndarray) -> None:
        raise NotImplementedError

    def _correct(self, z: np.ndarray, tracked: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def predict(self, dt_s: float) -> None:
        raise NotImplementedError


def small_matmul(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A @ B for stacks of tiny (m ≤ 2) matrices, as one broadcast product and sum: numpy's
    stacked matmul pays a per-matrix cost that dominates at this size."""
    return np.sum(A[..., :, :, None] * B[..., None, :, :], axis=-2)


def small_cholesky(A: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor of stacked SPD matrices (..., m, m), closed form for m = 1, 2:
    l00 = √a00, l10 = a10/l00, l11 = √(a11 − l10²). NaN marks a block that is not positive
    definite. Larger m uses LAPACK (which raises instead)."""
    m = A.shape[-1]
    if m > 2:
        return np.linalg.cholesky(A)
    L = np.zeros_like(A)
    with np.errstate(invalid="ignore", divide="ignore"):
        L[..., 0, 0] = np.sqrt(np.where(A[..., 0, 0] > 0, A[..., 0, 0], np.nan))
        if m == 2:
            L[..., 1, 0] = A[..., 1, 0] / L[..., 0, 0]
            rest = A[..., 1, 1] - L[..., 1, 0] ** 2
            L[..., 1, 1] = np.sqrt(np.where(rest > 0, rest, np.nan))
    return L


def landmark_nis(y: np.ndarray, S: np.ndarray, tracked: np.ndarray) -> np.ndarray:
    """NIS = yᵀ S⁻¹ y per landmark, with S = diag(S_x, S_y, S_z): Σ_a y_a² / S_a; NaN if untracked.
    (The sum is written out: the same additions as np.sum over the last axis, and cheaper.)"""
    terms = y * y / S
    nis = terms[..., 0] + terms[..., 1] + terms[..., 2]
    return nis if tracked.all() else np.where(tracked, nis, np.nan)
