"""Rotations for the rigid-head filters: SO(3) exponential and logarithm, unit quaternions, the
left Jacobian, and the weighted rotation mean. Everything is vectorised over leading axes.

Conventions
-----------
- A rotation vector φ ∈ R³ (rad) maps to R = Exp(φ) = I + (sin θ/θ)[φ]× + ((1 − cos θ)/θ²)[φ]×²,
  θ = |φ| (Rodrigues); Log is its inverse on θ ∈ [0, π].
- Quaternions are unit Hamilton quaternions q = (w, x, y, z) = (cos θ/2, sin(θ/2) φ/θ), acting as
  active rotations p ↦ q ⊗ p ⊗ q⁻¹, so q₁ ⊗ q₂ ↔ R₁ R₂. q and −q are the same rotation;
  ``log_quat`` picks the representative with w ≥ 0, so its angle lies in [0, π].
- Perturbations are *left* (camera-frame): R = Exp(δθ) R̂. That is the error state of the pose
  filters (``pose.models``), and ⊞ / ⊟ on SO(3) are R ⊞ δθ = Exp(δθ) R, R_a ⊟ R_b = Log(R_a R_bᵀ)
  (Hertzberg et al., "Integrating generic sensor fusion algorithms with sound state representations
  through encapsulation of manifolds", Information Fusion 2013).
"""

from __future__ import annotations

import math

import numpy as np

#: Below this angle (rad), Taylor series replace sin θ/θ and its kin (their relative error <
# 1e-16).
SMALL_ANGLE_RAD = 1e-4
#: Below this angle (rad), (θ − sin θ)/θ³ comes from its series (the direct form cancels).
C_SERIES_RAD = 0.1


def hat(v: np.ndarray) -> np.ndarray:
    """[v]×, the skew matrix with [v]× u = v × u; (..., 3) → (..., 3, 3)."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape + (3,))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def _sinc_terms(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """a = sin θ/θ, b = (1 − cos θ)/θ² = 2 sin²(θ/2)/θ², c = (θ − sin θ)/θ³.

    a and b need a guard at θ = 0 only (b in its half-angle form has no cancellation); θ − sin θ
    cancels, so c uses its Taylor series 1/6 − θ²/120 + θ⁴/5040 − θ⁶/362880 below
    ``C_SERIES_RAD`` (truncation and cancellation errors both ≈ 1e-15 relative there).
    """
    if np.ndim(theta) == 0:
        return _scalar_sinc_terms(float(theta))
    tiny = theta < SMALL_ANGLE_RAD
    t = np.where(tiny, 1.0, theta)
    t2 = theta**2
    a = np.where(tiny, 1.0 - t2 / 6.0, np.sin(t) / t)
    b = np.where(tiny, 0.5 - t2 / 24.0, 2.0 * np.sin(t / 2.0) ** 2 / t**2)
    series = theta < C_SERIES_RAD
    tc = np.where(series, 1.0, theta)
    c = np.where(
        series,
        1.0 / 6.0 - t2 / 120.0 + t2**2 / 5040.0 - t2**3 / 362880.0,
        (tc - np.sin(tc)) / tc**3,
    )
    return a, b, c


def _scalar_sinc_terms(theta: float) -> tuple[float, float, float]:
    """``_sinc_terms`` of one angle with ``math`` (one head's filter step: the array form's dozen
    numpy calls on a 0-d array cost ≈ 10× these few float operations); same branches, same
    formulas."""
    t2 = theta * theta
    if theta < SMALL_ANGLE_RAD:
        a, b = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0
    else:
        a, b = math.sin(theta) / theta, 2.0 * math.sin(theta / 2.0) ** 2 / theta**2
    if theta < C_SERIES_RAD:
        c = 1.0 / 6.0 - t2 / 120.0 + t2**2 / 5040.0 - t2**3 / 362880.0
    else:
        c = (theta - math.sin(theta)) / theta**3
    return np.float64(a), np.float64(b), np.float64(c)


def exp_rotvec(rotvec: np.ndarray) -> np.ndarray:
    """R = Exp(φ) = I + a[φ]× + b[φ]×² (Rodrigues; a, b of ``_sinc_terms``); (..., 3) → (..., 3,
    3)."""
    rotvec = np.asarray(rotvec, dtype=float)
    a, b, _ = _sinc_terms(last_axis_norm(rotvec))
    K = hat(rotvec)
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def log_matrix(rot: np.ndarray) -> np.ndarray:
    """φ = Log(R), θ = |φ| ∈ [0, π]; (..., 3, 3) → (..., 3). Goes through the quaternion, which is
    accurate at every angle (the arccos of the trace loses half the digits near 0 and π)."""
    return log_quat(quat_from_matrix(rot))


def left_jacobian(rotvec: np.ndarray) -> np.ndarray:
    """J_l(φ) = I + b[φ]× + c[φ]×², with Exp(φ + δ) ≈ Exp(J_l(φ) δ) Exp(φ) to first order in δ."""
    return exp_and_left_jacobian(rotvec)[1]


def exp_and_left_jacobian(rotvec: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Exp(φ), J_l(φ)) of ``exp_rotvec`` and ``left_jacobian`` from one θ, one [φ]× and one
    [φ]×² (a pose EKF's predict needs both for the same φ); (..., 3) → two (..., 3, 3)."""
    rotvec = np.asarray(rotvec, dtype=float)
    a, b, c = _sinc_terms(last_axis_norm(rotvec))
    K = hat(rotvec)
    K2 = K @ K
    b = b[..., None, None]
    return _EYE3 + a[..., None, None] * K + b * K2, _EYE3 + b * K + c[..., None, None] * K2


_EYE3 = np.eye(3)


# -- quaternions -------------------------------------------------------------------------------


def exp_quat(rotvec: np.ndarray) -> np.ndarray:
    """q = (cos θ/2, (sin(θ/2)/θ) φ), θ = |φ|; (..., 3) → (..., 4)."""
    rotvec = np.asarray(rotvec, dtype=float)
    theta = last_axis_norm(rotvec)
    if theta.ndim == 0:  # one rotation vector: ``math`` on the angle (``_scalar_sinc_terms``)
        angle = float(theta)
        half_sinc = (
            0.5 - angle**2 / 48.0 if angle < SMALL_ANGLE_RAD else math.sin(angle / 2.0) / angle
        )
        out = np.empty(4)
        out[0] = math.cos(angle / 2.0)
        np.multiply(half_sinc, rotvec, out=out[1:])
        return out
    small = theta < SMALL_ANGLE_RAD
    half = theta / 2.0
    if small.any():  # (each branch is evaluated only where some element needs it)
        t = np.where(small, 1.0, theta)
        half_sinc = np.where(small, 0.5 - theta**2 / 48.0, np.sin(t / 2.0) / t)
    else:
        half_sinc = np.sin(half) / theta
    out = np.empty(rotvec.shape[:-1] + (4,))
    out[..., 0] = np.cos(half)
    np.multiply(half_sinc[..., None], rotvec, out=out[..., 1:])
    return out


def log_quat(quat: np.ndarray) -> np.ndarray:
    """φ = (θ/|v|) v with θ = 2 atan2(|v|, |w|), the sign of q chosen so that w ≥ 0; (..., 4) →
    (..., 3)."""
    quat = np.asarray(quat, dtype=float)
    quat = np.where(quat[..., :1] < 0.0, -quat, quat)
    w, v = quat[..., 0], quat[..., 1:]
    norm_v = last_axis_norm(v)
    theta = 2.0 * np.arctan2(norm_v, w)
    small = norm_v < SMALL_ANGLE_RAD
    # θ/|v| = 2 atan(s/w)/s with s = |v|; below the threshold its series 2/w (1 − s²/(3w²)).
    if small.any():
        scale = np.where(
            small,
            2.0 / w * (1.0 - norm_v**2 / (3.0 * w**2)),
            theta / np.where(small, 1.0, norm_v),
        )
    else:
        scale = theta / norm_v
    return scale[..., None] * v


def _hamilton_table() -> np.ndarray:
    """C (16, 4) with (q₁ ⊗ q₂)_k = Σ_ij C[4i + j, k] q₁_i q₂_j (entries 0, ±1)."""
    C = np.zeros((4, 4, 4))
    w, x, y, z = range(4)
    for k, terms in enumerate(
        (
            ((w, w, 1), (x, x, -1), (y, y, -1), (z, z, -1)),
            ((w, x, 1), (x, w, 1), (y, z, 1), (z, y, -1)),
            ((w, y, 1), (y, w, 1), (z, x, 1), (x, z, -1)),
            ((w, z, 1), (z, w, 1), (x, y, 1), (y, x, -1)),
        )
    ):
        for i, j, sign in terms:
            C[i, j, k] = sign
    return C.reshape(16, 4)


_HAMILTON = _hamilton_table()
_CONJUGATE = np.array([1.0, -1.0, -1.0, -1.0])


def quat_multiply(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Hamilton product q₁ ⊗ q₂ = (w₁w₂ − v₁·v₂, w₁v₂ + w₂v₁ + v₁ × v₂); it composes R₁ R₂.

    Computed as the outer product q₁ q₂ᵀ (16 products) times the constant table of ±1 entries:
    two array operations instead of the ~35 of the component form, whose per-call cost dominates
    for the few quaternions of a filter step. Each component is the same 4-term sum (its order of
    additions is the matrix product's; the result differs by rounding only).
    """
    q1, q2 = np.asarray(q1, dtype=float), np.asarray(q2, dtype=float)
    outer = q1[..., :, None] * q2[..., None, :]
    return outer.reshape(outer.shape[:-2] + (16,)) @ _HAMILTON


def last_axis_norm(v: np.ndarray) -> np.ndarray:
    """|v| over the last axis: √(v·v), as ``np.linalg.norm(v, axis=-1)`` computes it (the same
    sum, the same rounding) without its argument handling."""
    return np.sqrt(np.add.reduce(v * v, axis=-1))


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b over the last axis (numpy's ``cross`` spends most of a call on axis handling)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def quat_conjugate(quat: np.ndarray) -> np.ndarray:
    """q⁻¹ = (w, −v) for a unit quaternion."""
    return np.asarray(quat, dtype=float) * _CONJUGATE


def quat_normalize(quat: np.ndarray) -> np.ndarray:
    """q/|q|."""
    quat = np.asarray(quat, dtype=float)
    return quat / last_axis_norm(quat)[..., None]


def matrix_from_quat(quat: np.ndarray) -> np.ndarray:
    """R(q) = (w² − v·v) I + 2 v vᵀ + 2w [v]× for a unit q; (..., 4) → (..., 3, 3)."""
    quat = np.asarray(quat, dtype=float)
    w, v = quat[..., 0], quat[..., 1:]
    outer = v[..., :, None] * v[..., None, :]
    diag = (w**2 - np.sum(v * v, axis=-1))[..., None, None] * np.eye(3)
    return diag + 2.0 * outer + 2.0 * w[..., None, None] * hat(v)


def quat_from_matrix(rot: np.ndarray) -> np.ndarray:
    """Unit q with R(q) = R (w ≥ 0), by Shepperd's method: of 4w², 4x², 4y², 4z² (from the trace
    and the diagonal) take the largest, then the other components from the off-diagonal
    sums/differences.
    """
    m = np.asarray(rot, dtype=float)
    if m.shape == (3, 3):
        return _quat_from_one_matrix(m)
    trace = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    # Rows: candidate quaternions scaled by 4·(chosen component); pick the best-conditioned one.
    cands = np.stack(
        [
            np.stack(
                [
                    1 + trace,
                    m[..., 2, 1] - m[..., 1, 2],
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 1, 0] - m[..., 0, 1],
                ],
                -1,
            ),
            np.stack(
                [
                    m[..., 2, 1] - m[..., 1, 2],
                    1 + 2 * m[..., 0, 0] - trace,
                    m[..., 0, 1] + m[..., 1, 0],
                    m[..., 0, 2] + m[..., 2, 0],
                ],
                -1,
            ),
            np.stack(
                [
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 0, 1] + m[..., 1, 0],
                    1 + 2 * m[..., 1, 1] - trace,
                    m[..., 1, 2] + m[..., 2, 1],
                ],
                -1,
            ),
            np.stack(
                [
                    m[..., 1, 0] - m[..., 0, 1],
                    m[..., 0, 2] + m[..., 2, 0],
                    m[..., 1, 2] + m[..., 2, 1],
                    1 + 2 * m[..., 2, 2] - trace,
                ],
                -1,
            ),
        ],
        axis=-2,
    )
    choice = np.argmax(np.stack([trace, m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]], -1), axis=-1)
    best = np.take_along_axis(cands, choice[..., None, None], axis=-2)[..., 0, :]
    best = quat_normalize(best)
    return np.where(best[..., :1] < 0.0, -best, best)


def _quat_from_one_matrix(m: np.ndarray) -> np.ndarray:
    """``quat_from_matrix`` of one matrix on Python floats (a head-pose message converts two per
    face: the array form's ~60 numpy calls on 3 × 3 cost ≈ 30× these float operations); the same
    candidates, choice, normalisation and sign."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m.tolist()
    trace = m00 + m11 + m22
    candidates = (
        (1 + trace, m21 - m12, m02 - m20, m10 - m01),
        (m21 - m12, 1 + 2 * m00 - trace, m01 + m10, m02 + m20),
        (m02 - m20, m01 + m10, 1 + 2 * m11 - trace, m12 + m21),
        (m10 - m01, m02 + m20, m12 + m21, 1 + 2 * m22 - trace),
    )
    keys = (trace, m00, m11, m22)
    best = np.array(candidates[keys.index(max(keys))])
    best = quat_normalize(best)
    return -best if best[0] < 0.0 else best


def rotation_angle_rad(quat: np.ndarray) -> np.ndarray:
    """Angle θ ∈ [0, π] of the rotation q: θ = 2 atan2(|v|, |w|)."""
    quat = np.asarray(quat, dtype=float)
    return 2.0 * np.arctan2(np.linalg.norm(quat[..., 1:], axis=-1), np.abs(quat[..., 0]))


def geodesic_distance_deg(rot_a: np.ndarray, rot_b: np.ndarray) -> np.ndarray:
    """Rotation error |Log(R_a R_bᵀ)| in degrees, for matrices (..., 3, 3)."""
    relative = np.asarray(rot_a, dtype=float) @ np.swapaxes(np.asarray(rot_b, dtype=float), -1, -2)
    return np.rad2deg(rotation_angle_rad(quat_from_matrix(relative)))


# -- averaging ---------------------------------------------------------------------------------


# The Karcher mean stops once its step is below this angle: two implementations of one UKF may
# disagree by that much in their rotation means (test/numerics.py).
KARCHER_TOL_RAD = 1e-13


def weighted_quat_mean(quats: np.ndarray, weights: np.ndarray, start=None) -> np.ndarray:
    """Weighted Karcher (geodesic) mean q̄ of rotations q_i, (..., K, 4) with weights (K,), Σ w_i =
    1: the mean of ``weighted_quat_mean_and_residuals`` at its default tolerances."""
    return weighted_quat_mean_and_residuals(quats, weights, start)[0]


def weighted_quat_mean_and_residuals(
    quats: np.ndarray,
    weights: np.ndarray,
    start: np.ndarray | None = None,
    iterations: int = 20,
    tol_rad: float = KARCHER_TOL_RAD,
) -> tuple[np.ndarray, np.ndarray]:
    """(q̄, r) with q̄ the weighted Karcher mean of q_i (..., K, 4), weights (K,), Σ w_i = 1, and
    r_i = Log(q_i ⊗ q̄⁻¹) (..., K, 3), the residuals at q̄ (a UKF's rotation deviations q_i ⊟ q̄).

    Fixed point of Σ_i w_i r_i = 0, by the Gauss–Newton iteration q̄ ← Exp(Σ_i w_i r_i) ⊗ q̄ from
    ``start`` (default q_0, the UKF's central point). It stops at the first q̄ whose step Σ w_i r_i
    is below ``tol_rad`` everywhere (q̄ is then returned without that step, with its residuals),
    after ``iterations`` steps, or, keeping the q̄ before it, at a step not smaller than the one
    before: weights may be negative (Merwe's W_0 at small α), and with Σ w_i = 1 the iteration
    still converges for sigma points, whose spread shrinks as the weights grow (spread² · max|w|
    stays ≈ n σ²), but it would diverge for widely spread points under huge weights. For two
    points one step is exact.
    """
    quats = np.asarray(quats, dtype=float)
    weights = np.asarray(weights, dtype=float)
    mean = quats[..., 0, :] if start is None else np.asarray(start, dtype=float)
    previous = np.inf
    for _ in range(iterations):
        residuals = log_quat(quat_multiply(quats, quat_conjugate(mean)[..., None, :]))
        step = weights @ residuals
        size = np.max(np.abs(step), initial=0.0)
        if size < tol_rad or size >= previous:
            return mean, residuals
        mean = quat_normalize(quat_multiply(exp_quat(step), mean))
        previous = size
    return mean, log_quat(quat_multiply(quats, quat_conjugate(mean)[..., None, :]))
