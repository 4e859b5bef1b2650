"""Face ids across frames: nearest predicted centroid with a gate.

Each detection is summarised by the centroid c of its image points (u, v) and its size a, the
diagonal of their bounding box. Each open track keeps its last detection's centroid and size and a
velocity v (px per frame: the centroid's displacement between its detections over the frames
between them, averaged with the previous v at weight 1/2), and predicts its centroid k frames after
its last detection as ĉ = c_track + min(k, K)·v (constant velocity: a hidden face moves on while
unseen, for at most K = 3 frames). In every frame, (track, detection) pairs are taken greedily in
order of increasing distance ‖c_det − ĉ_track‖; a pair is accepted if both are still free, the
distance is below ``gate`` · a_track (default 0.5, the rule of ROS4HRI's ``hri_face_detect``: half
the face's diagonal) and the sizes agree, |ln(a_det / a_track)| ≤ ln ``SIZE_GATE`` (1.5): a face's
image size goes as 1 / depth, so a 1.5 × change between two detections of one face is the head
moving a third of its distance between them; measured, the largest frame-to-frame change along a
face is 1.04 × on the close-ups and 1.25 × on the Hamilton clip's blurred 50 px faces, while
another person's face taking a track's place was 1.6–2.5 × (the clip's cut at frame 211; a face in
profile at 0.4 m followed by one at 1.1 m). The tracks and detections left are then paired the same
way on the tracks' last centroids (a face that left the image comes back where it left, not where
it was going). So two faces crossing keep their ids: the hidden one's track is looked for first
where it has gone, not where it was last seen (docs/results/REAL_VIDEO.md). Detections left over
open new tracks with fresh ids (``f00000``, ``f00001``, … as ``hri_face_detect``'s deterministic
ids; an id is never reused). A track that has gone ``max_missed`` consecutive frames without a
detection is closed, so a face that comes back later gets a new id. With one face in view the rule
reduces to "the same face while it moves less than half its size between frames".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

DEFAULT_GATE = 0.5
DEFAULT_MAX_MISSED = 15
# A hidden face moves on along its velocity for at most this many frames: long enough to leave
# the place where another face now is, short enough that a face which left the image comes back
# where it left (the astronaut sequence's exit and return, 50 frames later)
PREDICTED_FRAMES = 3
SIZE_GATE = 1.5


@dataclass
class _Track:
    face_id: str
    centroid: np.ndarray
    size: float
    missed: int = 0
    velocity: np.ndarray | None = None  # px per frame; None until a second detection

    def predicted(self) -> np.ndarray:
        """ĉ = c + min(k, K)·v, k = frames since the last detection (this frame included)."""
        if self.velocity is None:
            return self.centroid
        return self.centroid + min(self.missed + 1, PREDICTED_FRAMES) * self.velocity

    def matched(self, centroid: np.ndarray, size: float) -> None:
        """The track's detection of this frame: new velocity, centroid and size."""
        step = (centroid - self.centroid) / (self.missed + 1)
        self.velocity = step if self.velocity is None else 0.5 * (self.velocity + step)
        self.centroid, self.size, self.missed = centroid, size, 0


def centroid_and_size(points_uv: np.ndarray) -> tuple[np.ndarray, float]:
    """Centroid (2,) and bounding-box diagonal (px) of (N, 2+) image points."""
    uv = np.asarray(points_uv, dtype=float)[:, :2]
    low, high = uv.min(axis=0), uv.max(axis=0)
    return uv.mean(axis=0), float(np.linalg.norm(high - low))


def _sizes_agree(a: float, b: float) -> bool:
    """|ln(a / b)| ≤ ln SIZE_GATE (module docstring); degenerate (zero) sizes always agree."""
    if a <= 0 or b <= 0:
        return True
    return abs(math.log(a / b)) <= math.log(SIZE_GATE)


class FaceAssociator:
    """Give each detection of a frame a face id (module docstring).

    Examples
    --------
    >>> import numpy as np
    >>> face = np.array([[0.0, 0.0], [10.0, 10.0]])
    >>> a = FaceAssociator()
    >>> a.step([face]), a.step([face + 2.0]), a.step([face + 50.0])
    (['f00000'], ['f00000'], ['f00001'])
    """

    def __init__(self, gate: float = DEFAULT_GATE, max_missed: int = DEFAULT_MAX_MISSED) -> None:
        if not gate > 0 or max_missed < 0:
            raise ValueError(f"need gate > 0 and max_missed >= 0, got {gate}, {max_missed}")
        self.gate = float(gate)
        self.max_missed = int(max_missed)
        self._tracks: list[_Track] = []
        self._next_id = 0

    def reset(self) -> None:
        """Close every track (ids keep counting up)."""
        self._tracks = []

    def open_ids(self) -> list[str]:
        """The ids of the open tracks (seen in the last ``max_missed`` frames), oldest first."""
        return [track.face_id for track in self._tracks]

    def _match(self, summaries, where, ids: list, taken: set[int]) -> None:
        """Greedy nearest pairs of free tracks (at ``where``) and free detections, gated."""
        pairs = sorted(
            (float(np.linalg.norm(c - where[t])), t, d)
            for t in range(len(self._tracks))
            if t not in taken
            for d, (c, _) in enumerate(summaries)
            if ids[d] is None
        )
        for distance, t, d in pairs:
            track = self._tracks[t]
            if t in taken or ids[d] is not None or distance >= self.gate * track.size:
                continue
            if not _sizes_agree(summaries[d][1], track.size):
                continue
            taken.add(t)
            ids[d] = track.face_id
            track.matched(*summaries[d])

    def step(self, detections: list[np.ndarray]) -> list[str]:
        """The face id of each detection ((N, 2+) image points) of one frame, in their order."""
        summaries = [centroid_and_size(d) for d in detections]
        ids: list[str | None] = [None] * len(detections)
        taken: set[int] = set()
        # first where each face has gone, then, for what is left, where it was last seen
        for where in ([t.predicted() for t in self._tracks], [t.centroid for t in self._tracks]):
            self._match(summaries, where, ids, taken)
        for t, track in enumerate(self._tracks):
            if t not in taken:
                track.missed += 1
        self._tracks = [track for track in self._tracks if track.missed <= self.max_missed]
        for d, face_id in enumerate(ids):
            if face_id is None:
                centroid, size = summaries[d]
                ids[d] = f"f{self._next_id:05d}"
                self._next_id += 1
                self._tracks.append(_Track(ids[d], centroid, size))
        return ids  # type: ignore[return-value]
