"""The small-face pass on a face of known landmarks (detector environment): the astronaut, small.

``python -m face_filter.detector.small_faces_check --out FILE.npz`` writes two measurements on
scikit-image's astronaut photograph (:mod:`face_filter.detector.astronaut`), whose face mesh on
the full photograph (static mode, 478 points) is the reference R (u, v, z_px):

- **A small face.** The photograph scaled by s so that the mesh's face is ``SMALL_FACE_PX`` wide
  (``cv2.INTER_AREA``) and pasted into a ``SMALL_CANVAS`` frame; its truth is s·R shifted by the
  paste offset (z_px scales with the image, as MediaPipe's z does). Arrays: ``small_truth``
  (478, 3), ``small_mesh_faces`` (the face mesh alone, in tracking mode, after
  ``SETTLE_FRAMES`` frames), ``small_pass`` (478, 3) (the face mesh with the small-face pass; NaN
  if not found) and ``small_region_side`` (px, the region the pass meshed the face in).
- **A new face in a poor box.** The photograph scaled to a ``REFINE_FACE_PX`` face in a
  ``SMALL_CANVAS`` frame; the tracking fixed point F (the pass's refinement started from the
  truth); landmarks fitted once in F's region grown ``POOR_BOX_SCALE`` × (a detector's box too
  large, as on the Hamilton clip's first frame of a new face: 154 px against the 109 px its
  tracking reached) and those landmarks refined: ``refine_fixed``, ``refine_once``,
  ``refine_refined`` (478, 3).
- **A cut.** :class:`~face_filter.detector.cuts.ShotCuts` over the photograph, the photograph
  shifted by 5 px (one shot), then scikit-image's ``coffee`` resized to it (another shot):
  ``cut_flags`` (3,) bool and ``cut_distances`` (2,).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

SMALL_CANVAS = (320, 240)
SMALL_FACE_PX = 20.0
REFINE_FACE_PX = 60.0
REFINE_CANVAS = (640, 360)
POOR_BOX_SCALE = 1.4
SETTLE_FRAMES = 3


def scaled_frame(image: np.ndarray, reference: np.ndarray, face_px: float, canvas):
    """(frame, truth (478, 3)): ``image`` scaled so that ``reference``'s u extent is
    ``face_px``, its centroid at (0.6 W, 0.4 H) of a black ``canvas`` (W, H)."""
    import cv2

    width, height = canvas
    s = face_px / float(np.ptp(reference[:, 0]))
    offset = np.array([0.6 * width, 0.4 * height]) - s * reference[:, :2].mean(axis=0)
    affine = np.array([[s, 0.0, offset[0]], [0.0, s, offset[1]]])
    frame = cv2.warpAffine(image, affine, (width, height), flags=cv2.INTER_AREA)
    truth = reference * s
    truth[:, :2] += offset
    return frame, truth


def build() -> dict:
    """The arrays of the module docstring."""
    import skimage.data

    from face_filter.detector.mesh import FaceMeshDetector
    from face_filter.detector.small_faces import Region, SmallFacePass, region_of_landmarks

    image = skimage.data.astronaut()
    with FaceMeshDetector(max_faces=1, static=True, small_faces=False) as detector:
        (reference,) = detector.detect(image)
    frame, truth = scaled_frame(image, reference, SMALL_FACE_PX, SMALL_CANVAS)
    out = {"small_truth": truth}
    for small, name in ((False, "mesh"), (True, "pass")):
        with FaceMeshDetector(max_faces=1, small_faces=small) as detector:
            for _ in range(SETTLE_FRAMES):
                faces = detector.detect(frame)
        if small:
            found = faces[0] if faces else np.full((478, 3), np.nan)
            out["small_pass"] = found
            side = region_of_landmarks(found).side if faces else np.nan
            out["small_region_side"] = np.array(side)
        else:
            out["small_mesh_faces"] = np.array(len(faces))
    frame, truth = scaled_frame(image, reference, REFINE_FACE_PX, REFINE_CANVAS)
    refine = SmallFacePass(max_faces=1)
    try:
        fixed = refine.refine(frame, truth)
        r = region_of_landmarks(fixed)
        poor = Region(r.cx, r.cy, POOR_BOX_SCALE * r.side, r.rotation)
        once = refine.mesh.landmarks(frame, poor)
        if once is None:
            raise RuntimeError("no face in the grown region")
        out.update(refine_fixed=fixed, refine_once=once, refine_refined=refine.refine(frame, once))
    finally:
        refine.close()
    out.update(shot_cuts(image))
    return out


def shot_cuts(image: np.ndarray) -> dict:
    """``cut_flags`` and ``cut_distances`` of the module docstring."""
    import cv2
    import skimage.data

    from face_filter.detector.cuts import ShotCuts

    cuts = ShotCuts()
    shifted = np.roll(image, 5, axis=1)
    other = cv2.resize(skimage.data.coffee(), image.shape[1::-1])
    flags, distances = [cuts(image)], []
    for frame in (shifted, other):
        flags.append(cuts(frame))
        distances.append(cuts.last_distance)
    return {"cut_flags": np.array(flags), "cut_distances": np.array(distances)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m face_filter.detector.small_faces_check")
    p.add_argument("--out", required=True, type=Path)
    args = p.parse_args(argv)
    os.environ.setdefault("GLOG_minloglevel", "2")
    np.savez(args.out, **build())
    return 0


if __name__ == "__main__":
    sys.exit(main())
