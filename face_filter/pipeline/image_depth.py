"""The ``coordinates`` parameter and the ``image_depth.*`` rows of the landmark filter nodes:
landmarks filtered in image coordinates and one shared depth
(:class:`face_filter.core.image_depth.ImageDepthFilter`), the real-face profile's filter."""

from __future__ import annotations

from face_filter.core.image_depth import ImageDepthConfig
from face_filter.pipeline.parameters import Param

COORDINATES = ("cartesian", "image_depth")
_D = ImageDepthConfig()

IMAGE_DEPTH_PARAMS = (
    Param(
        "coordinates",
        "cartesian",
        "What the filter runs on: 'cartesian' (x, y, z of each landmark, the model above) or "
        "'image_depth' (x/z, y/z of each landmark, one depth for the face fused from the "
        "measured depths and the face's image size, and each landmark's relief; noise "
        "estimated from the stream; constant velocity; docs/results/REAL_VIDEO.md); one_euro "
        "ignores it",
        choices=COORDINATES,
        read_only=True,
        field="",
    ),
    Param(
        "image_depth.image_acceleration_std",
        _D.image_acceleration_std,
        "image_depth: white acceleration std of x/z and y/z, 1/s^2",
        low=1.0e-6,
        high=1.0e4,
        field="image_depth.image_acceleration_std",
    ),
    Param(
        "image_depth.depth_acceleration_std",
        _D.depth_acceleration_std,
        "image_depth: white acceleration std of the face's depth, m/s^2",
        low=1.0e-6,
        high=1.0e4,
        field="image_depth.depth_acceleration_std",
    ),
    Param(
        "image_depth.relief_acceleration_std",
        _D.relief_acceleration_std,
        "image_depth: white acceleration std of each landmark's relief (depth less the face's), "
        "m/s^2",
        low=1.0e-6,
        high=1.0e4,
        field="image_depth.relief_acceleration_std",
    ),
    Param(
        "image_depth.scale_time_constant_s",
        _D.scale_time_constant_s,
        "image_depth: memory of the face's size in metres (depth x image size), which turns the "
        "image size into a depth, s",
        low=1.0e-3,
        high=1.0e4,
        field="image_depth.scale_time_constant_s",
    ),
    Param(
        "image_depth.noise_time_constant_s",
        _D.noise_time_constant_s,
        "image_depth: memory of the measurement noise estimated from the stream, s",
        low=1.0e-3,
        high=1.0e4,
        field="image_depth.noise_time_constant_s",
    ),
    Param(
        "image_depth.lead_s",
        _D.lead_s,
        "image_depth: the image coordinates are published extrapolated this far along their "
        "velocity (offsets the filter's delay; 0 = off), s",
        low=0.0,
        high=1.0,
        field="image_depth.lead_s",
    ),
)
