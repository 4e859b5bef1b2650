"""Compiled (numba) steps of the pose EKF and UKF: the arithmetic of ``pose.filters.PoseEKF`` and
``PoseUKF`` on one head at a time, looped over a batch of heads, in place.

Layout: x (B, 13) = [T, q (w first), v, ω] per head, P (B, 12, 12) on [δT, δθ, δv, δω] (left
rotation error, ``pose.models``), z (B, N, d) with NaN rows occluded, ``active`` (B,) the heads
that take the step (initialised ones; the others are left as they are). Every function returns
0, or the index + 1 of the first head whose step failed: 1 000 000 + b for a P whose Cholesky
factor does not exist (UKF), 2 000 000 + b for a singular solve (the callers raise
``numpy.linalg.LinAlgError``, as the numpy path does).

The equations are those of ``pose.filters`` (EKF in information form with one 6 × 6 solve; UKF
with the Woodbury identity, its kernels in ``pose.kernel_ukf``, which shares this module's
helpers); the UKF's innovation terms go through the sigma points' Gram matrix
G = Zc W Zcᵀ ((2n+1) square) and g = Zc W y only:

    Pxz S⁻¹ y = Dᵀ C (g − G C X₀),  Pxz S⁻¹ Pxzᵀ = Dᵀ C G C (D − X₁),  yᵀ S⁻¹ y = yᵀ W y − gᵀ C X₀
    with [X₀, X₁] = (I + G C)⁻¹ [g, G C D],  C = diag(W^(c)),  D the sigma deviations,

and in 3D G, g come from the landmarks' weighted moments (Zc_{k,i} = A_k m_i + t_k with
A_k = R_k − R̄, t_k = T_k − T̄, so G_kl = tr(A_kᵀ A_l M) + (A_k c)·t_l + (A_l c)·t_k + s t_k·t_l,
M = Σ w m mᵀ, c = Σ w m, s = Σ w): O(N) work instead of O((2n+1)² N).

The two paths differ by rounding only: summation orders, the 6- and 25-square solves by Gaussian
elimination with partial pivoting here and LAPACK there, and the UKF's Karcher mean stopping per
head here, over the whole batch there (both below 1e-13 rad). ``cache=True`` keeps the compiled
code beside this module (or numba's user-wide cache where that is not writable).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from face_filter.core.geometry.rotations import C_SERIES_RAD, SMALL_ANGLE_RAD

CHOLESKY_FAILED = 1_000_000
SINGULAR = 2_000_000
KARCHER_ITERATIONS = 20
KARCHER_TOL_RAD = 1e-13

_jit = njit(cache=True, nogil=True)


# -- rotations (``geometry.rotations``'s formulas, one at a time)
# ------------------------------------------
@_jit
def _sinc_terms(theta):
    t2 = theta * theta
    if theta < SMALL_ANGLE_RAD:
        a, b = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0
    else:
        a, b = math.sin(theta) / theta, 2.0 * math.sin(theta / 2.0) ** 2 / theta**2
    if theta < C_SERIES_RAD:
        c = 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0 - t2 * t2 * t2 / 362880.0
    else:
        c = (theta - math.sin(theta)) / theta**3
    return a, b, c


@_jit
def _exp_quat(p0, p1, p2, out):
    theta = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
    if theta < SMALL_ANGLE_RAD:
        half_sinc = 0.5 - theta * theta / 48.0
    else:
        half_sinc = math.sin(theta / 2.0) / theta
    out[0] = math.cos(theta / 2.0)
    out[1], out[2], out[3] = half_sinc * p0, half_sinc * p1, half_sinc * p2


@_jit
def _quat_mul(a, b, out):
    """out = a ⊗ b (Hamilton, w first); out may not alias a or b."""
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    out[2] = a[0] * b[2] + a[2] * b[0] + a[3] * b[1] - a[1] * b[3]
    out[3] = a[0] * b[3] + a[3] * b[0] + a[1] * b[2] - a[2] * b[1]


@_jit
def _normalize4(q):
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    for i in range(4):
        q[i] /= n


@_jit
def _log_quat(q, out):
    """φ = Log(q) with the sign of q making w ≥ 0 (``geometry.rotations.log_quat``)."""
    s = -1.0 if q[0] < 0.0 else 1.0
    w, v0, v1, v2 = s * q[0], s * q[1], s * q[2], s * q[3]
    nv = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    if nv < SMALL_ANGLE_RAD:
        scale = 2.0 / w * (1.0 - nv * nv / (3.0 * w * w))
    else:
        scale = 2.0 * math.atan2(nv, w) / nv
    out[0], out[1], out[2] = scale * v0, scale * v1, scale * v2


@_jit
def _rotation(q, R):
    """R(q) = (w² − v·v) I + 2 v vᵀ + 2w [v]×."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    d = w * w - (x * x + y * y + z * z)
    R[0, 0], R[1, 1], R[2, 2] = d + 2 * x * x, d + 2 * y * y, d + 2 * z * z
    R[0, 1], R[1, 0] = 2 * x * y - 2 * w * z, 2 * x * y + 2 * w * z
    R[0, 2], R[2, 0] = 2 * x * z + 2 * w * y, 2 * x * z - 2 * w * y
    R[1, 2], R[2, 1] = 2 * y * z - 2 * w * x, 2 * y * z + 2 * w * x


@_jit
def _rotate_quat(p0, p1, p2, x, out):
    """out[3:7] = normalize(Exp(p) ⊗ x[3:7]) on scalars (``_exp_quat``, ``_quat_mul``,
    ``_normalize4`` unrolled: no temporary arrays); out may alias x."""
    theta = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
    if theta < SMALL_ANGLE_RAD:
        half_sinc = 0.5 - theta * theta / 48.0
    else:
        half_sinc = math.sin(theta / 2.0) / theta
    a0, a1, a2, a3 = math.cos(theta / 2.0), half_sinc * p0, half_sinc * p1, half_sinc * p2
    b0, b1, b2, b3 = x[3], x[4], x[5], x[6]
    q0 = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
    q1 = a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2
    q2 = a0 * b2 + a2 * b0 + a3 * b1 - a1 * b3
    q3 = a0 * b3 + a3 * b0 + a1 * b2 - a2 * b1
    n = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    out[3], out[4], out[5], out[6] = q0 / n, q1 / n, q2 / n, q3 / n


@_jit
def _boxplus(x, d, out):
    """out = x ⊞ δ = (T + δT, Exp(δθ) ⊗ q, v + δv, ω + δω); out may alias x."""
    _rotate_quat(d[3], d[4], d[5], x, out)
    for i in range(3):
        out[i] = x[i] + d[i]
        out[7 + i] = x[7 + i] + d[6 + i]
        out[10 + i] = x[10 + i] + d[9 + i]


@_jit
def _propagate(x, dt, out):
    """f: T' = T + vΔt, q' = Exp(ωΔt) ⊗ q, v' = v, ω' = ω; out may alias x."""
    _rotate_quat(x[10] * dt, x[11] * dt, x[12] * dt, x, out)
    for i in range(3):
        out[i] = x[i] + x[7 + i] * dt
        out[7 + i] = x[7 + i]
        out[10 + i] = x[10 + i]


@_jit
def _add_process_noise(P, dt, var_a, var_alpha):
    """P += Q: σ² G Gᵀ on (δT, δv) and (δθ, δω), G = [Δt²/2; Δt] (``pose.models``)."""
    d4, d3, d2 = dt**4 / 4.0, dt**3 / 2.0, dt**2
    for block, var in ((0, var_a), (3, var_alpha)):
        for i in range(3):
            p, v = block + i, block + 6 + i
            P[p, p] += d4 * var
            P[p, v] += d3 * var
            P[v, p] += d3 * var
            P[v, v] += d2 * var


@_jit
def _symmetrize(P):
    n = P.shape[0]
    for i in range(n):
        for j in range(i + 1, n):
            s = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = s
            P[j, i] = s


@_jit
def _solve(A, B):
    """A X = B in place (X in B) by Gaussian elimination with partial pivoting; False if A is
    singular."""
    n, m = A.shape[0], B.shape[1]
    for k in range(n):
        p, big = k, abs(A[k, k])
        for i in range(k + 1, n):
            if abs(A[i, k]) > big:
                p, big = i, abs(A[i, k])
        if not big > 0.0:
            return False
        if p != k:
            for j in range(n):
                A[k, j], A[p, j] = A[p, j], A[k, j]
            for j in range(m):
                B[k, j], B[p, j] = B[p, j], B[k, j]
        inv = 1.0 / A[k, k]
        for i in range(k + 1, n):
            f = A[i, k] * inv
            if f != 0.0:
                for j in range(k + 1, n):
                    A[i, j] -= f * A[k, j]
                for j in range(m):
                    B[i, j] -= f * B[k, j]
    for k in range(n - 1, -1, -1):
        inv = 1.0 / A[k, k]
        for j in range(m):
            s = B[k, j]
            for i in range(k + 1, n):
                s -= A[k, i] * B[i, j]
            B[k, j] = s * inv
    return True


@_jit
def _cholesky(A, L):
    """L Lᵀ = A (lower L); False if A is not positive definite."""
    n = A.shape[0]
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
        for i in range(j):
            L[i, j] = 0.0
    return True


# -- EKF ------------------------------------------------------------------------------------------
@_jit
def ekf_predict(x, P, dt, var_a, var_alpha, active):
    """x⁻ = f(x), P⁻ = F P Fᵀ + Q (``PoseEKF.predict``)."""
    F = np.empty((12, 12))
    FP = np.empty((12, 12))
    K = np.empty((3, 3))
    K2 = np.empty((3, 3))
    for b in range(x.shape[0]):
        if not active[b]:
            continue
        p0, p1, p2 = x[b, 10] * dt, x[b, 11] * dt, x[b, 12] * dt
        a, bb, c = _sinc_terms(math.sqrt(p0 * p0 + p1 * p1 + p2 * p2))
        K[0, 0], K[0, 1], K[0, 2] = 0.0, -p2, p1
        K[1, 0], K[1, 1], K[1, 2] = p2, 0.0, -p0
        K[2, 0], K[2, 1], K[2, 2] = -p1, p0, 0.0
        for i in range(3):  # K² by hand: a matrix product here would call BLAS through scipy
            for j in range(3):
                K2[i, j] = K[i, 0] * K[0, j] + K[i, 1] * K[1, j] + K[i, 2] * K[2, j]
        F[:] = 0.0
        for i in range(12):
            F[i, i] = 1.0
        for i in range(3):
            F[i, 6 + i] = dt
            for j in range(3):
                eye = 1.0 if i == j else 0.0
                F[3 + i, 3 + j] = eye + a * K[i, j] + bb * K2[i, j]
                F[3 + i, 9 + j] = dt * (eye + bb * K[i, j] + c * K2[i, j])
        Pb = P[b]
        for i in range(12):
            for j in range(12):
                s = 0.0
                for k in range(12):
                    s += F[i, k] * Pb[k, j]
                FP[i, j] = s
        for i in range(12):
            for j in range(12):
                s = 0.0
                for k in range(12):
                    s += FP[i, k] * F[j, k]
                Pb[i, j] = s
        _symmetrize(Pb)
        _add_process_noise(Pb, dt, var_a, var_alpha)
        _propagate(x[b], dt, x[b])
    return 0


@_jit
def _information_3d(xb, z, model, r_inv, Lam, bvec):
    """Λ, b, yᵀWy of ``RigidHead3DModel.information`` (closed form from moments of a_i = R m_i)."""
    R = np.empty((3, 3))
    _rotation(xb[3:7], R)
    M = np.zeros((3, 3))
    C = np.zeros((3, 3))
    c = np.zeros(3)
    ys = np.zeros(3)
    s, yWy = 0.0, 0.0
    a = np.empty(3)
    y = np.empty(3)
    for i in range(model.shape[0]):
        if not (np.isfinite(z[i, 0]) and np.isfinite(z[i, 1]) and np.isfinite(z[i, 2])):
            continue
        for r in range(3):
            a[r] = R[r, 0] * model[i, 0] + R[r, 1] * model[i, 1] + R[r, 2] * model[i, 2]
            y[r] = z[i, r] - (a[r] + xb[r])
        s += r_inv
        for r in range(3):
            wa = r_inv * a[r]
            c[r] += wa
            ys[r] += r_inv * y[r]
            yWy += r_inv * y[r] * y[r]
            for q in range(3):
                M[r, q] += wa * a[q]
                C[r, q] += wa * y[q]
    Lam[:] = 0.0
    trace = M[0, 0] + M[1, 1] + M[2, 2]
    for r in range(3):
        Lam[r, r] = s
        for q in range(3):
            Lam[3 + r, 3 + q] = (trace if r == q else 0.0) - M[r, q]
    Lam[3, 1], Lam[3, 2] = -c[2], c[1]
    Lam[4, 0], Lam[4, 2] = c[2], -c[0]
    Lam[5, 0], Lam[5, 1] = -c[1], c[0]
    for r in range(3):
        for q in range(3):
            Lam[r, 3 + q] = -Lam[3 + r, q]
    bvec[0], bvec[1], bvec[2] = ys[0], ys[1], ys[2]
    bvec[3] = C[1, 2] - C[2, 1]
    bvec[4] = C[2, 0] - C[0, 2]
    bvec[5] = C[0, 1] - C[1, 0]
    return yWy


@_jit
def _information_2d(xb, z, model, focal, principal, r_inv, Lam, bvec):
    """Λ = Jᵀ W J, b = Jᵀ W y, yᵀ W y of ``RigidHeadModel.information`` for z = π(R m + T), row
    by row: row a of J_π gives [a, (R m_i) × a]."""
    R = np.empty((3, 3))
    _rotation(xb[3:7], R)
    Lam[:] = 0.0
    bvec[:] = 0.0
    yWy = 0.0
    a = np.empty(3)
    p = np.empty(3)
    row = np.empty(6)
    for i in range(model.shape[0]):
        if not (np.isfinite(z[i, 0]) and np.isfinite(z[i, 1])):
            continue
        for r in range(3):
            a[r] = R[r, 0] * model[i, 0] + R[r, 1] * model[i, 1] + R[r, 2] * model[i, 2]
            p[r] = a[r] + xb[r]
        inv_z = 1.0 / p[2]
        for k in range(2):
            y = z[i, k] - (p[k] / p[2] * focal[k] + principal[k])
            j0 = focal[k] * inv_z
            j2 = -focal[k] * p[k] * inv_z**2
            row[0], row[1], row[2] = 0.0, 0.0, j2
            row[k] = j0
            # (R m_i) × row[:3]
            row[3] = a[1] * row[2] - a[2] * row[1]
            row[4] = a[2] * row[0] - a[0] * row[2]
            row[5] = a[0] * row[1] - a[1] * row[0]
            yWy += r_inv * y * y
            for u in range(6):
                wu = r_inv * row[u]
                bvec[u] += wu * y
                for v in range(6):
                    Lam[u, v] += wu * row[v]
    return yWy


@_jit
def _ekf_correct(xb, Pb, Lam, bvec, yWy):
    """The information-form update of ``PoseEKF._correct``; (False, NaN) if the solve is
    singular, else (True, NIS)."""
    A = np.empty((6, 6))
    rhs = np.empty((6, 13))
    for i in range(6):
        for j in range(6):
            s = 0.0
            for k in range(6):
                s += Lam[i, k] * Pb[k, j]
            A[i, j] = (1.0 if i == j else 0.0) + s
        for j in range(12):
            s = 0.0
            for k in range(6):
                s += Lam[i, k] * Pb[k, j]
            rhs[i, j] = s
        rhs[i, 12] = bvec[i]
    if not _solve(A, rhs):
        return False, np.nan
    delta = np.empty(12)
    for i in range(12):
        s = 0.0
        for k in range(6):
            s += Pb[i, k] * rhs[k, 12]
        delta[i] = s
    newP = np.empty((12, 12))
    for i in range(12):
        for j in range(12):
            s = 0.0
            for k in range(6):
                s += Pb[i, k] * rhs[k, j]
            newP[i, j] = Pb[i, j] - s
    _symmetrize(newP)
    Pb[:] = newP
    _boxplus(xb, delta, xb)
    nis = yWy
    for i in range(6):
        nis -= bvec[i] * delta[i]
    return True, nis


@_jit
def noise_terms(z, r0, k2, kz2, r_inv, scale_var):
    """1/r and σ_ε² per head b of z (B, N, d), ``pose.models``' face-size R: 2D (d = 2) r = r0 +
    k2 s², s² the mean |z_i − z̄|² of the visible rows; 3D r = r0 and σ_ε² = kz2 Z̄², Z̄ their mean
    depth; k2 = kz2 = 0 is the fixed R. (The same as ``RigidHeadModel.measurement_variances`` and
    ``common_scale_variance``, in one pass: numpy's version costs ≈ 30 µs a message.)"""
    d = z.shape[2]
    mean = np.empty(d)
    for b in range(z.shape[0]):
        count = 0
        mean[:] = 0.0
        for i in range(z.shape[1]):
            finite = True
            for c in range(d):
                finite = finite and np.isfinite(z[b, i, c])
            if finite:
                count += 1
                for c in range(d):
                    mean[c] += z[b, i, c]
        r_inv[b] = 1.0 / r0
        scale_var[b] = 0.0
        if count == 0:
            continue
        for c in range(d):
            mean[c] /= count
        if d == 3:
            scale_var[b] = kz2 * mean[2] * mean[2]
            continue
        s2 = 0.0
        for i in range(z.shape[1]):
            if np.isfinite(z[b, i, 0]) and np.isfinite(z[b, i, 1]):
                for c in range(d):
                    s2 += (z[b, i, c] - mean[c]) ** 2
        r_inv[b] = 1.0 / (r0 + k2 * s2 / count)
    return 0


@_jit
def _common_scale_3d(xb, z, model, r_inv, var, Lam, bvec, yWy):
    """The common scale error of ``RigidHead3DModel.information`` (R = r I + σ_ε² u uᵀ, u = z):
    Λ −= γ g gᵀ, b −= γ (uᵀWy) g, returns yᵀWy − γ (uᵀWy)², g = (Σ w z_i, Σ w a_i × z_i),
    γ = σ_ε² / (1 + σ_ε² uᵀWu)."""
    R = np.empty((3, 3))
    _rotation(xb[3:7], R)
    g = np.zeros(6)
    a = np.empty(3)
    uWu, uWy = 0.0, 0.0
    for i in range(model.shape[0]):
        if not (np.isfinite(z[i, 0]) and np.isfinite(z[i, 1]) and np.isfinite(z[i, 2])):
            continue
        for r in range(3):
            a[r] = R[r, 0] * model[i, 0] + R[r, 1] * model[i, 1] + R[r, 2] * model[i, 2]
        for r in range(3):
            u = z[i, r]
            g[r] += r_inv * u
            uWu += r_inv * u * u
            uWy += r_inv * u * (u - (a[r] + xb[r]))
        g[3] += r_inv * (a[1] * z[i, 2] - a[2] * z[i, 1])
        g[4] += r_inv * (a[2] * z[i, 0] - a[0] * z[i, 2])
        g[5] += r_inv * (a[0] * z[i, 1] - a[1] * z[i, 0])
    gamma = var / (1.0 + var * uWu)
    for r in range(6):
        bvec[r] -= gamma * uWy * g[r]
        for q in range(6):
            Lam[r, q] -= gamma * g[r] * g[q]
    return yWy - gamma * uWy * uWy


@_jit
def ekf_update_3d(x, P, z, model, r_inv, scale_var, active, nis):
    """``PoseEKF._correct`` for ``rigid_head_3d``, r_inv (B,) = 1/r and scale_var (B,) = σ_ε²
    per head (``pose.models``); NIS into ``nis`` (B,)."""
    Lam = np.empty((6, 6))
    bvec = np.empty(6)
    for b in range(x.shape[0]):
        if active[b]:
            yWy = _information_3d(x[b], z[b], model, r_inv[b], Lam, bvec)
            if scale_var[b] > 0.0:
                yWy = _common_scale_3d(x[b], z[b], model, r_inv[b], scale_var[b], Lam, bvec, yWy)
            ok, nis[b] = _ekf_correct(x[b], P[b], Lam, bvec, yWy)
            if not ok:
                return SINGULAR + b
    return 0


@_jit
def ekf_update_2d(x, P, z, model, focal, principal, r_inv, active, nis):
    """``PoseEKF._correct`` for ``rigid_head_2d``, r_inv (B,) = 1/r per head; NIS into ``nis``
    (B,)."""
    Lam = np.empty((6, 6))
    bvec = np.empty(6)
    for b in range(x.shape[0]):
        if active[b]:
            yWy = _information_2d(x[b], z[b], model, focal, principal, r_inv[b], Lam, bvec)
            ok, nis[b] = _ekf_correct(x[b], P[b], Lam, bvec, yWy)
            if not ok:
                return SINGULAR + b
    return 0


# -- outputs --------------------------------------------------------------------------------------
@_jit
def landmark_estimates(x, P, model, positions, variances):
    """p_i = R m_i + T and diag(J_i P J_iᵀ), J_i = [I, −[a_i]×], a_i = R m_i, per head:
    var_j = P_TT[j, j] − 2 r_j · P_Tθ[j, :] + r_j P_θθ r_jᵀ with r_j row j of [a_i]×."""
    R = np.empty((3, 3))
    r = np.empty((3, 3))
    for b in range(x.shape[0]):
        _rotation(x[b, 3:7], R)
        Pb = P[b]
        for i in range(model.shape[0]):
            m0, m1, m2 = model[i, 0], model[i, 1], model[i, 2]
            a0 = R[0, 0] * m0 + R[0, 1] * m1 + R[0, 2] * m2
            a1 = R[1, 0] * m0 + R[1, 1] * m1 + R[1, 2] * m2
            a2 = R[2, 0] * m0 + R[2, 1] * m1 + R[2, 2] * m2
            positions[b, i, 0] = a0 + x[b, 0]
            positions[b, i, 1] = a1 + x[b, 1]
            positions[b, i, 2] = a2 + x[b, 2]
            r[0, 0], r[0, 1], r[0, 2] = 0.0, -a2, a1
            r[1, 0], r[1, 1], r[1, 2] = a2, 0.0, -a0
            r[2, 0], r[2, 1], r[2, 2] = -a1, a0, 0.0
            for j in range(3):
                cross_term = 0.0
                quad = 0.0
                for k in range(3):
                    cross_term += r[j, k] * Pb[j, 3 + k]
                    for q in range(3):
                        quad += r[j, k] * Pb[3 + k, 3 + q] * r[j, q]
                variances[b, i, j] = Pb[j, j] - 2.0 * cross_term + quad
    return 0
