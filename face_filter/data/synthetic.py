"""A synthetic UPNA-like head-pose database, written in exactly the UPNA layout (see ``upna``).

Each user has a face model from :func:`face_model.synthetic_face_model` and 12 videos of
``frames`` frames. Every video starts and ends frontal (angles 0) at T0 = (x0, y0, z0) with
x0 ~ U(−15, 15) mm, y0 ~ U(−35, −25) mm (the face, which lies below the head's rotation centre,
near the image centre) and z0 ~ U(550, 600) mm:

- videos 1–6 are guided: one pose column each, in the order Tx, Ty, Tz, Roll, Yaw, Pitch, follows
  a minimum-jerk path 0 → +A → −A → 0 (with short holds) on top of a small free sway
  (``SWAY_AMPLITUDE``) of the other columns;
- videos 7 and later are free: every column is a windowed sum of three low-frequency sinusoids
  (0.1–0.4 Hz, seeded phases), scaled to a seeded fraction of ``FREE_AMPLITUDE``.

All offsets stay within |T − T0| ≤ 200 mm and |angle| ≤ 30° (UPNA's ranges). The Ty and free-motion
amplitudes are smaller than 200 mm so that every landmark stays inside the 1280×720 image of
``CAMERA`` (a ≈65° horizontal field of view webcam), as in UPNA's annotated 2D files.

Values are rounded before writing (pose and model to 1e-6 mm / 1e-6 deg, 2D to 1e-4 px) and
written with Python's shortest round-trip ``repr``, so what the loader reads back is bit-identical
to :func:`synthetic_sequence`. Everything is deterministic in ``seed``. The full embedded database
is 10 users × 12 videos × 300 frames (38.9 MB on disk).
"""

from __future__ import annotations

import errno
import io
import json
import os
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from face_filter.core.geometry.rigid_head import landmarks_from_pose, project_pinhole
from face_filter.data.face_model import synthetic_face_model
from face_filter.data.upna import (
    CAMERA_FILE,
    CameraParameters,
    DatasetError,
    model_path,
    sequence_path,
    user_dir,
)
from face_filter.outputs import OutputError, hidden_folder_beside, unwritable_reason

FORMAT_VERSION = 1
MARKER_FILE = "synthetic_database.json"
IMAGE_SIZE_PX = (1280, 720)
CAMERA = CameraParameters(
    focal_length=np.array([1010.0, 1005.0]), principal_point=np.array([640.0, 360.0])
)

N_GUIDED = 6
# Peak offsets per pose column [Tx Ty Tz (mm), Roll Yaw Pitch (deg)].
GUIDED_AMPLITUDE = np.array([200.0, 85.0, 200.0, 30.0, 30.0, 30.0])
FREE_AMPLITUDE = np.array([120.0, 40.0, 110.0, 25.0, 30.0, 20.0])
SWAY_AMPLITUDE = np.array([6.0, 4.0, 6.0, 2.0, 2.0, 2.0])
FRONTAL_X_MM = (-15.0, 15.0)
FRONTAL_Y_MM = (-35.0, -25.0)  # the face (not the head centre) near the image centre
FRONTAL_Z_MM = (550.0, 600.0)
FREE_FREQUENCY_HZ = (0.1, 0.4)

_MAT_HEADER_TEXT_BYTES = 116  # MAT v5: 116 bytes of free text open the 128-byte header
POSE_DECIMALS = 6
PIXEL_DECIMALS = 4

# Leading tag of the generator's seed sequence. SeedSequence ignores trailing zeros, so an untagged
# (seed, user, video) would be the very stream of noise.py's (seed, user, video, realization 0).
POSE_STREAM = 0x706F7365  # "pose"

EMBEDDED = {"users": 10, "videos": 12, "frames": 300, "fps": 30.0, "seed": 0}


@dataclass(frozen=True, eq=False)
class SyntheticSequence:
    """One synthetic video, exactly as written: pose (T, 6) mm/deg, pose_zeroed (T, 6),
    face_model_mm (54, 3), landmarks_3d_mm (T, 54, 3), landmarks_2d_px (T, 54, 2)."""

    pose: np.ndarray
    pose_zeroed: np.ndarray
    face_model_mm: np.ndarray
    landmarks_3d_mm: np.ndarray
    landmarks_2d_px: np.ndarray


def _minimum_jerk(s: np.ndarray) -> np.ndarray:
    """Minimum-jerk blend 10s³ − 15s⁴ + 6s⁵ of s clipped to [0, 1].

    Its velocity and acceleration vanish at s = 0 and s = 1."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s**2)


def _keyframe_path(tau: np.ndarray, knots_tau: np.ndarray, knots_value: np.ndarray) -> np.ndarray:
    """Piecewise minimum-jerk path through (knots_tau, knots_value), constant past the end
    knots."""
    seg = np.clip(np.searchsorted(knots_tau, tau, side="right") - 1, 0, len(knots_tau) - 2)
    s = (tau - knots_tau[seg]) / (knots_tau[seg + 1] - knots_tau[seg])
    return knots_value[seg] + (knots_value[seg + 1] - knots_value[seg]) * _minimum_jerk(s)


def _guided_profile(tau: np.ndarray, amplitude: float, rng: np.random.Generator) -> np.ndarray:
    """0 → +A → −A → 0 on normalised time tau ∈ [0, 1], with seeded start and end times."""
    start, end = rng.uniform(0.05, 0.10), rng.uniform(0.85, 0.92)
    # rise to +A, hold, cross to -A, hold, return to 0
    fractions = np.array([0.0, 0.25, 0.30, 0.65, 0.70, 1.0])
    knots = np.concatenate([[0.0], start + (end - start) * fractions, [1.0]])
    values = amplitude * np.array([0.0, 0.0, 1.0, 1.0, -1.0, -1.0, 0.0, 0.0])
    return _keyframe_path(tau, knots, values)


def _free_motion(
    tau: np.ndarray, duration_s: float, amplitude: np.ndarray, rng: np.random.Generator
) -> np.ndarray:
    """Per column c: w(τ)·Σ_j a_j sin(2π f_j τ·duration + φ_j), scaled to peak |·| = A_c·U(0.7, 1).

    w is a minimum-jerk window, 0 for τ ≤ 0.03 and τ ≥ 0.97, 1 on [0.15, 0.85]. Returns (T, 6).
    """
    window = _minimum_jerk((tau - 0.03) / 0.12) * _minimum_jerk((0.97 - tau) / 0.12)
    freq_hz = rng.uniform(*FREE_FREQUENCY_HZ, size=(6, 3))
    phase = rng.uniform(0.0, 2.0 * np.pi, size=(6, 3))
    weight = rng.uniform(0.5, 1.0, size=(6, 3))
    t_s = tau[:, None, None] * duration_s
    motion = window[:, None] * (weight * np.sin(2.0 * np.pi * freq_hz * t_s + phase)).sum(-1)
    peak = np.abs(motion).max(axis=0)
    return motion * (amplitude * rng.uniform(0.7, 1.0, size=6) / np.where(peak > 0, peak, 1.0))


def synthetic_pose(
    user: int, video: int, frames: int = 300, fps: float = 30.0, seed: int = 0
) -> np.ndarray:
    """Head pose of one synthetic video, (frames, 6) ``[Tx Ty Tz Roll Yaw Pitch]`` mm/deg.

    pose_k = [T0, 0, 0, 0] + motion(τ_k) with τ_k = k/(frames − 1), so frames 0 and frames−1 are
    frontal at T0. Drawn from ``numpy.random.default_rng((POSE_STREAM, seed, user, video))``;
    rounded to 1e-6.
    """
    if frames < 2 or fps <= 0:
        raise ValueError(f"need frames >= 2 and fps > 0, got frames={frames}, fps={fps}")
    rng = np.random.default_rng((POSE_STREAM, seed, user, video))
    tau = np.linspace(0.0, 1.0, frames)
    duration_s = (frames - 1) / fps
    frontal = np.array(
        [
            rng.uniform(*FRONTAL_X_MM),
            rng.uniform(*FRONTAL_Y_MM),
            rng.uniform(*FRONTAL_Z_MM),
            0.0,
            0.0,
            0.0,
        ]
    )
    if video <= N_GUIDED:
        motion = _free_motion(tau, duration_s, SWAY_AMPLITUDE, rng)
        axis = video - 1
        motion[:, axis] = _guided_profile(tau, GUIDED_AMPLITUDE[axis] * rng.uniform(0.8, 1.0), rng)
    else:
        motion = _free_motion(tau, duration_s, FREE_AMPLITUDE, rng)
    return np.round(frontal + motion, POSE_DECIMALS)


def synthetic_user_model(user: int, seed: int = 0) -> np.ndarray:
    """The user's face model as written, (54, 3) mm: ``synthetic_face_model`` rounded to
    1e-6 mm."""
    return np.round(synthetic_face_model(user, seed), POSE_DECIMALS)


def synthetic_sequence(
    user: int, video: int, frames: int = 300, fps: float = 30.0, seed: int = 0
) -> SyntheticSequence:
    """All arrays of one synthetic video: landmarks = R·model + T, 2D = pinhole(landmarks)."""
    pose = synthetic_pose(user, video, frames, fps, seed)
    model_mm = synthetic_user_model(user, seed)
    landmarks_mm = landmarks_from_pose(model_mm, pose)
    pixels = project_pinhole(landmarks_mm, CAMERA.focal_length, CAMERA.principal_point)
    return SyntheticSequence(
        pose=pose,
        pose_zeroed=np.round(pose - pose[0], POSE_DECIMALS),
        face_model_mm=model_mm,
        landmarks_3d_mm=landmarks_mm,
        landmarks_2d_px=np.round(pixels, PIXEL_DECIMALS),
    )


def _write_table(path: Path, table: np.ndarray) -> None:
    path.write_text(_table_text(table), encoding="ascii")


def _table_text(table: np.ndarray) -> str:
    """One row per line, tab-separated with a trailing tab (as UPNA), values as shortest repr."""
    return "".join("\t".join(map(repr, row)) + "\t\n" for row in table.tolist())


def _write_user(root: Path, user: int, videos: int, frames: int, fps: float, seed: int) -> None:
    user_dir(root, user).mkdir()
    for video in range(1, videos + 1):
        seq = synthetic_sequence(user, video, frames, fps, seed)
        _write_table(sequence_path(root, user, video, "groundtruth3D"), seq.pose)
        _write_table(sequence_path(root, user, video, "groundtruth3D_zeroed"), seq.pose_zeroed)
        _write_table(
            sequence_path(root, user, video, "groundtruth2D"),
            seq.landmarks_2d_px.reshape(frames, -1),
        )
    _write_table(model_path(root, user), synthetic_user_model(user, seed))


def _write_camera(path: Path) -> None:
    """``Camera_parameters.mat`` (plus ``image_size``), with a fixed header text instead of
    scipy's creation time, so the file is byte-for-byte reproducible."""
    import scipy.io  # imported here: it costs a CLI start-up second the other commands skip

    buffer = io.BytesIO()
    scipy.io.savemat(
        buffer,
        {
            "focal_length": CAMERA.focal_length,
            "principal_point": CAMERA.principal_point,
            "image_size": np.array(IMAGE_SIZE_PX, dtype=float),
        },
    )
    header = b"MATLAB 5.0 MAT-file, written by face_filter.data.synthetic"
    text_bytes = _MAT_HEADER_TEXT_BYTES
    path.write_bytes(header.ljust(text_bytes) + buffer.getvalue()[text_bytes:])


def _database_info(users: int, videos: int, frames: int, fps: float, seed: int) -> dict:
    return {
        "format_version": FORMAT_VERSION,
        "users": users,
        "videos": videos,
        "frames": frames,
        "fps": fps,
        "seed": seed,
    }


def generate_database(
    out_dir: str | Path,
    users: int = 10,
    videos: int = 12,
    frames: int = 300,
    fps: float = 30.0,
    seed: int = 0,
) -> Path:
    """Write a synthetic database in the UPNA layout to ``out_dir`` and return its path.

    Written into a temporary sibling folder and renamed into place, so ``out_dir`` never holds a
    half-written database; ``synthetic_database.json`` (the parameters) is written last.
    Raises FileExistsError if ``out_dir`` exists and is not an empty folder (also when a
    concurrent writer renamed its copy first), ``outputs.OutputError`` if it cannot be written.
    """
    if not (1 <= users <= 99 and 1 <= videos <= 99):
        raise ValueError(f"users and videos must be in 1..99, got users={users}, videos={videos}")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out} exists and is not a folder; give a new or empty folder")
    if out.is_dir() and any(out.iterdir()):
        raise FileExistsError(f"{out} exists and is not empty")
    tmp = hidden_folder_beside(out)
    try:
        for user in range(1, users + 1):
            _write_user(tmp, user, videos, frames, fps, seed)
        _write_camera(tmp / CAMERA_FILE)
        info = _database_info(users, videos, frames, fps, seed)
        (tmp / MARKER_FILE).write_text(json.dumps(info, indent=2) + "\n", encoding="ascii")
        tmp.chmod(0o755)
        _rename_into_place(tmp, out)
    except BaseException as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(exc, OSError) and not isinstance(exc, FileExistsError):
            raise OutputError(f"cannot write {out}: {unwritable_reason(out, exc)}") from exc
        raise
    return out


def _rename_into_place(tmp: Path, out: Path) -> None:
    try:
        os.rename(tmp, out)
    except OSError as exc:
        if exc.errno in (errno.EEXIST, errno.ENOTEMPTY):
            raise FileExistsError(f"{out} appeared while generating (another writer?)") from exc
        raise


def ensure_database(
    root: str | Path, users: int, videos: int, frames: int, fps: float, seed: int
) -> Path:
    """Return ``root`` holding the synthetic database with these parameters; generate it if absent.

    Safe when several processes race: each generates a private copy, one rename wins, the others
    discard theirs. A folder without the marker, or with other parameters, raises DatasetError.
    """
    root = Path(root)
    info = _database_info(users, videos, frames, fps, seed)
    if not (root / MARKER_FILE).is_file():
        try:
            generate_database(root, users, videos, frames, fps, seed)
        except FileExistsError:
            if not (root / MARKER_FILE).is_file():
                raise DatasetError(
                    f"{root} exists but is not a complete synthetic database "
                    f"(no {MARKER_FILE}); delete it to regenerate"
                ) from None
    found = json.loads((root / MARKER_FILE).read_text(encoding="ascii"))
    if found != info:
        raise DatasetError(
            f"{root / MARKER_FILE} describes {found}, expected {info}; "
            "delete the folder to regenerate"
        )
    if not _matches_generator(root, frames, fps, seed):
        _replace_stale(root, users, videos, frames, fps, seed)
    return root


def _matches_generator(root: Path, frames: int, fps: float, seed: int) -> bool:
    """Whether user 1's model and video 1's ground truth on disk are what this code generates
    (a cache written by an older generator with the same parameters passes the marker check, yet
    holds other data)."""
    expected = {
        model_path(root, 1): synthetic_user_model(1, seed),
        sequence_path(root, 1, 1, "groundtruth3D"): synthetic_sequence(
            1, 1, frames, fps, seed
        ).pose,
    }
    try:
        return all(
            path.read_text(encoding="ascii") == _table_text(table)
            for path, table in expected.items()
        )
    except OSError:
        return False


def _replace_stale(
    root: Path, users: int, videos: int, frames: int, fps: float, seed: int
) -> None:
    """Move a stale cached database aside, generate the current one in its place, delete the
    old one."""
    stale = root.with_name(f"{root.name}.stale-{os.getpid()}")
    print(
        f"face_filter: {root} was written by another version of the generator; regenerating it",
        file=sys.stderr,
    )
    try:
        os.rename(root, stale)
    except FileNotFoundError:  # another process moved it first
        pass
    try:
        generate_database(root, users, videos, frames, fps, seed)
    except FileExistsError:  # another process regenerated it first
        pass
    shutil.rmtree(stale, ignore_errors=True)


def cache_dir() -> Path:
    """``$FACE_FILTER_CACHE``, else ``$XDG_CACHE_HOME/face_filter``, else
    ``~/.cache/face_filter``."""
    if os.environ.get("FACE_FILTER_CACHE"):
        return Path(os.environ["FACE_FILTER_CACHE"])
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "face_filter"


def embedded_dataset_root() -> Path:
    """The embedded synthetic database (10 users × 12 videos × 300 frames, seed 0), generated on
    first use into ``cache_dir()/synthetic_upna_v<FORMAT_VERSION>_seed0`` (39 MB)."""
    name = f"synthetic_upna_v{FORMAT_VERSION}_seed{EMBEDDED['seed']}"
    return ensure_database(cache_dir() / name, **EMBEDDED)
