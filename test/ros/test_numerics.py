"""Numerics of the fast filters: P stays finite, symmetric and positive
definite over Q/R from 1e-12 to 1e6 for every model and both filters (``covariance_stress``;
CI runs STEPS steps per ratio, ``python -m bench.reliability numerics`` 10^6 landmark steps per
ratio and 10^6 sequential steps at the extremes); the deterministic case R = 0 stays positive
semidefinite and publishes no negative variance; the UKF's square-root fallback is counted and
reported in /diagnostics."""

from __future__ import annotations

import numpy as np
import pytest
from test_node_filter import Harness, landmarks, stamp

from bench.reliability.covariance_stress import RATIOS, axis_metrics, stress, stress_over_ratios
from face_filter.core.filters import make_filter
from face_filter.core.filters.models import MODEL_NAMES, FilterConfig

STEPS = 250


@pytest.mark.parametrize("model", MODEL_NAMES)
@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_covariance_stays_symmetric_positive_definite_over_extreme_noise_ratios(kind, model):
    ratios = (
        RATIOS if model != "constant_velocity" else RATIOS[::2]
    )  # the 2x2 filters cost more a step
    for ratio in ratios:
        result = stress(kind, model, ratio, STEPS, seed=int(np.log10(ratio)) + 20)
        assert result.first_bad_step is None, result
        assert result.sqrt_fallbacks == 0, result
        assert result.max_asymmetry <= (
            0.0 if kind == "ukf" or model != "constant_velocity" else 1e-14
        ), result


@pytest.mark.parametrize("model", MODEL_NAMES)
@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_one_long_run_holds_every_noise_ratio_through_the_measurement_scale(kind, model):
    """The batched form of the 10⁶-step run (``python -m bench.reliability numerics``), 1000 steps
    here."""
    results = stress_over_ratios(kind, model, 1000, seed=3)
    assert [r.ratio for r in results] == list(RATIOS)
    assert all(r.first_bad_step is None for r in results), [
        r for r in results if r.first_bad_step is not None
    ]
    assert results[0].sqrt_fallbacks == 0


def test_axis_metrics_flags_each_kind_of_bad_block():
    good = np.array([[2.0, 0.5], [0.5, 1.0]])
    blocks = np.stack(
        [good, [[1.0, 2.0], [2.0, 1.0]], [[1.0, 0.1], [0.2, 1.0]], [[np.nan, 0], [0, 1.0]]]
    )
    ok, asymmetry, relative = axis_metrics(blocks)
    assert ok.tolist() == [True, False, False, False]  # good, indefinite, asymmetric, not finite
    assert asymmetry[2] == pytest.approx(0.1) and relative[1] < 0


@pytest.mark.parametrize("model", MODEL_NAMES)
@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_deterministic_case_r0_keeps_p_semidefinite_and_variances_non_negative(kind, model):
    """R = 0 (the paper's deterministic case): the UKF's floored update gave P_00 = −ε = −1e-15
    (a negative published variance, and a square-root fallback on every step of ``static``)."""
    filt = make_filter(kind, FilterConfig(model=model, measurement_noise_std=0.0), 54)
    rng = np.random.default_rng(0)
    truth = rng.normal(0.0, 0.05, (54, 3)) + [0.0, 0.0, 0.6]
    filt.initialize(truth)
    for _ in range(100):
        filt.predict(1 / 30)
        filt.update(truth + rng.normal(0.0, 1e-3, (54, 3)))
        assert np.all(filt.position_variances >= 0.0)
        eigenvalues = np.linalg.eigvalsh(filt.Pa)
        assert np.all(eigenvalues >= -1e-18 * np.abs(eigenvalues).max())
        np.testing.assert_array_equal(filt.Pa, np.swapaxes(filt.Pa, -1, -2))
    assert filt.sqrt_fallbacks == 0


def test_ukf_square_root_fallback_is_counted_and_keeps_p_usable():
    """Blocks whose Cholesky factorisation fails take the documented fallback (eigenvalues
    clipped at the floor, ``psd_sqrt_lower``) and are counted in ``sqrt_fallbacks``."""
    filt = make_filter("ukf", FilterConfig(model="constant_velocity"), 54)
    filt.initialize(np.zeros((54, 3)))
    filt.Pa[:5, :, :, :] = [
        [-1e-6, 0.0],
        [0.0, 1e-6],
    ]  # 5 landmarks x 3 axes not positive definite
    filt.predict(1 / 30)
    assert filt.sqrt_fallbacks == 15
    assert np.all(np.isfinite(filt.Pa))
    np.testing.assert_array_equal(filt.Pa, np.swapaxes(filt.Pa, -1, -2))
    scalar = make_filter("ukf", FilterConfig(), 54)
    scalar.initialize(np.zeros((54, 3)))
    scalar.Pa[0, 0, 0, 0] = -1.0
    scalar.predict(1 / 30)
    assert scalar.sqrt_fallbacks == 1 and np.all(np.isfinite(scalar.Pa))


@pytest.fixture
def harness(ros_context):
    return lambda preset="ukf", **params: Harness(ros_context, preset, **params)


def test_node_reports_square_root_fallbacks_in_diagnostics(harness):
    """P0 = 0 with no floor: the first predict's √((n+λ)·0) is the clipped-eigenvalue fallback
    for all 54 × 3 axes, and /diagnostics says so."""
    h = harness("ukf", initial_covariance=0.0, ukf__sqrt_floor=0.0)
    h.send_points(landmarks(0), stamp(0))
    h.send_points(landmarks(1), stamp(1))
    h.wait_estimates(2)
    assert h.wait_diagnostics(received=2)["sqrt_fallbacks"] == str(54 * 3)
    assert np.all(np.isfinite(h.output(1)))


@pytest.mark.parametrize("model", MODEL_NAMES)
@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_update_of_a_huge_prior_stays_positive_definite(kind, model):
    """Priors like the stress run's after long occlusions at Q/R = 1e6 (there P_00/r = 3e15; here
    3e18, so that rounding is certain): the UKF's P⁻ − K S Kᵀ cancelled to P_00 = 0 (a multiple
    of ulp(P⁻_00) ≫ r) and det P < 0; the Joseph form keeps P_00 ≈ r and P positive definite."""
    filt = make_filter(kind, FilterConfig(model=model), 54)
    filt.initialize(np.zeros((54, 3)))
    filt.Pa[:] = [[3.0e12, 1.0e10], [1.0e10, 1.0e9]] if model == "constant_velocity" else 3.0e12
    filt.update(np.random.default_rng(0).normal(0.0, 1e-3, (54, 3)))
    P = filt.Pa
    r = FilterConfig().measurement_noise_std ** 2
    assert np.all(P[..., 0, 0] > 0.5 * r) and np.all(P[..., 0, 0] < 1.5 * r)
    if model == "constant_velocity":
        assert np.all(P[..., 0, 0] * P[..., 1, 1] - P[..., 0, 1] * P[..., 1, 0] > 0)
