"""The one step interface every product implements: a message in, :class:`StepResult` out.

A node, ``face-filter replay``, the experiment drivers and the benchmarks drive a product only
through :class:`Step`; none of them looks at which product it holds. One output type for every
step: :class:`Output` = (topic, CDR payload bytes, stamp). Bytes, not rclpy messages, because
they were measured cheaper for every product, published or written to a bag
(``bench/nodes/product_output.py``; BENCHMARKS.md › One output type: bytes), and a bag holds
bytes.

``Output.topic`` is the output's name relative to the face (``landmarks/filtered``,
``head_pose``, ``head_pose/transform``, the FacialLandmarks topic), which a node maps onto the
face's publisher and replay onto a bag topic, or an absolute name (``/tf``) for an output of the
node itself. ``Output.stamp_ns`` is the answered measurement's stamp (the header the payload
carries).

``wanted`` (a set of topics, None = every output) names the outputs to build: a node asks for
those with a subscriber, replay for those it writes. It never changes the step's state, so the
numbers do not depend on who listens.
"""

from __future__ import annotations

from collections.abc import Mapping, Set
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

from face_filter.core.tracker import TrackOutcome


class Output(NamedTuple):
    """One serialized message a step produced (module docstring)."""

    topic: str
    payload: bytes
    stamp_ns: int


@dataclass(frozen=True)
class StepResult:
    """What one measurement produced: the tracker's outcome (None after a numerical failure),
    the outputs in publication order, and two texts for the node's log: a frame mismatch under
    ``frame_check`` warn, a numerical failure (the step reset its tracker)."""

    outcome: TrackOutcome | None
    outputs: tuple[Output, ...] = ()
    frame_mismatch: str = ""
    numerical_failure: str = ""
    #: The face has a pose (head-pose product), whether or not its outputs were wanted.
    has_pose: bool = False

    def payload(self, topic: str) -> bytes | None:
        """The payload on ``topic``, None if the result has none."""
        for output in self.outputs:
            if output.topic == topic:
                return output.payload
        return None


class Step(Protocol):
    """One face's filter, as every driver sees it.

    - ``process(msg, wanted)``: one parsed measurement (``io.pointcloud_cdr.CdrPointCloud2`` or
      any object with a PointCloud2's fields) → :class:`StepResult`; ``MalformedCloudError``
      before any state changes for a message that breaks the input contract.
    - ``outputs()``: ``{topic: ROS type name}`` of every output the step can produce.
    - ``tracker``: the face's tracker (``counts``, ``reset()``, ``filter``);
      ``landmark_tracker()`` the built ``LandmarkTracker`` (None while a face enrolls).
    - ``update_settings(settings)``: a live parameter change; ``counters()``: the filter's
      counters for /diagnostics.
    """

    tracker: Any

    def process(self, msg: Any, wanted: Set[str] | None = None) -> StepResult: ...

    def outputs(self) -> Mapping[str, str]: ...

    def landmark_tracker(self) -> Any: ...

    def update_settings(self, settings: Any) -> None: ...

    def counters(self) -> dict[str, str]: ...


def is_wanted(wanted: Set[str] | None, topic: str) -> bool:
    """Whether ``topic`` is among the ``wanted`` outputs (None: all)."""
    return wanted is None or topic in wanted
