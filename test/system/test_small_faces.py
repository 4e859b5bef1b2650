"""The small-face pass on the astronaut at 20 px (face_filter.detector.small_faces_check).

Tolerances: the pass meshes the small face in a region of side S px resampled to the landmark
model's 192 px input, an upscale u = 192 / S (≈ 5 here); however it upsamples, the image holds no
detail finer than one source pixel, so the best a landmark can be placed is that pixel: a
uniform error over one pixel per coordinate, RMS √(1/12) per axis, √(2/12) = 0.41 px for (u, v).
The bound is twice that (the truth, the full photograph's mesh scaled by s ≈ 0.2, adds its own
error times s). Skipped without the detector environment.
"""

from __future__ import annotations

import math
import subprocess

import numpy as np
import pytest

from face_filter.detector.command import default_detector_python
from face_filter.detector.geometry import eye_distance_px

DETECTOR_PYTHON = default_detector_python()
UV_BOUND_PX = 2 * math.sqrt(2 / 12)
Z_BOUND_PX = 2 * math.sqrt(1 / 12)
MODEL_INPUT_PX = 192

pytestmark = pytest.mark.skipif(
    not DETECTOR_PYTHON.exists(),
    reason="no detector environment (.venv-detector): run `make detector`",
)


@pytest.fixture(scope="module")
def check(tmp_path_factory):
    out = tmp_path_factory.mktemp("small_faces") / "check.npz"
    subprocess.run(
        [str(DETECTOR_PYTHON), "-m", "face_filter.detector.small_faces_check", "--out", str(out)],
        check=True,
        timeout=600,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    with np.load(out) as data:
        return {key: data[key] for key in data.files}


def _rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=-1))))


def test_the_mesh_misses_a_20px_face_and_the_pass_finds_it_within_a_source_pixel(check):
    truth, found = check["small_truth"], check["small_pass"]
    assert int(check["small_mesh_faces"]) == 0  # the premise: the face mesh alone misses it
    assert np.isfinite(found).all(), "the small-face pass did not find the face"
    upscale = MODEL_INPUT_PX / float(check["small_region_side"])
    assert 3 < upscale < 8  # the region is 1.5 x the face box: a 20 px face, ~25-40 px region
    assert _rms(found[:, :2], truth[:, :2]) <= UV_BOUND_PX
    # z in the mesh's convention (MediaPipe z x image width, scaled with the image): same bound
    assert float(np.sqrt(np.mean((found[:, 2] - truth[:, 2]) ** 2))) <= Z_BOUND_PX
    # the depth prior's input, the eyes' distance, within the same bound
    assert abs(eye_distance_px(found) - eye_distance_px(truth)) <= UV_BOUND_PX


def test_a_new_face_in_a_too_large_box_is_refined_to_the_tracking_fixed_point(check):
    fixed, once, refined = check["refine_fixed"], check["refine_once"], check["refine_refined"]
    # the premise: fitted once in a box 1.4 x too large, the landmarks are off by pixels
    assert _rms(once[:, :2], fixed[:, :2]) > 2 * UV_BOUND_PX
    assert _rms(refined[:, :2], fixed[:, :2]) <= UV_BOUND_PX
    assert abs(eye_distance_px(refined) - eye_distance_px(fixed)) <= UV_BOUND_PX


def test_a_shot_cut_is_another_picture_not_a_moved_one(check):
    from face_filter.detector.cuts import CUT_DISTANCE

    assert check["cut_flags"].tolist() == [False, False, True]
    moved, other = check["cut_distances"]
    assert moved < CUT_DISTANCE / 2 and other > CUT_DISTANCE
