"""Parameter profiles: the defaults one kind of input needs, kept in one place.

A profile is a set of parameter values that sit *under* what the user sets and *over* the
parameter table's defaults: ``value = user's value, else profile's value, else table default``.

- ``paper``: the table defaults, i.e. the paper's settings (random walk, the synthetic UPNA-like
  database's noise). The reproduction (``face-filter experiment``, ``demo``, ``publisher_node``)
  runs on it.
- ``real_faces``: the settings measured on real faces from MediaPipe's face mesh (``face-filter
  detect``, ``landmark_detector_node``, ROS4HRI's hri_face_detect); measured in
  docs/results/REAL_VIDEO.md.

Each product (``landmarks``: filter_node, ekf_node, ukf_node; ``head_pose``: head_pose_node) has
its own values. :func:`profile_values` is the one accessor.
"""

from __future__ import annotations

from typing import Any

PROFILE_NAMES = ("paper", "real_faces")
PRODUCTS = ("landmarks", "head_pose")

# The values each profile sets, per product; absent names keep the table's default.
PROFILES: dict[str, dict[str, dict[str, Any]]] = {
    "paper": {"landmarks": {}, "head_pose": {}},
    "real_faces": {
        "landmarks": {
            # config/real_faces.yaml of the earlier real-video study (docs/results/REAL_VIDEO.md)
            "model": "constant_velocity",
            "acceleration_noise_std": 0.1,
        },
        "head_pose": {
            # Measured on the three shared clips (docs/results/REAL_VIDEO.md, "Head pose on
            # real faces"; bench/real_video/real_face_pose_noise.py): MediaPipe's 2D landmarks
            # are white to 0.3-1.2 px, but the rigid mean face misses a real face by 6-8.5 px RMS
            # (shape, expression), which R must carry. sigma_px = 8 px with slower motion
            # (sigma_a 0.1 m/s^2, sigma_alpha 0.3 rad/s^2) gives a mean NIS per degree of freedom
            # of 1.03, 1.18 and 0.95 (rigid_head_2d, EKF); the paper's 1 px gave 55-70.
            "pose.pixel_noise_std": 8.0,
            "pose.acceleration_noise_std": 0.1,
            "pose.angular_acceleration_noise_std": 0.3,
        },
    },
}


def profile_values(profile: str, product: str) -> dict[str, Any]:
    """The parameter values ``profile`` sets for ``product`` (a copy); KeyError names a bad one."""
    if profile not in PROFILES:
        raise KeyError(f"unknown profile {profile!r}: expected one of {', '.join(PROFILE_NAMES)}")
    if product not in PRODUCTS:
        raise KeyError(f"unknown product {product!r}: expected one of {', '.join(PRODUCTS)}")
    return dict(PROFILES[profile][product])
