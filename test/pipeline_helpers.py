"""Test-side helpers around the pipeline steps (``filter_measurement`` lives in bench/common.py:
the reliability scenarios use it too)."""

from __future__ import annotations

from typing import Any

import numpy as np

from bench.common import filter_measurement  # noqa: F401 (re-exported for the tests)


def pose_from_message(msg: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(T (3,) m, q (4,) w first, covariance (6, 6)) of a PoseWithCovarianceStamped."""
    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    return (
        np.array([p.x, p.y, p.z]),
        np.array([o.w, o.x, o.y, o.z]),
        np.asarray(msg.pose.covariance, dtype=float).reshape(6, 6),
    )
