"""The ``coordinates`` parameter and the ``image_depth.*`` rows of the landmark filter nodes:
landmarks filtered in image coordinates and one shared depth
(:class:`face_filter.core.filters.image_depth.ImageDepthFilter`), the real-face profile's
filter."""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from face_filter.core.config_checks import ConfigFieldError
from face_filter.core.filters.image_depth import IMAGE_MODELS, ImageDepthConfig, ImageDepthFilter
from face_filter.core.tracker import UPDATED
from face_filter.pipeline.parameters import Param, SettingsError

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
        "fixed_lag_frames",
        0,
        "image_depth: answer each measurement L frames later with the fixed-lag RTS smoother "
        "over those frames (the estimate keeps the stamp of the measurement it answers and is "
        "published L frames after it); 0 = the causal filter, frames",
        low=0,
        high=10,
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
        "velocity (offsets the filter's delay; 0 = off; not with fixed_lag_frames > 0), s",
        low=0.0,
        high=1.0,
        field="image_depth.lead_s",
    ),
    Param(
        "image_depth.image_model",
        _D.image_model,
        "image_depth: how x/z, y/z move: 'per_landmark' (a constant-velocity filter per "
        "coordinate, white acceleration image_acceleration_std) or 'rigid_offsets' (a rigid head "
        "plus slowly changing per-landmark offsets: image_acceleration_std on the 6-DoF motion's "
        "span, deformation_acceleration_std on the rest; core/filters/rigid_image.py)",
        choices=IMAGE_MODELS,
        read_only=True,
        field="image_depth.image_model",
    ),
    Param(
        "image_depth.deformation_acceleration_std",
        _D.deformation_acceleration_std,
        "image_depth, image_model rigid_offsets: white acceleration std of x/z, y/z off the "
        "rigid head's motion (the face's deformation), 1/s^2",
        low=1.0e-6,
        high=1.0e4,
        field="image_depth.deformation_acceleration_std",
    ),
    Param(
        "image_depth.moving_acceleration_std",
        _D.moving_acceleration_std,
        "image_depth: white acceleration std of x/z and y/z while the face moves: with it, a "
        "still/moving IMM (image_acceleration_std the still mode's, one mode probability per "
        "face); 0 = one constant-velocity model, 1/s^2",
        low=0.0,
        high=1.0e4,
        read_only=True,
        field="image_depth.moving_acceleration_std",
    ),
    Param(
        "image_depth.moving_depth_acceleration_std",
        _D.moving_depth_acceleration_std,
        "image_depth: white acceleration std of the face's depth while the face moves (the "
        "still/moving IMM's mode probability mixes it with depth_acceleration_std); 0 = "
        "depth_acceleration_std always, m/s^2",
        low=0.0,
        high=1.0e4,
        field="image_depth.moving_depth_acceleration_std",
    ),
    Param(
        "image_depth.mode_dwell_s",
        _D.mode_dwell_s,
        "image_depth: mean time the face stays still or moving (the IMM's switching; with "
        "image_depth.moving_acceleration_std > 0), s",
        low=1.0e-3,
        high=1.0e4,
        field="image_depth.mode_dwell_s",
    ),
    Param(
        "image_depth.mode_pooling",
        _D.mode_pooling,
        "image_depth: divisor of the face's pooled mode likelihood (its channels' noise is "
        "correlated, so they are fewer independent looks; 1 = independent; with "
        "image_depth.moving_acceleration_std > 0)",
        low=1.0,
        high=1.0e4,
        field="image_depth.mode_pooling",
    ),
)


class LaggedAnswers:
    """The headers of the last L + 1 measurements of one face, so the fixed-lag answer to
    measurement t − L goes out with ``header[t − L]``; a restart of the tracker starts over."""

    def __init__(self, lag_frames: int) -> None:
        self.lag = int(lag_frames)
        self.headers: deque[Any] = deque(maxlen=self.lag + 1)

    def answer(
        self, landmark_filter: ImageDepthFilter, status: str, header: Any
    ) -> tuple[np.ndarray, np.ndarray, Any] | None:
        """(positions, variances, the header they answer) after a processed measurement with
        ``header`` and tracker ``status``; None while fewer than L + 1 frames are held."""
        if status != UPDATED:
            self.headers.clear()
        self.headers.append(header)
        lagged = landmark_filter.lagged()
        if lagged is None or len(self.headers) <= self.lag:
            return None
        return lagged[0], lagged[1], self.headers[0]


def image_depth_config(values: dict[str, Any], lag_frames: int) -> ImageDepthConfig:
    """The ``ImageDepthConfig`` of the ``image_depth.*`` values (attribute names, as
    ``parameters.grouped`` gives them); a combination that cannot run is a ``SettingsError``
    naming the parameter as the user types it (the config's own checks, prefixed)."""
    moving_depth = values.get("moving_depth_acceleration_std", 0.0)
    if moving_depth and not values.get("moving_acceleration_std"):
        raise SettingsError(
            f"invalid parameter 'image_depth.moving_depth_acceleration_std' = {moving_depth}: "
            "it follows the still/moving IMM's mode, which image_depth.moving_acceleration_std > "
            "0 turns on"
        )
    if lag_frames and values.get("lead_s"):
        raise SettingsError(
            f"invalid parameter 'image_depth.lead_s' = {values['lead_s']}: the fixed-lag answer "
            f"(fixed_lag_frames {lag_frames}) is published without a lead"
        )
    try:
        return ImageDepthConfig(**values)
    except ConfigFieldError as err:
        raise SettingsError(
            f"invalid parameter 'image_depth.{err.field}' = {err.value}: {err.reason}"
        ) from err
    except ValueError as err:
        raise SettingsError(f"invalid image_depth parameters: {err}") from err
