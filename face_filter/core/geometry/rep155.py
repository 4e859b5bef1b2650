"""REP-155 (ROS4HRI) face and gaze frames from a head pose, and the pose covariance in them.

The pose filters (``pose.filters``, ``pose.models``) estimate R, T with p = R m + T: R rotates
the face model's coordinates into the camera optical frame (REP-103 optical: x right, y down,
z forward out of the lens) and T is the model origin there. The face model frame
(``face_filter.data.face_model``) is the optical frame of a frontal face: x to the subject's
left, y down, z into the head; its origin lies inside the head, behind the face.

REP-155 names two frames per face ``<id>``:

``face_<id>``
    origin at the sellion (the deepest point of the nasal bridge, between the eyes); x forward,
    out of the face; z up, toward the scalp; y to the face's left (right-handed, REP-103 body
    convention). In the model's coordinates its axes are x_f = −e_z, y_f = +e_x, z_f = −e_y, so

        R_face = R · M,   M = [[0, 1, 0], [0, 0, −1], [−1, 0, 0]]  (columns x_f, y_f, z_f)
        t_face = R s + T  (s: the sellion in the model, m)

``gaze_<id>``
    collocated with ``face_<id>``, in the optical convention, z along the gaze. Without an eye
    gaze estimate the gaze is the face's forward axis, so the gaze frame is a fixed rotation of
    the face frame: z_g = x_f, x_g = −y_f (the face's right, the image right as the face sees
    it), y_g = −z_f (down):

        R_gaze = R_face · G,   G = [[0, 0, 1], [−1, 0, 0], [0, −1, 0]]

    G equals hri_face_detect's ``quaternion_from_euler(−π/2, 0, −π/2)`` (static x-y-z axes).

Quaternions here are in ROS order (x, y, z, w) with w ≥ 0, R(q) the usual active rotation taking
child-frame coordinates to parent-frame coordinates (``geometry_msgs/Transform``). A frontal face
(R = I) seen in an optical parent frame has the face frame x = −z_cam, y = +x_cam, z = −y_cam,
i.e. q_face = (0.5, 0.5, −0.5, 0.5), and the gaze frame q_gaze = (0, 1, 0, 0) (a half turn about
the camera's y: the gaze z points back at the camera).

Covariance: the filter's 6 × 6 covariance is of (δT, δθ), δθ the left rotation error about the
camera axes (R = Exp(δθ) R̂). ``geometry_msgs/PoseWithCovariance`` wants (x, y, z, rotation about
the parent's fixed X, Y, Z): the same left error, since R_face = Exp(δθ) R̂ M. Only the origin
moves, from T to R s + T: δt = δT − [R s]× δθ, so Σ_face = J Σ Jᵀ with J = [[I, −[R s]×], [0, I]].
Re-expressed in another parent frame B (R_B: optical-frame vectors to B), both blocks rotate:
Σ_B = diag(R_B, R_B) Σ_face diag(R_B, R_B)ᵀ.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from face_filter.core.geometry.rotations import hat, quat_from_matrix

#: Columns: the face_<id> axes (forward, left, up) in the face model's coordinates.
MODEL_TO_FACE = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])
#: Columns: the gaze_<id> axes (right, down, gaze) in face_<id> coordinates.
FACE_TO_GAZE = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def face_frame_id(face_id: str) -> str:
    """``face_<id>``, REP-155's TF frame of a face."""
    return f"face_{face_id}"


def gaze_frame_id(face_id: str) -> str:
    """``gaze_<id>``, REP-155's TF frame of a face's gaze."""
    return f"gaze_{face_id}"


def quat_xyzw_from_matrix(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion (..., 4) in ROS order (x, y, z, w), w ≥ 0, of rotation matrices (..., 3, 3).

    Examples
    --------
    >>> quat_xyzw_from_matrix(MODEL_TO_FACE).round(3).tolist()
    [0.5, 0.5, -0.5, 0.5]
    """
    q_wxyz = quat_from_matrix(np.asarray(rotation, dtype=float))
    return np.concatenate([q_wxyz[..., 1:], q_wxyz[..., :1]], axis=-1)


@dataclass(frozen=True)
class FrameTransform:
    """A child frame in its parent: p_parent = rotation · p_child + translation_m.

    ``quat_xyzw`` is ``rotation`` as a ROS quaternion (x, y, z, w), computed once (the fields are
    not changed in place); shapes (..., 3), (..., 4), (..., 3, 3) for a batch of poses.
    """

    translation_m: np.ndarray
    rotation: np.ndarray

    @cached_property
    def quat_xyzw(self) -> np.ndarray:
        return quat_xyzw_from_matrix(self.rotation)


def face_frame(
    rotation: np.ndarray, translation_m: np.ndarray, sellion_m: np.ndarray
) -> FrameTransform:
    """``face_<id>`` in the camera optical frame from a filter's pose.

    Parameters
    ----------
    rotation : (..., 3, 3)
        R of p = R m + T (face model → camera optical frame).
    translation_m : (..., 3)
        T, m.
    sellion_m : (3,) or (..., 3)
        The sellion in face model coordinates, m (``face_model_70.sellion_mm() / 1000``).

    Returns
    -------
    FrameTransform
        translation R s + T and rotation R · ``MODEL_TO_FACE``.

    Examples
    --------
    >>> f = face_frame(np.eye(3), np.array([0.0, 0.0, 1.0]), np.array([0.0, -0.015, -0.09]))
    >>> f.translation_m.tolist(), f.quat_xyzw.round(3).tolist()
    ([0.0, -0.015, 0.91], [0.5, 0.5, -0.5, 0.5])
    """
    R = np.asarray(rotation, dtype=float)
    origin = np.einsum("...ij,...j->...i", R, np.asarray(sellion_m, dtype=float))
    return FrameTransform(origin + np.asarray(translation_m, dtype=float), R @ MODEL_TO_FACE)


def gaze_in_face() -> FrameTransform:
    """``gaze_<id>`` in ``face_<id>``: no translation, rotation ``FACE_TO_GAZE``.

    Examples
    --------
    >>> gaze_in_face().quat_xyzw.round(3).tolist()
    [-0.5, 0.5, -0.5, 0.5]
    """
    return FrameTransform(np.zeros(3), FACE_TO_GAZE.copy())


def gaze_frame(face: FrameTransform) -> FrameTransform:
    """``gaze_<id>`` in the parent of ``face``: same origin, rotation R_face · ``FACE_TO_GAZE``."""
    return FrameTransform(np.array(face.translation_m, copy=True), face.rotation @ FACE_TO_GAZE)


def rotate_covariance(covariance: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """diag(A, A) Σ diag(A, A)ᵀ: a (position, rotation-vector) covariance in rotated axes.

    ``rotation`` A (..., 3, 3) maps the current axes' coordinates to the new axes'
    (for the face's own axes, A = R_faceᵀ).
    """
    A = np.asarray(rotation, dtype=float)
    block = np.zeros(A.shape[:-2] + (6, 6))
    block[..., :3, :3] = A
    block[..., 3:, 3:] = A
    return block @ np.asarray(covariance, dtype=float) @ np.swapaxes(block, -1, -2)


def face_pose_covariance(
    covariance: np.ndarray,
    rotation: np.ndarray,
    sellion_m: np.ndarray,
    parent_rotation: np.ndarray | None = None,
) -> np.ndarray:
    """The 6 × 6 covariance of ``face_<id>``'s pose, ROS order (x, y, z, rot X, rot Y, rot Z).

    Parameters
    ----------
    covariance : (..., 6, 6)
        Covariance of (δT [m], δθ [rad]) of the filter (``pose_covariance``), δθ about the
        camera axes.
    rotation : (..., 3, 3)
        The filter's R.
    sellion_m : (3,) or (..., 3)
        The face frame's origin in model coordinates, m.
    parent_rotation : (3, 3) or (..., 3, 3), optional
        R_B mapping camera optical coordinates to the pose's parent frame B; None keeps the
        optical frame.

    Returns
    -------
    (..., 6, 6)
        J Σ Jᵀ, J = [[I, −[R s]×], [0, I]], then rotated by diag(R_B, R_B) when given.
    """
    R = np.asarray(rotation, dtype=float)
    lever = np.einsum("...ij,...j->...i", R, np.asarray(sellion_m, dtype=float))
    J = np.broadcast_to(np.eye(6), lever.shape[:-1] + (6, 6)).copy()
    J[..., :3, 3:] = -hat(lever)
    out = J @ np.asarray(covariance, dtype=float) @ np.swapaxes(J, -1, -2)
    if parent_rotation is not None:
        out = rotate_covariance(out, parent_rotation)
    return 0.5 * (out + np.swapaxes(out, -1, -2))
