"""Landmark layouts: which MediaPipe face-mesh points stand for the UPNA 54 and ROS4HRI 70 points.

MediaPipe's face mesh (the legacy ``mediapipe.solutions.face_mesh``) gives 468 surface points, or
478 with ``refine_landmarks=True`` (468–472 the subject's right iris: 468 its centre; 473–477 the
left iris: 473 its centre). A :class:`Layout` picks one mesh point per named landmark, so a
(478, k) detection becomes (N, k) points in the layout's order: ``points[layout.indices]``.

Sides are the subject's, as in :mod:`face_filter.data.face_model`: ``side`` is −1 for the
subject's right (the image's left in a frontal view, x < 0 in the head frame), +1 for the left and
0 on the midline; ``mirror[i]`` is the landmark symmetric to ``i`` (itself on the midline).

Layouts:

- ``upna54``: the 54 points of :mod:`face_filter.data.face_model` (UPNA's order: eyebrows, eyes,
  nose, mouth, contour), each the mesh vertex at the same anatomical place. Chosen here by anatomy
  on the mesh topology and checked on a real photograph (scikit-image's ``astronaut``): a
  similarity fit of the mean face model's (x, y) to the 54 detected points leaves an RMS residual
  of about 5 mm (largest at the eyebrows and mouth corners, where the mean model's proportions are
  not the photographed face's).
- ``ros4hri70``: the 70 points of ROS4HRI's ``hri_msgs/FacialLandmarks`` (dlib / OpenPose 68 +
  right and left pupil, indices 0–69 as that message's constants). The table is
  ``ros4hri_to_mp_landmarks_mapping`` of PAL Robotics' ``hri_face_detect``
  (ros4hri/hri_face_detect, ``hri_face_detect/node_face_detect.py``, Apache-2.0), with one
  correction: there the outer (55–59) and inner (65–67) lower lip are mirrored (e.g. 59, next to
  the right corner 48, gets vertex 321, which lies beside the *left* corner 291). Here 55–59 are
  321, 314, 17, 84, 91 and 65–67 are 403, 15, 179, so every point keeps its dlib side; the side
  check in ``test/unit/test_layouts.py`` fails on the uncorrected table.
- ``mediapipe478``: all 478 refined mesh points, in MediaPipe's order.

:data:`MEDIAPIPE_MIRROR_PAIRS` (subject's right vertex, left vertex) and
:data:`MEDIAPIPE_MIDLINE` list the mesh symmetry of every vertex the two tables use; they are
MediaPipe facts stated here and checked on the photograph by the detector test (each right vertex
lies on the image-left side of the face's midline, its partner at the mirrored place).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MEDIAPIPE_REFINED_POINTS = 478
RIGHT_IRIS_CENTRE = 468
LEFT_IRIS_CENTRE = 473

#: (subject's right vertex, subject's left vertex) symmetric pairs of the face mesh.
MEDIAPIPE_MIRROR_PAIRS: tuple[tuple[int, int], ...] = (
    # eyebrows (upper edge), outer -> inner
    (70, 300), (63, 293), (105, 334), (66, 296), (107, 336),
    # eye contour: corners, upper and lower lid
    (33, 263), (160, 387), (159, 386), (158, 385), (133, 362), (153, 380), (145, 374), (144, 373),
    # the outer eye ring ROS4HRI uses
    (130, 359), (29, 259), (28, 258), (243, 463), (24, 254), (22, 252),
    # nose wings and nostrils
    (129, 358), (98, 327), (97, 326), (242, 462), (141, 370),
    # lips: outer corners, outer upper, outer lower, inner
    (61, 291), (40, 270), (39, 269), (37, 267), (91, 321), (181, 405), (84, 314),
    (62, 292), (41, 271), (179, 403),
    # face contour
    (34, 264), (227, 447), (137, 366), (177, 401), (215, 435), (135, 364), (170, 395), (171, 396),
    (234, 454), (132, 361), (136, 365), (176, 400),
    # iris centres
    (RIGHT_IRIS_CENTRE, LEFT_IRIS_CENTRE),
)  # fmt: skip

#: Face-mesh vertices on the facial midline (their own mirror image).
MEDIAPIPE_MIDLINE: tuple[int, ...] = (168, 6, 197, 5, 4, 1, 2, 94, 0, 12, 15, 17, 152, 175)


def mediapipe_mirror() -> dict[int, int]:
    """``{vertex: mirror vertex}`` of every vertex in the two tables above."""
    mirror = {v: v for v in MEDIAPIPE_MIDLINE}
    for right, left in MEDIAPIPE_MIRROR_PAIRS:
        mirror[right], mirror[left] = left, right
    return mirror


def mediapipe_side() -> dict[int, int]:
    """``{vertex: side}``: −1 subject's right, +1 left, 0 midline (the tables above)."""
    side = {v: 0 for v in MEDIAPIPE_MIDLINE}
    for right, left in MEDIAPIPE_MIRROR_PAIRS:
        side[right], side[left] = -1, 1
    return side


@dataclass(frozen=True)
class Layout:
    """A named choice of face-mesh points.

    Parameters
    ----------
    name
        The layout's name (``--layout`` value).
    names
        Name of each landmark, in the layout's order.
    indices
        The face-mesh vertex (0–477) of each landmark.
    sides
        −1 subject's right, +1 left, 0 midline, per landmark.
    mirror
        Index (in this layout) of the landmark symmetric to each one.

    Examples
    --------
    >>> import numpy as np
    >>> mesh = np.zeros((478, 2))
    >>> UPNA54.take(mesh).shape
    (54, 2)
    """

    name: str
    names: tuple[str, ...]
    indices: tuple[int, ...]
    sides: tuple[int, ...]
    mirror: tuple[int, ...]

    @property
    def n_landmarks(self) -> int:
        return len(self.indices)

    def take(self, mesh_points: np.ndarray) -> np.ndarray:
        """The layout's points of ``(..., 478, k)`` mesh points: ``(..., N, k)``."""
        mesh_points = np.asarray(mesh_points)
        if (
            mesh_points.shape[-2] < MEDIAPIPE_REFINED_POINTS
            and max(self.indices) >= (mesh_points.shape[-2])
        ):
            raise ValueError(
                f"layout {self.name} needs {max(self.indices) + 1} mesh points "
                f"(refine_landmarks), got {mesh_points.shape[-2]}"
            )
        return mesh_points[..., list(self.indices), :]


def _mirror_by_name(names: tuple[str, ...], swap: tuple[tuple[str, str], ...]) -> tuple[int, ...]:
    """Mirror of each name: the name with each ``(a, b)`` of ``swap`` exchanged (else itself)."""
    position = {n: i for i, n in enumerate(names)}
    mirror = []
    for name in names:
        other = name
        for a, b in swap:
            if a in name:
                other = name.replace(a, b)
                break
            if b in name:
                other = name.replace(b, a)
                break
        mirror.append(position[other])
    return tuple(mirror)


def _side_by_name(names: tuple[str, ...], right: str, left: str) -> tuple[int, ...]:
    return tuple(-1 if right in n else 1 if left in n else 0 for n in names)


def _upna54() -> Layout:
    # In face_filter.data.face_model's order (its LANDMARK_NAMES; the unit test checks).
    vertex = {
        "right_eyebrow_outer": 70,
        "right_eyebrow_2": 63,
        "right_eyebrow_middle": 105,
        "right_eyebrow_4": 66,
        "right_eyebrow_inner": 107,
        "left_eyebrow_inner": 336,
        "left_eyebrow_4": 296,
        "left_eyebrow_middle": 334,
        "left_eyebrow_2": 293,
        "left_eyebrow_outer": 300,
        "right_exocanthion": 33,
        "right_upper_lid_outer": 160,
        "right_palpebrale_superius": 159,
        "right_upper_lid_inner": 158,
        "right_endocanthion": 133,
        "right_lower_lid_inner": 153,
        "right_palpebrale_inferius": 145,
        "right_lower_lid_outer": 144,
        "left_endocanthion": 362,
        "left_upper_lid_inner": 385,
        "left_palpebrale_superius": 386,
        "left_upper_lid_outer": 387,
        "left_exocanthion": 263,
        "left_lower_lid_outer": 373,
        "left_palpebrale_inferius": 374,
        "left_lower_lid_inner": 380,
        "nasion": 168,
        "nasal_dorsum_upper": 197,
        "nasal_dorsum_lower": 5,
        "pronasale": 1,
        "subnasale": 2,
        "right_alare": 129,
        "right_alar_curvature": 98,
        "right_subalare": 97,
        "left_subalare": 326,
        "left_alar_curvature": 327,
        "left_alare": 358,
        "right_cheilion": 61,
        "upper_lip_right": 39,
        "labrale_superius": 0,
        "upper_lip_left": 269,
        "left_cheilion": 291,
        "lower_lip_left": 405,
        "labrale_inferius": 17,
        "lower_lip_right": 181,
        "right_zygion": 234,
        "right_cheek_contour": 132,
        "right_gonion": 136,
        "right_chin_contour": 176,
        "gnathion": 152,
        "left_chin_contour": 400,
        "left_gonion": 365,
        "left_cheek_contour": 361,
        "left_zygion": 454,
    }
    names = tuple(vertex)
    swap = (("right", "left"),)
    return Layout(
        "upna54",
        names,
        tuple(vertex[n] for n in names),
        _side_by_name(names, "right", "left"),
        _mirror_by_name(names, swap),
    )


# hri_msgs/FacialLandmarks: (constant name, index), and the face-mesh vertex of each.
_ROS4HRI: tuple[tuple[str, int, int], ...] = (
    ("RIGHT_EAR", 0, 34),
    ("RIGHT_PROFILE_1", 1, 227),
    ("RIGHT_PROFILE_2", 2, 137),
    ("RIGHT_PROFILE_3", 3, 177),
    ("RIGHT_PROFILE_4", 4, 215),
    ("RIGHT_PROFILE_5", 5, 135),
    ("RIGHT_PROFILE_6", 6, 170),
    ("RIGHT_PROFILE_7", 7, 171),
    ("MENTON", 8, 175),
    ("LEFT_PROFILE_7", 9, 396),
    ("LEFT_PROFILE_6", 10, 395),
    ("LEFT_PROFILE_5", 11, 364),
    ("LEFT_PROFILE_4", 12, 435),
    ("LEFT_PROFILE_3", 13, 401),
    ("LEFT_PROFILE_2", 14, 366),
    ("LEFT_PROFILE_1", 15, 447),
    ("LEFT_EAR", 16, 264),
    ("RIGHT_EYEBROW_OUTSIDE", 17, 70),
    ("RIGHT_EYEBROW_1", 18, 63),
    ("RIGHT_EYEBROW_2", 19, 105),
    ("RIGHT_EYEBROW_3", 20, 66),
    ("RIGHT_EYEBROW_INSIDE", 21, 107),
    ("LEFT_EYEBROW_INSIDE", 22, 336),
    ("LEFT_EYEBROW_3", 23, 296),
    ("LEFT_EYEBROW_2", 24, 334),
    ("LEFT_EYEBROW_1", 25, 293),
    ("LEFT_EYEBROW_OUTSIDE", 26, 300),
    ("SELLION", 27, 6),
    ("NOSE_1", 28, 197),
    ("NOSE_2", 29, 4),
    ("NOSE", 30, 1),
    ("NOSTRIL_1", 31, 242),
    ("NOSTRIL_2", 32, 141),
    ("NOSTRIL_3", 33, 94),
    ("NOSTRIL_4", 34, 370),
    ("NOSTRIL_5", 35, 462),
    ("RIGHT_EYE_OUTSIDE", 36, 130),
    ("RIGHT_EYE_TOP_1", 37, 29),
    ("RIGHT_EYE_TOP_2", 38, 28),
    ("RIGHT_EYE_INSIDE", 39, 243),
    ("RIGHT_EYE_BOTTOM_2", 40, 22),
    ("RIGHT_EYE_BOTTOM_1", 41, 24),
    ("LEFT_EYE_INSIDE", 42, 463),
    ("LEFT_EYE_TOP_2", 43, 258),
    ("LEFT_EYE_TOP_1", 44, 259),
    ("LEFT_EYE_OUTSIDE", 45, 359),
    ("LEFT_EYE_BOTTOM_1", 46, 254),
    ("LEFT_EYE_BOTTOM_2", 47, 252),
    ("MOUTH_OUTER_RIGHT", 48, 61),
    ("MOUTH_OUTER_TOP_1", 49, 40),
    ("MOUTH_OUTER_TOP_2", 50, 37),
    ("MOUTH_OUTER_TOP_3", 51, 0),
    ("MOUTH_OUTER_TOP_4", 52, 267),
    ("MOUTH_OUTER_TOP_5", 53, 270),
    ("MOUTH_OUTER_LEFT", 54, 291),
    ("MOUTH_OUTER_BOTTOM_5", 55, 321),
    ("MOUTH_OUTER_BOTTOM_4", 56, 314),
    ("MOUTH_OUTER_BOTTOM_3", 57, 17),
    ("MOUTH_OUTER_BOTTOM_2", 58, 84),
    ("MOUTH_OUTER_BOTTOM_1", 59, 91),
    ("MOUTH_INNER_RIGHT", 60, 62),
    ("MOUTH_INNER_TOP_1", 61, 41),
    ("MOUTH_INNER_TOP_2", 62, 12),
    ("MOUTH_INNER_TOP_3", 63, 271),
    ("MOUTH_INNER_LEFT", 64, 292),
    ("MOUTH_INNER_BOTTOM_3", 65, 403),
    ("MOUTH_INNER_BOTTOM_2", 66, 15),
    ("MOUTH_INNER_BOTTOM_1", 67, 179),
    ("RIGHT_PUPIL", 68, RIGHT_IRIS_CENTRE),
    ("LEFT_PUPIL", 69, LEFT_IRIS_CENTRE),
)

#: dlib / OpenPose side of each of the 70 points (subject's right −1, left +1, midline 0): the
#: jaw 0–7 right, 8 chin, 9–16 left; points along the lips go from the right corner round.
_ROS4HRI_SIDES = (
    (-1,) * 8 + (0,) + (1,) * 8  # contour 0-16
    + (-1,) * 5 + (1,) * 5  # eyebrows 17-26
    + (0,) * 4  # nose bridge 27-30
    + (-1, -1, 0, 1, 1)  # nostrils 31-35
    + (-1,) * 6 + (1,) * 6  # eyes 36-47
    + (-1, -1, -1, 0, 1, 1, 1)  # outer upper lip 48-54
    + (1, 1, 0, -1, -1)  # outer lower lip 55-59 (left corner back to the right)
    + (-1, -1, 0, 1, 1)  # inner upper lip 60-64
    + (1, 0, -1)  # inner lower lip 65-67
    + (-1, 1)  # pupils 68, 69
)  # fmt: skip

#: Mirror of each dlib / OpenPose point (by position in the 68-point scheme).
_ROS4HRI_MIRROR = (
    tuple(range(16, -1, -1))  # contour
    + tuple(range(26, 16, -1))  # eyebrows
    + (27, 28, 29, 30)
    + (35, 34, 33, 32, 31)
    + (45, 44, 43, 42, 47, 46)  # right eye -> left eye
    + (39, 38, 37, 36, 41, 40)  # left eye -> right eye
    + (54, 53, 52, 51, 50, 49, 48)
    + (59, 58, 57, 56, 55)
    + (64, 63, 62, 61, 60)
    + (67, 66, 65)
    + (69, 68)
)  # fmt: skip


def _ros4hri70() -> Layout:
    order = sorted(_ROS4HRI, key=lambda row: row[1])
    return Layout(
        "ros4hri70",
        tuple(row[0] for row in order),
        tuple(row[2] for row in order),
        _ROS4HRI_SIDES,
        _ROS4HRI_MIRROR,
    )


def _mediapipe478() -> Layout:
    mirror = mediapipe_mirror()
    side = mediapipe_side()
    n = MEDIAPIPE_REFINED_POINTS
    return Layout(
        "mediapipe478",
        tuple(f"mediapipe_{i}" for i in range(n)),
        tuple(range(n)),
        tuple(side.get(i, 0) for i in range(n)),  # 0 where the side is not tabulated
        tuple(mirror.get(i, i) for i in range(n)),  # itself where the mirror is not tabulated
    )


UPNA54 = _upna54()
ROS4HRI70 = _ros4hri70()
MEDIAPIPE478 = _mediapipe478()

#: The layouts by ``--layout`` name.
LAYOUTS: dict[str, Layout] = {layout.name: layout for layout in (UPNA54, ROS4HRI70, MEDIAPIPE478)}
