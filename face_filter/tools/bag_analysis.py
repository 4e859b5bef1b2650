"""``face-filter analyze``: per-topic MSE against ground truth in a recorded bag, in one pass.

Any rosbag2 folder or bare ``.mcap`` with the landmark topics (the evaluator's ``OUT/bag``, a
``ros2 bag record -s mcap``, a replay's output) is read as a stream (:func:`iter_bag_messages`).
Every message goes through the evaluator node's step
(:class:`~face_filter.pipeline.evaluation.EvaluationStep`): decoded, matched to ground truth by
exact header stamp in bounded buffers (``max_pending`` messages per topic, oldest evicted first)
and scored, by the node's code; ``frame`` is the 0-based index of the ground-truth message in
log-time order. Memory holds the buffers, a (stamp, MSE)
pair per matched frame (16 bytes) and the plotted landmarks' tracks on at most
``MAX_TRACK_FRAMES`` frames, so it does not grow with the size of the point clouds.

Outputs: ``OUT/mse.csv`` (``topic,stamp_ns,frame,mse_mm2``, the evaluator's schema),
``OUT/summary.json``, ``OUT/figures/mse_over_time.png`` and ``OUT/figures/landmark_tracks.png``,
staged beside ``OUT`` and moved in together at the end (``outputs.output_folder``): an analysis
that fails leaves ``OUT`` as it was.
"""

from __future__ import annotations

import json
import re
import warnings
from array import array
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from face_filter.io.bag import TopicInfo, describe_bag, iter_bag_messages
from face_filter.outputs import output_folder
from face_filter.pipeline.evaluation import CSV_HEADER, EvaluationStep
from face_filter.tools.bag_figures import plot_landmark_tracks, plot_mse_over_time

CLOUD_TYPE = "sensor_msgs/msg/PointCloud2"
TRUTH_SUFFIX = "landmarks/ground_truth"
MEASURED_SUFFIX = "landmarks/measured"
DEFAULT_LANDMARKS = (1, 11, 30, 38)  # 1-based, as the experiment's figures
DEFAULT_MAX_PENDING = 2000
MAX_TRACK_FRAMES = 20_000  # landmark tracks keep every k-th ground-truth frame beyond this
_LANDMARK_TOPIC = re.compile(r"(^|/)landmarks/")


class AnalysisError(ValueError):
    """The bag cannot be analysed as asked (no ground truth, nothing to score, a bad topic)."""


@dataclass(frozen=True)
class TopicSelection:
    """The ground-truth topic and the topics scored against it (measured first if present)."""

    truth: str
    measured: str | None
    estimates: tuple[str, ...]

    @property
    def scored(self) -> tuple[str, ...]:
        """Every scored topic: the raw baseline, then the estimates."""
        return ((self.measured,) if self.measured else ()) + self.estimates


def absolute_topic(name: str) -> str:
    """A topic as stored in bags: ``landmarks/x`` → ``/landmarks/x``."""
    return "/" + name.lstrip("/")


def select_topics(
    topics: dict[str, TopicInfo],
    truth: str | None = None,
    measured: str | None = None,
    estimates: Sequence[str] | None = None,
) -> TopicSelection:
    """Pick the topics to score: PointCloud2 topics with a ``landmarks/`` segment; truth ends in
    ``landmarks/ground_truth``, the raw baseline in ``landmarks/measured``, estimates are the rest.
    Each of ``truth``, ``measured``, ``estimates`` overrides its default; raises AnalysisError."""
    clouds = sorted(t for t, info in topics.items() if info.type_name == CLOUD_TYPE)
    landmark_clouds = [t for t in clouds if _LANDMARK_TOPIC.search(t)]
    truth = (
        _checked_topic(truth, topics)
        if truth
        else _unique_suffix(landmark_clouds, TRUTH_SUFFIX, topics)
    )
    if measured:
        measured = _checked_topic(measured, topics)
        if measured == truth:
            raise AnalysisError(f"--measured {measured} is the ground truth; choose another topic")
    else:
        found = [t for t in landmark_clouds if t.endswith(MEASURED_SUFFIX) and t != truth]
        measured = found[0] if len(found) == 1 else None
    if estimates:
        chosen = tuple(dict.fromkeys(_checked_topic(t, topics) for t in estimates))
        if truth in chosen:
            raise AnalysisError(f"--estimate {truth} is the ground truth; it cannot be scored")
    else:
        chosen = tuple(landmark_clouds)
    chosen = tuple(t for t in chosen if t not in (truth, measured))
    if not chosen and measured is None:
        raise AnalysisError(
            f"nothing to score against {truth}: no estimate or measured PointCloud2 topic "
            f"(PointCloud2 topics: {clouds or 'none'}); pass --estimate TOPIC"
        )
    return TopicSelection(truth, measured, chosen)


def _checked_topic(name: str, topics: dict[str, TopicInfo]) -> str:
    """An explicitly named topic, as the bag stores it (with or without the leading slash, which
    ROS 2 topic names imply and some writers leave out): present and a PointCloud2."""
    forms = (name, absolute_topic(name), name.lstrip("/"))
    topic = next((form for form in forms if form in topics), None)
    if topic is None:
        raise AnalysisError(f"topic {name} is not in the bag (topics: {sorted(topics) or 'none'})")
    if topics[topic].type_name != CLOUD_TYPE:
        raise AnalysisError(f"topic {topic} is {topics[topic].type_name}, not {CLOUD_TYPE}")
    return topic


def _unique_suffix(candidates: list[str], suffix: str, topics: dict[str, TopicInfo]) -> str:
    """The one candidate ending in ``suffix``; AnalysisError when there is none or several."""
    found = [t for t in candidates if t.endswith(suffix)]
    if len(found) == 1:
        return found[0]
    listing = ", ".join(f"{t} [{info.type_name}]" for t, info in sorted(topics.items())) or "none"
    if not found:
        raise AnalysisError(
            f"no ground-truth topic (a PointCloud2 topic ending in {suffix}); "
            f"the bag has: {listing}; pass --truth TOPIC"
        )
    raise AnalysisError(f"several ground-truth topics {found}; pass --truth TOPIC")


# --- scoring ------------------------------------------------------------------------------------


@dataclass
class Track:
    """Stamps and the chosen landmarks' x, y, z (m, float32 as in the messages) on some frames."""

    stamps_ns: array = field(default_factory=lambda: array("q"))
    positions_m: array = field(default_factory=lambda: array("f"))  # per stamp: landmarks × xyz


class StreamingScorer:
    """Scores a bag's messages through the evaluator's step
    (:class:`~face_filter.pipeline.evaluation.EvaluationStep`, no ``evaluation/mse`` messages
    built), writes each score's row to ``csv`` as it is found, and keeps what the figures and
    the summary need: per scored topic the scores' stamps (their MSE are the step's
    :attr:`~EvaluationStep.mse`), the chosen landmarks' tracks, the first reasons of rejection."""

    def __init__(
        self,
        selection: TopicSelection,
        landmarks: Sequence[int],
        csv: IO[str],
        max_pending: int = DEFAULT_MAX_PENDING,
        track_every: int = 1,
    ) -> None:
        if max_pending < 1 or track_every < 1:
            raise ValueError(
                f"max_pending and track_every must be >= 1, got {max_pending}, {track_every}"
            )
        self.selection = selection
        self.landmarks = [int(n) for n in landmarks]
        # numbers beyond int64 (no cloud has that many points) are refused by _check_landmarks
        self.landmark_index = np.asarray([min(n, 2**62) for n in self.landmarks]) - 1
        self.csv = csv
        self.track_every = track_every
        self.step = EvaluationStep(selection.truth, selection.scored, max_pending, "", "analyze")
        self.first_stamp_ns: int | None = None
        self.truth_track = Track()
        self.stamps_ns = {topic: array("q") for topic in selection.scored}
        self.tracks = {topic: Track() for topic in selection.scored}
        self.rejections: list[str] = []

    def add(self, topic: str, cdr: bytes) -> None:
        """Score one stored message of a selected topic."""
        result = self.step.process(topic, cdr, wanted=frozenset())
        for rejection in result.rejections[: 10 - len(self.rejections)]:
            self.rejections.append(f"{rejection.topic}: {rejection.reason}")
        if topic == self.selection.truth and result.points_m is not None:
            if self.first_stamp_ns is None:
                self._check_landmarks(result.points_m.shape[0])
                self.first_stamp_ns = result.stamp_ns
            frame = self.truth_frames - 1
            self._add_to_track(self.truth_track, frame, result.stamp_ns, result.points_m)
        for score in result.scores:
            self.stamps_ns[score.topic].append(score.stamp_ns)
            self._add_to_track(
                self.tracks[score.topic], score.frame, score.stamp_ns, score.estimate_m
            )
            self.csv.write(score.csv_row)

    @property
    def truth_frames(self) -> int:
        """Ground-truth frames seen so far."""
        return self.step.matcher.truth_frames

    @property
    def rejected(self) -> int:
        """Messages refused, over every topic."""
        return sum(self.step.rejected.values())

    def scored(self, topic: str) -> int:
        """Frames of ``topic`` scored so far."""
        return len(self.step.mse[topic])

    def _check_landmarks(self, count: int) -> None:
        """AnalysisError when a chosen landmark is not among the ground truth's ``count``."""
        beyond = [n for n in self.landmarks if n > count]
        if beyond:
            raise AnalysisError(
                f"--landmarks {','.join(map(str, beyond))}: the ground truth has {count} "
                f"landmarks; choose landmarks in 1..{count}"
            )

    def _add_to_track(self, track: Track, frame: int, stamp_ns: int, points_m: np.ndarray) -> None:
        """Keep the chosen landmarks' x, y, z (NaN for one the cloud lacks) on every
        ``track_every``-th ground-truth frame."""
        if frame % self.track_every:
            return
        chosen = np.full((self.landmark_index.size, 3), np.nan, dtype=np.float32)
        present = self.landmark_index < points_m.shape[0]
        chosen[present] = points_m[self.landmark_index[present]]
        track.stamps_ns.append(stamp_ns)
        track.positions_m.frombytes(chosen.tobytes())


# --- statistics and outputs ---------------------------------------------------------------------


def summary_of(
    scorer: StreamingScorer,
    bag: Path,
    topics: dict[str, TopicInfo],
    warning_texts: list[str],
    figures: list[Path],
) -> dict[str, Any]:
    """summary.json: the bag's topics, the ground truth, per scored topic statistics and counts."""
    selection = scorer.selection
    step_summary = scorer.step.summary()
    scored = {}
    for topic, stats in step_summary["topics"].items():
        counts = {key: stats.pop(key) for key in ("received", "rejected", "evicted_unmatched")}
        scored[topic] = {
            **stats,
            "frames_matched": stats["frames"],
            "frames_missing": scorer.truth_frames - stats["frames"],
            **counts,
            "role": "measured" if topic == selection.measured else "estimate",
        }
    return {
        "bag": str(bag),
        "bag_topics": {
            t: {"type": i.type_name, "count": i.message_count} for t, i in sorted(topics.items())
        },
        "ground_truth": step_summary["ground_truth"],
        "topics": scored,
        "landmarks": (scorer.landmark_index + 1).tolist(),
        "mse_csv": "mse.csv",
        "figures": [str(p.relative_to(p.parents[1])) for p in figures],
        "warnings": warning_texts,
        "rejections": scorer.rejections,
    }


def format_table(summary: dict[str, Any]) -> str:
    """The per-topic summary table printed by ``face-filter analyze``."""
    header = (
        f"{'topic':<32} {'mean':>10} {'median':>10} {'p95':>10} {'max':>10} "
        f"{'matched':>8} {'missing':>8}   (MSE, mm²)"
    )
    lines = [header, "-" * len(header)]
    for topic, s in summary["topics"].items():
        cells = [
            _cell(s[key])
            for key in ("mean_mse_mm2", "median_mse_mm2", "p95_mse_mm2", "max_mse_mm2")
        ]
        lines.append(
            f"{topic:<32} {' '.join(cells)} {s['frames_matched']:>8} {s['frames_missing']:>8}"
        )
    truth = summary["ground_truth"]
    lines.append(f"ground truth {truth['topic']}: {truth['frames']} frames")
    return "\n".join(lines)


def _cell(value: float | None) -> str:
    return f"{'-':>10}" if value is None else f"{value:>10.4g}"


def format_topics(topics: dict[str, TopicInfo]) -> str:
    """One line per topic of the bag: name, type, message count."""
    width = max((len(t) for t in topics), default=0)
    type_width = max((len(i.type_name) for i in topics.values()), default=0)
    return "\n".join(
        f"  {t:<{width}}  {i.type_name:<{type_width}}  {i.message_count} msgs"
        for t, i in sorted(topics.items())
    )


# --- the command --------------------------------------------------------------------------------


@dataclass
class AnalysisResult:
    """What ``analyze_bag`` produced."""

    summary: dict[str, Any]
    topics: dict[str, TopicInfo]


def analyze_bag(
    bag: Path,
    out_dir: Path,
    truth: str | None = None,
    measured: str | None = None,
    estimates: Sequence[str] | None = None,
    landmarks: Sequence[int] = DEFAULT_LANDMARKS,
    max_pending: int = DEFAULT_MAX_PENDING,
    progress: Callable[[int, int], None] | None = None,
    on_warning: Callable[[str], None] | None = None,
    figures: bool = True,
) -> AnalysisResult:
    """Score a bag (module docstring). ``progress(read, total)`` is called with the messages read
    so far and the number to read (at the start, every 256 messages and at the end); ``on_warning``
    receives each reader warning (a truncated file). OUT is written whole or not at all
    (``outputs.output_folder``); without ``figures`` it gets no figures/ (an earlier one is
    removed). Malformed messages are counted and reported in one warning (count and first
    reason). Raises BagError or AnalysisError for input that cannot be analysed, including one
    where nothing could be scored (every estimate rejected or unmatched; OUT is then left as it
    was), OutputError for an OUT that cannot be written."""
    if not landmarks or min(landmarks) < 1:
        raise AnalysisError(f"--landmarks are 1-based numbers, got {list(landmarks)}")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        description = describe_bag(bag)
        topics = description.topics
        try:
            selection = select_topics(topics, truth, measured, estimates)
        except AnalysisError as err:
            if description.complete:
                raise
            problems = "; ".join(description.problems)
            raise AnalysisError(f"the bag is incomplete: {problems}; {err}") from None
    read_warnings = list(caught)
    with output_folder(out_dir, drops=("figures",)) as stage:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", RuntimeWarning)
            with (stage / "mse.csv").open("w") as csv:
                csv.write(CSV_HEADER)
                track_every = -(-topics[selection.truth].message_count // MAX_TRACK_FRAMES) or 1
                scorer = StreamingScorer(selection, landmarks, csv, max_pending, track_every)
                _stream(
                    bag,
                    scorer,
                    sum(topics[t].message_count for t in (selection.truth, *selection.scored)),
                    progress,
                )
        warning_texts = _reader_warnings([*read_warnings, *caught])
        rejection = rejection_text(scorer)
        if not any(scorer.step.mse.values()):
            raise AnalysisError(f"nothing scored: {rejection or _why_unmatched(scorer)}")
        if rejection:
            warning_texts.append(rejection)
        for text in warning_texts:
            if on_warning:
                on_warning(text)
        figure_paths = _plot(scorer, stage / "figures") if figures else []
        summary = summary_of(scorer, bag, topics, warning_texts, figure_paths)
        (stage / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return AnalysisResult(summary, topics)


def rejection_text(scorer: StreamingScorer) -> str:
    """``N malformed message(s) rejected, first: TOPIC: REASON`` (as replay says it), or ""."""
    total = scorer.rejected
    if not total:
        return ""
    return f"{total} malformed message(s) rejected, first: {scorer.rejections[0]}"


def _why_unmatched(scorer: StreamingScorer) -> str:
    """Why no estimate was scored, when none was rejected."""
    truth = scorer.selection.truth
    if not scorer.truth_frames:
        return f"{truth} has no message"
    received = {t: scorer.step.received[t] for t in scorer.selection.scored}
    if not any(received.values()):
        return f"no message on {', '.join(received)}"
    return (
        f"no message of {', '.join(received)} has the header stamp of a {truth} message "
        f"({scorer.truth_frames} ground-truth frames)"
    )


def _plot(scorer: StreamingScorer, fig_dir: Path) -> list[Path]:
    """The two figures of the analysis (:mod:`face_filter.tools.bag_figures`)."""
    origin_ns = scorer.first_stamp_ns or 0
    series = {
        topic: (stamps, scorer.step.mse[topic]) for topic, stamps in scorer.stamps_ns.items()
    }
    tracks = [("ground truth", scorer.truth_track.stamps_ns, scorer.truth_track.positions_m)]
    tracks += [(t, track.stamps_ns, track.positions_m) for t, track in scorer.tracks.items()]
    landmarks = (scorer.landmark_index + 1).tolist()
    return [
        plot_mse_over_time(series, scorer.selection.truth, origin_ns, fig_dir),
        plot_landmark_tracks(tracks, landmarks, origin_ns, fig_dir),
    ]


def _reader_warnings(caught: list[warnings.WarningMessage]) -> list[str]:
    """The distinct RuntimeWarning texts (the reader's truncation notice); other warnings are
    issued again as they came."""
    texts: list[str] = []
    for item in caught:
        if not issubclass(item.category, RuntimeWarning):
            warnings.warn_explicit(item.message, item.category, item.filename, item.lineno)
        elif str(item.message) not in texts:
            texts.append(str(item.message))
    return texts


def _stream(
    bag: Path, scorer: StreamingScorer, total: int, progress: Callable[[int, int], None] | None
) -> None:
    """Feed every message of the selected topics to ``scorer`` in log-time order."""
    wanted = (scorer.selection.truth, *scorer.selection.scored)
    count = 0
    if progress:
        progress(count, total)
    for message in iter_bag_messages(bag, topics=wanted):
        scorer.add(message.topic, message.data)
        count += 1
        if progress and count % 256 == 0:
            progress(count, total)
    if progress:
        progress(count, max(count, total))
