"""Covariance stress for the fast filters (issue 8 › Numerics), shared by ``test_numerics`` and
``bench/reliability.py numerics``.

One run = one filter kind, one model, one process/measurement noise ratio Q/R, ``steps``
sequential predict + update calls on N = 54 landmarks with hostile timing: Δt is 1/30 s, but 5 %
of the steps take 0.1 ms, 0.5 s or 3 s; each landmark is occluded (predict only) 10 % of the time
and all of them are for steps 200–229 of every 250. After every step every landmark's axis
covariance P_a (1×1 or 2×2; the landmark block is P_a ⊗ I_3, so it is positive definite exactly
when P_a is) must be finite, symmetric and positive definite.

Q/R for a model is the position process variance of one 1/30 s step over σ_m² (R = 10⁻⁶ m²):
static σ_w²; random_walk σ_v²Δt² + σ_w² (half each); constant_velocity σ_a²Δt⁴/4 with σ_w = 0,
so Q is rank one, the hardest case for a 2×2 P.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from face_filter.core.filters import make_filter
from face_filter.core.models import FilterConfig

N = 54
FRAME_S = 1.0 / 30.0
R_M2 = 1.0e-6
RATIOS = tuple(10.0 ** e for e in range(-12, 7))  # 1e-12 … 1e6


def stress_config(model: str, ratio: float, r_m2: float = R_M2) -> FilterConfig:
    """The FilterConfig whose one-frame position process variance is ``ratio`` · ``r_m2``."""
    q = ratio * r_m2
    sigma_m = float(np.sqrt(r_m2))
    if model == "static":
        return FilterConfig(model=model, measurement_noise_std=sigma_m, process_noise_std=float(np.sqrt(q)),
                            initial_covariance=r_m2)
    if model == "random_walk":
        return FilterConfig(model=model, measurement_noise_std=sigma_m, process_noise_std=float(np.sqrt(q / 2)),
                            velocity_noise_std=float(np.sqrt(q / 2) / FRAME_S), initial_covariance=r_m2)
    return FilterConfig(model=model, measurement_noise_std=sigma_m, process_noise_std=0.0,
                        acceleration_noise_std=float(np.sqrt(4 * q) / FRAME_S ** 2), initial_covariance=r_m2)


@dataclass
class StressResult:
    kind: str
    model: str
    ratio: float
    steps: int
    landmark_steps: int  # steps × landmarks whose covariance was checked after the step
    first_bad_step: int | None  # first step after which some P_a was not finite, symmetric and PD
    max_asymmetry: float  # max |P01 − P10| / √(P00 P11)
    min_relative_eigenvalue: float  # min over steps of λ_min / λ_max of P_a (1.0 for m = 1)
    min_variance_m2: float
    sqrt_fallbacks: int


def axis_check(Pa: np.ndarray) -> tuple[bool, float, float]:
    """(finite, symmetric and PD everywhere; max relative asymmetry; min λ_min/λ_max) of the
    stacked axis covariances ``Pa`` (..., m, m), m = 1 or 2."""
    if not np.all(np.isfinite(Pa)):
        return False, np.inf, -np.inf
    if Pa.shape[-1] == 1:
        p = Pa[..., 0, 0]
        return bool(np.all(p > 0)), 0.0, 1.0 if np.all(p > 0) else -1.0
    a, b, c, d = Pa[..., 0, 0], Pa[..., 0, 1], Pa[..., 1, 0], Pa[..., 1, 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        asymmetry = float(np.max(np.abs(b - c) / np.sqrt(np.abs(a * d))))
        mean, off = 0.5 * (a + d), 0.5 * (b + c)
        root = np.sqrt((0.5 * (a - d)) ** 2 + off ** 2)
        relative = float(np.min((mean - root) / (mean + root)))
    pd = bool(np.all(a > 0) and np.all(a * d - b * c > 0) and relative > 0)
    return pd and asymmetry <= 1e-12, asymmetry, relative


def stress(kind: str, model: str, ratio: float, steps: int, seed: int = 0, r_m2: float = R_M2) -> StressResult:
    """One stress run (module docstring)."""
    rng = np.random.default_rng(seed)
    filt = make_filter(kind, stress_config(model, ratio, r_m2), N)
    truth = rng.normal(0.0, 0.05, (N, 3)) + [0.0, 0.0, 0.6]
    filt.initialize(truth)
    gaps = rng.random(steps) < 0.05
    dts = np.where(gaps, rng.choice([1e-4, 0.5, 3.0], steps), FRAME_S)
    noise = np.sqrt(r_m2)
    first_bad, max_asym, min_rel, min_var, checked = None, 0.0, 1.0, np.inf, 0
    for k in range(steps):
        filt.predict(float(dts[k]))
        z = truth + noise * rng.standard_normal((N, 3))
        if 200 <= k % 250 < 230:
            z[:] = np.nan
        else:
            z[rng.random(N) < 0.1] = np.nan
        filt.update(z)
        ok, asym, rel = axis_check(filt.Pa)
        checked += N
        max_asym, min_rel = max(max_asym, asym), min(min_rel, rel)
        min_var = min(min_var, float(np.min(filt.Pa[..., 0, 0])))
        if not ok and first_bad is None:
            first_bad = k
    return StressResult(kind, model, ratio, steps, checked, first_bad, max_asym, min_rel, min_var,
                        int(filt.sqrt_fallbacks))
