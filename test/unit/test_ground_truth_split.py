"""bench.real_video.astronaut_degraded's two splits of the error against the known motion:
over time per landmark (:func:`decompose`), and over renders with independent noise
(:func:`ensemble_decompose`, the standard bias–variance decomposition of an estimator)."""

from __future__ import annotations

import numpy as np
import pytest

from bench.real_video.astronaut_degraded import decompose, ensemble_decompose

S, F, N = 8, 200, 54
SIGMA = 0.4  # px, white noise per coordinate and render


def errors(seed: int = 5):
    """(S, F, N, 2) errors = a constant offset per landmark (bias² 0.5 px²) + an error that
    follows the pose, the same in every render (0.6 px²) + white noise of SIGMA (2 σ² px²)."""
    rng = np.random.default_rng(seed)
    constant = rng.normal(0, 0.5, (N, 2))
    t = np.arange(F)[:, None, None]
    pose = np.sqrt(0.6) * np.sin(2 * np.pi * t / 150 + rng.uniform(0, 2 * np.pi, (N, 2)))
    noise = rng.normal(0, SIGMA, (S, F, N, 2))
    return constant + pose + noise, constant, pose


def test_the_ensemble_split_adds_up_and_finds_each_part():
    e, constant, pose = errors()
    r = ensemble_decompose(e)
    # S·F·N·2 ≈ 1.7e5 squares of O(1) px² summed in float64: rounding ~1e-11 relative
    assert r["ens_mse_px2"] == pytest.approx(r["ens_bias2_px2"] + r["ens_variance_px2"], rel=1e-9)
    assert r["ens_bias2_px2"] == pytest.approx(
        r["ens_bias2_constant_px2"] + r["ens_bias2_pose_px2"], rel=1e-9
    )
    # the variance: a χ² of F·N·2·(S − 1) degrees of freedom, relative sd √(2 / dof): 4 sd
    dof = F * N * 2 * (S - 1)
    assert r["ens_variance_px2"] == pytest.approx(2 * SIGMA**2, rel=4 * np.sqrt(2 / dof))
    # the biases: the noise's mean over S renders leaves σ²/S per term, removed by the
    # estimator up to its own spread (cross terms of sd ≈ 2·0.8·(σ/√S)/√(F·N·2) ≈ 2e-3, so the
    # tolerances below are ≥ 5 sd); the sample of N·2 landmarks' constants and poses is exact
    # (the pose's mean over the 200 frames, 1.3 of its periods, belongs to the constant)
    offset = constant + pose.mean(axis=0)
    assert r["ens_bias2_constant_px2"] == pytest.approx(np.mean(np.sum(offset**2, -1)), abs=0.01)
    pose_power = np.mean(np.sum((pose - pose.mean(0)) ** 2, -1))
    assert r["ens_bias2_pose_px2"] == pytest.approx(pose_power, abs=0.02)


def test_the_split_over_time_counts_the_pose_dependent_error_as_variance():
    e, _, pose = errors()
    over_time = decompose(e[0])
    pose_power = np.mean(np.sum((pose - pose.mean(0)) ** 2, -1))
    # over time, "variance" is the noise plus the pose's error: what a filter could remove is
    # only the first (F·N·2 = 21600 squares: 4 sd of the χ² ≈ 4 %)
    assert over_time["variance_px2"] == pytest.approx(2 * SIGMA**2 + pose_power, rel=0.04)


def test_one_render_is_no_ensemble():
    with pytest.raises(ValueError, match="at least 2 renders"):
        ensemble_decompose(np.zeros((1, F, N, 2)))
