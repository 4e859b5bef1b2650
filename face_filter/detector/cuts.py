"""Shot cuts: a frame whose colours differ from the previous frame's as another shot's do.

A face never continues across a cut (the camera changed), so ``face-filter detect`` closes every
face id at a cut (:func:`face_filter.detector.command.associate`) and the small-face pass
forgets the previous frame's faces. The test is the standard histogram one: the Bhattacharyya
distance (OpenCV ``HISTCMP_BHATTACHARYYA``, 0 = same, 1 = disjoint) between the 16 × 16
hue–saturation histograms of consecutive frames, a cut above :data:`CUT_DISTANCE`. Measured on
the shared clips: the Hamilton clip's three cuts (frames 20, 82, 211) 0.42–0.52; the largest
distance within a shot 0.16 (Hamilton), 0.16 (d14), 0.05 (d3); 0.3 sits between with a margin
of 1.4 × below the cuts and 1.9 × above the shots. Detector environment (cv2).
"""

from __future__ import annotations

import numpy as np

CUT_DISTANCE = 0.3
_BINS = (16, 16)


class ShotCuts:
    """Call with each RGB frame in order: True when it starts a new shot (never the first)."""

    def __init__(self, threshold: float = CUT_DISTANCE) -> None:
        self.threshold = float(threshold)
        self._previous = None
        self.last_distance = 0.0

    def __call__(self, frame_rgb: np.ndarray) -> bool:
        import cv2

        hsv = cv2.cvtColor(np.ascontiguousarray(frame_rgb), cv2.COLOR_RGB2HSV)
        hist = cv2.calcHist([hsv], [0, 1], None, list(_BINS), [0, 180, 0, 256])
        cv2.normalize(hist, hist, 1.0, 0.0, cv2.NORM_L1)
        previous, self._previous = self._previous, hist
        if previous is None:
            return False
        self.last_distance = float(cv2.compareHist(previous, hist, cv2.HISTCMP_BHATTACHARYYA))
        return self.last_distance > self.threshold
