"""The evaluator's step: one recorded message (topic, CDR) → the scores it completes and their
``evaluation/mse`` messages, as CDR bytes (:class:`~face_filter.pipeline.step.Output`).

A message of ``truth_topic`` or of a scored topic is decoded (:mod:`face_filter.io.pointcloud_cdr`)
and matched to the ground-truth message with the same header stamp in bounded buffers
(:class:`~face_filter.core.matching.StampMatcher`, ``max_pending`` each; evictions counted).
Each match gives one per-frame MSE (mm², :func:`face_filter.core.metrics.mse_mm2`) and one
diagnostic_msgs/DiagnosticArray on ``mse_topic``: ``header.stamp`` = the frame's stamp,
``header.frame_id`` = the ground truth's, one ``DiagnosticStatus`` named after the scored topic
with values ``mse_mm2``, ``rmse_mm``, ``frame``, ``stamp_ns``. A message that does not decode, or
whose point count is not the ground truth's, is rejected (counted, its reason returned). Every
score is kept (8 bytes each, :attr:`EvaluationStep.mse`) for :meth:`EvaluationStep.summary`'s
exact medians.

The evaluator node and ``face-filter analyze`` (:mod:`face_filter.tools.bag_analysis`) both score
through this step, so the two give the same scores by construction.
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Sequence, Set
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from face_filter.core.matching import Match, StampMatcher, mse_statistics
from face_filter.core.metrics import mse_mm2
from face_filter.io.diagnostics_cdr import OK, Status, diagnostic_array_cdr
from face_filter.io.pointcloud import MalformedCloudError, cloud_stamp_ns, cloud_to_points
from face_filter.io.pointcloud_cdr import parse_pointcloud2
from face_filter.pipeline.step import Output, is_wanted

CSV_HEADER = "topic,stamp_ns,frame,mse_mm2\n"


@dataclass(frozen=True)
class Score:
    """One match's MSE (mm²): ``frame`` is the 0-based index of the ground-truth message in
    arrival order."""

    topic: str
    stamp_ns: int
    frame: int
    mse_mm2: float
    #: The scored estimate (m), for a caller that plots it; not part of the score's value.
    estimate_m: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def csv_row(self) -> str:
        """The ``mse.csv`` row (:data:`CSV_HEADER`)."""
        return f"{self.topic},{self.stamp_ns},{self.frame},{self.mse_mm2!r}\n"


@dataclass(frozen=True)
class Rejection:
    """A message refused: its topic and why (the decoder's or the point-count text)."""

    topic: str
    reason: str


@dataclass(frozen=True)
class EvaluationResult:
    """What one message produced: its scores and, in the same order, their ``evaluation/mse``
    outputs (those wanted); the messages it refused (itself, or the estimates a ground truth
    completed with another point count); ``points_m`` and ``stamp_ns`` the message's decoded
    points and header stamp (None and 0 if it did not decode)."""

    scores: tuple[Score, ...] = ()
    outputs: tuple[Output, ...] = ()
    rejections: tuple[Rejection, ...] = ()
    points_m: np.ndarray | None = field(default=None, repr=False, compare=False)
    stamp_ns: int = 0

    @property
    def rejection(self) -> str:
        """The refusals as one log line ("" if none)."""
        return "; ".join(f"{r.topic}: rejected message: {r.reason}" for r in self.rejections)


class EvaluationStep:
    """Scores ``scored_topics`` against ``truth_topic`` (module docstring); ``status_source``
    is the DiagnosticStatus ``hardware_id`` (the evaluator's node name)."""

    def __init__(
        self,
        truth_topic: str,
        scored_topics: Sequence[str],
        max_pending: int,
        mse_topic: str,
        status_source: str,
    ) -> None:
        self.truth_topic = truth_topic
        self.scored_topics = list(scored_topics)
        self.mse_topic = mse_topic
        self.status_source = status_source
        self.matcher = StampMatcher(self.scored_topics, max_pending)
        self.mse: dict[str, array] = {topic: array("d") for topic in self.scored_topics}
        self.received = dict.fromkeys((truth_topic, *self.scored_topics), 0)
        self.rejected = dict.fromkeys(self.received, 0)
        self.truth_frame_id = ""

    def process(self, topic: str, cdr: bytes, wanted: Set[str] | None = None) -> EvaluationResult:
        """One message of ``topic`` (the truth topic or a scored one); ``wanted`` as in
        :class:`~face_filter.pipeline.step.Step` (``frozenset()``: scores only, no messages)."""
        self.received[topic] += 1
        try:
            msg = parse_pointcloud2(cdr)
            points_m = cloud_to_points(msg)
            stamp_ns = cloud_stamp_ns(msg)
        except MalformedCloudError as err:
            return EvaluationResult(rejections=(self._reject(topic, str(err)),))
        if topic == self.truth_topic:
            self.truth_frame_id = msg.header.frame_id
            matches = self.matcher.add_truth(stamp_ns, points_m)
        else:
            match = self.matcher.add_estimate(topic, stamp_ns, points_m)
            matches = [] if match is None else [match]
        scores, outputs, rejections = [], [], []
        build = is_wanted(wanted, self.mse_topic)
        for match in matches:
            if match.estimate_m.shape != match.truth_m.shape:
                reason = (
                    f"{match.estimate_m.shape[0]} points, ground truth has "
                    f"{match.truth_m.shape[0]}"
                )
                rejections.append(self._reject(match.topic, reason))
                continue
            mse = float(mse_mm2(match.estimate_m, match.truth_m))
            score = Score(match.topic, match.stamp_ns, match.frame, mse, match.estimate_m)
            self.mse[match.topic].append(mse)
            scores.append(score)
            if build:
                cdr = self._mse_message(match, score)
                outputs.append(Output(self.mse_topic, cdr, match.stamp_ns))
        return EvaluationResult(
            tuple(scores), tuple(outputs), tuple(rejections), points_m, stamp_ns
        )

    def _reject(self, topic: str, reason: str) -> Rejection:
        self.rejected[topic] += 1
        return Rejection(topic, reason)

    def _mse_message(self, match: Match, score: Score) -> bytes:
        """The CDR bytes of the ``evaluation/mse`` message of one match."""
        values = (
            ("mse_mm2", repr(score.mse_mm2)),
            ("rmse_mm", repr(math.sqrt(score.mse_mm2))),
            ("frame", str(match.frame)),
            ("stamp_ns", str(match.stamp_ns)),
        )
        status = Status(OK, match.topic, f"frame {match.frame}", self.status_source, values)
        sec, nanosec = divmod(match.stamp_ns, 1_000_000_000)
        return diagnostic_array_cdr(sec, nanosec, self.truth_frame_id, [status])

    def summary(self) -> dict[str, Any]:
        """Per scored topic the MSE statistics and message counts, and the ground truth's."""
        topics = {
            topic: {
                **mse_statistics(values),
                "received": self.received[topic],
                "rejected": self.rejected[topic],
                "evicted_unmatched": self.matcher.evicted[topic],
            }
            for topic, values in self.mse.items()
        }
        truth = {
            "topic": self.truth_topic,
            "frames": self.matcher.truth_frames,
            "received": self.received[self.truth_topic],
            "rejected": self.rejected[self.truth_topic],
            "evicted": self.matcher.evicted_truth,
        }
        return {"ground_truth": truth, "topics": topics}
