"""Rigid-head models, per-frame baselines and pose filters: Jacobians against finite differences,
baselines recover known poses, the fast UKF equals filterpy's, the EKF equals the textbook update,
and both filters beat the per-frame baseline on a synthetic head."""

import numerics
import numpy as np
import pytest
from scipy.optimize import least_squares

from face_filter.core.geometry.rigid_head import rotation_matrices
from face_filter.core.geometry.rotations import (
    KARCHER_TOL_RAD,
    exp_quat,
    exp_rotvec,
    geodesic_distance_deg,
)
from face_filter.core.pose import baselines as pb
from face_filter.core.pose.filters import make_pose_filter
from face_filter.core.pose.models import (
    POSITION,
    ROTATION,
    HeadState,
    PoseFilterConfig,
    make_pose_model,
)
from face_filter.core.tracker import LandmarkTracker, frame_stamps_ns
from face_filter.data.synthetic import CAMERA, synthetic_sequence, synthetic_user_model

MODEL_M = synthetic_user_model(1) / 1000.0
RNG = np.random.default_rng(11)
CONFIG = {name: PoseFilterConfig(model=name) for name in ("rigid_head_3d", "rigid_head_2d")}


def random_state(rng=RNG) -> HeadState:
    return HeadState(
        np.array([0.02, -0.03, 0.6]) + rng.normal(size=3) * 0.05,
        exp_quat(rng.normal(size=3) * 0.3),
        rng.normal(size=3) * 0.2,
        rng.normal(size=3) * 1.0,
    )


def central_difference(fun, state: HeadState, eps: float = 1e-6) -> np.ndarray:
    """∂fun(x ⊞ δ)/∂δ at δ = 0, column by column."""
    return np.stack(
        [
            (fun(state.boxplus(eps * e)) - fun(state.boxplus(-eps * e))) / (2 * eps)
            for e in np.eye(12)
        ],
        axis=-1,
    )


@pytest.mark.parametrize("dt_s", [1 / 30, 0.2])
def test_transition_jacobian_matches_finite_differences(dt_s):
    model = make_pose_model(CONFIG["rigid_head_3d"])
    for _ in range(3):
        x = random_state()
        fx = model.propagate(x, dt_s)
        fd = central_difference(lambda s: model.propagate(s, dt_s).boxminus(fx), x)
        F = model.transition_jacobian(x, dt_s)
        assert np.abs(F - fd).max() <= 1e-6 * np.abs(F).max()


@pytest.mark.parametrize("name", ["rigid_head_3d", "rigid_head_2d"])
def test_measurement_jacobian_matches_finite_differences(name):
    model = make_pose_model(CONFIG[name], CAMERA)
    for _ in range(3):
        x = random_state()
        fd = central_difference(lambda s: model.measure(s, MODEL_M).ravel(), x)
        H = model.measurement_jacobian(x, MODEL_M)
        assert H.shape == (54 * model.measurement_dim, 12)
        assert np.abs(H - fd).max() <= 1e-6 * np.abs(H).max()


def test_boxplus_boxminus_round_trip():
    x = random_state()
    delta = RNG.normal(size=12) * 0.1
    # elementwise: (T + δ) − T and Log(Exp(δθ) q q⁻¹) round to a few eps of the larger operand
    tol = numerics.rounding_tolerance(np.abs(x.to_vector()).max() + np.abs(delta).max())
    np.testing.assert_allclose(x.boxplus(delta).boxminus(x), delta, rtol=0, atol=tol)
    y = HeadState.from_vector(x.to_vector())
    np.testing.assert_allclose(y.boxminus(x), 0.0, atol=tol)


# -- baselines -----------------------------------------------------------------------------------


def poses(n: int, rng=RNG):
    R = exp_rotvec(rng.normal(size=(n, 3)) * 0.3)
    T = np.array([0.01, -0.03, 0.57]) + rng.normal(size=(n, 3)) * 0.05
    return R, T


def project(R, T):
    points = MODEL_M @ np.swapaxes(R, -1, -2) + T[..., None, :]
    return points, points[..., :2] / points[..., 2:] * CAMERA.focal_length + CAMERA.principal_point


def test_kabsch_recovers_the_pose_with_occluded_landmarks():
    R, T = poses(20)
    points, _ = project(R, T)
    points[:, :40] = np.nan
    R_est, T_est = pb.kabsch_pose(MODEL_M, points)
    np.testing.assert_allclose(R_est, R, atol=1e-13)
    np.testing.assert_allclose(T_est, T, atol=1e-13)
    points[0, 40:52] = np.nan  # 2 landmarks left
    assert np.isnan(pb.kabsch_pose(MODEL_M, points)[0][0]).all()


def test_umeyama_recovers_a_similarity():
    R, T = poses(5)
    dst = 1.7 * MODEL_M @ np.swapaxes(R, -1, -2) + T[:, None]
    R_est, T_est, s = pb.umeyama(MODEL_M, dst, with_scale=True)
    np.testing.assert_allclose(s, 1.7, rtol=1e-13)
    np.testing.assert_allclose(R_est, R, atol=1e-13)
    np.testing.assert_allclose(T_est, T, atol=1e-13)


def test_pnp_recovers_the_pose_and_matches_scipy_least_squares():
    R, T = poses(30)
    _, pixels = project(R, T)
    R_est, T_est = pb.pnp_gauss_newton(
        MODEL_M, pixels, CAMERA.focal_length, CAMERA.principal_point
    )
    assert geodesic_distance_deg(R_est, R).max() < 1e-9
    np.testing.assert_allclose(T_est, T, atol=1e-11)
    noisy = pixels + RNG.normal(size=pixels.shape)
    noisy[:, :10] = np.nan
    R_est, T_est = pb.pnp_gauss_newton(MODEL_M, noisy, CAMERA.focal_length, CAMERA.principal_point)
    for k in range(3):

        def residual(p, k=k):
            return pb.reprojection_residual(
                exp_rotvec(p[3:]) @ R[k],
                T[k] + p[:3],
                MODEL_M,
                noisy[k],
                CAMERA.focal_length,
                CAMERA.principal_point,
            ).ravel()

        sol = least_squares(residual, np.zeros(6), xtol=1e-15, ftol=1e-15, gtol=1e-15)
        R_ls, T_ls = exp_rotvec(sol.x[3:]) @ R[k], T[k] + sol.x[:3]
        assert geodesic_distance_deg(R_est[k], R_ls) < 1e-7
        np.testing.assert_allclose(T_est[k], T_ls, atol=1e-9)


def test_weak_perspective_start_is_within_a_few_degrees():
    R, T = poses(30)
    _, pixels = project(R, T)
    R0, T0 = pb.weak_perspective_pose(MODEL_M, pixels, CAMERA.focal_length, CAMERA.principal_point)
    assert np.median(geodesic_distance_deg(R0, R)) < 10.0
    assert np.median(np.abs(T0[:, 2] - T[:, 2])) < 0.02


def test_face_model_from_frames_equals_the_model_up_to_a_rigid_gauge():
    R, T = poses(8)
    points, _ = project(R, T)
    points[3, 5] = np.nan
    est = pb.estimate_face_model(points)
    Rg, tg, _ = pb.umeyama(est, MODEL_M)
    np.testing.assert_allclose(est @ Rg.T + tg, MODEL_M, atol=1e-13)
    noisy = points + RNG.normal(size=points.shape) * 0.001
    Rg, tg, _ = pb.umeyama(pb.estimate_face_model(noisy), MODEL_M)
    err_mm = np.linalg.norm(pb.estimate_face_model(noisy) @ Rg.T + tg - MODEL_M, axis=-1) * 1000
    assert 0.3 < np.sqrt(np.mean(err_mm**2)) < 1.0  # ≈ σ√3/√K·… ≈ 0.6 mm for K = 8, σ = 1 mm


# -- filters -------------------------------------------------------------------------------------


def measurement(name, R, T, rng, std):
    points, pixels = project(R, T)
    z = points if name == "rigid_head_3d" else pixels
    return z + rng.normal(size=z.shape) * std


def test_closed_form_3d_information_equals_the_stacked_jacobian_form():
    """RigidHead3DModel.information (moments of R m_i) = RigidHeadModel.information (Jᵀ W J from
    the stacked Jacobian) for a batch of heads with occluded landmarks, to rounding."""
    from face_filter.core.pose.models import RigidHeadModel

    model = make_pose_model(CONFIG["rigid_head_3d"], CAMERA)
    states = [random_state() for _ in range(3)]
    batch = HeadState(*(np.stack(f) for f in zip(*(s.fields() for s in states))))
    z = model.measure(batch, MODEL_M) + RNG.normal(scale=1e-3, size=(3, len(MODEL_M), 3))
    z[0, [2, 9]] = np.nan
    z[2, :] = np.nan
    closed = model.information(batch, MODEL_M, z)
    stacked = RigidHeadModel.information(model, batch, MODEL_M, z)
    for got, want in zip(closed, stacked):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    assert np.all(closed[0][2] == 0) and closed[2][2] == 0  # no visible landmark: no information


def test_ekf_update_equals_the_textbook_update_without_occluded_rows():
    """Information form (P⁻⁻¹ + HᵀWH)⁻¹ with W = 0 on occluded rows = K = P⁻Hᵀ(HP⁻Hᵀ + R)⁻¹ on
    visible rows."""
    for name, std in (("rigid_head_3d", 0.001), ("rigid_head_2d", 1.0)):
        R, T = poses(2)
        filt = make_pose_filter("ekf", CONFIG[name], MODEL_M, CAMERA)
        filt.initialize(measurement(name, R[0], T[0], RNG, std))
        filt.predict(1 / 30)
        x0, P0 = filt.state, filt.P.copy()
        z = measurement(name, R[1], T[1], RNG, std)
        z[[3, 17, 40]] = np.nan
        nis = filt.update(z)
        model = filt.model
        keep = np.repeat(model.visible(z), model.measurement_dim)
        H = model.measurement_jacobian(x0, MODEL_M)[keep]
        y = (z.ravel() - model.measure(x0, MODEL_M).ravel())[keep]
        S = H @ P0 @ H.T + model.measurement_variance() * np.eye(keep.sum())
        K = P0 @ H.T @ np.linalg.inv(S)
        np.testing.assert_allclose(filt.state.boxminus(x0), K @ y, rtol=1e-9, atol=1e-14)
        np.testing.assert_allclose(filt.P, (np.eye(12) - K @ H) @ P0, rtol=1e-7, atol=1e-16)
        assert nis == pytest.approx(y @ np.linalg.solve(S, y), rel=1e-9)


@pytest.mark.parametrize("noise_scale", ["fixed", "face_size"])
@pytest.mark.parametrize("name", ["rigid_head_3d", "rigid_head_2d"])
def test_fast_ukf_equals_the_filterpy_ukf(name, noise_scale):
    """The fast UKF and filterpy's agree to the bound of ``numerics.filter_agreement_bound``: both
    stop their Karcher means at ``KARCHER_TOL_RAD``, and rounding differs with the BLAS kernel,
    so states are compared in units of the filter's standard deviations (whitened) against
    κ(C) · (tol / σ_rot + n eps), P likewise (ΔP_ij / (σ_i σ_j)), and the NIS relative to the same
    bound. Seen: ≤ 4.3e-9 whitened against a bound of 4e-8 (2D), 2e-9 against 3e-8 (3D).
    face_size: filterpy gets the dense R = r I + σ_ε² u uᵀ (3D), the fast UKF its Woodbury
    column."""
    seq = synthetic_sequence(1, 11, frames=12)
    std = 0.001 if name == "rigid_head_3d" else 1.0
    truth = seq.landmarks_3d_mm / 1000 if name == "rigid_head_3d" else seq.landmarks_2d_px
    z = truth + np.random.default_rng(2).normal(size=truth.shape) * std
    z[5:8, 10:30] = np.nan
    model_m = seq.face_model_mm / 1000
    config = CONFIG[name].with_changes(noise_scale=noise_scale)
    fast, ref = (
        make_pose_filter("ukf", config, model_m, CAMERA, impl) for impl in ("fast", "reference")
    )
    for f in (fast, ref):
        f.initialize(z[0])
    for k in range(1, len(z)):
        for f in (fast, ref):
            f.predict(1 / 30)
        prior = ref.P.copy()
        nis_fast, nis_ref = fast.update(z[k]), ref.update(z[k])
        sd = np.sqrt(np.diagonal(prior))
        scale = np.abs(ref.state.to_vector())
        bound = numerics.filter_agreement_bound(prior, scale, KARCHER_TOL_RAD, sd[ROTATION].min())
        assert nis_fast == pytest.approx(nis_ref, rel=bound)
        assert numerics.whitened(fast.state.boxminus(ref.state), prior).max() <= bound
        assert (np.abs(fast.P - ref.P) / np.outer(sd, sd)).max() <= bound


def run_sequence(kind, name, z, model_m, batch_shape=()):
    filt = make_pose_filter(
        kind,
        CONFIG[name].with_changes(pixel_noise_std=1.0),
        model_m,
        CAMERA,
        batch_shape=batch_shape,
    )
    tracker = LandmarkTracker(filt)
    stamps = frame_stamps_ns(z.shape[0], 30.0)
    R, T = [], []
    for k in range(z.shape[0]):
        tracker.process(z[k], stamps[k])
        R.append(filt.rotation)
        T.append(filt.position_m)
    return np.stack(R), np.stack(T), filt


@pytest.mark.parametrize("name", ["rigid_head_3d", "rigid_head_2d"])
def test_filters_beat_the_per_frame_baseline_on_a_moving_head(name):
    """Free head motion, frames 60–149 of a 30 fps video, 4 noise draws batched: the median
    rotation error of both filters (after 30 frames) is at least 15 % below the per-frame
    baseline's."""
    seq = synthetic_sequence(1, 8)
    frames = slice(60, 150)
    R_true = rotation_matrices(seq.pose[frames, 3], seq.pose[frames, 4], seq.pose[frames, 5])
    std = 0.001 if name == "rigid_head_3d" else 1.0
    truth = (seq.landmarks_3d_mm / 1000 if name == "rigid_head_3d" else seq.landmarks_2d_px)[
        frames
    ]
    z = truth[:, None] + np.random.default_rng(5).normal(size=(90, 4) + truth.shape[1:]) * std
    model_m = seq.face_model_mm / 1000
    if name == "rigid_head_3d":
        R_base, _ = pb.kabsch_pose(model_m, z)
    else:
        R_base, _ = pb.pnp_gauss_newton(model_m, z, CAMERA.focal_length, CAMERA.principal_point)
    base = np.median(geodesic_distance_deg(R_base, R_true[:, None]))
    assert 0.1 < base < 0.5
    for kind in ("ekf", "ukf"):
        R, _, filt = run_sequence(kind, name, z, model_m, batch_shape=(4,))
        err = np.median(geodesic_distance_deg(R[30:], R_true[30:, None]))
        assert err < 0.85 * base, (kind, err, base)


def test_mean_nis_is_the_measurement_dimension():
    """A consistent filter's NIS averages dim z: 162 for 54 3D landmarks (within 5 %)."""
    seq = synthetic_sequence(1, 8)
    truth = seq.landmarks_3d_mm[100:160] / 1000
    z = truth + np.random.default_rng(3).normal(size=truth.shape) * 0.001
    filt = make_pose_filter("ekf", CONFIG["rigid_head_3d"], seq.face_model_mm / 1000)
    filt.initialize(z[0])
    nis = []
    for k in range(1, 60):
        filt.predict(1 / 30)
        nis.append(filt.update(z[k]))
    assert np.mean(nis[10:]) == pytest.approx(162, rel=0.05)


def test_batched_filter_equals_one_filter_per_head():
    seq = synthetic_sequence(2, 9, frames=15)
    truth = seq.landmarks_3d_mm / 1000
    z = truth[:, None] + np.random.default_rng(4).normal(size=(15, 3) + truth.shape[1:]) * 0.001
    z[:4, 1] = np.nan  # head 1 appears at frame 4
    for kind in ("ekf", "ukf"):
        R_b, T_b, _ = run_sequence(
            kind, "rigid_head_3d", z, seq.face_model_mm / 1000, batch_shape=(3,)
        )
        assert np.isnan(T_b[:4, 1]).all() and np.isfinite(T_b[4:, 1]).all()
        for head in (0, 2):
            R_1, T_1, one = run_sequence(
                kind, "rigid_head_3d", z[:, head], seq.face_model_mm / 1000
            )
            # a batch sums in other orders (BLAS): the bound of numerics.filter_agreement_bound,
            # at the converged P (its σ is the smallest, so the absolute bound the tightest)
            sd = np.sqrt(np.diagonal(one.P))
            tol = KARCHER_TOL_RAD if kind == "ukf" else 0.0
            bound = numerics.filter_agreement_bound(
                one.P, np.abs(one.state.to_vector()), tol, sd[ROTATION].min()
            )
            assert (np.abs(T_b[:, head] - T_1) / sd[POSITION]).max() <= bound
            angle = np.radians(geodesic_distance_deg(R_b[:, head], R_1))
            assert angle.max() <= bound * np.linalg.norm(sd[ROTATION])


def test_outputs_of_an_initialised_filter():
    R, T = (
        rotation_matrices(10.0, -20.0, 5.0),
        np.array([0.01, -0.02, 0.6]),
    )  # roll, yaw, pitch (deg)
    filt = make_pose_filter("ukf", CONFIG["rigid_head_3d"], MODEL_M)
    assert np.isnan(filt.positions).all()
    points, _ = project(R, T)
    filt.initialize(points)
    np.testing.assert_allclose(filt.positions, points, atol=1e-13)
    np.testing.assert_allclose(filt.rotation, R, atol=1e-13)
    np.testing.assert_allclose(filt.upna_angles_deg(), [10.0, -20.0, 5.0], atol=1e-11)
    np.testing.assert_allclose(filt.velocity_m_s, 0.0)
    var = filt.position_variances
    assert var.shape == (54, 3) and np.all((var > 0) & (var < 0.001**2))  # below one landmark's σ²
    assert filt.pose_covariance.shape == (6, 6)
    with pytest.raises(ValueError, match="model is fixed"):
        filt.set_config(CONFIG["rigid_head_2d"])
    with pytest.raises(ValueError, match="measurement shape"):
        filt.update(np.zeros((54, 2)))
    with pytest.raises(ValueError, match="camera"):
        make_pose_filter("ekf", CONFIG["rigid_head_2d"], MODEL_M)


# -- the quaternion functions as they were written before their per-call cost was cut -----------
def _old_norm(v):
    return np.linalg.norm(v, axis=-1)


def _old_quat_multiply(q1, q2):
    q1, q2 = np.asarray(q1, dtype=float), np.asarray(q2, dtype=float)
    w1, v1, w2, v2 = q1[..., :1], q1[..., 1:], q2[..., :1], q2[..., 1:]
    w = w1 * w2 - np.sum(v1 * v2, axis=-1, keepdims=True)
    return np.concatenate([w, w1 * v2 + w2 * v1 + np.cross(v1, v2)], axis=-1)


def _old_quat_conjugate(quat):
    quat = np.asarray(quat, dtype=float)
    return np.concatenate([quat[..., :1], -quat[..., 1:]], axis=-1)


def _old_quat_normalize(quat):
    quat = np.asarray(quat, dtype=float)
    return quat / np.linalg.norm(quat, axis=-1, keepdims=True)


def _old_exp_quat(rotvec):
    rotvec = np.asarray(rotvec, dtype=float)
    theta = np.linalg.norm(rotvec, axis=-1)
    small = theta < 1e-4
    t = np.where(small, 1.0, theta)
    half_sinc = np.where(small, 0.5 - theta**2 / 48.0, np.sin(t / 2.0) / t)
    return np.concatenate([np.cos(theta / 2.0)[..., None], half_sinc[..., None] * rotvec], axis=-1)


def _old_log_quat(quat):
    quat = np.asarray(quat, dtype=float)
    quat = np.where(quat[..., :1] < 0.0, -quat, quat)
    w, v = quat[..., 0], quat[..., 1:]
    norm_v = np.linalg.norm(v, axis=-1)
    theta = 2.0 * np.arctan2(norm_v, w)
    small = norm_v < 1e-4
    scale = np.where(
        small, 2.0 / w * (1.0 - norm_v**2 / (3.0 * w**2)), theta / np.where(small, 1.0, norm_v)
    )
    return scale[..., None] * v


OLD_QUATERNION_FUNCTIONS = {
    "quat_multiply": _old_quat_multiply,
    "quat_conjugate": _old_quat_conjugate,
    "quat_normalize": _old_quat_normalize,
    "exp_quat": _old_exp_quat,
    "log_quat": _old_log_quat,
}


def test_quaternion_functions_equal_their_former_vector_forms():
    """exp/log/normalize/conjugate bit for bit (same operations, one branch skipped where no
    element needs it), the Hamilton product to rounding (its 4-term sums added in another order),
    at small angles (series branch) and large ones."""
    from face_filter.core.geometry import rotations

    rng = np.random.default_rng(3)
    rotvecs = np.concatenate([rng.normal(size=(50, 3)), 1e-6 * rng.normal(size=(50, 3))])
    quats = rng.normal(size=(100, 4))
    for name in ("exp_quat", "log_quat", "quat_normalize", "quat_conjugate"):
        arg = rotvecs if name == "exp_quat" else quats
        new, old = getattr(rotations, name), OLD_QUATERNION_FUNCTIONS[name]
        np.testing.assert_array_equal(new(arg), old(arg))
        np.testing.assert_array_equal(new(arg[50:]), old(arg[50:]))  # no element in the series
    np.testing.assert_allclose(
        rotations.quat_multiply(quats, quats[::-1]),
        _old_quat_multiply(quats, quats[::-1]),
        rtol=0,
        atol=4 * np.finfo(float).eps * np.abs(quats).max() ** 2,
    )


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
@pytest.mark.parametrize("model", ["rigid_head_3d", "rigid_head_2d"])
def test_filters_equal_their_former_arithmetic_on_a_fixed_sequence(kind, model, monkeypatch):
    """The pose filters run 40 frames of a synthetic head (one landmark hidden every 7th frame)
    with today's quaternion functions and with the former ones patched in: same pose, velocities
    and P to 1e-9 relative."""
    from face_filter.core.geometry import rotations
    from face_filter.core.pose import models as pose_models

    rng = np.random.default_rng(8)
    truth = random_state(rng)
    m = make_pose_model(CONFIG[model], CAMERA)
    frames = []
    for k in range(41):
        state = HeadState(
            truth.position_m + 0.002 * k,
            exp_quat(np.array([0.01, 0.02, -0.01]) * k),
            truth.velocity_m_s,
            truth.angular_velocity_rad_s,
        )
        z = m.measure(state, MODEL_M)
        frames.append(
            z + rng.normal(scale=1e-3 if model == "rigid_head_3d" else 1.0, size=z.shape)
        )
    z = np.array(frames)
    z[::7, 3] = np.nan

    def run():
        filt = make_pose_filter(kind, CONFIG[model], MODEL_M, CAMERA)
        filt.initialize(z[0])
        for zk in z[1:]:
            filt.predict(1 / 30)
            filt.update(zk)
        return np.concatenate([filt.position_m, filt.quat, filt.velocity_m_s]), filt.P

    state_now, P_now = run()
    for name, old in OLD_QUATERNION_FUNCTIONS.items():
        monkeypatch.setattr(rotations, name, old)
        if hasattr(pose_models, name):
            monkeypatch.setattr(pose_models, name, old)
    state_before, P_before = run()
    assert np.max(np.abs(state_now - state_before)) <= 1e-9 * np.max(np.abs(state_before))
    assert np.max(np.abs(P_now - P_before)) <= 1e-9 * np.max(np.abs(P_before))
    assert not np.array_equal(P_now, make_pose_filter(kind, CONFIG[model], MODEL_M, CAMERA).P)
