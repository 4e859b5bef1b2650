"""Rigid-head geometry: UPNA angles -> rotation matrices, pose -> landmarks, pinhole projection.

Conventions (docs/DESIGN.md › Units and frames): millimetres and degrees, camera optical frame (x
right, y down, z forward). UPNA gives a head pose as ``[Tx Ty Tz Roll Yaw Pitch]``; the angles
rotate about the camera axes z (roll), y (yaw) and x (pitch). The right-handed elementary rotations
are::

    Rx(a) = [[1, 0, 0], [0, c, -s], [0, s, c]]
    Ry(a) = [[c, 0, s], [0, 1, 0], [-s, 0, c]]          c = cos a, s = sin a
    Rz(a) = [[c, -s, 0], [s, c, 0], [0, 0, 1]]

and the default order ``"zyx"`` is R = Rz(roll)·Ry(yaw)·Rx(pitch).
"""

from __future__ import annotations

import numpy as np

#: Which UPNA angle rotates about which axis.
AXIS_ANGLE = {"x": "pitch", "y": "yaw", "z": "roll"}
_AXIS_INDEX = {"x": 0, "y": 1, "z": 2}


def _check_order(order: str) -> str:
    if sorted(order) != ["x", "y", "z"]:
        raise ValueError(f"order must be a permutation of 'xyz', got {order!r}")
    return order


def _elementary(axis: str, angle_rad: np.ndarray) -> np.ndarray:
    """Right-handed rotation by ``angle_rad`` about ``axis``: ``angle_rad.shape + (3, 3)``."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    i = _AXIS_INDEX[axis]
    j, k = (i + 1) % 3, (i + 2) % 3
    rot = np.zeros(angle_rad.shape + (3, 3))
    rot[..., i, i] = 1.0
    rot[..., j, j] = c
    rot[..., k, k] = c
    rot[..., j, k] = -s
    rot[..., k, j] = s
    return rot


def rotation_matrices(roll_deg, yaw_deg, pitch_deg, order: str = "zyx") -> np.ndarray:
    """Rotation matrices of UPNA angles, vectorised over frames.

    R = R_{order[0]} · R_{order[1]} · R_{order[2]}, with x ↔ pitch, y ↔ yaw, z ↔ roll; the default
    ``"zyx"`` is R = Rz(roll)·Ry(yaw)·Rx(pitch). Angles in degrees, any (equal) shape S;
    returns S + (3, 3), e.g. (T, 3, 3) for T frames.
    """
    angles_deg = {"roll": roll_deg, "yaw": yaw_deg, "pitch": pitch_deg}
    factors = [
        _elementary(a, np.deg2rad(np.asarray(angles_deg[AXIS_ANGLE[a]], dtype=float)))
        for a in _check_order(order)
    ]
    return factors[0] @ factors[1] @ factors[2]


def landmarks_from_pose(model_mm: np.ndarray, pose: np.ndarray, order: str = "zyx") -> np.ndarray:
    """Landmarks of a rigid head: p_{k,i} = R_k · m_i + T_k.

    ``model_mm`` (N, 3) mm in the head frame; ``pose`` (T, 6) rows ``[Tx Ty Tz Roll Yaw Pitch]``
    in mm and degrees (any leading shape works). Returns (T, N, 3) mm in the camera frame.
    """
    pose = np.asarray(pose, dtype=float)
    rot = rotation_matrices(pose[..., 3], pose[..., 4], pose[..., 5], order)
    rotated = np.einsum("...ij,nj->...ni", rot, np.asarray(model_mm, dtype=float))
    return rotated + pose[..., None, :3]


def project_pinhole(points_mm: np.ndarray, focal_length_px, principal_point_px) -> np.ndarray:
    """Pinhole projection u = fx·x/z + cx, v = fy·y/z + cy.

    ``points_mm`` (..., N, 3) in the camera optical frame (any length unit: only ratios matter);
    ``focal_length_px`` = (fx, fy), ``principal_point_px`` = (cx, cy). Returns (..., N, 2) pixels.
    """
    points_mm = np.asarray(points_mm, dtype=float)
    return points_mm[..., :2] / points_mm[..., 2:3] * np.asarray(
        focal_length_px, dtype=float
    ) + np.asarray(principal_point_px, dtype=float)


def rotation_to_upna_angles(rot: np.ndarray, order: str = "zyx") -> np.ndarray:
    """UPNA angles of rotation matrices: the inverse of :func:`rotation_matrices`.

    For R = R_a(θ1)·R_b(θ2)·R_c(θ3) with axes (a, b, c) = (i, j, k) and ε = +1 if (i, j, k) is an
    even permutation of (0, 1, 2), else −1 (Tait–Bryan angles)::

        θ2 = asin(ε·R[i, k]),  θ1 = atan2(−ε·R[j, k], R[k, k]),  θ3 = atan2(−ε·R[i, j], R[i, i])

    so for ``"zyx"``: yaw = asin(−R[2, 0]), roll = atan2(R[1, 0], R[0, 0]),
    pitch = atan2(R[2, 1], R[2, 2]). θ2 lies in [−90°, 90°]; at θ2 = ±90° (gimbal lock) θ1 and θ3
    are not unique. ``rot`` (..., 3, 3); returns (..., 3) ``[roll, yaw, pitch]`` in degrees.
    """
    i, j, k = (_AXIS_INDEX[a] for a in _check_order(order))
    rot = np.asarray(rot, dtype=float)
    eps = 1.0 if (j - i) % 3 == 1 else -1.0
    theta = {
        order[0]: np.arctan2(-eps * rot[..., j, k], rot[..., k, k]),
        order[1]: np.arcsin(np.clip(eps * rot[..., i, k], -1.0, 1.0)),
        order[2]: np.arctan2(-eps * rot[..., i, j], rot[..., i, i]),
    }
    return np.rad2deg(np.stack([theta["z"], theta["y"], theta["x"]], axis=-1))
