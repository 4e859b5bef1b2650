"""A pose tracker whose face model is estimated from the face's first frames
(``face_model.source: estimated``).

``EnrollingPoseTracker.process(z, stamp_ns)`` has ``LandmarkTracker.process``'s signature. Until it
holds K frames it only collects them (status ``enrolling``: no estimate); at the K-th it builds the
face model by generalized Procrustes (``pose.baselines.estimate_face_model`` over those K frames of
3D landmarks, m; the model's frame is frame 0's orientation about the landmarks' centroid), builds
the tracker with it and lets that K-th frame initialise it. Every later frame goes to that tracker.
A landmark not seen in any of the K frames has no model point: the oldest frame is then dropped and
collection continues until every landmark was seen once in K frames.

During enrollment a stamp not newer than the last collected one is dropped (``dropped_stale``).
``reset()`` forgets the filter state but keeps the model (it is the face's shape, not its state).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

import numpy as np

from face_filter.core.pose.baselines import estimate_face_model
from face_filter.core.tracker import (
    DROPPED_STALE,
    ENROLLING,
    LandmarkTracker,
    TrackerCounts,
    TrackOutcome,
)


class EnrollingPoseTracker:
    """Collects K frames, estimates the face model, then tracks with ``build(model_m)`` (module
    docstring)."""

    def __init__(self, build: Callable[[np.ndarray], LandmarkTracker], frames: int) -> None:
        if frames < 2:
            raise ValueError(f"the face model needs at least 2 frames, got {frames}")
        self.build = build
        self.frames = frames
        self.collected: deque[np.ndarray] = deque(maxlen=frames)
        self.last_stamp_ns: int | None = None
        self.tracker: LandmarkTracker | None = None
        self.enrollment_counts = TrackerCounts()

    @property
    def face_model_m(self) -> np.ndarray | None:
        """The estimated model (N, 3) m, None while enrolling."""
        return None if self.tracker is None else self.tracker.filter.face_model_m

    @property
    def filter(self):
        """The pose filter, None while enrolling."""
        return None if self.tracker is None else self.tracker.filter

    @property
    def counts(self) -> TrackerCounts:
        """Enrollment's counts (``enrolling``, ``dropped_stale``) plus the tracker's once built."""
        counts = TrackerCounts(**vars(self.enrollment_counts))
        if self.tracker is not None:
            for name, value in vars(self.tracker.counts).items():
                setattr(counts, name, getattr(counts, name) + value)
        return counts

    def reset(self) -> None:
        """Forget the filter state (the model is kept); while enrolling, restart collection."""
        if self.tracker is not None:
            self.tracker.reset()
        else:
            self.collected.clear()
            self.last_stamp_ns = None

    def process(self, z_m: np.ndarray, stamp_ns: int) -> TrackOutcome:
        """Collect (status ``enrolling``), or track (``LandmarkTracker.process``)."""
        if self.tracker is not None:
            return self.tracker.process(z_m, stamp_ns)
        if self.last_stamp_ns is not None and int(stamp_ns) <= self.last_stamp_ns:
            self.enrollment_counts.add(DROPPED_STALE)
            return TrackOutcome(DROPPED_STALE)
        self.last_stamp_ns = int(stamp_ns)
        self.collected.append(np.asarray(z_m, dtype=float))
        if len(self.collected) < self.frames or not np.all(
            np.isfinite(np.stack(self.collected)).all(axis=-1).any(axis=0)
        ):
            self.enrollment_counts.add(ENROLLING)
            return TrackOutcome(ENROLLING)
        self.tracker = self.build(estimate_face_model(np.stack(self.collected)))
        return self.tracker.process(z_m, stamp_ns)
