"""Measurements behind docs/results/POSE.md beyond the experiment's own sweep:
`.venv/bin/python -m bench.reproduction.pose_study OUT.json` (about 10 minutes on the 2-core
machine).

1. tuning: σ_a, σ_α of the constant-velocity model on the held-out users 9–10 (EKF, 30 fps,
   σ = 1 mm / 1 px, 2 realizations), which chose the defaults of ``PoseFilterConfig``;
2. speed: µs per predict + update of one head (the node's case) for the fast EKF and UKF and
   filterpy's UKF, and of the per-frame baselines on one frame; best of 3 repeats, since other
   processes share the cores;
3. the UKF's α: UKF − EKF rotation error at α = 1e-3, 0.1, 1 where the sweep's gap is largest
   (5 fps, largest σ), users 1–8, 2 realizations (rotation and translation);
4. where the gap comes from: UKF − EKF at 5 fps on frame 1 (the first update after
   initialisation), on frames 3 on, and with a 10× tighter prior on the initial velocities; and
   with only 6 landmarks visible (eye corners, nose tip, nasion, mouth corners; all others NaN).
"""

import itertools
import json
import sys
import time
from dataclasses import replace

import numpy as np

from face_filter.core.geometry.rotations import geodesic_distance_deg
from face_filter.core.pose.filters import make_pose_filter
from face_filter.core.tracker import frame_stamps_ns
from face_filter.data.sequence import open_database
from face_filter.research.pose import (
    default_pose_setup,
    load_user_groups,
    measure_step_us,
    run_pose_filter,
    simulate_measurements,
)

DB = open_database()
CAMERA = DB.camera()
#: 0-based: exocanthia 11 and 23, pronasale 30, cheilia 38 and 42 (1-based), nasion 27.
SPARSE_LANDMARKS = [10, 22, 29, 37, 41, 26]


def pose_errors(
    case: str,
    users,
    config_changes: dict,
    fps: float,
    noise_std: float,
    realizations: int,
    kinds=("ekf", "ukf"),
    visible: list[int] | None = None,
) -> dict:
    """Per-frame rotation (deg) and translation (mm) errors of each filter, arrays (groups, V, R,
    T)."""
    setup = default_pose_setup(case, noise_std=noise_std)
    setup = replace(setup, filter_config=setup.filter_config.with_changes(**config_changes))
    config = setup.config_for(noise_std)
    step = int(round(30.0 / fps))
    out = {(metric, k): [] for metric in ("rot", "trans") for k in kinds}
    for user in users:
        for data in load_user_groups(DB, user, None):
            z = simulate_measurements(setup, data, CAMERA, noise_std, realizations, seed=0)[
                :, :, ::step
            ]
            if visible is not None:
                hidden = np.setdiff1d(np.arange(z.shape[-2]), visible)
                z[..., hidden, :] = np.nan
            stamps = frame_stamps_ns(z.shape[2], fps)
            for kind in kinds:
                R, T, _ = run_pose_filter(kind, config, z, stamps, data.model_m, CAMERA)
                out[("rot", kind)].append(geodesic_distance_deg(R, data.rotation[:, None, ::step]))
                out[("trans", kind)].append(
                    np.linalg.norm(T - data.position_m[:, None, ::step], axis=-1) * 1000
                )
    return {key: np.stack(v) for key, v in out.items()}


def tuning() -> dict:
    rows = {}
    for case, noise in (("pose3d", 1.0), ("pose2d", 1.0)):
        for sa, sw in itertools.product((0.1, 0.3, 1.0), (0.25, 0.5, 1.0, 2.0, 4.0)):
            err = pose_errors(
                case,
                (9, 10),
                {"acceleration_noise_std": sa, "angular_acceleration_noise_std": sw},
                30.0,
                noise,
                2,
                kinds=("ekf",),
            )
            rows[f"{case} sigma_a={sa} sigma_alpha={sw}"] = {
                "median_rot_err_deg": float(np.median(err[("rot", "ekf")])),
                "median_trans_err_mm": float(np.median(err[("trans", "ekf")])),
            }
    return rows


def speed() -> dict:
    out = {}
    for case in ("pose3d", "pose2d"):
        runs = [
            measure_step_us(default_pose_setup(case), DB, steps=200, reference_steps=20)
            for _ in range(3)
        ]
        out[case] = {name: min(r[name] for r in runs) for name in runs[0]}
    out["batched_per_head_us"] = batched_speed()
    return out


def batched_speed(heads: int = 60, steps: int = 100) -> dict:
    """µs per head-step when 60 heads (12 videos × 5 realizations) run as one batch, best of 3."""
    out = {}
    for case in ("pose3d", "pose2d"):
        setup = default_pose_setup(case)
        data = load_user_groups(DB, 1, None)[0]
        z = simulate_measurements(
            setup, data, CAMERA, setup.noise_std, heads // len(data.videos), seed=0
        )
        for kind in ("ekf", "ukf"):
            best = np.inf
            for _ in range(3):
                filt = make_pose_filter(
                    kind,
                    setup.config_for(setup.noise_std),
                    data.model_m,
                    CAMERA,
                    batch_shape=z.shape[:2],
                )
                filt.initialize(z[:, :, 0])
                started = time.perf_counter()
                for k in range(1, steps + 1):
                    filt.predict(1 / 30)
                    filt.update(z[:, :, k])
                best = min(
                    best, (time.perf_counter() - started) / steps / np.prod(z.shape[:2]) * 1e6
                )
            out[f"{case} {kind}"] = best
    return out


def gap(errors: dict, frames: slice = slice(None)) -> dict:
    """Mean errors of EKF and UKF over the selected frames and the paired UKF − EKF difference with
    its 95 % half-width over sequences, for rotation (deg) and translation (mm)."""
    out = {}
    for metric in ("rot", "trans"):
        ekf, ukf = errors[(metric, "ekf")][..., frames], errors[(metric, "ukf")][..., frames]
        diff = (ukf - ekf).mean(axis=-1).ravel()
        out[metric] = {
            "ekf_mean": float(ekf.mean()),
            "ukf_mean": float(ukf.mean()),
            "ukf_minus_ekf": float(diff.mean()),
            "ci95": float(1.96 * diff.std(ddof=1) / np.sqrt(diff.size)),
        }
    return out


def alpha_study() -> dict:
    out = {}
    for case, noise in (("pose3d", 5.0), ("pose2d", 3.0)):
        for alpha in (1e-3, 0.1, 1.0):
            errors = pose_errors(case, range(1, 9), {"alpha": alpha}, 5.0, noise, 2)
            out[f"{case} 5fps sigma={noise} alpha={alpha}"] = gap(errors)
    return out


def stress() -> dict:
    """UKF − EKF by frame range: frame 1 (the first update after initialisation, where the prior
    holds the unknown velocities × Δt), frames 3 on (steady state), and all frames."""
    ranges = {"frame 1": slice(1, 2), "frames 3+": slice(3, None), "all frames": slice(None)}
    runs = {
        "pose2d 54 landmarks 5fps sigma=0.5px": ("pose2d", 0.5, {}, None),
        "pose2d 54 landmarks 5fps sigma=0.5px, velocity prior /10": (
            "pose2d",
            0.5,
            {"velocity_noise_std": 0.01, "angular_velocity_noise_std": 0.05},
            None,
        ),
        "pose2d 6 landmarks 5fps sigma=3px": ("pose2d", 3.0, {}, SPARSE_LANDMARKS),
        "pose3d 6 landmarks 5fps sigma=5mm": ("pose3d", 5.0, {}, SPARSE_LANDMARKS),
    }
    out = {}
    for label, (case, noise, changes, visible) in runs.items():
        errors = pose_errors(case, range(1, 9), changes, 5.0, noise, 2, visible=visible)
        out[label] = {name: gap(errors, frames) for name, frames in ranges.items()}
    return out


if __name__ == "__main__":
    results = {}
    for name, fn in (
        ("speed", speed),
        ("tuning", tuning),
        ("alpha", alpha_study),
        ("stress", stress),
    ):
        started = time.perf_counter()
        results[name] = fn()
        results[name + "_wall_s"] = round(time.perf_counter() - started, 1)
        print(name, json.dumps(results[name], indent=1), flush=True)
    with open(sys.argv[1], "w") as f:
        json.dump(results, f, indent=2)
