"""Gating, a Huber update and innovation-based adaptive R/Q around a landmark filter.

``RobustFilter(inner, options)`` keeps the ``LandmarkFilterAPI`` (``initialize``, ``predict``,
``update(z, mask)`` → NIS, ``positions``, ``position_variances``, ``x``, ``P``, ``reset``,
``set_config``), so ``LandmarkTracker`` drives it unchanged. Every feature is off by default, and
with all of them off it is the inner filter, bit for bit. Per landmark j, from the prior:

    y_j = z_j − x⁻_j (m),  S_j,a = P⁻_j,aa + r (m², per axis a),  d²_j = Σ_a y²_j,a / S_j,a

(exact for the EKF; the UKF's S is P⁻ + ε + r with ε = sqrt_floor ≈ 10⁻¹⁵ m², 10⁻⁹ relative).

Gating, ``gate_probability`` p ∈ (0, 1) — a χ² **probability**, not sigmas
    a landmark is rejected (predicted only) when d²_j > χ²₃⁻¹(p): p = 0.997 rejects 0.3 % of
    consistent measurements of a 3D landmark. robot_localization's ``*_rejection_threshold`` is
    instead in **sigmas** (it tests d² ≥ n_σ², whatever the measurement's dimension), so its
    "3 sigmas" on a 3D measurement is χ²₃ probability 0.971 (2.9 % of good data rejected, not the
    0.3 % a 1D 3σ suggests) and "2 sigmas" is 0.739 (26 %); its users keep mixing the two up.
    ``sigmas_to_probability`` converts. A landmark hidden in the
    previous frame is not gated (its prediction drifted through the occlusion, and P⁻ of a
    constant-velocity model extrapolated for 5–30 frames understates that drift: gating it, or
    restarting it, both measured worse than the plain update); a landmark rejected
    ``reacquire_frames`` times in a row (a real jump) restarts from the measurement
    (x = [z, 0], P = P0), so no landmark is lost for good. Outliers hit landmarks independently,
    a manoeuvre that the motion model cannot follow moves them all: when more than
    ``gate_max_fraction`` of a face's tracked landmarks, and more than one, fail the gate in one
    frame, that frame is not gated (without this rule a fast head turn was rejected landmark by
    landmark, and the gated filter's error grew to 100+ mm, measured on 60-frame synthetic
    videos; 0.2 rather than 0.5: docs/results/ROBUSTNESS.md › The manoeuvre rule).
Huber update, ``huber_k`` k > 0 (in sigmas)
    iteratively reweighted least squares on the landmark's posterior residual
    e_j = √(Σ_a (z − x̂(w))²_a / (3 r)) (RMS per axis, in σ_m): w_j = min(1, k/e_j), R_j = r/w_j,
    x̂(w) = x⁻ + P⁻/(P⁻ + r/w)·y, ``robust_iterations`` times from w = 1 (Huber's M-estimator of
    the measurement with the prior kept quadratic).
Adaptive R and Q, ``adaptive_forgetting`` λ ∈ (0, 1] (per frame)
    innovation-based (Mohamed & Schwarz 1999; Mehra's whiteness idea), with exponential forgetting
    (Sage–Husa) instead of a window, per landmark, from accepted updates only, and not from a
    landmark's first update after it was hidden (its innovation holds the occlusion's drift, not
    noise; the gate lets that update through unchecked, so one outlier there drove R̂ to 10¹⁶ r
    and the landmark ignored every later measurement); a restarted landmark's ĉ₀, ĉ₁ start again:
        ĉ₀ ← (1−λ) ĉ₀ + λ ⟨y_k²⟩,   ĉ₁ ← (1−λ) ĉ₁ + λ ⟨y_k y_{k−1}⟩   (m², ⟨⟩ = mean over axes)
    A consistent filter has white innovations, ĉ₁ ≈ 0 and ĉ₀ ≈ P⁻ + r. Innovation power that is
    correlated from frame to frame (ĉ₁ > 0: the filter lags a manoeuvre) is put on Q, the white
    rest on R, with P̄⁻ the model's own prior position variance:
        φ = clip(1 + ĉ₁⁺/P̄⁻, 1, ``adaptive_max_inflation``)    after each predict P⁻ ← φ P⁻
        R̂ = max(ĉ₀ − ĉ₁⁺ − P̄⁻, ``adaptive_r_min_scale``·r)    R̂/r scales the update's R
    so that the filter's S = φP̄⁻ + R̂ equals the measured ĉ₀. (Two first versions failed and are
    recorded in docs/results/ROBUSTNESS.md: an additive Q̂ = K Ĉ Kᵀ on the position ran away on
    ``constant_velocity``, and a residual-based R̂ with an innovation fading factor let Q absorb
    everything — R̂ stayed at 1.1 mm with 3 mm noise — since R and Q are not separable from the
    innovation power alone.) Needs a fast (batched) inner filter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from face_filter.core.filters.base import CorrectableFilter, LandmarkFilterAPI
from face_filter.core.filters.models import FilterConfig


def chi2_3_cdf(x: float) -> float:
    """P(χ²₃ ≤ x) = erf(√(x/2)) − √(2x/π) e^{−x/2}."""
    return (
        math.erf(math.sqrt(x / 2.0)) - math.sqrt(2.0 * x / math.pi) * math.exp(-x / 2.0)
        if x > 0
        else 0.0
    )


def chi2_3_ppf(probability: float) -> float:
    """x with P(χ²₃ ≤ x) = p, by bisection on ``chi2_3_cdf`` (to 1e-12)."""
    if not 0.0 < probability < 1.0:
        raise ValueError(f"gate probability must be in (0, 1), got {probability}")
    lo, hi = 0.0, 1.0
    while chi2_3_cdf(hi) < probability:
        hi *= 2.0
    while hi - lo > 1e-12 * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if chi2_3_cdf(mid) < probability else (lo, mid)
    return 0.5 * (lo + hi)


def sigmas_to_probability(n_sigmas: float) -> float:
    """The χ²₃ probability of robot_localization's n-sigma gate d² < n²: P(χ²₃ ≤ n²)."""
    return chi2_3_cdf(n_sigmas**2)


@dataclass(frozen=True)
class RobustOptions:
    """Robustness options (module docstring); 0 switches a feature off."""

    gate_probability: float = 0.0
    reacquire_frames: int = 3
    gate_max_fraction: float = 0.2
    huber_k: float = 0.0
    robust_iterations: int = 3
    adaptive_forgetting: float = 0.0
    adaptive_r_min_scale: float = 0.1
    adaptive_max_inflation: float = 100.0

    def __post_init__(self) -> None:
        if self.gate_probability:
            chi2_3_ppf(self.gate_probability)
        if (
            self.reacquire_frames < 1
            or self.robust_iterations < 1
            or not 0 < self.gate_max_fraction <= 1
        ):
            raise ValueError(
                "need reacquire_frames >= 1, robust_iterations >= 1, gate_max_fraction in (0, 1]"
            )
        if (
            self.huber_k < 0
            or not 0.0 <= self.adaptive_forgetting <= 1.0
            or self.adaptive_r_min_scale <= 0
            or self.adaptive_max_inflation < 1
        ):
            raise ValueError(
                "need huber_k >= 0, adaptive_forgetting in [0, 1], adaptive_r_min_scale > 0, "
                "adaptive_max_inflation >= 1"
            )

    @property
    def enabled(self) -> bool:
        return bool(self.gate_probability or self.huber_k or self.adaptive_forgetting)


class RobustFilter(LandmarkFilterAPI):
    """A ``LandmarkFilter`` with gating, a Huber update and adaptive R/Q (module docstring).

    ``inner`` is a ``CorrectableFilter`` (a fast ``LandmarkFilter`` or ``hybrid.HybridFilter``);
    the wrapper has the ``LandmarkFilterAPI``."""

    def __init__(self, inner: CorrectableFilter, options: RobustOptions) -> None:
        self.inner = inner
        self.options = options
        self._gate_d2 = (
            chi2_3_ppf(options.gate_probability) if options.gate_probability else math.inf
        )
        self.gated_total = 0
        self.restarted_total = 0
        self.reset()

    # -- the delegated API (``LandmarkFilterAPI``): the inner filter's ---------------------------
    @property
    def kind(self) -> str:
        return self.inner.kind

    @property
    def config(self) -> FilterConfig:
        return self.inner.config

    @property
    def n_landmarks(self) -> int:
        return self.inner.n_landmarks

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return self.inner.batch_shape

    @property
    def initialized(self) -> np.ndarray:
        return self.inner.initialized

    @property
    def positions(self) -> np.ndarray:
        return self.inner.positions

    @property
    def position_variances(self) -> np.ndarray:
        return self.inner.position_variances

    @property
    def x(self) -> np.ndarray:
        return self.inner.x

    @property
    def P(self) -> np.ndarray:
        return self.inner.P

    @property
    def sqrt_fallbacks(self) -> int:
        return self.inner.sqrt_fallbacks

    def set_config(self, config: FilterConfig) -> None:
        self.inner.set_config(config)

    def reset(self) -> None:
        """Forget the state and the robustness statistics (``gated_total`` / ``restarted_total``,
        landmark-updates rejected / restarted by the gate since construction, are kept)."""
        self.inner.reset()
        shape = self.inner.batch_shape + (self.inner.n_landmarks,)
        self.rejected_run = np.zeros(shape, dtype=int)
        self.was_hidden = np.zeros(shape, dtype=bool)
        self.last_gated = np.zeros(shape, dtype=bool)
        self.last_distance2 = np.full(shape, np.nan)
        self._c0 = np.full(shape, np.nan)
        self._c1 = np.zeros(shape)
        self._last_y = np.full(shape + (3,), np.nan)
        self._model_prior_var = np.full(shape, np.nan)

    def initialize(self, z: np.ndarray, mask: np.ndarray | None = None) -> None:
        self.reset()
        self.inner.initialize(z, mask)

    def predict(self, dt_s: float) -> None:
        """The inner predict, then P⁻ ← φ P⁻ when adaptive (module docstring)."""
        self.inner.predict(dt_s)
        if self.options.adaptive_forgetting:
            self._model_prior_var = np.mean(self.inner.position_variances, axis=-1)
            self.inner.scale_covariance(self._fading_factor())

    def update(self, z: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """Gate, weight and adapt (module docstring), then the inner update. Returns its NIS."""
        z = np.asarray(z, dtype=float)
        r = self.inner.model.measurement_variance()
        prior, p_prior = self.inner.positions, self.inner.position_variances
        y = z - prior
        r_scale = self._adaptive_r_scale(p_prior, r)
        d2 = np.sum(y**2 / (p_prior + r * r_scale[..., None]), axis=-1)
        returning = self.was_hidden
        accept, restart = self._gate(d2)
        if self.options.huber_k:
            r_scale = r_scale / self._huber_weights(y, p_prior, r * r_scale)
        keep = accept if mask is None else accept & np.asarray(mask, dtype=bool)
        nis = self.inner.update(z, keep, r_scale if self.options.enabled else None)
        if restart.any():
            restart = restart if mask is None else restart & np.asarray(mask, dtype=bool)
            self.inner.reinitialize_landmarks(z, restart)
            self._forget_adaptation(restart)
        self._adapt(y, np.isfinite(d2) & keep & ~returning)
        return nis

    # -- the features
    # -------------------------------------------------------------------------------
    def _gate(self, d2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(accept, restart): accept d² ≤ χ²₃⁻¹(p); restart a landmark failing the gate after
        ``reacquire_frames`` consecutive rejections; a landmark hidden last frame is not gated.
        NaN d² (occluded or new) is accepted, for the inner filter's own bookkeeping."""
        with np.errstate(invalid="ignore"):
            outside = (d2 > self._gate_d2) & ~self.was_hidden
        allowed = np.maximum(1.0, self.options.gate_max_fraction * np.isfinite(d2).sum(axis=-1))
        outside &= (outside.sum(axis=-1) <= allowed)[
            ..., None
        ]  # more failing: a manoeuvre, not gated
        restart = outside & (self.rejected_run >= self.options.reacquire_frames)
        reject = outside & ~restart
        self.rejected_run = np.where(
            reject, self.rejected_run + 1, np.where(np.isfinite(d2), 0, self.rejected_run)
        )
        self.was_hidden = ~np.isfinite(d2) & self.inner.initialized
        self.last_gated, self.last_distance2 = reject, d2
        self.gated_total += int(reject.sum())
        self.restarted_total += int(restart.sum())
        return ~outside, restart

    def _huber_weights(self, y: np.ndarray, p_prior: np.ndarray, r: np.ndarray) -> np.ndarray:
        """IRLS weights w_j = min(1, k/e_j) (module docstring), (..., N); 1 where y is NaN."""
        w = np.ones(y.shape[:-1])
        rr = np.broadcast_to(np.asarray(r)[..., None] if np.ndim(r) else r, y.shape)
        for _ in range(self.options.robust_iterations):
            residual = y * (rr / w[..., None]) / (p_prior + rr / w[..., None])  # z − x̂(w)
            e = np.sqrt(np.mean(residual**2 / rr, axis=-1))
            with np.errstate(invalid="ignore", divide="ignore"):
                w = np.where(e > self.options.huber_k, self.options.huber_k / e, 1.0)
        return np.where(np.isfinite(w), w, 1.0)

    def _adaptive_r_scale(self, p_prior: np.ndarray, r: float) -> np.ndarray:
        """R̂/r per landmark (module docstring); 1 when off or before ĉ₀ has a value."""
        if not self.options.adaptive_forgetting:
            return np.ones(self.rejected_run.shape)
        with np.errstate(invalid="ignore"):
            r_hat = self._c0 - np.maximum(self._c1, 0.0) - self._model_prior_var
        scale = np.maximum(r_hat / r, self.options.adaptive_r_min_scale)
        return np.where(np.isfinite(scale), scale, 1.0)

    def _fading_factor(self) -> np.ndarray:
        """φ = clip(1 + ĉ₁⁺/P̄⁻, 1, max) per landmark."""
        with np.errstate(invalid="ignore", divide="ignore"):
            phi = 1.0 + np.maximum(self._c1, 0.0) / self._model_prior_var
        return np.clip(
            np.where(np.isfinite(phi), phi, 1.0), 1.0, self.options.adaptive_max_inflation
        )

    def _forget_adaptation(self, which: np.ndarray) -> None:
        """ĉ₀ unknown, ĉ₁ = 0 for the landmarks in ``which`` (restarted tracks)."""
        self._c0 = np.where(which, np.nan, self._c0)
        self._c1 = np.where(which, 0.0, self._c1)
        self._last_y = np.where(which[..., None], np.nan, self._last_y)

    def _adapt(self, y: np.ndarray, used: np.ndarray) -> None:
        """ĉ₀, ĉ₁ by exponential forgetting over the accepted landmarks (module docstring)."""
        lam = self.options.adaptive_forgetting
        if not lam:
            return
        c0_new = np.mean(y**2, axis=-1)
        c1_new = np.mean(y * self._last_y, axis=-1)
        self._c0 = np.where(
            used & ~np.isfinite(self._c0),
            c0_new,
            np.where(used, (1 - lam) * self._c0 + lam * c0_new, self._c0),
        )
        pair = used & np.isfinite(c1_new)
        self._c1 = np.where(pair, (1 - lam) * self._c1 + lam * c1_new, self._c1)
        self._last_y = np.where(used[..., None], y, np.nan)
