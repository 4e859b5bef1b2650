"""SO(3) exp/log, quaternions, the left Jacobian and the weighted rotation mean, against scipy and
finite differences."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from face_filter.core.geometry import rotations as rot

RNG = np.random.default_rng(7)
# Rotation vectors from 1e-9 rad to just below π, so every branch of the series is hit.
SCALES = np.array([1e-9, 1e-6, 5e-5, 2e-4, 0.05, 0.099, 0.101, 0.5, 1.5, 3.0])
ROTVECS = RNG.normal(size=(len(SCALES), 40, 3)) * SCALES[:, None, None]
ROTVECS = ROTVECS[np.linalg.norm(ROTVECS, axis=-1) < np.pi - 1e-3]


def test_exp_matches_scipy():
    np.testing.assert_allclose(
        rot.exp_rotvec(ROTVECS), Rotation.from_rotvec(ROTVECS).as_matrix(), atol=1e-15
    )


def test_log_inverts_exp_to_relative_precision():
    for log, exp in ((rot.log_matrix, rot.exp_rotvec), (rot.log_quat, rot.exp_quat)):
        back = log(exp(ROTVECS))
        rel = np.linalg.norm(back - ROTVECS, axis=-1) / np.linalg.norm(ROTVECS, axis=-1)
        assert rel.max() < 5e-15


def test_quaternion_matrix_round_trip_and_product():
    q = rot.exp_quat(ROTVECS)
    np.testing.assert_allclose(
        q, Rotation.from_rotvec(ROTVECS).as_quat(scalar_first=True) * np.sign(q[:, :1]), atol=1e-15
    )
    R = rot.matrix_from_quat(q)
    np.testing.assert_allclose(R, rot.exp_rotvec(ROTVECS), atol=1e-15)
    np.testing.assert_allclose(rot.quat_from_matrix(R), q * np.sign(q[:, :1]), atol=2e-15)
    np.testing.assert_allclose(
        rot.matrix_from_quat(rot.quat_multiply(q[1:], q[:-1])), R[1:] @ R[:-1], atol=2e-15
    )


def test_quat_from_matrix_near_pi_picks_the_stable_branch():
    axis = np.array([0.6, -0.8, 0.0])
    for angle in (np.pi - 1e-9, np.pi):
        R = Rotation.from_rotvec(angle * axis).as_matrix()
        q = rot.quat_from_matrix(R)
        assert abs(np.linalg.norm(q) - 1) < 1e-15
        np.testing.assert_allclose(rot.matrix_from_quat(q), R, atol=1e-15)


def test_exp_and_left_jacobian_equal_the_separate_functions_bit_for_bit():
    """Same θ, [φ]× and [φ]×², same operations: identical to exp_rotvec and left_jacobian at every
    angle of ROTVECS (every branch of the series)."""
    rotation, jacobian = rot.exp_and_left_jacobian(ROTVECS)
    np.testing.assert_array_equal(rotation, rot.exp_rotvec(ROTVECS))
    np.testing.assert_array_equal(jacobian, rot.left_jacobian(ROTVECS))


def test_quat_from_one_matrix_equals_the_batched_form_bit_for_bit():
    """The float path for a single 3 × 3 (a head-pose message's frames) against the array path, on
    random rotations and the four diagonal ones where Shepperd's choice changes."""
    q = RNG.normal(size=(500, 4))
    matrices = np.concatenate(
        [
            rot.matrix_from_quat(q / np.linalg.norm(q, axis=-1, keepdims=True)),
            [np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])],
        ]
    )
    one_by_one = np.array([rot.quat_from_matrix(m) for m in matrices])
    np.testing.assert_array_equal(one_by_one, rot.quat_from_matrix(matrices))
    assert np.isnan(rot.quat_from_matrix(np.full((3, 3), np.nan))).all()


def test_left_jacobian_against_finite_differences():
    """Exp(φ + δ) Exp(φ)ᵀ = Exp(J_l(φ) δ + O(δ²)): central differences of Log, to 1e-6 relative."""
    eps = 1e-6
    for phi in ROTVECS[::17]:
        J = rot.left_jacobian(phi)
        fd = np.stack(
            [
                (
                    rot.log_matrix(rot.exp_rotvec(phi + eps * e) @ rot.exp_rotvec(phi).T)
                    - rot.log_matrix(rot.exp_rotvec(phi - eps * e) @ rot.exp_rotvec(phi).T)
                )
                / (2 * eps)
                for e in np.eye(3)
            ],
            axis=1,
        )
        assert np.abs(fd - J).max() <= 1e-6 * np.abs(J).max()


@pytest.mark.parametrize("alpha", [1.0, 0.3, 1e-3])
def test_weighted_mean_recovers_the_centre_of_sigma_points(alpha):
    """Merwe sigma points of n = 3 with σ = 0.05 rad: χ = Exp(±α√3 σ e_k) ⊗ q̄ with weights
    W_0 = 1 − 1/α², W_k = 1/(6α²) (W_0 ≈ −10⁶ at α = 1e-3). Rounding of the ~1e-4 rad offsets,
    amplified by the weights, bounds the accuracy at ≈ 1e-16/α²."""
    centre = rot.exp_quat(np.array([0.3, -0.2, 0.5]))
    offsets = alpha * np.sqrt(3) * 0.05 * np.concatenate([np.zeros((1, 3)), np.eye(3), -np.eye(3)])
    points = rot.quat_multiply(rot.exp_quat(offsets), centre)
    weights = np.r_[1 - 1 / alpha**2, np.full(6, 1 / (6 * alpha**2))]
    for start in (None, points[1]):
        mean = rot.weighted_quat_mean(points, weights, start=start)
        error = rot.rotation_angle_rad(rot.quat_multiply(mean, rot.quat_conjugate(centre)))
        assert error < 1e-13 + 2e-16 / alpha**2


def test_weighted_mean_stops_instead_of_diverging():
    """Wide points under huge negative weights: not a contraction, so the iteration keeps q_0."""
    centre = rot.exp_quat(np.array([0.3, -0.2, 0.5]))
    points = rot.quat_multiply(
        rot.exp_quat(0.05 * np.concatenate([np.zeros((1, 3)), np.eye(3), -np.eye(3)])), centre
    )
    mean = rot.weighted_quat_mean(points, np.r_[-1e6 + 1, np.full(6, 1e6 / 6)])
    assert rot.rotation_angle_rad(rot.quat_multiply(mean, rot.quat_conjugate(centre))) < 1e-9


def test_weighted_mean_is_the_karcher_fixed_point():
    """Σ w_i Log(q_i ⊗ q̄⁻¹) = 0 for scattered points and uneven weights; close to scipy's chordal
    mean."""
    points = rot.exp_quat(RNG.normal(size=(25, 3)) * 0.1 + np.array([0.2, 0.1, -0.3]))
    weights = RNG.uniform(0.5, 1.5, size=25)
    weights /= weights.sum()
    mean = rot.weighted_quat_mean(points, weights)
    residual = weights @ rot.log_quat(rot.quat_multiply(points, rot.quat_conjugate(mean)))
    assert np.abs(residual).max() < 1e-14
    chordal = (
        Rotation.from_quat(points, scalar_first=True).mean(weights).as_quat(scalar_first=True)
    )
    assert rot.rotation_angle_rad(rot.quat_multiply(mean, rot.quat_conjugate(chordal))) < 1e-3


def test_weighted_mean_is_batched():
    points = rot.exp_quat(RNG.normal(size=(4, 9, 3)) * 0.05)
    weights = np.full(9, 1 / 9)
    batched = rot.weighted_quat_mean(points, weights)
    for b in range(4):
        np.testing.assert_allclose(
            batched[b], rot.weighted_quat_mean(points[b], weights), atol=1e-15
        )


@pytest.mark.parametrize("angle_deg", [0.0, 1e-6, 0.3, 30.0, 179.0])
def test_geodesic_distance(angle_deg):
    axis = np.array([1.0, 2.0, -2.0]) / 3.0
    base = rot.exp_rotvec(np.array([0.1, 0.2, 0.3]))
    other = rot.exp_rotvec(np.deg2rad(angle_deg) * axis) @ base
    assert rot.geodesic_distance_deg(other, base) == pytest.approx(angle_deg, rel=1e-9, abs=1e-12)


def test_hat_is_the_cross_product():
    a, b = RNG.normal(size=(2, 10, 3))
    np.testing.assert_allclose((rot.hat(a) @ b[..., None])[..., 0], np.cross(a, b), atol=1e-15)
    np.testing.assert_allclose(rot.cross(a, b), np.cross(a, b), atol=1e-15)
