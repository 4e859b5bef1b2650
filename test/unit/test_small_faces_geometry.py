"""The small-face pass's regions (face_filter.detector.small_faces, numpy part): MediaPipe's
region rules, checked on hand-made points."""

from __future__ import annotations

import math

import numpy as np
import pytest

from face_filter.detector.small_faces import (
    ROI_SCALE,
    covers,
    region_of_box,
    region_of_landmarks,
    same_face,
)


def test_a_box_region_is_centred_square_and_turns_the_eyes_level():
    level = region_of_box((100.0, 50.0, 40.0, 30.0), (110.0, 60.0), (130.0, 60.0))
    assert (level.cx, level.cy, level.side, level.rotation) == (120.0, 65.0, 60.0, 0.0)
    # left eye 20 px right of and 20 px below the right eye: the face leans 45° clockwise in the
    # image (y down); MediaPipe's rotation -atan2(-(dy), dx) = +45°
    tilted = region_of_box((100.0, 50.0, 40.0, 40.0), (110.0, 60.0), (130.0, 80.0))
    assert tilted.rotation == pytest.approx(math.pi / 4, abs=1e-12)
    assert tilted.side == ROI_SCALE * 40.0


def test_a_landmark_region_is_the_bounding_box_grown_and_turned_by_the_eye_corners():
    points = np.zeros((478, 2))
    points[:, 0] = np.linspace(10.0, 50.0, 478)
    points[:, 1] = np.linspace(20.0, 40.0, 478)
    points[33], points[263] = (20.0, 30.0), (40.0, 30.0)
    region = region_of_landmarks(points)
    assert (region.cx, region.cy) == (30.0, 30.0)
    assert region.side == pytest.approx(ROI_SCALE * 40.0, rel=1e-12)
    assert region.rotation == 0.0


def test_same_face_is_a_centroid_inside_the_other_box():
    square = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    assert covers(square, 5.0, 5.0) and not covers(square, 11.0, 5.0)
    assert same_face(square, square + 4.0)  # centroid (9, 9) inside
    assert not same_face(square, square + 12.0)
