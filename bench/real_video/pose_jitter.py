"""Rotation jitter and lag of head_pose's filters against the per-frame fit, on real faces.

    .venv/bin/python -m bench.real_video.pose_jitter BAG... [--out out/pose_jitter.json]
        [-p NAME:=VALUE ...] [--filters ekf,ukf] [--models rigid_head_2d,rigid_head_3d]

Each BAG is a ``face-filter detect`` bag (upna54). For its face with the most detections
(``landmarks/measured_2d`` and ``landmarks/measured``, the bag's ``/camera/camera_info``) it runs
head_pose_node's step (``HeadPoseStep``, the ``real_faces`` profile's values under the ``-p``
overrides) and the project's per-frame baseline with the same face model and camera
(``core.pose.baselines``: Kabsch in 3D, Gauss–Newton PnP in 2D), and reports:

- **jitter ratio** = mean (Δ²φ̂)² / mean (Δ²φ)², φ_k = Log(R_k R_refᵀ) the rotation vector of
  frame k relative to the per-frame fit's first pose (rad; about the camera axes, so roll, pitch
  and yaw to first order), Δ²φ_k = φ_{k+1} − 2φ_k + φ_{k−1}, over the three components and every
  frame triple where both are finite; φ̂ the filter's, φ the per-frame fit's;
- **lag** = the shift (frames) maximising the mean correlation of φ̂(t + k) with φ(t)
  (``face_filter.tools.annotate_smoothing.pearson_lag_frames``, the landmarks' definition);
- **NIS/dof** = the mean over updated frames of yᵀS⁻¹y / (d · visible points), d = 2 (px) or 3
  (m): about 1 for a filter whose R and Q match what it sees.

The issue's target (#23, item 4): jitter ratio ≤ 0.25 at ≤ 1 frame of lag.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo

from bench.real_video.frontier import second_diff
from bench.real_video.real_face_pose_noise import main_face
from face_filter.core.geometry.rotations import log_matrix
from face_filter.core.pose.baselines import kabsch_pose, pnp_gauss_newton
from face_filter.io.bag import iter_bag_messages
from face_filter.io.pointcloud import PIXEL_FIELDS, cloud_to_points
from face_filter.io.pointcloud_cdr import parse_pointcloud2
from face_filter.pipeline.head_pose import HeadPoseStep, head_pose_settings, load_face_model
from face_filter.pipeline.hri import camera_from_info
from face_filter.pipeline.profiles import profile_values
from face_filter.tools.annotate_smoothing import pearson_lag_frames

#: model -> (topic suffix, point fields, degrees of freedom per landmark)
INPUT = {
    "rigid_head_2d": ("/landmarks/measured_2d", PIXEL_FIELDS, 2),
    "rigid_head_3d": ("/landmarks/measured", ("x", "y", "z"), 3),
}


def read_face(bag: Path) -> dict:
    """The main face's 2D and 3D clouds (parsed, one per frame) and the bag's camera."""
    topic_2d = main_face(bag)
    face = topic_2d.removesuffix("/landmarks/measured_2d")
    info = next(iter_bag_messages(bag, ["/camera/camera_info"]))
    clouds = {}
    for model, (suffix, _, _) in INPUT.items():
        clouds[model] = [
            parse_pointcloud2(m.data) for m in iter_bag_messages(bag, [face + suffix])
        ]
    return {
        "face": face,
        "clouds": clouds,
        "camera": camera_from_info(deserialize_message(info.data, CameraInfo)),
    }


def rotation_vectors(R: np.ndarray, R_ref: np.ndarray) -> np.ndarray:
    """φ_k = Log(R_k R_refᵀ), (T, 3) rad; NaN where R_k is."""
    ok = np.isfinite(R).all(axis=(1, 2))
    phi = np.full((R.shape[0], 3), np.nan)
    phi[ok] = log_matrix(R[ok] @ R_ref.T)
    return phi


def per_frame_fit(model: str, face_model_m: np.ndarray, z: np.ndarray, camera) -> np.ndarray:
    """The per-frame baseline's R (T, 3, 3) (NaN where fewer than 4 points are seen)."""
    R = np.full((z.shape[0], 3, 3), np.nan)
    seen = np.isfinite(z).all(axis=2).sum(axis=1) >= 4
    if model == "rigid_head_3d":
        R[seen], _ = kabsch_pose(face_model_m, z[seen])
    else:
        R[seen], _ = pnp_gauss_newton(
            face_model_m, z[seen], camera.focal_length, camera.principal_point
        )
    return R


def run_filter(face: dict, model: str, filter_type: str, overrides: dict) -> dict:
    """The filter's R per frame (NaN before initialisation), its NIS/dof and the face model."""
    _, fields, dof = INPUT[model]
    values = {
        **profile_values("real_faces", "head_pose"),
        **overrides,
        "model": model,
        "filter_type": filter_type,
    }
    settings = head_pose_settings(values)
    step = HeadPoseStep(settings, load_face_model(settings), face["camera"])
    clouds = face["clouds"][model]
    R = np.full((len(clouds), 3, 3), np.nan)
    z = np.full((len(clouds), settings.n_landmarks, dof), np.nan)
    nis_dof = []
    for k, cloud in enumerate(clouds):
        z[k] = cloud_to_points(cloud, fields)
        outcome = step.process(cloud).outcome
        tracker = step.landmark_tracker()
        if tracker is None or not tracker.filter.initialized:
            continue
        R[k] = tracker.filter.rotation
        visible = np.isfinite(z[k]).all(axis=1)
        if outcome is not None and outcome.nis is not None and visible.any():
            nis = np.asarray(outcome.nis, dtype=float).ravel()
            if np.isfinite(nis).all():
                nis_dof.append(float(nis.sum()) / (dof * visible.sum()))
    return {
        "R": R,
        "z": z,
        "face_model_m": step.landmark_tracker().filter.face_model_m,
        "nis_per_dof": float(np.mean(nis_dof)) if nis_dof else float("nan"),
    }


def score(filtered_R: np.ndarray, fit_R: np.ndarray) -> dict:
    """Jitter ratio and lag (module docstring) of the filter's rotations against the fit's."""
    ref = fit_R[np.isfinite(fit_R).all(axis=(1, 2))][0]
    phi_hat, phi = rotation_vectors(filtered_R, ref), rotation_vectors(fit_R, ref)
    phi_hat = np.where(np.isfinite(phi), phi_hat, np.nan)
    dh, d = second_diff(phi_hat), second_diff(phi)
    ok = np.isfinite(dh) & np.isfinite(d)
    return {
        "jitter_ratio": float(np.mean(dh[ok] ** 2) / np.mean(d[ok] ** 2)),
        "lag_frames": pearson_lag_frames(phi_hat, phi),
        "fit_jitter_deg2": float(np.mean(d[ok] ** 2) * np.degrees(1) ** 2),
    }


def measure(face: dict, model: str, filter_type: str, overrides: dict) -> dict:
    run = run_filter(face, model, filter_type, overrides)
    fit_R = per_frame_fit(model, run["face_model_m"], run["z"], face["camera"])
    return {**score(run["R"], fit_R), "nis_per_dof": run["nis_per_dof"]}


def parse_overrides(rules: list[str]) -> dict:
    out = {}
    for rule in rules:
        name, _, text = rule.partition(":=")
        try:
            out[name] = json.loads(text)
        except json.JSONDecodeError:
            out[name] = text
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("bags", nargs="+", type=Path)
    p.add_argument("--out", type=Path, default=Path("out/pose_jitter.json"))
    p.add_argument("-p", dest="param", action="append", default=[], metavar="NAME:=VALUE")
    p.add_argument("--filters", default="ekf,ukf")
    p.add_argument("--models", default="rigid_head_2d,rigid_head_3d")
    args = p.parse_args(argv)
    overrides = parse_overrides(args.param)
    results: dict = {"overrides": overrides, "clips": {}}
    print("| clip | model | filter | jitter ratio | lag frames | NIS/dof |")
    print("|---|---|---|---|---|---|")
    for bag in args.bags:
        face = read_face(bag)
        entry = results["clips"][bag.name] = {"face": face["face"], "runs": {}}
        for model in args.models.split(","):
            for filter_type in args.filters.split(","):
                r = measure(face, model, filter_type, overrides)
                entry["runs"][f"{model}/{filter_type}"] = r
                print(
                    f"| {bag.name} | {model} | {filter_type} | {r['jitter_ratio']:.4f} | "
                    f"{r['lag_frames']:.2f} | {r['nis_per_dof']:.3f} |",
                    flush=True,
                )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
