"""What ``face-filter annotate``'s smoothers do on real faces: per clip and face, the jitter J (×
raw) and lag (ms; and the first-difference reading) of the landmarks
(``tools.annotate_smoothing``'s definitions) for ``rts``, ``fixed-lag`` (L = 10 frames) and
``none``, and the median 1-σ of the head angles, from bags of
``face-filter detect`` (the same code ``annotate VIDEO`` runs first).

    .venv/bin/python -m bench.real_video.annotate_quality BAG... [--json F]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from face_filter.outputs import write_json
from face_filter.tools.annotate_input import read_recording
from face_filter.tools.annotate_smoothing import SMOOTHERS, estimate_face, face_summary


def measure(bag: Path) -> dict:
    recording = read_recording(bag, bag.name)
    faces = {}
    for face_id, face in recording.faces.items():
        rows = {}
        for smoother in SMOOTHERS:
            estimate = estimate_face(face, recording.stamps_ns, smoother, 10)
            summary = face_summary(face, estimate, recording.stamps_ns)
            rows[smoother] = {
                "jitter_ratio": summary["landmarks"]["jitter_ratio"],
                "lag_ms": summary["landmarks"]["lag_ms"],
                "lag_diff_ms": summary["landmarks"]["lag_diff_ms"],
                "median_angle_sigma_deg": summary["head_pose"]["median_angle_sigma_deg"],
            }
        faces[face_id] = {
            "first_frame": summary["first_frame"],
            "frames": summary["frames"],
            "jitter_raw_mm2": summary["landmarks"]["jitter_raw_mm2"],
            "smoothers": rows,
        }
    return {"clip": bag.name, "frames": recording.n_frames, "faces": faces}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("bags", type=Path, nargs="+")
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    results = [measure(bag) for bag in args.bags]
    for clip in results:
        for face_id, face in clip["faces"].items():
            cells = []
            for name, row in face["smoothers"].items():
                j, lag, diff = row["jitter_ratio"], row["lag_ms"], row["lag_diff_ms"]
                cells.append(
                    f"{name} J {j:.4f} lag {lag:+.2f} ms (differences {diff:+.2f})"
                    if np.isfinite(j) and np.isfinite(lag)
                    else f"{name} (under 3 frames)"
                )
            print(f"{clip['clip']} {face_id} ({face['frames']} frames): " + "; ".join(cells))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        write_json(args.json, results)  # NaN (a face under 3 frames) -> null
    return 0


if __name__ == "__main__":
    sys.exit(main())
