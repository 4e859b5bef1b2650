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
its own values; ``annotate`` holds the landmark values that ``face-filter annotate VIDEO|BAG``'s
offline smoother sets over ``landmarks`` (a smoother sees the future, so it takes a smaller σ_a
than a live filter can afford in lag). :func:`profile_values` is the one accessor.
"""

from __future__ import annotations

from typing import Any

PROFILE_NAMES = ("paper", "real_faces")
PRODUCTS = ("landmarks", "head_pose", "annotate")

# The values each profile sets, per product; absent names keep the table's default.
PROFILES: dict[str, dict[str, dict[str, Any]]] = {
    "paper": {"landmarks": {}, "head_pose": {}, "annotate": {}},
    "real_faces": {
        "landmarks": {
            # config/real_faces.yaml of the earlier real-video study (docs/results/REAL_VIDEO.md)
            "model": "constant_velocity",
            "acceleration_noise_std": 0.1,
        },
        "head_pose": {},
        "annotate": {
            # the RTS over constant velocity at σ_a = 0.1 m/s²: J 0.007-0.016 x raw at |lag| <=
            # 0.5 ms on the long tracks of the three clips, against 0.020-0.076 at 1 m/s²
            # (docs/results/REAL_VIDEO.md › Annotating real video); the RTS runs on x, y, z
            # (core.smoother's axis blocks), whatever coordinates the live filters use
            "coordinates": "cartesian",
            "model": "constant_velocity",
            "acceleration_noise_std": 0.1,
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
