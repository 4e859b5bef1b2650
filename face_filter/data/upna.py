"""Loader for the UPNA Head Pose Database layout (the real database or our synthetic copy).

Layout (XX = user, YY = video, both 2-digit and 1-based)::

    ROOT/Camera_parameters.mat                          focal_length, principal_point (px)
    ROOT/User_XX/user_XX_model3D.txt                    54 rows × 3: x y z (mm, head frame)
    ROOT/User_XX/user_XX_video_YY_groundtruth3D.txt     per frame: Tx Ty Tz Roll Yaw Pitch
                                                        (mm, deg)
    ROOT/User_XX/user_XX_video_YY_groundtruth3D_zeroed.txt   the same, relative to frame 1
    ROOT/User_XX/user_XX_video_YY_groundtruth2D.txt     per frame: u1 v1 … u54 v54 (px)

Text files are whitespace- (tab-) separated with a trailing tab tolerated. Every problem raises
:class:`DatasetError` naming the file and, for content, the 1-based line.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from face_filter.core.geometry.rigid_head import landmarks_from_pose
from face_filter.data.face_model import N_LANDMARKS

POSE_COLUMNS = ("Tx", "Ty", "Tz", "Roll", "Yaw", "Pitch")
CAMERA_FILE = "Camera_parameters.mat"
_VIDEO_RE = re.compile(r"user_(\d{2})_video_(\d{2})_groundtruth3D\.txt")
_USER_RE = re.compile(r"User_(\d{2})")
LAYOUT_HELP = (
    "expected the UPNA layout ROOT/User_XX/user_XX_video_YY_groundtruth3D.txt, "
    "..._groundtruth3D_zeroed.txt, ..._groundtruth2D.txt, ROOT/User_XX/user_XX_model3D.txt "
    f"and ROOT/{CAMERA_FILE} (XX, YY 2-digit, 1-based)"
)


class DatasetError(ValueError):
    """A dataset file is missing or malformed; the message names the file (and line)."""


@dataclass(frozen=True, eq=False)
class CameraParameters:
    """Pinhole intrinsics in pixels: focal_length (fx, fy), principal_point (cx, cy).

    Both are stored as read-only float arrays of shape (2,).
    """

    focal_length: np.ndarray
    principal_point: np.ndarray

    def __post_init__(self) -> None:
        for name in ("focal_length", "principal_point"):
            value = np.array(getattr(self, name), dtype=float).reshape(2)
            value.setflags(write=False)
            object.__setattr__(self, name, value)


def user_dir(root: Path, user: int) -> Path:
    """``ROOT/User_XX``."""
    return Path(root) / f"User_{_two_digits(user)}"


def model_path(root: Path, user: int) -> Path:
    """``ROOT/User_XX/user_XX_model3D.txt``."""
    return user_dir(root, user) / f"user_{_two_digits(user)}_model3D.txt"


def sequence_path(root: Path, user: int, video: int, kind: str) -> Path:
    """``ROOT/User_XX/user_XX_video_YY_<kind>.txt``, kind = groundtruth3D[_zeroed] or
    groundtruth2D."""
    if kind not in ("groundtruth3D", "groundtruth3D_zeroed", "groundtruth2D"):
        raise ValueError(f"unknown UPNA file kind {kind!r}")
    xx, yy = _two_digits(user), _two_digits(video)
    return user_dir(root, user) / f"user_{xx}_video_{yy}_{kind}.txt"


def _two_digits(number: int) -> str:
    if not 1 <= int(number) <= 99:
        raise ValueError(f"UPNA user and video numbers are 1-based, 1..99; got {number}")
    return f"{int(number):02d}"


def read_table(path: Path, n_columns: int) -> np.ndarray:
    """Rows of ``n_columns`` floats from a whitespace/tab-separated text file, (rows, n_columns).

    A trailing tab is ignored and blank lines after the last row are skipped; anything else that
    is not exactly ``n_columns`` finite numbers per line raises :class:`DatasetError` with the
    1-based line, and so do a blank line between rows (a lost frame would shift every later one)
    and a last row cut short: without the newline and the trailing tab that end the file's other
    rows (a file truncated inside its last number would otherwise read as a valid shorter row).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="ascii")
    except FileNotFoundError:
        raise DatasetError(f"missing file {path}; {LAYOUT_HELP}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"cannot read {path}: {exc}") from None
    rows, line_numbers, blank = [], [], None
    lines = text.splitlines()
    for number, line in enumerate(lines, start=1):
        fields = line.split()
        if not fields:
            blank = blank or number
            continue
        if blank is not None:
            raise DatasetError(
                f"{path}, line {blank}: blank line between rows (a missing frame?); "
                f"expected {n_columns} numbers on every line up to the last row"
            )
        if len(fields) != n_columns:
            raise DatasetError(
                f"{path}, line {number}: expected {n_columns} columns, found {len(fields)}"
            )
        rows.append(fields)
        line_numbers.append(number)
    if not rows:
        raise DatasetError(f"{path}: empty file, expected rows of {n_columns} numbers")
    _check_last_row(path, lines, line_numbers, text)
    try:
        table = np.array(rows, dtype=float)
    except ValueError:
        raise _first_bad_value(path, rows, line_numbers) from None
    if not np.isfinite(table).all():
        bad_row = int(np.flatnonzero(~np.isfinite(table).all(axis=1))[0])
        raise DatasetError(f"{path}, line {line_numbers[bad_row]}: non-finite value")
    return table


def _check_last_row(path: Path, lines: list[str], line_numbers: list[int], text: str) -> None:
    """The last row is cut short if the file ends inside it (no newline) while every other row
    ends with a trailing tab and this one does not (module docstring: the UPNA convention)."""
    last = line_numbers[-1]
    if len(line_numbers) < 2 or last != len(lines) or text.endswith(("\n", "\r")):
        return
    others_end_in_tab = all(lines[n - 1].endswith("\t") for n in line_numbers[:-1])
    if others_end_in_tab and not lines[last - 1].endswith("\t"):
        raise DatasetError(
            f"{path}, line {last}: the last row is cut short (the file ends without the newline "
            "and trailing tab of the other rows: truncated?)"
        )


def _first_bad_value(path: Path, rows: list[list[str]], line_numbers: list[int]) -> DatasetError:
    for fields, number in zip(rows, line_numbers, strict=True):
        for column, field in enumerate(fields, start=1):
            try:
                float(field)
            except ValueError:
                return DatasetError(
                    f"{path}, line {number}, column {column}: non-numeric value {field!r}"
                )
    return DatasetError(f"{path}: cannot parse as numbers")


def read_camera(path: Path) -> CameraParameters:
    """``Camera_parameters.mat``: ``focal_length``, ``principal_point`` (px), each of shape (1, 2),
    (2, 1) or (2,)."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"missing file {path}; {LAYOUT_HELP}")
    import scipy.io  # imported here: it costs a CLI start-up second the other commands skip

    try:
        content = scipy.io.loadmat(path)
    except Exception as exc:  # noqa: BLE001 - a damaged file raises whatever the parser meets
        reason = str(exc) or type(exc).__name__
        raise DatasetError(f"cannot read {path} as a MATLAB file: {reason}") from None
    values = {}
    for key in ("focal_length", "principal_point"):
        if key not in content:
            found = sorted(k for k in content if not k.startswith("__"))
            raise DatasetError(f"{path}: no variable {key!r} (found {found})")
        try:
            value = np.asarray(content[key], dtype=float)
        except (TypeError, ValueError):
            raise DatasetError(f"{path}: {key} is not numeric") from None
        if value.size != 2 or value.squeeze().ndim != 1:
            raise DatasetError(f"{path}: {key} must hold 2 values, got shape {value.shape}")
        values[key] = value
    return CameraParameters(**values)


class UpnaDatabase:
    """Read access to a UPNA-layout folder. Users and videos are 1-based integers.

    ``face_model_path``, if given, replaces ``ROOT/User_XX/user_XX_model3D.txt`` for every user
    (the real database's model file name is not public).
    """

    def __init__(self, root: str | Path, face_model_path: str | Path | None = None) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise DatasetError(f"dataset root {self.root} is not a directory; {LAYOUT_HELP}")
        self.face_model_path = None if face_model_path is None else Path(face_model_path)

    def users(self) -> list[int]:
        """Sorted user numbers that have a ``User_XX`` folder."""
        found = sorted(
            int(m.group(1))
            for p in self.root.iterdir()
            if p.is_dir() and (m := _USER_RE.fullmatch(p.name))
        )
        if not found:
            raise DatasetError(f"no User_XX folder in {self.root}; {LAYOUT_HELP}")
        return found

    def videos(self, user: int) -> list[int]:
        """Sorted video numbers of ``user`` that have a ``..._groundtruth3D.txt`` file."""
        folder = user_dir(self.root, user)
        if not folder.is_dir():
            raise DatasetError(f"missing folder {folder}; users found: {self.users()}")
        found = sorted(
            int(m.group(2))
            for p in folder.iterdir()
            if (m := _VIDEO_RE.fullmatch(p.name)) and int(m.group(1)) == user
        )
        if not found:
            raise DatasetError(
                f"no user_{user:02d}_video_YY_groundtruth3D.txt in {folder}; {LAYOUT_HELP}"
            )
        return found

    def pose(self, user: int, video: int, zeroed: bool = False) -> np.ndarray:
        """Head pose per frame, (T, 6) ``[Tx Ty Tz Roll Yaw Pitch]`` in mm and degrees."""
        kind = "groundtruth3D_zeroed" if zeroed else "groundtruth3D"
        return read_table(sequence_path(self.root, user, video, kind), len(POSE_COLUMNS))

    def landmarks_2d(self, user: int, video: int) -> np.ndarray:
        """Annotated image landmarks per frame, (T, 54, 2) pixels (u, v)."""
        table = read_table(sequence_path(self.root, user, video, "groundtruth2D"), 2 * N_LANDMARKS)
        return table.reshape(-1, N_LANDMARKS, 2)

    def face_model(self, user: int) -> np.ndarray:
        """The user's 3D face model, (54, 3) mm in the head frame."""
        path = self.face_model_path or model_path(self.root, user)
        model = read_table(path, 3)
        if model.shape[0] != N_LANDMARKS:
            raise DatasetError(
                f"{path}: expected {N_LANDMARKS} rows (one per landmark), found {model.shape[0]}"
            )
        return model

    def camera(self) -> CameraParameters:
        """Intrinsics from ``ROOT/Camera_parameters.mat``."""
        return read_camera(self.root / CAMERA_FILE)

    def landmarks_3d_mm(self, user: int, video: int, order: str = "zyx") -> np.ndarray:
        """Ground-truth 3D landmarks p_{k,i} = R_k·m_i + T_k, (T, 54, 3) mm, camera frame."""
        return landmarks_from_pose(self.face_model(user), self.pose(user, video), order)
