"""The rigid-head RANSAC option of the pose filters (``pose.ransac.enabled``,
``core.robust.ransac.RansacPoseGate``): accuracy against mislabelled landmarks, and cost per
message.

A synthetic head (user 1's face model, N = 54) moves along user 1 video 7's ground-truth pose;
measurements carry 1 mm (3D) or 1 px (2D) Gaussian noise, and from frame 10 on, 5 landmarks
(3, 17, 30, 44, 50; a detector's mislabelled points) are displaced by 30 mm (3D) or 40 px (2D)
along x. Per model, the pose EKF with and without the gate: median rotation error (deg) and
translation error (mm) over frames 20 onwards, over 5 noise seeds; then the best of 3 mean µs per
predict + update step.

Run with ``nice .venv/bin/python -m bench.filters.ransac_pose [--frames 150] [--hypotheses 64]``.
"""

import argparse
import time

import numpy as np

from face_filter.core.geometry.rigid_head import rotation_matrices
from face_filter.core.geometry.rotations import geodesic_distance_deg
from face_filter.core.pose.filters import make_pose_filter
from face_filter.core.pose.models import PoseFilterConfig, project
from face_filter.core.robust.ransac import RansacPoseGate
from face_filter.data.synthetic import CAMERA, synthetic_pose, synthetic_user_model
from face_filter.pipeline.head_pose import DEFAULT_RANSAC_THRESHOLD_M, DEFAULT_RANSAC_THRESHOLD_PX

DISPLACED = np.array([3, 17, 30, 44, 50])
THRESHOLD = {
    "rigid_head_3d": DEFAULT_RANSAC_THRESHOLD_M,
    "rigid_head_2d": DEFAULT_RANSAC_THRESHOLD_PX,
}


def sequence(model_name: str, frames: int, seed: int):
    """(face model m, rotations, positions m, measurements) of the corrupted synthetic stream."""
    model = synthetic_user_model(1) / 1000.0
    pose = synthetic_pose(1, 7, frames)
    R = rotation_matrices(pose[:, 3], pose[:, 4], pose[:, 5])
    T = pose[:, :3] / 1000.0
    points = np.einsum("kij,nj->kni", R, model) + T[:, None, :]
    two_d = model_name == "rigid_head_2d"
    truth = project(points, CAMERA.focal_length, CAMERA.principal_point) if two_d else points
    noise, jump = (1.0, 40.0) if two_d else (0.001, 0.03)
    rng = np.random.default_rng(seed)
    z = truth + rng.normal(scale=noise, size=truth.shape)
    z[10:, DISPLACED, 0] += jump
    return model, R, T, z


def run(model_name: str, gated: bool, model, z, hypotheses: int):
    config = PoseFilterConfig(model=model_name)
    filt = make_pose_filter("ekf", config, model, CAMERA)
    if gated:
        filt = RansacPoseGate(filt, THRESHOLD[model_name], hypotheses)
    rotations, positions = [], []
    filt.initialize(z[0])
    rotations.append(filt.rotation)
    positions.append(filt.position_m)
    for zk in z[1:]:
        filt.predict(1 / 30)
        filt.update(zk)
        rotations.append(filt.rotation)
        positions.append(filt.position_m)
    return np.array(rotations), np.array(positions)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--hypotheses", type=int, default=64)
    args = parser.parse_args()
    for model_name in ("rigid_head_3d", "rigid_head_2d"):
        for gated in (False, True):
            rot, trans = [], []
            for seed in range(5):
                model, R, T, z = sequence(model_name, args.frames, seed)
                Re, Te = run(model_name, gated, model, z, args.hypotheses)
                rot.append([geodesic_distance_deg(a, b) for a, b in zip(Re[20:], R[20:])])
                trans.append(1000 * np.linalg.norm(Te[20:] - T[20:], axis=1))
            best = np.inf
            for _ in range(3):
                started = time.perf_counter()
                run(model_name, gated, model, z, args.hypotheses)
                best = min(best, (time.perf_counter() - started) / len(z))
            name = f"{model_name} {'ransac' if gated else 'plain'}"
            print(
                f"{name:>20}: rotation {np.median(rot):.3f} deg, translation "
                f"{np.median(trans):.2f} mm (median, frames 20+, 5 seeds); "
                f"{best * 1e6:.0f} µs per message"
            )


if __name__ == "__main__":
    main()
