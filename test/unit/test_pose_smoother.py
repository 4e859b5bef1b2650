"""Pose RTS on SO(3) and the fixed-lag smoothers: the linear case against batch least squares, a
rotating head against the filter, and the fixed lag's two limits."""

import numpy as np
import pytest

from face_filter.core.filters import make_filter
from face_filter.core.filters.models import FilterConfig
from face_filter.core.filters.smoother import fixed_lag_smooth, forward_pass, rts_smooth
from face_filter.core.geometry.rigid_head import rotation_matrices
from face_filter.core.geometry.rotations import exp_rotvec, geodesic_distance_deg, log_matrix
from face_filter.core.pose.filters import make_pose_filter
from face_filter.core.pose.models import PoseFilterConfig
from face_filter.core.pose.smoother import (
    angles_with_sigma_deg,
    filtered_track,
    manifold_rts,
    pose_fixed_lag_smooth,
    pose_forward_pass,
    pose_rts_smooth,
)
from face_filter.data.face_model import mean_face_model

EPS = np.finfo(float).eps


def linear_model(dt: np.ndarray):
    """2D constant velocity, state [x, y, vx, vy], position measured; per-step F_k, Q_k."""
    F, Q = [], []
    for d in dt:
        f = np.eye(4)
        f[0, 2] = f[1, 3] = d
        g = np.array([[d * d / 2, 0], [0, d * d / 2], [d, 0], [0, d]])
        F.append(f)
        Q.append(0.3**2 * g @ g.T + 1e-8 * np.eye(4))
    return F, Q


def test_manifold_rts_with_vector_ops_is_the_batch_least_squares_solution():
    rng = np.random.default_rng(3)
    n = 50
    dt = rng.uniform(0.02, 0.05, n - 1)  # uneven stamps
    F, Q = linear_model(dt)
    H, r = np.eye(2, 4), 0.01**2
    m0, P0 = np.zeros(4), np.diag([1.0, 1.0, 0.5, 0.5])
    z = np.cumsum(rng.normal(0, 0.02, (n, 2)), axis=0)
    z[17:21] = np.nan  # a gap: prediction only
    # forward Kalman filter, keeping what the backward pass needs
    x, P = m0, P0
    filtered, Pf, predicted, Pp = [], [], [None], [None]
    for k in range(n):
        if k:
            x, P = F[k - 1] @ x, F[k - 1] @ P @ F[k - 1].T + Q[k - 1]
            predicted.append(x)
            Pp.append(P)
        if np.isfinite(z[k]).all():
            S = H @ P @ H.T + r * np.eye(2)
            K = P @ H.T @ np.linalg.inv(S)
            x, P = x + K @ (z[k] - H @ x), (np.eye(4) - K @ H) @ P
        filtered.append(x)
        Pf.append(P)
    states, _ = manifold_rts(
        filtered, Pf, predicted, Pp, F, lambda a, d: a + d, lambda a, b: a - b, n - 1, 0
    )
    # batch least squares: the minimiser of the whole problem's quadratic A x = b
    A, b = np.zeros((4 * n, 4 * n)), np.zeros(4 * n)
    blk = lambda k: slice(4 * k, 4 * k + 4)  # noqa: E731
    A[blk(0), blk(0)] += np.linalg.inv(P0)
    b[blk(0)] += np.linalg.inv(P0) @ m0
    for k in range(n - 1):
        Qi = np.linalg.inv(Q[k])
        G = np.hstack([-F[k], np.eye(4)])  # x_{k+1} − F x_k
        idx = np.r_[blk(k), blk(k + 1)]
        A[np.ix_(idx, idx)] += G.T @ Qi @ G
    for k in range(n):
        if np.isfinite(z[k]).all():
            A[blk(k), blk(k)] += H.T @ H / r
            b[blk(k)] += H.T @ z[k] / r
    batch = np.linalg.solve(A, b).reshape(n, 4)
    # both are the same linear solve done two ways: their difference is bounded by the
    # conditioning of A times the rounding of its scale (state scale × cond × eps, with margin)
    tolerance = 100 * np.linalg.cond(A) * EPS * np.abs(batch).max()
    np.testing.assert_allclose(np.array(states), batch, rtol=0, atol=tolerance)
    assert tolerance < 1e-4 * np.abs(batch).max()  # the bound is tight enough to mean something


def rotating_head(n=180, fps=30.0, seed=5, noise_m=0.002):
    """A head turning (yaw ±35°, pitch ±15°, roll ±10°) and moving, 3D landmarks with noise."""
    t = np.arange(n) / fps
    R = rotation_matrices(
        10 * np.sin(2 * np.pi * 0.3 * t), 35 * np.sin(2 * np.pi * 0.5 * t), 15 * np.cos(t)
    )
    T = np.stack([0.05 * np.sin(t), 0.02 * np.cos(2 * t), 0.6 + 0.05 * np.sin(0.7 * t)], -1)
    model = mean_face_model() / 1000.0
    truth = np.einsum("tij,nj->tni", R, model) + T[:, None, :]
    z = truth + np.random.default_rng(seed).normal(0, noise_m, truth.shape)
    return model, R, z, np.full(n - 1, 1 / fps)


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_pose_rts_beats_the_filter_in_rotation_error(kind):
    model, R, z, dt = rotating_head()
    config = PoseFilterConfig(measurement_noise_std=0.002, angular_acceleration_noise_std=4.0)
    fw = pose_forward_pass(make_pose_filter(kind, config, model), z, dt)
    filt, smooth = filtered_track(fw), pose_rts_smooth(fw)
    err_filter = geodesic_distance_deg(filt.rotation, R)[10:].mean()
    err_smooth = geodesic_distance_deg(smooth.rotation, R)[10:].mean()
    assert err_smooth < 0.75 * err_filter, (err_smooth, err_filter)
    # the smoother's 1-σ roughly covers its rotation error: e = Log(R̂ Rᵀ), d = eᵀ Σ_θ⁻¹ e has
    # median ≈ 2.37 (χ²₃) if consistent (measured 2.1 here; the band allows a factor 2)
    e = log_matrix(smooth.rotation[10:] @ np.swapaxes(R[10:], -1, -2))
    d = np.einsum("ti,ti->t", e, np.linalg.solve(smooth.P[10:, 3:6, 3:6], e[..., None])[..., 0])
    assert 1.0 < np.median(d) < 5.0, np.median(d)
    # the last frame has no future: smoother = filter there
    np.testing.assert_allclose(smooth.quat[-1], filt.quat[-1], rtol=0, atol=1e-15)


def test_pose_fixed_lag_limits_are_the_filter_and_the_rts():
    model, _, z, dt = rotating_head(n=40)
    fw = pose_forward_pass(make_pose_filter("ekf", PoseFilterConfig(), model), z, dt)
    filt, rts = filtered_track(fw), pose_rts_smooth(fw)
    zero, whole = pose_fixed_lag_smooth(fw, 0), pose_fixed_lag_smooth(fw, 39)
    np.testing.assert_array_equal(zero.quat, filt.quat)
    np.testing.assert_array_equal(whole.quat, rts.quat)
    lag5 = pose_fixed_lag_smooth(fw, 5)
    np.testing.assert_array_equal(lag5.quat[-6:], rts.quat[-6:])  # the window reaches the end


def test_landmark_fixed_lag_limits_are_the_filter_and_the_rts():
    rng = np.random.default_rng(2)
    z = np.cumsum(rng.normal(0, 0.001, (30, 4, 3)), axis=0)
    dt = np.full(29, 1 / 30)
    config = FilterConfig(model="constant_velocity", acceleration_noise_std=0.1)
    fw = forward_pass(make_filter("ekf", config, 4), z, dt)
    filtered = np.array([x[..., 0] for x in fw.xf])
    zero, _ = fixed_lag_smooth(make_filter("ekf", config, 4), z, dt, 0)
    np.testing.assert_array_equal(zero, filtered)
    whole, whole_var = fixed_lag_smooth(make_filter("ekf", config, 4), z, dt, 29)
    rts, rts_var = rts_smooth(make_filter("ekf", config, 4), z, dt)
    np.testing.assert_array_equal(whole, rts)
    np.testing.assert_array_equal(whole_var, rts_var)
    with pytest.raises(ValueError, match="fixed lag"):
        fixed_lag_smooth(make_filter("ekf", config, 4), z, dt, -1)


def test_angle_sigmas_follow_the_rotation_covariance():
    R = rotation_matrices(np.array([5.0]), np.array([20.0]), np.array([-10.0]))
    # a small rotation about the camera's y axis only, near this pose, is mostly yaw
    cov = np.diag([0.0, np.deg2rad(2.0) ** 2, 0.0])[None]
    angles, sigma = angles_with_sigma_deg(R, cov)
    np.testing.assert_allclose(angles[0], [5.0, 20.0, -10.0], atol=1e-12)
    # σ of each angle = |∂angle/∂θ_y| · 2°: check against a finite rotation of 2°
    moved, _ = angles_with_sigma_deg(exp_rotvec(np.deg2rad([0.0, 2.0, 0.0])) @ R, cov)
    np.testing.assert_allclose(sigma[0], np.abs(moved[0] - angles[0]), rtol=0.05, atol=1e-3)
