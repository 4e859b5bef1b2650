"""One step of each filter against values worked out by hand for a single landmark."""

import numpy as np
import pytest

from face_filter.core.filters import make_filter, merwe_weights
from face_filter.core.filters.models import FilterConfig, make_model

CONFIG = FilterConfig(
    model="random_walk",
    measurement_noise_std=0.001,
    process_noise_std=0.0005,
    velocity_noise_std=0.05,
    initial_covariance=1e-6,
)
Z0 = np.array([[0.1, 0.2, 0.5]])
Z1 = np.array([[0.102, 0.199, 0.503]])
DT_S = 0.1

# By hand: P⁻ = p0 + σ_v²Δt² + σ_w² = 1e-6 + 2.5e-5 + 2.5e-7 = 2.625e-5 m² (isotropic);
# S = P⁻ + σ_m² = 2.725e-5; K = 2.625/2.725 = 0.963302752293578;
# x = z0 + K (z1 − z0); P = P⁻ R / S = 9.63302752293578e-7; NIS = |y|²/S = 14e-6 / 2.725e-5.
K_HAND = 0.963302752293578
X_HAND = np.array([0.1 + 0.002 * K_HAND, 0.2 - 0.001 * K_HAND, 0.5 + 0.003 * K_HAND])
P_HAND = 9.63302752293578e-7
NIS_HAND = 14e-6 / 2.725e-5


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
@pytest.mark.parametrize("implementation", ["fast", "reference"])
def test_one_random_walk_step_by_hand(kind, implementation):
    filt = make_filter(kind, CONFIG.with_changes(sqrt_floor=0.0, alpha=1.0), 1, implementation)
    filt.initialize(Z0)
    np.testing.assert_array_equal(filt.positions, Z0)
    filt.predict(DT_S)
    np.testing.assert_allclose(filt.P[0], 2.625e-5 * np.eye(3), rtol=1e-12)
    nis = filt.update(Z1)
    np.testing.assert_allclose(filt.positions[0], X_HAND, rtol=1e-12)
    np.testing.assert_allclose(filt.P[0], P_HAND * np.eye(3), rtol=1e-9, atol=1e-20)
    np.testing.assert_allclose(nis, [NIS_HAND], rtol=1e-9)


def test_constant_velocity_prediction_by_hand():
    """P⁻ per axis = F P0 Fᵀ + Q with P0 = diag(p0, σ_v²), F = [[1, Δt], [0, 1]]."""
    config = FilterConfig(model="constant_velocity", acceleration_noise_std=2.0)
    filt = make_filter("ekf", config, 1)
    filt.initialize(Z0)
    filt.predict(DT_S)
    p0, var_v, var_a, var_w = 1e-6, 0.05**2, 4.0, 0.0005**2
    pp = p0 + DT_S**2 * var_v + var_a * DT_S**4 / 4 + var_w
    pv = DT_S * var_v + var_a * DT_S**3 / 2
    vv = var_v + var_a * DT_S**2
    np.testing.assert_allclose(filt.P[0][0, [0, 3]], [pp, pv], rtol=1e-12)
    np.testing.assert_allclose(filt.P[0][3, 3], vv, rtol=1e-12)
    np.testing.assert_array_equal(filt.positions, Z0)  # zero initial velocity: no motion


def test_merwe_weights_by_hand():
    """n = 3, α = 1, β = 2, κ = 0: λ = 0, W_m = [0, 1/6 …], W_c0 = 0 + 1 − 1 + 2 = 2."""
    Wm, Wc, spread = merwe_weights(3, 1.0, 2.0, 0.0)
    np.testing.assert_allclose(Wm, [0.0] + [1 / 6] * 6)
    np.testing.assert_allclose(Wc, [2.0] + [1 / 6] * 6)
    assert spread == 3.0
    Wm, _, spread = merwe_weights(162, 1e-3, 2.0, 0.0)
    assert spread == pytest.approx(1.62e-4)
    assert Wm[0] == pytest.approx(1 - 1 / 1e-6)
    assert Wm.sum() == pytest.approx(1.0)


def test_static_model_matrices():
    model = make_model(
        FilterConfig(model="static", process_noise_std=0.002, measurement_noise_std=0.003)
    )
    np.testing.assert_array_equal(model.transition_matrix(5.0), np.eye(3))
    np.testing.assert_allclose(model.process_covariance(5.0), 4e-6 * np.eye(3))
    assert model.measurement_variance() == pytest.approx(9e-6)


def test_occluded_landmark_is_predicted_not_updated():
    filt = make_filter("ukf", FilterConfig(model="constant_velocity"), 2)
    filt.initialize(np.array([[0.1, 0.2, 0.5], [0.3, 0.3, 0.6]]))
    filt.predict(DT_S)
    prior_x, prior_P = filt.x.copy(), filt.P.copy()
    nis = filt.update(np.array([[np.nan, np.nan, np.nan], [0.301, 0.3, 0.6]]))
    np.testing.assert_array_equal(filt.x[0], prior_x[0])
    np.testing.assert_array_equal(filt.P[0], prior_P[0])
    assert np.isnan(nis[0]) and np.isfinite(nis[1])
    assert not np.array_equal(filt.x[1], prior_x[1])


def test_landmark_unseen_at_start_is_initialised_on_first_sight():
    filt = make_filter("ekf", CONFIG, 2)
    filt.initialize(np.array([[np.nan] * 3, [0.3, 0.3, 0.6]]))
    assert np.all(np.isnan(filt.positions[0])) and not filt.initialized[0]
    filt.predict(DT_S)
    filt.update(np.array([[0.1, 0.2, 0.5], [0.3, 0.3, 0.6]]))
    np.testing.assert_array_equal(filt.positions[0], [0.1, 0.2, 0.5])
    np.testing.assert_array_equal(filt.P[0], CONFIG.initial_covariance * np.eye(3))


def test_live_noise_change_keeps_state_and_refuses_model_change():
    filt = make_filter("ukf", CONFIG, 1)
    filt.initialize(Z0)
    filt.set_config(CONFIG.with_changes(measurement_noise_std=0.01))
    np.testing.assert_array_equal(filt.positions, Z0)
    filt.predict(DT_S)
    filt.update(Z1)
    assert filt.positions[0, 0] < X_HAND[0]  # larger R, smaller gain
    with pytest.raises(ValueError, match="model is fixed"):
        filt.set_config(CONFIG.with_changes(model="static"))


@pytest.mark.parametrize(
    "bad",
    [
        dict(alpha=0.0),
        dict(measurement_noise_std=-1.0),
        dict(model="kalman"),
        dict(initial_covariance=float("nan")),
        dict(measurement_noise_std=0.0, process_noise_std=0.0),
    ],
)
def test_config_rejects_invalid_values(bad):
    with pytest.raises(ValueError):
        FilterConfig(**bad)
