"""Check issue #24's three targets on ``face-filter annotate`` outputs, from the files alone.

For every ``OUT/<name>/`` (a folder with ``summary.json``):

- **J and lag of the smoothed landmarks in bag/**: read with rosbags (not with face_filter's
  reader): per face, ``<ns>/<id>/landmarks/smoothed`` against ``<ns>/<id>/landmarks/measured`` at
  the same header stamps; J = mean (Δ²x̂)² / mean (Δ²x)² over frame triples with raw detections,
  lag = the shift maximising the mean Pearson correlation of x̂(t + k) with x(t), parabola-refined
  (``tools.annotate_smoothing``'s functions), × the median frame period. Target J ≤ 0.05 at
  |lag| ≤ 5 ms, for every face with at least 3 frames.
- **labels.csv covers ≥ 95 % of the frames**: distinct ``frame`` values over the summary's frame
  count (and over the frames with a detection).
- **overlay.mp4 has exactly the input's frame count**: decoded frames of the overlay against those
  of the input video (PyAV), when ``--videos DIR`` holds ``<name>.<suffix>``; else against the
  summary's frame count.

    .venv/bin/python -m bench.real_video.annotate_check OUT [--videos DIR] [--json F]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from face_filter.outputs import write_json
from face_filter.tools.annotate_input import VIDEO_SUFFIXES
from face_filter.tools.annotate_smoothing import jitter, pearson_lag_frames
from face_filter.tools.overlay import count_frames

J_MAX, LAG_MAX_MS, COVERAGE_MIN = 0.05, 5.0, 0.95


def _clouds(bag: Path, suffix: str) -> dict[str, dict[int, np.ndarray]]:
    """{face topic prefix: {stamp ns: (N, 3)}} of every topic ending in ``suffix``."""
    from rosbags.highlevel import AnyReader

    out: dict[str, dict[int, np.ndarray]] = {}
    with AnyReader([bag]) as reader:
        connections = [c for c in reader.connections if c.topic.endswith(suffix)]
        for connection, _, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            data = np.frombuffer(bytes(msg.data), dtype="<f4").reshape(msg.width, -1)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            out.setdefault(connection.topic[: -len(suffix)], {})[stamp] = data[:, :3]
    return out


def check_bag(bag: Path) -> list[dict]:
    measured, smoothed = _clouds(bag, "landmarks/measured"), _clouds(bag, "landmarks/smoothed")
    faces = []
    for prefix, estimate in sorted(smoothed.items()):
        stamps = np.array(sorted(estimate))
        blank = np.full(next(iter(estimate.values())).shape, np.nan)
        raw = np.array([measured[prefix].get(s, blank) for s in stamps])
        est = np.array([estimate[s] for s in stamps], dtype=float)
        detected = np.isfinite(raw).all(axis=-1).any(axis=-1)
        j_raw = jitter(raw, detected)
        ratio = jitter(est, detected) / j_raw if j_raw > 0 else float("nan")
        period_ms = float(np.median(np.diff(stamps))) / 1e6 if stamps.size > 1 else float("nan")
        lag_ms = pearson_lag_frames(est, raw) * period_ms
        long_enough = stamps.size >= 3
        faces.append(
            {
                "face": prefix.rstrip("/"),
                "frames": int(stamps.size),
                "jitter_ratio": ratio,
                "lag_ms": lag_ms,
                "met": bool(ratio <= J_MAX and abs(lag_ms) <= LAG_MAX_MS) if long_enough else None,
            }
        )
    return faces


def check_folder(folder: Path, videos: Path | None) -> dict:
    summary = json.loads((folder / "summary.json").read_text())
    lines = (folder / "labels.csv").read_text().splitlines()[1:]
    frames_labelled = len({line.split(",", 1)[0] for line in lines})
    source = None
    if videos is not None:
        source = next(
            (
                videos / f"{folder.name}{s}"
                for s in VIDEO_SUFFIXES
                if (videos / f"{folder.name}{s}").is_file()
            ),
            None,
        )
    input_frames = count_frames(source) if source else summary["frames"]
    overlay_frames = count_frames(folder / "overlay.mp4")
    detected = summary["frames_with_detection"]
    return {
        "name": folder.name,
        "faces": check_bag(folder / "bag"),
        "coverage": frames_labelled / summary["frames"] if summary["frames"] else float("nan"),
        "coverage_of_detected": frames_labelled / detected if detected else float("nan"),
        "input_frames": input_frames,
        "input_frames_from": "video" if source else "summary.json",
        "overlay_frames": overlay_frames,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("out", type=Path, help="annotate's OUT")
    p.add_argument("--videos", type=Path, help="the input videos' folder (frame counts)")
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    folders = sorted(f for f in args.out.iterdir() if (f / "summary.json").is_file())
    results = [check_folder(f, args.videos) for f in folders]
    all_met = True
    for r in results:
        for face in r["faces"]:
            verdict = {True: "met", False: "MISSED", None: "(under 3 frames)"}[face["met"]]
            all_met &= face["met"] is not False
            print(
                f"{r['name']} {face['face']}: {face['frames']} frames, "
                f"J {face['jitter_ratio']:.4f} x raw, lag {face['lag_ms']:+.2f} ms: {verdict}"
            )
        coverage_met = r["coverage"] >= COVERAGE_MIN
        frames_met = r["overlay_frames"] == r["input_frames"]
        all_met &= coverage_met and frames_met
        print(
            f"{r['name']}: labels cover {100 * r['coverage']:.1f} % of the frames "
            f"({100 * r['coverage_of_detected']:.1f} % of those with a detection): "
            f"{'met' if coverage_met else 'MISSED'}; overlay {r['overlay_frames']} frames, input "
            f"{r['input_frames']} ({r['input_frames_from']}): {'met' if frames_met else 'MISSED'}"
        )
    if args.json:
        write_json(args.json, results)
    return 0 if all_met else 1


if __name__ == "__main__":
    sys.exit(main())
