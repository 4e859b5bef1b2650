"""Camera intrinsics and the face-size depth prior that turns face-mesh pixels into metres.

A monocular face mesh gives each point's image position (u, v) in pixels and a relative depth
z_px (MediaPipe's normalised z times the image width: "roughly the same scale as x", origin near
the head's centre, negative towards the camera). The absolute depth comes from a prior on the
face's size: the distance between the two iris centres (mesh points 468 and 473; the eye centres
(33+133)/2 and (263+362)/2 on an unrefined mesh) is taken to be ``ipd_m`` (default 63 mm, the
adult mean interpupillary distance, N. A. Dodgson, "Variation and extrema of human interpupillary
distance", Proc. SPIE 5291, 2004). With d the eyes' distance measured in the mesh's own pixel
units, in 3D (Δu, Δv, Δz_px) so that it does not shrink when the head turns,

    s = ipd / d            (metres per pixel at the face),
    Z0 = f_x · s           (depth of the mesh's origin),
    Z_i = Z0 + s · z_px_i,
    X_i = (u_i − c_x) · Z_i / f_x,   Y_i = (v_i − c_y) · Z_i / f_y,

in the camera optical frame (x right, y down, z forward). The projection of (X_i, Y_i, Z_i) is
(u_i, v_i) exactly, whatever the prior: the prior scales the face's distance, never its image.
Lens distortion is not removed (pass a rectified video, or accept its error at the image edges).

Intrinsics come from a CameraInfo YAML as ``camera_calibration`` writes it, from a horizontal
field of view, or by default f_x = f_y = image width and the principal point at the image centre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from face_filter.core.layouts import LEFT_IRIS_CENTRE, RIGHT_IRIS_CENTRE

DEFAULT_IPD_M = 0.063
_RIGHT_EYE_CORNERS = (33, 133)
_LEFT_EYE_CORNERS = (263, 362)


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of one video, pixels; ``source`` says where they came from.

    Examples
    --------
    >>> Intrinsics.default(640, 360).fx
    640.0
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion_model: str = "plumb_bob"
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
    source: str = "default f = image width"

    @classmethod
    def default(cls, width: int, height: int) -> Intrinsics:
        """f_x = f_y = width, principal point at the image centre ((w − 1)/2, (h − 1)/2)."""
        return cls(width, height, float(width), float(width), (width - 1) / 2, (height - 1) / 2)

    @classmethod
    def from_fov(cls, width: int, height: int, fov_deg: float) -> Intrinsics:
        """Square pixels with horizontal field of view ``fov_deg``: f = (w/2) / tan(fov/2)."""
        if not 0 < fov_deg < 180:
            raise ValueError(f"--fov must be in (0, 180) degrees, got {fov_deg}")
        f = (width / 2) / math.tan(math.radians(fov_deg) / 2)
        return cls(
            width, height, f, f, (width - 1) / 2, (height - 1) / 2, source=f"--fov {fov_deg:g}"
        )

    @classmethod
    def from_k(
        cls,
        width: int,
        height: int,
        k: np.ndarray,
        distortion_model: str,
        distortion: tuple[float, ...],
        source: str,
    ) -> Intrinsics:
        """From a row-major 3×3 K as 9 numbers (checked by :func:`valid_k`): f_x = K[0],
        f_y = K[4], c = (K[2], K[5])."""
        return cls(
            width,
            height,
            float(k[0]),
            float(k[4]),
            float(k[2]),
            float(k[5]),
            distortion_model,
            distortion,
            source=source,
        )

    @property
    def k(self) -> np.ndarray:
        """The 3×3 camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def p(self) -> np.ndarray:
        """The 3×4 projection matrix [K | 0]."""
        return np.hstack([self.k, np.zeros((3, 1))])


def intrinsics_from_camera_info(data: Any, name: str = "--camera-info") -> Intrinsics:
    """Intrinsics from a parsed CameraInfo YAML (``image_width``, ``image_height``,
    ``camera_matrix: {rows: 3, cols: 3, data: [...]}``, optional ``distortion_model`` and
    ``distortion_coefficients``); ValueError naming ``name`` and the missing or bad key."""
    if not isinstance(data, dict):
        raise ValueError(f"{name}: not a CameraInfo YAML mapping")
    try:
        width, height = int(data["image_width"]), int(data["image_height"])
        k = np.asarray(data["camera_matrix"]["data"], dtype=float)
    except (KeyError, TypeError, ValueError) as err:
        raise ValueError(
            f"{name}: needs image_width, image_height and camera_matrix.data ({err!r})"
        ) from None
    if not valid_k(k):
        raise ValueError(f"{name}: camera_matrix.data must be 9 finite numbers with fx, fy > 0")
    if width <= 0 or height <= 0:
        raise ValueError(f"{name}: image_width and image_height must be positive")
    coefficients = data.get("distortion_coefficients") or {}
    distortion = tuple(float(c) for c in (coefficients.get("data") or ()))
    return Intrinsics.from_k(
        width, height, k, str(data.get("distortion_model", "plumb_bob")), distortion, name
    )


def valid_k(k: np.ndarray) -> bool:
    """Whether ``k`` is a camera matrix as 9 finite numbers with f_x = K[0] > 0, f_y = K[4] > 0."""
    return k.shape == (9,) and bool(np.all(np.isfinite(k))) and k[0] > 0 and k[4] > 0


def eye_distance_px(mesh: np.ndarray) -> np.ndarray:
    """Distance between the eyes' centres in (u, v, z_px), (...,) pixels, of (..., 468|478, 3)
    mesh points: the iris centres on a refined mesh, else the mid-points of the eye corners."""
    mesh = np.asarray(mesh, dtype=float)
    if mesh.shape[-2] > LEFT_IRIS_CENTRE:
        right, left = mesh[..., RIGHT_IRIS_CENTRE, :], mesh[..., LEFT_IRIS_CENTRE, :]
    else:
        right = mesh[..., list(_RIGHT_EYE_CORNERS), :].mean(axis=-2)
        left = mesh[..., list(_LEFT_EYE_CORNERS), :].mean(axis=-2)
    return np.linalg.norm(left - right, axis=-1)


def backproject(
    points_px: np.ndarray,
    eye_distance: np.ndarray | float,
    intrinsics: Intrinsics,
    ipd_m: float = DEFAULT_IPD_M,
) -> np.ndarray:
    """(..., N, 3) metres in the camera optical frame of (..., N, 3) (u, v, z_px) points whose
    face has eye distance ``eye_distance`` (..., px), by the module docstring's equations; a face
    whose eye distance is not positive (degenerate) is all-NaN, never ±Inf."""
    points_px = np.asarray(points_px, dtype=float)
    distance = np.asarray(eye_distance, dtype=float)[..., None]
    with np.errstate(divide="ignore", invalid="ignore"):  # a degenerate face becomes NaN
        scale = np.where(distance > 0, ipd_m / distance, np.nan)  # m per px, (..., 1)
    depth = intrinsics.fx * scale + scale * points_px[..., 2]
    x = (points_px[..., 0] - intrinsics.cx) * depth / intrinsics.fx
    y = (points_px[..., 1] - intrinsics.cy) * depth / intrinsics.fy
    return np.stack([x, y, depth], axis=-1)


def measure(
    mesh: np.ndarray, layout, intrinsics: Intrinsics, ipd_m: float = DEFAULT_IPD_M
) -> tuple[np.ndarray, np.ndarray]:
    """The layout's landmarks of (..., 478, 3) face-mesh points (u, v, z_px): metres in the camera
    optical frame ((..., N, 3), :func:`backproject` with the eyes' distance of the whole mesh) and
    pixels ((..., N, 2)). ``face-filter detect`` and ``landmark_detector_node`` both measure
    through this function, so a bag and a live stream of the same video hold the same numbers.

    Examples
    --------
    >>> from face_filter.core.layouts import UPNA54
    >>> mesh = np.zeros((478, 3)); mesh[468, 0], mesh[473, 0] = 100.0, 163.0
    >>> metres, pixels = measure(mesh, UPNA54, Intrinsics.default(640, 480))
    >>> metres.shape, pixels.shape, float(metres[0, 2])
    ((54, 3), (54, 2), 0.64)
    """
    mesh = np.asarray(mesh, dtype=np.float64)
    points = layout.take(mesh)
    metres = backproject(points, eye_distance_px(mesh), intrinsics, ipd_m)
    return metres, points[..., :2]


def project(points_m: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Pinhole projection (..., N, 3) metres -> (..., N, 2) pixels (u, v); NaN stays NaN."""
    points_m = np.asarray(points_m, dtype=float)
    z = points_m[..., 2]
    u = intrinsics.fx * points_m[..., 0] / z + intrinsics.cx
    v = intrinsics.fy * points_m[..., 1] / z + intrinsics.cy
    return np.stack([u, v], axis=-1)
