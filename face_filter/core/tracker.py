"""Message-level semantics of a landmark filter (docs/DESIGN.md › Message semantics).

``LandmarkTracker.process(z, stamp_ns)`` is what the filter node does with each message and what
the offline experiment and replay do with each frame, so the three agree by construction:

- the first message initialises x = z₀, P = P0, and is answered as is;
- a later message: Δt from the stamps (or the fixed ``dt_s``), predict, update;
- a stamp not newer than the last one processed is dropped (and counted);
- a stamp older than the last one by more than ``reset_jump_s`` (a looped bag, a restarted
  publisher whose stamps ran ahead of the clock) resets the filter, which re-initialises from
  that message;
- a stamp newer than the last one by more than ``max_gap_s`` (> 0; 0 disables the rule, the
  default) re-initialises from that message instead of extrapolating across the gap (a sensor
  outage, a publisher restarted in real time). The gap is measured on the stamps, also when a
  fixed ``dt_s`` is used for the step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from face_filter.core.filters.base import LandmarkFilterAPI

NS_PER_S = 1_000_000_000

INITIALIZED = "initialized"
UPDATED = "updated"
DROPPED_STALE = "dropped_stale"
RESET = "reset"
GAP_RESET = "gap_reset"
ENROLLING = (
    "enrolling"  # core.pose.tracking: a frame collected for the face model, no estimate yet
)


@dataclass(frozen=True)
class TrackOutcome:
    """What one message did: its status, the Δt used (s, 0 on (re)initialisation) and the NIS."""

    status: str
    dt_s: float = 0.0
    nis: np.ndarray | None = None

    @property
    def has_estimate(self) -> bool:
        """True when the filter holds an estimate answering this message."""
        return self.status not in (DROPPED_STALE, ENROLLING)


@dataclass
class TrackerCounts:
    """Running counts of message outcomes."""

    initialized: int = 0
    updated: int = 0
    dropped_stale: int = 0
    reset: int = 0
    gap_reset: int = 0
    enrolling: int = 0

    def add(self, status: str) -> None:
        setattr(self, status, getattr(self, status) + 1)


class LandmarkTracker:
    """Drive a landmark filter from stamped measurements (the rules of the module docstring).

    Parameters
    ----------
    landmark_filter : LandmarkFilterAPI
        Any filter with ``initialize``, ``predict``, ``update`` and ``reset``
        (``filters.make_filter``, ``robust.RobustFilter``, ``hybrid.HybridFilter``,
        ``one_euro.OneEuroLandmarks``, or a ``pose.filters`` pose filter).
    dt_s : float
        Fixed step Δt in s for every predict; 0 (default) uses the stamps' differences.
    reset_jump_s : float
        > 0: a stamp older than the last one by more than this resets the filter.
    max_gap_s : float
        ≥ 0: a stamp newer than the last one by more than this re-initialises instead of
        predicting across the gap; 0 disables the rule.

    Attributes
    ----------
    filter : LandmarkFilterAPI
        The driven filter (read its ``positions``, ``position_variances`` after ``process``).
    last_stamp_ns : int or None
        The stamp of the last message processed; None before the first.
    counts : TrackerCounts
        How many messages ended in each status.

    Raises
    ------
    ValueError
        If dt_s < 0, reset_jump_s ≤ 0 or max_gap_s < 0.

    Examples
    --------
    >>> import numpy as np
    >>> from face_filter.core.filters import make_filter
    >>> from face_filter.core.filters.models import FilterConfig
    >>> tracker = LandmarkTracker(make_filter("ekf", FilterConfig(), n_landmarks=1))
    >>> tracker.process(np.array([[0.0, 0.0, 0.6]]), stamp_ns=0).status
    'initialized'
    >>> outcome = tracker.process(np.array([[0.001, 0.0, 0.6]]), stamp_ns=33_333_333)
    >>> outcome.status, round(outcome.dt_s, 6)
    ('updated', 0.033333)
    >>> tracker.process(np.array([[0.001, 0.0, 0.6]]), stamp_ns=33_333_333).status
    'dropped_stale'
    """

    def __init__(
        self,
        landmark_filter: LandmarkFilterAPI,
        dt_s: float = 0.0,
        reset_jump_s: float = 1.0,
        max_gap_s: float = 0.0,
    ) -> None:
        if not (dt_s >= 0 and reset_jump_s > 0 and max_gap_s >= 0):
            raise ValueError(
                f"need dt_s >= 0, reset_jump_s > 0 and max_gap_s >= 0, "
                f"got {dt_s}, {reset_jump_s}, {max_gap_s}"
            )
        self.filter = landmark_filter
        self.dt_s = float(dt_s)
        self.reset_jump_s = float(reset_jump_s)
        self.max_gap_s = float(max_gap_s)
        self.last_stamp_ns: int | None = None
        self.counts = TrackerCounts()

    def reset(self) -> None:
        """Forget the state; the next message initialises."""
        self.filter.reset()
        self.last_stamp_ns = None

    def process(self, z: np.ndarray, stamp_ns: int) -> TrackOutcome:
        """Apply one measurement stamped ``stamp_ns``.

        Parameters
        ----------
        z : ndarray, shape (..., N, 3)
            The measurement in metres (NaN rows: occluded landmarks).
        stamp_ns : int
            Its stamp in nanoseconds.

        Returns
        -------
        TrackOutcome
            The status (``initialized``, ``updated``, ``dropped_stale``, ``reset``,
            ``gap_reset``), the Δt used and, after an update, the per-landmark NIS.
        """
        stamp_ns = int(stamp_ns)
        if self.last_stamp_ns is None:
            return self._start(z, stamp_ns, INITIALIZED)
        elapsed_ns = stamp_ns - self.last_stamp_ns
        if elapsed_ns <= 0:
            if -elapsed_ns > seconds_to_ns(self.reset_jump_s):
                return self._start(z, stamp_ns, RESET)
            self.counts.add(DROPPED_STALE)
            return TrackOutcome(DROPPED_STALE)
        dt_s = self.next_dt(stamp_ns)
        if dt_s is None:  # past max_gap_s
            return self._start(z, stamp_ns, GAP_RESET)
        self.filter.predict(dt_s)
        return self.record_update(stamp_ns, dt_s, self.filter.update(z))

    def next_dt(self, stamp_ns: int) -> float | None:
        """The Δt :meth:`process` would predict over for a message stamped ``stamp_ns``; None
        when it would not predict (a start, a reset, a stale drop or a gap reset)."""
        if self.last_stamp_ns is None:
            return None
        elapsed_ns = int(stamp_ns) - self.last_stamp_ns
        if elapsed_ns <= 0 or (self.max_gap_s > 0 and elapsed_ns > seconds_to_ns(self.max_gap_s)):
            return None
        return self.dt_s if self.dt_s > 0 else elapsed_ns / NS_PER_S

    def record_update(self, stamp_ns: int, dt_s: float, nis: np.ndarray) -> TrackOutcome:
        """What :meth:`process` does after its predict + update, for a filter stepped elsewhere
        (several faces' filters batched into one step, ``pipeline.head_pose.process_frame``)."""
        self.last_stamp_ns = int(stamp_ns)
        self.counts.add(UPDATED)
        return TrackOutcome(UPDATED, dt_s, nis)

    def _start(self, z: np.ndarray, stamp_ns: int, status: str) -> TrackOutcome:
        self.filter.initialize(z)
        self.last_stamp_ns = stamp_ns
        self.counts.add(status)
        return TrackOutcome(status)


def seconds_to_ns(seconds: float) -> int:
    """round(s · 10⁹): thresholds are compared in integer nanoseconds, like the stamps, so that
    1.001 s means 1 001 000 000 ns and not 1.001 · 10⁹ = 1000999999.9999999."""
    return round(seconds * NS_PER_S)


def frame_stamps_ns(n_frames: int, fps: float, start_ns: int = 0) -> np.ndarray:
    """Stamps of a sequence played at ``fps``: t_k = start + round(k·10⁹/fps) ns, k = 0…n−1.

    The publisher node stamps frame k with exactly this, and the offline experiment derives its
    Δt from the same integers, so both see bit-identical Δt (they differ by 1 ns at 30 fps).
    """
    if fps <= 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    return int(start_ns) + np.round(np.arange(n_frames) * (NS_PER_S / float(fps))).astype(np.int64)
