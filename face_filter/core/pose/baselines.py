"""Per-frame head pose with no filtering: Umeyama/Kabsch (3D), Gauss–Newton PnP (2D), and the face
model estimated from a few frames by generalized Procrustes. Vectorised over leading (frame) axes;
NaN landmarks are left out (weight 0). Poses follow ``pose.models``: p_i = R m_i + T.
"""

from __future__ import annotations

import numpy as np

from face_filter.core.geometry.rotations import exp_rotvec
from face_filter.core.pose.models import camera_landmarks_m, project, projected_pose_jacobian

PNP_ITERATIONS = 20
#: PnP stops once no pose moves by more than this (m or rad) in an iteration.
PNP_STEP_TOL = 1e-10
PROCRUSTES_ITERATIONS = 5


def umeyama(
    src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None, with_scale: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares similarity dst_i ≈ s R src_i + t (Umeyama, IEEE TPAMI 13(4), 1991).

    With weights w_i (0 = ignore): μ_s, μ_d the weighted means, Σ = Σ_i w_i (d_i − μ_d)(s_i −
    μ_s)ᵀ/Σw, U D Vᵀ = svd(Σ), E = diag(1, 1, det(U V)), R = U E Vᵀ, s = tr(D E)/σ_s² (σ_s² the
    weighted variance of src; s = 1 without ``with_scale``, i.e. Kabsch), t = μ_d − s R μ_s. src,
    dst (..., N, 3); returns R (..., 3, 3), t (..., 3), s (...). Fewer than 3 weighted points give
    NaN.
    """
    src, dst = np.asarray(src, dtype=float), np.asarray(dst, dtype=float)
    w = (
        np.ones(np.broadcast_shapes(src.shape, dst.shape)[:-1])
        if weights is None
        else np.asarray(weights, dtype=float)
    )
    src, dst = np.where(w[..., None] > 0, src, 0.0), np.where(w[..., None] > 0, dst, 0.0)
    total = w.sum(axis=-1)
    mu_s = np.einsum("...n,...nd->...d", w, src) / total[..., None]
    mu_d = np.einsum("...n,...nd->...d", w, dst) / total[..., None]
    cs, cd = src - mu_s[..., None, :], dst - mu_d[..., None, :]
    sigma = np.einsum("...n,...ni,...nj->...ij", w, cd, cs) / total[..., None, None]
    U, D, Vt = np.linalg.svd(sigma)
    E = np.ones(D.shape)
    E[..., 2] = np.sign(np.linalg.det(U @ Vt))
    R = (U * E[..., None, :]) @ Vt
    var_s = np.einsum("...n,...nd->...", w, cs**2) / total
    scale = np.sum(D * E, axis=-1) / var_s if with_scale else np.ones(total.shape)
    t = mu_d - scale[..., None] * np.einsum("...ij,...j->...i", R, mu_s)
    few = (w > 0).sum(axis=-1) < 3
    return (
        np.where(few[..., None, None], np.nan, R),
        np.where(few[..., None], np.nan, t),
        np.where(few, np.nan, scale),
    )


def kabsch_pose(
    face_model_m: np.ndarray, landmarks_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame 3D baseline: R, T minimising Σ_i |z_i − (R m_i + T)|² over the landmarks visible
    in both. face_model (..., N, 3), landmarks (..., N, 3) m, NaN = occluded → R (..., 3, 3), T
    (..., 3)."""
    visible = np.all(np.isfinite(landmarks_m), axis=-1) & np.all(
        np.isfinite(face_model_m), axis=-1
    )
    R, T, _ = umeyama(face_model_m, landmarks_m, visible.astype(float))
    return R, T


def _normalized(pixels_px: np.ndarray, focal_length_px, principal_point_px) -> np.ndarray:
    """Image coordinates on the z = 1 plane: ((u − c_x)/f_x, (v − c_y)/f_y)."""
    return (pixels_px - np.asarray(principal_point_px, dtype=float)) / np.asarray(
        focal_length_px, dtype=float
    )


def weak_perspective_pose(
    face_model_m: np.ndarray, pixels_px: np.ndarray, focal_length_px, principal_point_px
) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form start for PnP under scaled orthography: x̃_i − x̄ ≈ s R_{12} (m_i − m̄).

    A = s R_{12} (2×3) by weighted least squares over the visible landmarks, then U Σ Vᵀ = svd(A),
    s = (σ_1 + σ_2)/2, rows r_1, r_2 of U [I_2 0] Vᵀ, r_3 = r_1 × r_2; depth of the model centroid
    1/s, so T = (x̄/s, ȳ/s, 1/s) − R m̄. Coplanar landmarks leave the 3 × 3 normal equations
    singular: then A is their least-norm solution (the start is rough, PnP refines it). Returns
    R (..., 3, 3), T (..., 3).
    """
    xy = _normalized(pixels_px, focal_length_px, principal_point_px)
    w = np.all(np.isfinite(xy), axis=-1).astype(float)
    xy, model = (
        np.where(w[..., None] > 0, xy, 0.0),
        np.broadcast_to(face_model_m, xy.shape[:-1] + (3,)),
    )
    total = w.sum(axis=-1)[..., None]
    m_bar = np.einsum("...n,...nd->...d", w, model) / total
    xy_bar = np.einsum("...n,...nd->...d", w, xy) / total
    cm, cxy = model - m_bar[..., None, :], xy - xy_bar[..., None, :]
    normal = np.einsum("...n,...ni,...nj->...ij", w, cm, cm)
    rhs = np.einsum("...n,...ni,...na->...ia", w, cm, cxy)
    try:
        solution = np.linalg.solve(normal, rhs)
    except np.linalg.LinAlgError:  # coplanar landmarks (a RANSAC minimal set): least norm
        solution = np.linalg.pinv(normal) @ rhs
    A = np.swapaxes(solution, -1, -2)  # (..., 2, 3)
    U, S, Vt = np.linalg.svd(A, full_matrices=False)
    rows = U @ Vt
    R = np.concatenate([rows, np.cross(rows[..., 0, :], rows[..., 1, :])[..., None, :]], axis=-2)
    scale = S.mean(axis=-1)
    centroid = np.concatenate([xy_bar, np.ones(scale.shape + (1,))], axis=-1) / scale[..., None]
    return R, centroid - np.einsum("...ij,...j->...i", R, m_bar)


def reprojection_residual(
    R: np.ndarray,
    T: np.ndarray,
    face_model_m: np.ndarray,
    pixels_px: np.ndarray,
    focal_length_px,
    principal_point_px,
) -> np.ndarray:
    """z_i − π(R m_i + T) (px), 0 where z is NaN; (..., N, 2)."""
    predicted = project(
        camera_landmarks_m(R, T, face_model_m),
        np.asarray(focal_length_px, dtype=float),
        np.asarray(principal_point_px, dtype=float),
    )
    residual = pixels_px - predicted
    return np.where(np.isfinite(residual), residual, 0.0)


def pnp_gauss_newton(
    face_model_m: np.ndarray,
    pixels_px: np.ndarray,
    focal_length_px,
    principal_point_px,
    initial: tuple[np.ndarray, np.ndarray] | None = None,
    iterations: int = PNP_ITERATIONS,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame 2D baseline: R, T minimising Σ_i |z_i − π(R m_i + T)|² (px²) over visible
    landmarks.

    Levenberg–Marquardt on the pose error (δT, δθ), R ← Exp(δθ) R, with the analytic Jacobian of
    ``pose.models.RigidHead2DModel``: (JᵀJ + μ diag(JᵀJ)) δ = Jᵀ r; a step is kept where it lowers
    the cost (μ ← μ/3), else μ ← 4μ. Starts from ``initial`` or ``weak_perspective_pose``; stops
    after ``iterations`` or once no step exceeds ``PNP_STEP_TOL``.
    pixels (..., N, 2), NaN = occluded; returns R (..., 3, 3), T (..., 3).
    """
    f = np.asarray(focal_length_px, dtype=float)
    args = (face_model_m, pixels_px, f, principal_point_px)
    R, T = initial if initial is not None else weak_perspective_pose(*args)
    visible = np.all(np.isfinite(pixels_px), axis=-1)
    cost = np.sum(reprojection_residual(R, T, *args) ** 2, axis=(-1, -2))
    mu = np.full(cost.shape, 1e-3)
    for _ in range(iterations):
        J = projected_pose_jacobian(R, T, face_model_m, f)  # (..., N, 2, 6)
        J = np.where(visible[..., None, None], J, 0.0).reshape(J.shape[:-3] + (-1, 6))
        r = reprojection_residual(R, T, *args).reshape(J.shape[:-1])
        JtJ = np.swapaxes(J, -1, -2) @ J
        damped = JtJ + mu[..., None, None] * (
            np.diagonal(JtJ, axis1=-2, axis2=-1)[..., None, :] * np.eye(6)
        )
        delta = np.linalg.solve(damped, np.einsum("...mi,...m->...i", J, r)[..., None])[..., 0]
        R_new, T_new = exp_rotvec(delta[..., 3:]) @ R, T + delta[..., :3]
        cost_new = np.sum(reprojection_residual(R_new, T_new, *args) ** 2, axis=(-1, -2))
        better = cost_new < cost
        R, T = np.where(better[..., None, None], R_new, R), np.where(better[..., None], T_new, T)
        cost, mu = np.where(better, cost_new, cost), np.where(better, mu / 3.0, mu * 4.0)
        if np.max(np.abs(np.where(better[..., None], delta, 0.0)), initial=0.0) < PNP_STEP_TOL:
            break
    return R, T


def estimate_face_model(
    landmarks_m: np.ndarray, iterations: int = PROCRUSTES_ITERATIONS
) -> np.ndarray:
    """A face model from K frames of measured 3D landmarks (..., K, N, 3), by generalized
    Procrustes.

    m⁰ = frame 0 minus its centroid; then repeat: align every frame to m (Kabsch, z_k ≈ R_k m +
    T_k), m ← mean_k R_kᵀ (z_k − T_k), centred. The model lives in frame 0's orientation with its
    origin at the landmarks' centroid (a gauge, fixed by the evaluation: ``research.pose``); NaN
    landmarks are left out of every fit and mean. Returns (..., N, 3) m.
    """
    z = np.asarray(landmarks_m, dtype=float)
    first = z[..., 0, :, :]
    model = first - np.nanmean(first, axis=-2, keepdims=True)
    for _ in range(iterations):
        R, T = kabsch_pose(model[..., None, :, :], z)
        in_model = np.einsum("...ji,...nj->...ni", R, z - T[..., None, :])  # R_kᵀ (z_k − T_k)
        model = np.nanmean(in_model, axis=-3)
        model = model - np.nanmean(model, axis=-2, keepdims=True)
    return model
