"""Measurement noise relative to the face's size (``pose.models``, ``noise_scale`` face_size):
R follows its formula for a head at two distances, the 3D common-scale term equals the dense
R = r I + σ_ε² u uᵀ, and a stream simulated from the model has NIS per dof ≈ 1 at both sizes,
where a fixed R fits only one of them."""

import numpy as np
import pytest

from face_filter.core.geometry.rotations import exp_quat
from face_filter.core.pose.filters import make_pose_filter
from face_filter.core.pose.models import HeadState, PoseFilterConfig, make_pose_model
from face_filter.data.synthetic import CAMERA, synthetic_user_model

MODEL_M = synthetic_user_model(1) / 1000.0
N = MODEL_M.shape[0]
NEAR_M, FAR_M = 0.5, 2.0
K, FLOOR_PX = 0.08, 0.5  # 2D: σ² = floor² + (k s)²
K_Z, SIGMA_M = 0.02, 0.005  # 3D: σ_ε = k_z Z̄, per point σ_m
SIGMA_A, SIGMA_ALPHA = 0.05, 0.3
SIZE_2D = PoseFilterConfig(
    model="rigid_head_2d",
    noise_scale="face_size",
    relative_noise_std=K,
    pixel_noise_std=FLOOR_PX,
    acceleration_noise_std=SIGMA_A,
    angular_acceleration_noise_std=SIGMA_ALPHA,
)
SIZE_3D = PoseFilterConfig(
    model="rigid_head_3d",
    noise_scale="face_size",
    depth_noise_per_m=K_Z,
    measurement_noise_std=SIGMA_M,
    acceleration_noise_std=SIGMA_A,
    angular_acceleration_noise_std=SIGMA_ALPHA,
)


def head(distance_m: float) -> HeadState:
    return HeadState.at_rest(exp_quat(np.array([0.1, -0.2, 0.05])), [0.03, -0.02, distance_m])


def rms_radius(points: np.ndarray) -> float:
    """√(mean |z_i − z̄|²) of the finite rows, written out independently of ``face_radius``."""
    rows = points[np.isfinite(points).all(axis=1)]
    return float(np.sqrt(np.mean(np.sum((rows - rows.mean(axis=0)) ** 2, axis=1))))


def test_2d_variance_follows_the_face_radius_at_two_distances():
    model = make_pose_model(SIZE_2D, CAMERA)
    z = np.stack([model.measure(head(d), MODEL_M) for d in (NEAR_M, FAR_M)])
    z[:, [3, 9]] = np.nan
    s = np.array([rms_radius(zk) for zk in z])
    r = model.measurement_variances(z)
    np.testing.assert_allclose(r, FLOOR_PX**2 + (K * s) ** 2, rtol=1e-12)
    # the image radius scales as 1 / the face's mean depth, up to its relief over that depth
    p = np.stack([model.measure_3d(head(d), MODEL_M) for d in (NEAR_M, FAR_M)])
    relief = np.std(p[0, :, 2]) / p[0, :, 2].mean()
    assert s[0] / s[1] == pytest.approx(p[1, :, 2].mean() / p[0, :, 2].mean(), rel=2 * relief)
    weights = model.landmark_weights(z)
    assert np.all(weights[:, [3, 9]] == 0)
    np.testing.assert_allclose(weights[:, 0], 1 / r, rtol=1e-15)
    fixed = make_pose_model(SIZE_2D.with_changes(noise_scale="fixed"), CAMERA)
    np.testing.assert_array_equal(fixed.measurement_variances(z), [FLOOR_PX**2] * 2)


def test_3d_common_scale_variance_follows_the_depth_at_two_distances():
    model = make_pose_model(SIZE_3D)
    z = np.stack([model.measure(head(d), MODEL_M) for d in (NEAR_M, FAR_M)])
    z[1, 5] = np.nan
    depth = np.array([np.nanmean(zk[:, 2]) for zk in z])
    np.testing.assert_allclose(model.common_scale_variance(z), (K_Z * depth) ** 2, rtol=1e-12)
    np.testing.assert_array_equal(model.measurement_variances(z), [SIGMA_M**2] * 2)
    fixed = make_pose_model(SIZE_3D.with_changes(noise_scale="fixed"))
    np.testing.assert_array_equal(fixed.common_scale_variance(z), [0.0, 0.0])


def test_3d_information_with_the_common_scale_equals_the_dense_r():
    """Λ = Jᵀ R⁻¹ J, b = Jᵀ R⁻¹ y, yᵀ R⁻¹ y with the dense R = σ_m² I + σ_ε² u uᵀ (u = z on the
    visible rows): the Sherman–Morrison form agrees to the dense solve's rounding, c κ(R) eps."""
    model = make_pose_model(SIZE_3D)
    rng = np.random.default_rng(4)
    state = head(FAR_M)
    z = model.measure(state, MODEL_M) + rng.normal(scale=SIGMA_M, size=(N, 3))
    z[[2, 30]] = np.nan
    # a state off the measurement, so that y is not just the noise
    state = state.boxplus(np.r_[0.01, -0.005, 0.02, 0.02, -0.01, 0.03, np.zeros(6)])
    Lam, b, yWy = model.information(state, MODEL_M, z)
    visible = model.visible(z)
    J = model.pose_jacobian(state, MODEL_M)[visible].reshape(-1, 6)
    y = (z - model.measure(state, MODEL_M))[visible].ravel()
    u = z[visible].ravel()
    R = SIGMA_M**2 * np.eye(u.size) + model.common_scale_variance(z) * np.outer(u, u)
    Ri_J, Ri_y = np.linalg.solve(R, J), np.linalg.solve(R, y)
    tol = u.size * np.linalg.cond(R) * np.finfo(float).eps
    for got, want in ((Lam, J.T @ Ri_J), (b, J.T @ Ri_y), (yWy, y @ Ri_y)):
        np.testing.assert_allclose(got, want, rtol=0, atol=tol * np.max(np.abs(want)))
    # the term is not negligible here: without it Λ's translation block is far larger
    assert Lam[2, 2] < 0.5 * model._information(state, MODEL_M, z)[0][2, 2]


def simulate(config: PoseFilterConfig, distance_m: float, frames: int, seed: int) -> np.ndarray:
    """z (frames, N, d) of a head moving by the filter's own motion model (white accelerations
    σ_a, σ_α held over each step) with the face_size noise of ``config``: 2D N(0, floor² +
    (k s)²) per coordinate, s the true image radius; 3D z_i = (1 + ε) p_i + e_i, ε ~ N(0,
    (k_z Z̄)²), e ~ N(0, σ_m²)."""
    rng = np.random.default_rng(seed)
    model = make_pose_model(config, CAMERA)
    dt = 1 / 30
    state = head(distance_m)
    out = []
    for _ in range(frames):
        p = model.measure(state, MODEL_M)
        if config.model == "rigid_head_2d":
            sigma = np.sqrt(
                config.pixel_noise_std**2 + (config.relative_noise_std * rms_radius(p)) ** 2
            )
            out.append(p + rng.normal(scale=sigma, size=p.shape))
        else:
            eps = rng.normal(scale=config.depth_noise_per_m * p[:, 2].mean())
            out.append(
                (1 + eps) * p + rng.normal(scale=config.measurement_noise_std, size=p.shape)
            )
        a = rng.normal(scale=config.acceleration_noise_std, size=3)
        alpha = rng.normal(scale=config.angular_acceleration_noise_std, size=3)
        state = model.propagate(state, dt)
        state = HeadState(
            state.position_m + a * dt**2 / 2,
            HeadState.at_rest(state.quat, state.position_m)
            .boxplus(np.r_[np.zeros(3), alpha * dt**2 / 2, np.zeros(6)])
            .quat,
            state.velocity_m_s + a * dt,
            state.angular_velocity_rad_s + alpha * dt,
        )
    return np.array(out)


def mean_nis_per_dof(kind: str, config: PoseFilterConfig, z: np.ndarray, skip: int) -> float:
    filt = make_pose_filter(kind, config, MODEL_M, CAMERA, "numpy")
    filt.initialize(z[0])
    nis = []
    for zk in z[1:]:
        filt.predict(1 / 30)
        nis.append(filt.update(zk))
    return float(np.mean(nis[skip:]) / z[0].size)


FRAMES, SKIP = 150, 20


@pytest.mark.parametrize(
    "kind, config", [("ekf", SIZE_2D), ("ukf", SIZE_2D), ("ekf", SIZE_3D), ("ukf", SIZE_3D)]
)
def test_nis_per_dof_is_one_at_both_sizes_and_a_fixed_r_fits_one(kind, config):
    """Consistent at 0.5 m and 2 m: the mean NIS/dof of M frames of d = N·dim degrees of freedom
    is 1 ± 5 √(2 / (d M)) (χ² spread). 2D: R is evaluated at the measured radius, which the noise
    inflates by 2 σ² (N − 1)/N on average, so the expectation is 1 / (1 + 2k²) (−1.3 %). A fixed R
    equal to the near face's misses the far face by far more than that tolerance."""
    dof = N * (2 if config.model == "rigid_head_2d" else 3)
    tol = 5 * np.sqrt(2 / (dof * (FRAMES - 1 - SKIP)))
    expected = 1 / (1 + 2 * K**2) if config.model == "rigid_head_2d" else 1.0
    nis = {}
    for seed, distance in enumerate((NEAR_M, FAR_M)):
        z = simulate(config, distance, FRAMES, seed)
        nis[distance] = mean_nis_per_dof(kind, config, z, SKIP)
        assert nis[distance] == pytest.approx(expected, abs=tol), (distance, nis)
    z_far = simulate(config, FAR_M, FRAMES, 1)
    near_model = make_pose_model(config, CAMERA)
    z_near = simulate(config, NEAR_M, 2, 0)[0]
    if config.model == "rigid_head_2d":
        fixed = config.with_changes(
            noise_scale="fixed",
            pixel_noise_std=float(np.sqrt(near_model.measurement_variances(z_near))),
        )
    else:  # the near face's common depth error spread over the points, as a fixed σ_m would be
        sigma = np.sqrt(SIGMA_M**2 + near_model.common_scale_variance(z_near) * NEAR_M**2)
        fixed = config.with_changes(noise_scale="fixed", measurement_noise_std=float(sigma))
    assert abs(mean_nis_per_dof(kind, fixed, z_far, SKIP) - 1.0) > 3 * tol
