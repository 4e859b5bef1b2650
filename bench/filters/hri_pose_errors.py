"""ROS4HRI input, offline: the rotation and sellion errors of head_pose_node's filter against a
detector-style per-frame PnP, on the synthetic database's poses with the 70-point mean face.

Per user/video (free-motion videos 7–9 of users 1–3, 300 frames at 30 fps) the 70 points are
projected through the database's camera, Gaussian pixel noise of ``--pixel-noise`` px is added
(seed 0) and either all 70 points or YuNet's five (pupils, nose tip, mouth corners) are kept.
Per-frame PnP: ``pnp_gauss_newton`` on that frame alone, started from the previous frame's
solution (hri_face_detect runs solvePnP per frame). Filter: the node's own step
(``HeadPoseStep``, ``hri.input`` settings: EKF, rigid_head_2d, defaults). Errors: geodesic angle
of R (deg) and the distance of the REP-155 origin (the sellion) from the truth (mm), over frames
15 and later (the filter has converged).

    .venv/bin/python -m bench.filters.hri_pose_errors --pixel-noise 1.0
"""

from __future__ import annotations

import argparse

import numpy as np

from face_filter.core.geometry.rigid_head import rotation_matrices
from face_filter.core.geometry.rotations import geodesic_distance_deg
from face_filter.core.pose.baselines import pnp_gauss_newton
from face_filter.data.face_model_70 import SELLION, mean_face_model_70
from face_filter.data.synthetic import CAMERA, synthetic_pose
from face_filter.pipeline.head_pose import HeadPoseStep, head_pose_settings

YUNET = (68, 69, 30, 48, 54)
SETTLE = 15


def run(user: int, video: int, points, noise_px: float, rng) -> dict[str, np.ndarray]:
    model_m = mean_face_model_70() / 1000.0
    pose = synthetic_pose(user, video)
    R_true = rotation_matrices(pose[:, 3], pose[:, 4], pose[:, 5])
    T_true = pose[:, :3] / 1000.0
    p = np.einsum("kij,nj->kni", R_true, model_m) + T_true[:, None]
    px = p[..., :2] / p[..., 2:] * CAMERA.focal_length + CAMERA.principal_point
    px = px + rng.normal(scale=noise_px, size=px.shape)
    hidden = np.setdiff1d(np.arange(70), points)
    px[:, hidden] = np.nan
    settings = head_pose_settings({"model": "rigid_head_2d", "hri.input": True})
    step = HeadPoseStep(settings, model_m, CAMERA, "face_x", face_id="x")
    sellion = model_m[SELLION]
    out = {k: [] for k in ("pnp_deg", "pnp_mm", "filter_deg", "filter_mm")}
    previous = None
    for k in range(len(pose)):
        R, T = pnp_gauss_newton(
            model_m, px[k], CAMERA.focal_length, CAMERA.principal_point, initial=previous
        )
        previous = (R, T)
        step.tracker.process(px[k], 1_000_000_000 + k * 33_333_333)
        f = step.tracker.filter
        if k < SETTLE:
            continue
        true_origin = R_true[k] @ sellion + T_true[k]
        out["pnp_deg"].append(float(geodesic_distance_deg(R, R_true[k])))
        out["pnp_mm"].append(1000 * float(np.linalg.norm(R @ sellion + T - true_origin)))
        out["filter_deg"].append(float(geodesic_distance_deg(f.rotation, R_true[k])))
        out["filter_mm"].append(
            1000 * float(np.linalg.norm(f.rotation @ sellion + f.position_m - true_origin))
        )
    return {k: np.array(v) for k, v in out.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pixel-noise", type=float, default=1.0, help="px (Gaussian std)")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    print(f"pixel noise {args.pixel_noise} px; mean (p95) over users 1-3, videos 7-9")
    print("points | PnP rot deg | filter rot deg | PnP origin mm | filter origin mm")
    for name, points in (("70", tuple(range(70))), ("5 (YuNet)", YUNET)):
        runs = [run(u, 6 + u, points, args.pixel_noise, rng) for u in (1, 2, 3)]
        cat = {k: np.concatenate([r[k] for r in runs]) for k in runs[0]}
        cells = [
            f"{cat[k].mean():.2f} ({np.percentile(cat[k], 95):.2f})"
            for k in ("pnp_deg", "filter_deg", "pnp_mm", "filter_mm")
        ]
        print(f"{name} | " + " | ".join(cells))


if __name__ == "__main__":
    main()
