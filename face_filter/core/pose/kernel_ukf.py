"""The UKF's compiled steps (numba): ``pose.filters.PoseUKF``'s predict and update one head at a
time, in place; layout, failure codes and equations in ``pose.kernel``, whose helpers these use.
"""

from __future__ import annotations

import numpy as np

from face_filter.core.pose.kernel import (
    CHOLESKY_FAILED,
    KARCHER_ITERATIONS,
    KARCHER_TOL_RAD,
    SINGULAR,
    _add_process_noise,
    _boxplus,
    _cholesky,
    _exp_quat,
    _jit,
    _log_quat,
    _normalize4,
    _propagate,
    _quat_mul,
    _rotation,
    _solve,
    _symmetrize,
)


# -- UKF ------------------------------------------------------------------------------------------
@_jit
def _sigma_deviations(Pb, spread, D):
    """D (2n+1, 12) = [0, +L_k, −L_k], L Lᵀ = spread·P; False if P is not positive definite."""
    L = np.empty((12, 12))
    if not _cholesky(spread * Pb, L):
        return False
    D[0, :] = 0.0
    for k in range(12):
        for j in range(12):
            D[1 + k, j] = L[j, k]
            D[13 + k, j] = -L[j, k]
    return True


@_jit
def _karcher(quats, Wm, mean, residuals):
    """``geometry.rotations.weighted_quat_mean_and_residuals`` of one head from q_0 (same stopping
    rule)."""
    K = quats.shape[0]
    mean[:] = quats[0]
    conj = np.empty(4)
    rel = np.empty(4)
    e = np.empty(4)
    newmean = np.empty(4)
    step = np.empty(3)
    previous = np.inf
    for it in range(KARCHER_ITERATIONS + 1):
        conj[0], conj[1], conj[2], conj[3] = mean[0], -mean[1], -mean[2], -mean[3]
        for k in range(K):
            _quat_mul(quats[k], conj, rel)
            _log_quat(rel, residuals[k])
        if it == KARCHER_ITERATIONS:
            return
        step[:] = 0.0
        for k in range(K):
            for j in range(3):
                step[j] += Wm[k] * residuals[k, j]
        size = max(abs(step[0]), abs(step[1]), abs(step[2]))
        if size < KARCHER_TOL_RAD or size >= previous:
            return
        _exp_quat(step[0], step[1], step[2], e)
        _quat_mul(e, mean, newmean)
        _normalize4(newmean)
        mean[:] = newmean
        previous = size


@_jit
def ukf_predict(x, P, dt, var_a, var_alpha, Wm, Wc, spread, active):
    """``PoseUKF.predict``: sigma points of (x, P) through f, their mean and covariance + Q."""
    K = Wm.shape[0]
    D = np.empty((K, 12))
    S = np.empty((K, 13))
    quats = np.empty((K, 4))
    dev = np.empty((K, 12))
    for b in range(x.shape[0]):
        if not active[b]:
            continue
        if not _sigma_deviations(P[b], spread, D):
            return CHOLESKY_FAILED + b
        for k in range(K):
            _boxplus(x[b], D[k], S[k])
            _propagate(S[k], dt, S[k])
            quats[k] = S[k, 3:7]
        mean = np.empty(4)
        _karcher(quats, Wm, mean, dev[:, 3:6])
        xb = x[b]
        for j in (0, 1, 2, 7, 8, 9, 10, 11, 12):
            s = 0.0
            for k in range(1, K):
                s += Wm[k] * (S[k, j] - S[0, j])
            xb[j] = S[0, j] + s
        xb[3:7] = mean
        for k in range(K):
            for j in range(3):
                dev[k, j] = S[k, j] - xb[j]
                dev[k, 6 + j] = S[k, 7 + j] - xb[7 + j]
                dev[k, 9 + j] = S[k, 10 + j] - xb[10 + j]
        Pb = P[b]
        for i in range(12):
            for j in range(12):
                s = 0.0
                for k in range(K):
                    s += Wc[k] * dev[k, i] * dev[k, j]
                Pb[i, j] = s
        _add_process_noise(Pb, dt, var_a, var_alpha)
        _symmetrize(Pb)
    return 0


@_jit
def _ukf_correct(xb, Pb, D, G, g, yWy, Wc):
    """The Woodbury update of ``PoseUKF._correct`` from G, g (module docstring); (False, NaN) if
    the (2n+1)-square solve is singular, else (True, NIS)."""
    K = Wc.shape[0]
    inner = np.empty((K, K))
    rhs = np.empty((K, 13))
    for k in range(K):
        for ll in range(K):
            inner[k, ll] = (1.0 if k == ll else 0.0) + G[k, ll] * Wc[ll]
        rhs[k, 0] = g[k]
        for j in range(12):
            s = 0.0
            for ll in range(K):
                s += G[k, ll] * Wc[ll] * D[ll, j]
            rhs[k, 1 + j] = s
    GCD = rhs[:, 1:].copy()
    if not _solve(inner, rhs):
        return False, np.nan
    # u = g − G C X₀, H = G C D − G C X₁
    u = np.empty(K)
    H = np.empty((K, 12))
    nis = yWy
    for k in range(K):
        s = 0.0
        for ll in range(K):
            s += G[k, ll] * Wc[ll] * rhs[ll, 0]
        u[k] = g[k] - s
        nis -= g[k] * Wc[k] * rhs[k, 0]
        for j in range(12):
            s = 0.0
            for ll in range(K):
                s += G[k, ll] * Wc[ll] * rhs[ll, 1 + j]
            H[k, j] = GCD[k, j] - s
    delta = np.zeros(12)
    newP = Pb.copy()
    for k in range(K):
        ck = Wc[k]
        for i in range(12):
            cd = ck * D[k, i]
            delta[i] += cd * u[k]
            for j in range(12):
                newP[i, j] -= cd * H[k, j]
    _symmetrize(newP)
    Pb[:] = newP
    _boxplus(xb, delta, xb)
    return True, nis


@_jit
def _with_common_scale(G, g, D, Wc, Rk, S, zb, model, r_inv, var):
    """G, g, D, Wc of ``_ukf_correct`` with one more row, u = z with weight σ_ε² and no sigma
    deviation (``PoseUKF._innovation_factors``): G_ku = tr(A_kᵀ Σ w z mᵀ) + t_k · Σ w z,
    G_uu = Σ w |z|², g_u = Σ w z · y (y = z − ẑ, ẑ_i = z_i − … from g's moments below); Rk and
    S[:, :3] hold A_k and t_k."""
    K = Wc.shape[0]
    Zm = np.zeros((3, 3))
    zs = np.zeros(3)
    uWu = 0.0
    for i in range(model.shape[0]):
        if not (np.isfinite(zb[i, 0]) and np.isfinite(zb[i, 1]) and np.isfinite(zb[i, 2])):
            continue
        for r in range(3):
            wz = r_inv * zb[i, r]
            zs[r] += wz
            uWu += wz * zb[i, r]
            for q in range(3):
                Zm[r, q] += wz * model[i, q]
    Ga = np.zeros((K + 1, K + 1))
    ga = np.empty(K + 1)
    Da = np.zeros((K + 1, 12))
    Wca = np.empty(K + 1)
    Ga[:K, :K] = G
    ga[:K] = g
    Da[:K] = D
    Wca[:K] = Wc
    for k in range(K):
        s = 0.0
        for r in range(3):
            s += S[k, r] * zs[r]
            for q in range(3):
                s += Rk[k, r, q] * Zm[r, q]
        Ga[k, K] = s
        Ga[K, k] = s
    Ga[K, K] = uWu
    Wca[K] = var
    return Ga, ga, Da, Wca


@_jit
def ukf_update_3d(x, P, z, model, r_inv_b, scale_var, Wm, Wc, spread, active, nis):
    """``PoseUKF._correct`` for ``rigid_head_3d``, G and g from moments (module docstring);
    r_inv_b (B,) = 1/r and scale_var (B,) = σ_ε² per head (``pose.models``)."""
    K = Wm.shape[0]
    N = model.shape[0]
    D = np.empty((K, 12))
    S = np.empty((K, 13))
    Rk = np.empty((K, 3, 3))
    G = np.empty((K, K))
    g = np.empty(K)
    AM = np.empty((K, 3, 3))
    Ac = np.empty((K, 3))
    for b in range(x.shape[0]):
        if not active[b]:
            continue
        if not _sigma_deviations(P[b], spread, D):
            return CHOLESKY_FAILED + b
        r_inv = r_inv_b[b]
        uWy = 0.0
        for k in range(K):
            _boxplus(x[b], D[k], S[k])
            _rotation(S[k, 3:7], Rk[k])
        # R̄, T̄: the centred means of the sigma points' R and T (ẑ_i = R̄ m_i + T̄)
        Rbar = Rk[0].copy()
        Tbar = S[0, 0:3].copy()
        for r in range(3):
            for q in range(3):
                s = 0.0
                for k in range(1, K):
                    s += Wm[k] * (Rk[k, r, q] - Rk[0, r, q])
                Rbar[r, q] += s
            s = 0.0
            for k in range(1, K):
                s += Wm[k] * (S[k, r] - S[0, r])
            Tbar[r] += s
        # moments of the visible landmarks and of the innovation y_i = z_i − ẑ_i
        M = np.zeros((3, 3))
        c = np.zeros(3)
        Y = np.zeros((3, 3))  # Σ w y mᵀ
        ys = np.zeros(3)
        sw, yWy = 0.0, 0.0
        zb = z[b]
        for i in range(N):
            if not (np.isfinite(zb[i, 0]) and np.isfinite(zb[i, 1]) and np.isfinite(zb[i, 2])):
                continue
            m0, m1, m2 = model[i, 0], model[i, 1], model[i, 2]
            sw += r_inv
            for r in range(3):
                yr = zb[i, r] - (Rbar[r, 0] * m0 + Rbar[r, 1] * m1 + Rbar[r, 2] * m2 + Tbar[r])
                wy = r_inv * yr
                ys[r] += wy
                yWy += wy * yr
                uWy += wy * zb[i, r]
                Y[r, 0] += wy * m0
                Y[r, 1] += wy * m1
                Y[r, 2] += wy * m2
            c[0] += r_inv * m0
            c[1] += r_inv * m1
            c[2] += r_inv * m2
            for r in range(3):
                wm = r_inv * model[i, r]
                M[r, 0] += wm * m0
                M[r, 1] += wm * m1
                M[r, 2] += wm * m2
        # A_k = R_k − R̄, t_k = T_k − T̄ (kept in Rk and S[:, :3])
        for k in range(K):
            for r in range(3):
                S[k, r] -= Tbar[r]
                for q in range(3):
                    Rk[k, r, q] -= Rbar[r, q]
            for r in range(3):
                Ac[k, r] = Rk[k, r, 0] * c[0] + Rk[k, r, 1] * c[1] + Rk[k, r, 2] * c[2]
                for q in range(3):
                    AM[k, r, q] = (
                        Rk[k, r, 0] * M[0, q] + Rk[k, r, 1] * M[1, q] + Rk[k, r, 2] * M[2, q]
                    )
            s = 0.0
            for r in range(3):
                s += S[k, r] * ys[r]
                for q in range(3):
                    s += Rk[k, r, q] * Y[r, q]
            g[k] = s
        for k in range(K):
            for ll in range(k, K):
                s = 0.0
                for r in range(3):
                    s += Ac[k, r] * S[ll, r] + Ac[ll, r] * S[k, r] + sw * S[k, r] * S[ll, r]
                    for q in range(3):
                        s += Rk[k, r, q] * AM[ll, r, q]
                G[k, ll] = s
                G[ll, k] = s
        if scale_var[b] > 0.0:
            Ga, ga, Da, Wca = _with_common_scale(
                G, g, D, Wc, Rk, S, zb, model, r_inv, scale_var[b]
            )
            ga[K] = uWy
            ok, nis[b] = _ukf_correct(x[b], P[b], Da, Ga, ga, yWy, Wca)
        else:
            ok, nis[b] = _ukf_correct(x[b], P[b], D, G, g, yWy, Wc)
        if not ok:
            return SINGULAR + b
    return 0


@_jit
def ukf_update_2d(x, P, z, model, focal, principal, r_inv_b, Wm, Wc, spread, active, nis):
    """``PoseUKF._correct`` for ``rigid_head_2d``: Zc of the projected sigma points on the
    visible rows, G = Zc W Zcᵀ and g = Zc W y by matrix products (BLAS); r_inv_b (B,) = 1/r
    per head."""
    K = Wm.shape[0]
    N = model.shape[0]
    D = np.empty((K, 12))
    S = np.empty((K, 13))
    R = np.empty((3, 3))
    Z = np.empty((K, 2 * N))
    for b in range(x.shape[0]):
        if not active[b]:
            continue
        if not _sigma_deviations(P[b], spread, D):
            return CHOLESKY_FAILED + b
        r_inv = r_inv_b[b]
        for k in range(K):
            _boxplus(x[b], D[k], S[k])
            _rotation(S[k, 3:7], R)
            for i in range(N):
                m0, m1, m2 = model[i, 0], model[i, 1], model[i, 2]
                p0 = R[0, 0] * m0 + R[0, 1] * m1 + R[0, 2] * m2 + S[k, 0]
                p1 = R[1, 0] * m0 + R[1, 1] * m1 + R[1, 2] * m2 + S[k, 1]
                p2 = R[2, 0] * m0 + R[2, 1] * m1 + R[2, 2] * m2 + S[k, 2]
                Z[k, 2 * i] = p0 / p2 * focal[0] + principal[0]
                Z[k, 2 * i + 1] = p1 / p2 * focal[1] + principal[1]
        # ẑ = Z_0 + Σ_{k≥1} W_k (Z_k − Z_0), summed row by row (contiguous)
        acc = np.zeros(2 * N)
        for k in range(1, K):
            wk = Wm[k]
            for j in range(2 * N):
                acc[j] += wk * (Z[k, j] - Z[0, j])
        # Zc and y on the visible rows only (an occluded row has weight 0: it adds nothing)
        zb = z[b]
        visible = 0
        for i in range(N):
            if np.isfinite(zb[i, 0]) and np.isfinite(zb[i, 1]):
                visible += 1
        Zv = np.empty((K, 2 * visible))
        yv = np.empty(2 * visible)
        yWy = 0.0
        col = 0
        for i in range(N):
            if not (np.isfinite(zb[i, 0]) and np.isfinite(zb[i, 1])):
                continue
            for c in range(2):
                j = 2 * i + c
                zhat = Z[0, j] + acc[j]
                yv[col] = zb[i, c] - zhat
                yWy += r_inv * yv[col] * yv[col]
                for k in range(K):
                    Zv[k, col] = Z[k, j] - zhat
                col += 1
        # W = r⁻¹ I on the visible rows: G = r⁻¹ Zc Zcᵀ, g = r⁻¹ Zc y
        G = (Zv @ Zv.T) * r_inv
        g = (Zv @ yv) * r_inv
        ok, nis[b] = _ukf_correct(x[b], P[b], D, G, g, yWy, Wc)
        if not ok:
            return SINGULAR + b
    return 0
