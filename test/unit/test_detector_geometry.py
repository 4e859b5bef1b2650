"""The detector's numpy parts: intrinsics, the face-size depth prior, face association."""

import math

import numpy as np
import pytest

from face_filter.core.layouts import LEFT_IRIS_CENTRE, RIGHT_IRIS_CENTRE
from face_filter.detector.association import FaceAssociator, centroid_and_size
from face_filter.detector.geometry import (
    Intrinsics,
    backproject,
    eye_distance_px,
    intrinsics_from_camera_info,
    project,
)

CAMERA_INFO = {  # as camera_calibration writes it
    "image_width": 640,
    "image_height": 480,
    "camera_name": "narrow_stereo",
    "camera_matrix": {"rows": 3, "cols": 3, "data": [600.0, 0, 320.5, 0, 610.0, 240.5, 0, 0, 1]},
    "distortion_model": "plumb_bob",
    "distortion_coefficients": {"rows": 1, "cols": 5, "data": [0.1, -0.2, 0.0, 0.0, 0.0]},
}


def test_intrinsics_from_camera_info_fov_and_default():
    cam = intrinsics_from_camera_info(CAMERA_INFO)
    assert (cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height) == (
        600.0,
        610.0,
        320.5,
        240.5,
        640,
        480,
    )
    assert cam.distortion == (0.1, -0.2, 0.0, 0.0, 0.0)
    fov = Intrinsics.from_fov(640, 480, 90.0)
    assert fov.fx == pytest.approx(320.0) and fov.cx == 319.5
    assert Intrinsics.default(512, 512).fx == 512.0
    with pytest.raises(ValueError, match="--fov must be in"):
        Intrinsics.from_fov(640, 480, 180.0)
    bad = dict(CAMERA_INFO, camera_matrix={"data": [1, 2, 3]})
    with pytest.raises(ValueError, match="--camera-info: camera_matrix.data must be 9"):
        intrinsics_from_camera_info(bad)
    with pytest.raises(ValueError, match="needs image_width"):
        intrinsics_from_camera_info({"image_width": 640})


def test_backprojection_recovers_a_face_of_known_size_and_reprojects_exactly():
    rng = np.random.default_rng(3)
    cam = Intrinsics(640, 480, 600.0, 610.0, 320.0, 240.0)
    # a face 0.8 m away whose pupils are 63 mm apart, seen by an ideal pinhole camera
    face_m = rng.normal(0.0, 0.04, size=(478, 3)) + np.array([0.05, -0.02, 0.8])
    face_m[RIGHT_IRIS_CENTRE] = [0.05 - 0.0315, -0.02, 0.8]
    face_m[LEFT_IRIS_CENTRE] = [0.05 + 0.0315, -0.02, 0.8]
    uv = project(face_m, cam)
    # weak-perspective mesh: z_px = (Z - Z0) · f / Z0, as MediaPipe's z in the image's scale
    z_px = (face_m[:, 2] - 0.8) * cam.fx / 0.8
    mesh = np.column_stack([uv, z_px])
    d = eye_distance_px(mesh)
    assert d == pytest.approx(0.063 * 600.0 / 0.8, rel=1e-9)
    back = backproject(mesh, d, cam)
    np.testing.assert_allclose(project(back, cam), uv, atol=1e-9)  # the image is kept exactly
    np.testing.assert_allclose(back[:, 2], face_m[:, 2], atol=1e-12)
    err_mm = 1e3 * np.linalg.norm(back - face_m, axis=1)
    assert err_mm.max() < 8.0  # x, y scale with Z/Z0 (weak perspective); within the face's depth
    # an unrefined mesh falls back to the eye corners' mid-points
    corners = np.zeros((468, 3))
    corners[[33, 133], 0], corners[[263, 362], 0] = (-40.0, -20.0), (40.0, 20.0)
    assert eye_distance_px(corners) == pytest.approx(60.0)


def test_nan_detections_stay_nan_and_a_degenerate_face_is_nan_not_inf():
    cam = Intrinsics.default(100, 100)
    points = np.full((5, 3), np.nan)
    assert np.isnan(backproject(points, 30.0, cam)).all()
    collapsed = np.ones((2, 5, 3))
    out = backproject(collapsed, np.array([0.0, 10.0]), cam)
    assert np.isnan(out[0]).all() and np.isfinite(out[1]).all()


def test_camera_info_must_match_the_video_and_options_pick_the_intrinsics():
    from face_filter.detector.command import choose_intrinsics

    assert choose_intrinsics(640, 480, CAMERA_INFO, None).fx == 600.0
    with pytest.raises(ValueError, match="calibrated for 640x480, the video is 512x512"):
        choose_intrinsics(512, 512, CAMERA_INFO, None, "cam.yaml")
    assert choose_intrinsics(640, 480, None, 90.0).source == "--fov 90"
    assert choose_intrinsics(640, 480, None, None).fx == 640.0


def _face(cx: float, cy: float, size: float = 40.0) -> np.ndarray:
    angles = np.linspace(0, 2 * math.pi, 12, endpoint=False)
    return np.column_stack([cx + size / 2 * np.cos(angles), cy + size / 2 * np.sin(angles)])


def test_association_keeps_ids_within_the_gate_and_swaps_nothing():
    a = FaceAssociator(gate=0.5, max_missed=2)
    centre, size = centroid_and_size(_face(100, 100))
    np.testing.assert_allclose(centre, [100, 100], atol=1e-9)
    assert size == pytest.approx(40.0 * math.sqrt(2), rel=0.05)
    assert a.step([_face(100, 100), _face(300, 100)]) == ["f00000", "f00001"]
    # listed in the other order and moved 10 px: the nearest centroid keeps each id
    assert a.step([_face(310, 100), _face(110, 100)]) == ["f00001", "f00000"]
    # a jump beyond half the face's diagonal (≈ 28 px) is a new face
    assert a.step([_face(150, 100), _face(310, 100)]) == ["f00002", "f00001"]


def test_association_closes_a_track_after_max_missed_frames():
    a = FaceAssociator(gate=0.5, max_missed=2)
    assert a.step([_face(100, 100)]) == ["f00000"]
    assert a.step([]) == [] and a.step([]) == []
    assert a.step([_face(101, 100)]) == ["f00000"]  # missed 2 frames: still open
    assert a.step([]) == [] and a.step([]) == [] and a.step([]) == []
    assert a.step([_face(101, 100)]) == ["f00001"]  # missed 3: closed, a new id
    with pytest.raises(ValueError, match="gate > 0"):
        FaceAssociator(gate=0.0)


def crossing_frames() -> list[list[tuple[str, np.ndarray]]]:
    """Two 200 px faces sliding past each other at 6 px per frame (REAL_VIDEO.md's crossing):
    A from x = 100 rightwards, B from x = 496 leftwards, B hidden behind A in frames 27-44; A at
    frame 40 stands exactly where B was last seen (frame 26), the case a last-centroid gate
    gives to B's id."""
    frames = []
    for k in range(60):
        faces = [("A", _face(100 + 6 * k, 120, size=200))]
        if not 27 <= k <= 44:
            faces.append(("B", _face(496 - 6 * k, 120, size=200)))
        frames.append(faces)
    return frames


def test_two_crossing_faces_keep_their_ids():
    a = FaceAssociator()  # gate 0.5, max_missed 15, as detect and the node run it
    ids_of: dict[str, set[str]] = {"A": set(), "B": set()}
    for faces in crossing_frames():
        for (who, _), face_id in zip(faces, a.step([points for _, points in faces])):
            ids_of[who].add(face_id)
    assert ids_of["A"] == {"f00000"}  # A keeps its id through and after the crossing
    # B, unseen 18 frames (> max_missed 15), comes back under a new id, never under A's
    assert ids_of["B"] == {"f00001", "f00002"}


def test_a_track_predicts_a_hidden_face_along_its_velocity():
    a = FaceAssociator(gate=0.5, max_missed=5)
    for k in range(5):
        assert a.step([_face(100 + 10 * k, 100)]) == ["f00000"]
    for _ in range(3):
        assert a.step([]) == []
    # 4 frames after its last detection (at x 140) the face is at x 180: 40 px from its last
    # centroid, beyond the 28 px gate, but on the predicted one
    assert a.step([_face(180, 100)]) == ["f00000"]


def test_a_face_that_left_comes_back_where_it_left_under_its_id():
    a = FaceAssociator(gate=0.5, max_missed=30)
    for k in range(6):  # moving right fast, 15 px a frame, then out of the image
        assert a.step([_face(400 + 15 * k, 100)]) == ["f00000"]
    for _ in range(20):
        assert a.step([]) == []
    # back at the edge it left from (x 475): far from where it was going (x 520), near its
    # last centroid
    assert a.step([_face(470, 100)]) == ["f00000"]


def test_another_persons_face_in_a_tracks_place_gets_a_new_id():
    # the Hamilton clip's cut at frame 211: a 144 px face replaced by an 87 px one 32 px away
    # (inside the 72 px position gate) is another face: sizes 1.66 x apart, beyond SIZE_GATE
    a = FaceAssociator(gate=0.5, max_missed=15)
    assert a.step([_face(200, 100, size=144 / math.sqrt(2))]) == ["f00000"]
    assert a.step([_face(232, 100, size=87 / math.sqrt(2))]) == ["f00001"]
    # a face growing 1.25 x between frames (the largest change measured along one face) keeps it
    b = FaceAssociator(gate=0.5, max_missed=15)
    assert b.step([_face(200, 100, size=80)]) == ["f00000"]
    assert b.step([_face(205, 100, size=100)]) == ["f00000"]


def test_a_shot_cut_closes_every_face_id():
    from face_filter.detector.command import associate
    from face_filter.detector.mesh import Detections

    # one face standing still over 4 frames, a cut before frame 2: the same place is a new face
    mesh = np.zeros((478, 3))
    mesh[:12, :2] = _face(100, 100)
    mesh[12:, :2] = mesh[0, :2]
    stamps = np.arange(4, dtype=np.int64) * 33_000_000
    frames = np.arange(4, dtype=np.int64)
    points = np.repeat(mesh[None], 4, axis=0).astype(np.float32)
    without = Detections("t", 640, 480, 30.0, stamps, np.zeros(4), np.zeros(4), frames, points)
    assert associate(without, 0.5, 15) == ["f00000"] * 4
    cut = np.array([False, False, True, False])
    with_cut = Detections(
        "t", 640, 480, 30.0, stamps, np.zeros(4), np.zeros(4), frames, points, None, cut
    )
    assert associate(with_cut, 0.5, 15) == ["f00000", "f00000", "f00001", "f00001"]
