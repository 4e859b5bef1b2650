"""``face-filter annotate --dataset DIR --out OUT``: offline labels by an RTS smoother.

The paper's title is automatic face annotation; offline, a smoother gives the best labels. For each
(user, video): the measured 3D landmarks z (the dataset's landmarks R·model + T, corrupted by the
``--scenario`` of ``research.robustness``, or as they are with ``none``) are smoothed by the
gated constant-velocity RTS smoother of the robustness experiment
(``core.filters.smoother.rts_smooth``
over the whole sequence), and written in the UPNA layout under OUT:

- ``User_XX/user_XX_video_YY_groundtruth2D.txt``: the smoothed landmarks projected with the
  dataset's ``Camera_parameters.mat``, 108 tab-separated values ``u1 v1 … u54 v54`` px per frame
  (UPNA's own 2D annotation format, trailing tab);
- ``User_XX/user_XX_video_YY_landmarks3D.txt``: the smoothed 3D landmarks, 162 values
  ``x1 y1 z1 … x54 y54 z54`` mm per frame, same conventions (not a UPNA file: UPNA has none);
- the pose files, face models and camera file copied unchanged, so OUT opens as a UPNA database;
- ``summary.json``: per video the MSE (mm²) of the measurement and of the labels against the
  dataset's landmarks.
Hidden landmarks that were never seen stay NaN (written ``nan``). OUT is written whole or not at
all (``outputs.output_folder``): a failure leaves an existing OUT as it was.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from face_filter.core.filters.smoother import rts_smooth
from face_filter.core.geometry.rigid_head import project_pinhole
from face_filter.core.metrics import MM_PER_M, mse_mm2
from face_filter.core.tracker import NS_PER_S, frame_stamps_ns
from face_filter.data.corruption import corrupt_measurements
from face_filter.data.sequence import ground_truth_m
from face_filter.data.upna import CAMERA_FILE, UpnaDatabase, model_path, sequence_path, user_dir
from face_filter.outputs import check_writable, output_folder, write_json
from face_filter.research.robustness import SCENARIOS, make_method

NO_CORRUPTION = "none"


def smooth_sequence(measured_m: np.ndarray, stamps_ns: np.ndarray) -> np.ndarray:
    """RTS-smoothed landmarks (T, N, 3) m of measurements (T, N, 3) m (module docstring)."""
    filt = make_method("rts", measured_m.shape[1], ())
    smoothed, _ = rts_smooth(filt, measured_m, np.diff(stamps_ns) / NS_PER_S)
    return smoothed


def landmarks_3d_path(root: Path, user: int, video: int) -> Path:
    """``ROOT/User_XX/user_XX_video_YY_landmarks3D.txt``, beside the pose file."""
    pose = sequence_path(root, user, video, "groundtruth3D")
    return pose.with_name(pose.name.replace("groundtruth3D", "landmarks3D"))


def write_rows(path: Path, table: np.ndarray) -> None:
    """One row per frame, tab-separated with a trailing tab (UPNA's convention), shortest repr."""
    path.write_text("".join("\t".join(map(repr, row)) + "\t\n" for row in table.tolist()))


def annotate_dataset(
    db: UpnaDatabase,
    out_dir: Path,
    users=None,
    videos=None,
    scenario: str = "gaussian",
    seed: int = 0,
    fps: float = 30.0,
    progress=None,
) -> dict:
    """Smooth and write every selected sequence (module docstring); returns the summary.
    ``progress(1)`` is called as each video is written."""
    camera = db.camera()
    summary = {"scenario": scenario, "seed": seed, "fps": fps, "videos": []}
    with output_folder(out_dir) as stage:
        shutil.copyfile(db.root / CAMERA_FILE, stage / CAMERA_FILE)
        for user in users or db.users():
            user_dir(stage, user).mkdir()
            model = db.face_model_path or model_path(db.root, user)
            shutil.copyfile(model, model_path(stage, user))
            for video in videos or db.videos(user):
                summary["videos"].append(
                    _annotate_video(db, stage, user, video, scenario, seed, fps, camera)
                )
                if progress:
                    progress(1)
        write_json(stage / "summary.json", summary)
    return summary


def _annotate_video(db, out_dir, user, video, scenario, seed, fps, camera) -> dict:
    truth = ground_truth_m(db, user, video)
    measured = (
        truth
        if scenario == NO_CORRUPTION
        else corrupt_measurements(truth, SCENARIOS[scenario], seed, user, video, [0])[0]
    )
    smoothed = smooth_sequence(measured, frame_stamps_ns(len(truth), fps))
    smoothed_mm = smoothed * MM_PER_M
    write_rows(landmarks_3d_path(out_dir, user, video), smoothed_mm.reshape(len(truth), -1))
    pixels = project_pinhole(smoothed_mm, camera.focal_length, camera.principal_point)
    write_rows(
        sequence_path(out_dir, user, video, "groundtruth2D"), pixels.reshape(len(truth), -1)
    )
    for kind in ("groundtruth3D", "groundtruth3D_zeroed"):
        if sequence_path(db.root, user, video, kind).exists():
            shutil.copyfile(
                sequence_path(db.root, user, video, kind),
                sequence_path(out_dir, user, video, kind),
            )
    return {
        "user": user,
        "video": video,
        "measured_mse_mm2": float(np.nanmean(mse_mm2(measured, truth))),
        "label_mse_mm2": float(np.nanmean(mse_mm2(smoothed, truth))),
    }


def run_annotate_command(args) -> int:
    """The CLI entry of ``face-filter annotate``."""
    from face_filter.data.sequence import open_database
    from face_filter.progress import Progress

    db = open_database(args.dataset)
    check_writable(args.out)
    users = args.users or db.users()
    total = sum(len(args.videos) if args.videos else len(db.videos(u)) for u in users)
    with Progress(total, "face-filter annotate", "videos") as bar:
        summary = annotate_dataset(
            db, args.out, users, args.videos, args.scenario, args.seed, args.fps, bar.update
        )
    measured = np.mean([v["measured_mse_mm2"] for v in summary["videos"]])
    labels = np.mean([v["label_mse_mm2"] for v in summary["videos"]])
    print(
        f"{len(summary['videos'])} sequences: measurement MSE {measured:.4g} mm², "
        f"label MSE {labels:.4g} mm²"
    )
    print(
        f"wrote {args.out} (UPNA layout: *_groundtruth2D.txt, *_landmarks3D.txt) and summary.json"
    )
    return 0
