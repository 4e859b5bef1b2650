"""Covariance stress for the fast filters, shared by ``test_numerics`` and
``python -m bench.reliability numerics``.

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

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from face_filter.core.filters import make_filter
from face_filter.core.filters.models import FilterConfig

N = 54
FRAME_S = 1.0 / 30.0
R_M2 = 1.0e-6
RATIOS = tuple(10.0**e for e in range(-12, 7))  # 1e-12 … 1e6


def stress_config(model: str, ratio: float, r_m2: float = R_M2) -> FilterConfig:
    """The FilterConfig whose one-frame position process variance is ``ratio`` · ``r_m2``."""
    q = ratio * r_m2
    sigma_m = float(np.sqrt(r_m2))
    if model == "static":
        return FilterConfig(
            model=model,
            measurement_noise_std=sigma_m,
            process_noise_std=float(np.sqrt(q)),
            initial_covariance=r_m2,
        )
    if model == "random_walk":
        return FilterConfig(
            model=model,
            measurement_noise_std=sigma_m,
            process_noise_std=float(np.sqrt(q / 2)),
            velocity_noise_std=float(np.sqrt(q / 2) / FRAME_S),
            initial_covariance=r_m2,
        )
    return FilterConfig(
        model=model,
        measurement_noise_std=sigma_m,
        process_noise_std=0.0,
        acceleration_noise_std=float(np.sqrt(4 * q) / FRAME_S**2),
        initial_covariance=r_m2,
    )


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


def axis_metrics(Pa: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per block of the stacked axis covariances ``Pa`` (..., m, m), m = 1 or 2: (finite,
    symmetric to 1e-12 relative and positive definite; relative asymmetry |P01 − P10| / √(P00 P11);
    λ_min/λ_max), each of shape (...)."""
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        finite = np.all(np.isfinite(Pa), axis=(-1, -2))
        if Pa.shape[-1] == 1:
            p = Pa[..., 0, 0]
            return finite & (p > 0), np.zeros(p.shape), np.where(p > 0, 1.0, -1.0)
        a, b, c, d = Pa[..., 0, 0], Pa[..., 0, 1], Pa[..., 1, 0], Pa[..., 1, 1]
        asymmetry = np.abs(b - c) / np.sqrt(np.abs(a * d))
        mean, off = 0.5 * (a + d), 0.5 * (b + c)
        root = np.sqrt((0.5 * (a - d)) ** 2 + off**2)
        relative = (mean - root) / (mean + root)
    pd = finite & (a > 0) & (a * d - b * c > 0) & (relative > 0) & (asymmetry <= 1e-12)
    return pd, np.where(finite, asymmetry, np.inf), np.where(finite, relative, -np.inf)


def axis_check(Pa: np.ndarray) -> tuple[bool, float, float]:
    """``axis_metrics`` over every block: (all good; max relative asymmetry; min λ_min/λ_max)."""
    ok, asymmetry, relative = axis_metrics(Pa)
    return bool(np.all(ok)), float(np.max(asymmetry)), float(np.min(relative))


def hostile_sequence(
    rng: np.random.Generator, truth: np.ndarray, noise_std: float | np.ndarray, steps: int
) -> Iterator[tuple[float, np.ndarray]]:
    """(Δt, z) for each step, the module docstring's hostile timing and occlusions: z = truth +
    noise; every landmark hidden for steps 200–229 of every 250, otherwise each one with
    probability 0.1."""
    gaps = rng.random(steps) < 0.05
    dts = np.where(gaps, rng.choice([1e-4, 0.5, 3.0], steps), FRAME_S)
    for k in range(steps):
        z = truth + noise_std * rng.standard_normal(truth.shape)
        if 200 <= k % 250 < 230:
            z[:] = np.nan
        else:
            z[rng.random(truth.shape[:-1]) < 0.1] = np.nan
        yield float(dts[k]), z


def stress(
    kind: str, model: str, ratio: float, steps: int, seed: int = 0, r_m2: float = R_M2
) -> StressResult:
    """One stress run (module docstring)."""
    rng = np.random.default_rng(seed)
    filt = make_filter(kind, stress_config(model, ratio, r_m2), N)
    truth = rng.normal(0.0, 0.05, (N, 3)) + [0.0, 0.0, 0.6]
    filt.initialize(truth)
    first_bad, max_asym, min_rel, min_var, checked = None, 0.0, 1.0, np.inf, 0
    for k, (dt_s, z) in enumerate(hostile_sequence(rng, truth, np.sqrt(r_m2), steps)):
        filt.predict(dt_s)
        filt.update(z)
        ok, asym, rel = axis_check(filt.Pa)
        checked += N
        max_asym, min_rel = max(max_asym, asym), min(min_rel, rel)
        min_var = min(min_var, float(np.min(filt.Pa[..., 0, 0])))
        if not ok and first_bad is None:
            first_bad = k
    return StressResult(
        kind,
        model,
        ratio,
        steps,
        checked,
        first_bad,
        max_asym,
        min_rel,
        min_var,
        int(filt.sqrt_fallbacks),
    )


def stress_over_ratios(
    kind: str,
    model: str,
    steps: int,
    seed: int = 0,
    n_per_ratio: int = 6,
    ratios: tuple[float, ...] = RATIOS,
) -> list[StressResult]:
    """``steps`` sequential steps of ONE filter whose batch holds every Q/R ratio at once.

    A FilterConfig has one Q, so here Q is fixed (the ``stress_config`` of the largest ratio,
    Q = max(ratios) · R_M2) and each ratio gets its own R = Q / ratio through the update's
    per-landmark R scale ``r_scale`` (R spans R_M2 … 10¹⁸ R_M2), with measurement noise of that
    R. Same hostile timing and occlusions as ``stress``; one result per ratio.
    """
    rng = np.random.default_rng(seed)
    ratios_array = np.asarray(ratios, dtype=float)
    shape = (len(ratios), n_per_ratio)
    filt = make_filter(
        kind,
        stress_config(model, float(ratios_array.max())),
        n_per_ratio,
        batch_shape=(len(ratios),),
    )
    r_scale = np.broadcast_to((ratios_array.max() / ratios_array)[:, None], shape)
    noise_std = np.sqrt(R_M2 * r_scale)[..., None]
    truth = rng.normal(0.0, 0.05, shape + (3,)) + [0.0, 0.0, 0.6]
    filt.initialize(truth)
    first_bad: list[int | None] = [None] * len(ratios)
    max_asym, min_rel, min_var = (
        np.zeros(len(ratios)),
        np.ones(len(ratios)),
        np.full(len(ratios), np.inf),
    )
    for k, (dt_s, z) in enumerate(hostile_sequence(rng, truth, noise_std, steps)):
        filt.predict(dt_s)
        filt.update(z, r_scale=r_scale)
        ok, asymmetry, relative = axis_metrics(filt.Pa)
        max_asym = np.maximum(max_asym, asymmetry.max(axis=(1, 2)))
        min_rel = np.minimum(min_rel, relative.min(axis=(1, 2)))
        min_var = np.minimum(min_var, filt.Pa[..., 0, 0].min(axis=(1, 2)))
        for i in np.flatnonzero(~ok.all(axis=(1, 2))):
            first_bad[i] = k if first_bad[i] is None else first_bad[i]
    return [
        StressResult(
            kind,
            model,
            float(ratio),
            steps,
            steps * n_per_ratio,
            first_bad[i],
            float(max_asym[i]),
            float(min_rel[i]),
            float(min_var[i]),
            int(filt.sqrt_fallbacks),
        )
        for i, ratio in enumerate(ratios)
    ]
