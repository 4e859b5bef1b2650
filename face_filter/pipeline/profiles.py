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

The parameter ``profile`` (:func:`profile_param`: ``auto``, ``paper``, ``real_faces``) picks one;
``auto`` (the default) is decided by :func:`choose_profile` from where the input comes from:
``real_faces`` on the real-face path (per-face topics under ``/humans/faces`` — the layout
``face-filter detect`` bags, ``landmark_detector_node`` and ROS4HRI's ``hri_face_detect`` share —,
``face_id_source`` ``namespace``, ``hri.input``), ``paper`` otherwise (the synthetic publisher's
``landmarks/measured``). :func:`apply_profile` merges the values.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace
from typing import Any

from face_filter.pipeline.parameters import Param

PROFILE_NAMES = ("paper", "real_faces")
PROFILE_CHOICES = ("auto", *PROFILE_NAMES)
PRODUCTS = ("landmarks", "head_pose", "annotate")
REAL_FACES_NAMESPACE = "/humans/faces"

# The values each profile sets, per product; absent names keep the table's default.
PROFILES: dict[str, dict[str, dict[str, Any]]] = {
    "paper": {"landmarks": {}, "head_pose": {}, "annotate": {}},
    "real_faces": {
        "landmarks": {
            # image coordinates + one fused depth, noise from the stream: the best causal method
            # of the frontier in docs/results/REAL_VIDEO.md (bench/real_video/frontier.py)
            "coordinates": "image_depth",
            "model": "constant_velocity",
            # the image coordinates as a rigid head plus slow per-landmark offsets
            # (core/filters/rigid_image.py): 49-92 % of MediaPipe's image jitter on the shared
            # clips is a motion of the whole face, the rest is averaged with σ_def 0.05 s^-2,
            # the least pixel jitter whose expression (similarity-aligned shape) lag stays
            # <= half a frame on liveportrait_d3 and d14 (Hamilton held out); REAL_VIDEO.md ›
            # Rigid head plus slow offsets
            "image_depth.image_model": "rigid_offsets",
            # σ_ab 0.8 s^-2 on the rigid span and σ_Z 0.4 m/s^2: the most even margin on the
            # 18-clip stress set (bench/real_video/clip_variants.py; REAL_VIDEO.md › Clips the
            # setting was not chosen on): the depth of a small face lagged 38-67 ms at σ_Z 0.2,
            # and σ_ab 0.5 lagged Hamilton at 2x speed and at half size beyond One Euro's lag +
            # 5 ms; 16 of 18 clips meet (14 before), the least margins 8 % of the lag bound on
            # half-size Hamilton and 13 % of the J bound on d14 at 2x speed
            "image_depth.image_acceleration_std": 0.8,
            "image_depth.depth_acceleration_std": 0.4,
        },
        "head_pose": {
            # Measured on the three shared clips (docs/results/REAL_VIDEO.md, "Head pose on
            # real faces"; bench/real_video/real_face_pose_noise.py, pose_jitter.py,
            # pose_noise_tuning.py): the face model is the anthropometric mean face of the layout
            # (54 points for detect's upna54, 70 for ros4hri70), not a synthetic user's. R
            # follows the face's size (noise_scale face_size, core/pose/models.py): the rigid
            # mean face misses a real face by 6-9 % of its image radius (2.0 px on Hamilton's
            # 32 px faces, 7.8-8.6 px on 100 px ones; k 0.08) above a 0.5 px floor (MediaPipe's
            # landmarks are white to 0.3-1.2 px); in 3D the per-point misfit is metric (5.4-6.1
            # mm on every clip; sigma_m 5 mm) and the depth from the face's image size carries a
            # common relative error k_z Z (k_z 0.04 /m). Process noise sigma_a 1 m/s^2, sigma_alpha
            # 4 rad/s^2: the least worst-case lag with jitter <= 0.25 x the per-frame fit's and
            # NIS/dof in [0.7, 1.4] on every clip, 2D and 3D; each held-out clip's own choice
            # (made on the other two) in REAL_VIDEO.md. The fixed 8 px / 7 mm R it replaces
            # missed Hamilton's lag (2.9 frames in 2D) and its 3D jitter (0.53 x, NIS 3.3).
            "face_model.source": "mean",
            "pose.noise_scale": "face_size",
            "pose.relative_noise_std": 0.08,
            "pose.pixel_noise_std": 0.5,
            "pose.depth_noise_per_m": 0.04,
            "pose.measurement_noise_std": 0.005,
            "pose.acceleration_noise_std": 1.0,
            "pose.angular_acceleration_noise_std": 4.0,
        },
        "annotate": {
            # the RTS over constant velocity at σ_a = 0.1 m/s²: J 0.007-0.016 x raw at |lag| <=
            # 0.5 ms on the long tracks of the three clips, against 0.020-0.076 at 1 m/s²
            # (docs/results/REAL_VIDEO.md › Annotating real video); the RTS runs on x, y, z
            # (core.filters.smoother's axis blocks), whatever coordinates the live filters use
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


def profile_param() -> Param:
    """The ``profile`` row both products declare (read-only: it decides the other defaults)."""
    return Param(
        "profile",
        "auto",
        "Defaults for the input: 'paper' (the reproduction's table defaults), 'real_faces' "
        "(measured on MediaPipe faces, docs/results/REAL_VIDEO.md) or 'auto' (real_faces when "
        f"the input comes from per-face topics under {REAL_FACES_NAMESPACE}, face_id_source "
        "'namespace' or hri.input; paper otherwise); a value the user sets always wins",
        choices=PROFILE_CHOICES,
        read_only=True,
    )


@dataclass(frozen=True)
class ProfileChoice:
    """The profile in force and why (``reason``: ``set`` or ``auto: ...``)."""

    name: str
    reason: str

    @property
    def log_line(self) -> str:
        """The start-up line, e.g. ``profile real_faces (auto: input under /humans/faces)``."""
        return f"profile {self.name} ({self.reason})"


def under_namespace(topic: str, namespace: str = REAL_FACES_NAMESPACE) -> bool:
    """True if the absolute ``topic`` lies under ``namespace`` (``/humans/faces/f0/...``)."""
    prefix = namespace.rstrip("/") + "/"
    return bool(namespace.strip("/")) and topic.startswith(prefix)


def choose_profile(
    requested: str,
    *,
    input_topic: str = "",
    face_id_source: str = "none",
    faces_namespace: str = REAL_FACES_NAMESPACE,
    hri_input: bool = False,
    recorded: str = "",
) -> ProfileChoice:
    """The profile for ``requested`` (``auto``, ``paper``, ``real_faces``): an explicit name is
    kept; ``auto`` is ``real_faces`` when ``recorded`` (a bag's marker) says so, with
    ``hri_input``, with ``face_id_source`` ``namespace``, or when ``input_topic`` (absolute, after
    remapping) lies under :data:`REAL_FACES_NAMESPACE` or ``faces_namespace``; else ``paper``.
    ValueError for an unknown name."""
    if requested not in PROFILE_CHOICES:
        raise ValueError(
            f"invalid parameter 'profile' = {requested!r}: must be one of "
            + ", ".join(repr(c) for c in PROFILE_CHOICES)
        )
    if requested != "auto":
        return ProfileChoice(requested, "set")
    if recorded in PROFILE_NAMES:
        return ProfileChoice(recorded, "auto: recorded in the bag")
    if hri_input:
        return ProfileChoice("real_faces", "auto: hri.input")
    if face_id_source == "namespace":
        return ProfileChoice("real_faces", f"auto: per-face topics under {faces_namespace}")
    for namespace in dict.fromkeys((REAL_FACES_NAMESPACE, faces_namespace)):
        if under_namespace(input_topic, namespace):
            return ProfileChoice("real_faces", f"auto: input under {namespace}")
    shown = input_topic or "the input"
    return ProfileChoice("paper", f"auto: {shown} is not under {REAL_FACES_NAMESPACE}")


def apply_profile(
    values: Mapping[str, Any], profile: str, product: str, table: Iterable[Param]
) -> dict[str, Any]:
    """``values`` (the user's) over ``profile``'s values for ``product`` (only the names
    ``table`` declares): ``value = user's, else profile's, else the table default`` once the
    table resolves it."""
    names = {row.name for row in table}
    merged = {k: v for k, v in profile_values(profile, product).items() if k in names}
    merged.update(values)
    return merged


def with_profile_defaults(table: Iterable[Param], profile: str, product: str) -> tuple[Param, ...]:
    """``table`` with the defaults ``profile`` sets for ``product`` (what a node declares, so
    ``ros2 param get`` shows the value in force)."""
    values = profile_values(profile, product)
    return tuple(
        replace(row, default=values[row.name]) if row.name in values else row for row in table
    )


def profile_for(values: Mapping[str, Any], input_topic: str) -> ProfileChoice:
    """:func:`choose_profile` from a node's parameter values (``profile``, ``face_id_source``,
    ``faces_namespace``, ``hri.input``) and its absolute input topic: the node and replay
    decide alike."""
    return choose_profile(
        str(values.get("profile", "auto")),
        input_topic=input_topic,
        face_id_source=str(values.get("face_id_source", "none")),
        faces_namespace=str(values.get("faces_namespace", "")),
        hri_input=values.get("hri.input") is True,
    )
