"""``python -m face_filter.detector VIDEO... --out-dir DIR`` (in ``.venv-detector``).

Runs the face mesh on every frame of each VIDEO (a file, or a camera's integer index) with a
progress bar on stderr and writes ``DIR/<k>.npz`` (k = 0, 1, ... in argument order; see
:func:`face_filter.detector.mesh.save_detections`). ``face-filter detect`` runs this as its child
process; it is also usable alone. Exit status 2 with one line on stderr for a video that cannot
be read; a file is written only once its video is done.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m face_filter.detector", description=__doc__)
    p.add_argument("videos", nargs="+", metavar="VIDEO")
    p.add_argument("--out-dir", required=True, type=Path)
    p.add_argument("--max-faces", type=int, default=4)
    p.add_argument("--static", action="store_true", help="detect afresh in every frame")
    p.add_argument("--max-frames", type=int, help="stop each video after this many frames")
    p.add_argument(
        "--no-small-faces",
        action="store_true",
        help="no small-face pass (face_filter.detector.small_faces): the face mesh alone",
    )
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    os.environ.setdefault("GLOG_minloglevel", "2")  # MediaPipe's C++ info lines
    from tqdm import tqdm

    from face_filter.detector.mesh import (
        FaceMeshDetector,
        detect_frames,
        iter_frames,
        save_detections,
        video_properties,
    )

    args.out_dir.mkdir(parents=True, exist_ok=True)
    for k, video in enumerate(args.videos):
        try:
            width, height, fps, count = video_properties(video)
        except ValueError as err:
            print(f"face-filter detect: {err}", file=sys.stderr)
            return 2
        total = min(count, args.max_frames) if args.max_frames and count else count or None
        with (
            FaceMeshDetector(
                max_faces=args.max_faces, static=args.static, small_faces=not args.no_small_faces
            ) as detector,
            tqdm(
                total=total,
                desc=Path(video).name,
                unit="frame",
                file=sys.stderr,
                disable=args.no_progress,
            ) as bar,
        ):
            detections = detect_frames(
                iter_frames(video, args.max_frames), detector, video, fps, bar.update
            )
        if detections.stamps_ns.size == 0:
            print(f"face-filter detect: video {video}: no frame could be read", file=sys.stderr)
            return 2
        partial = args.out_dir / f"{k}.partial.npz"
        save_detections(partial, detections)
        partial.replace(args.out_dir / f"{k}.npz")
    return 0


if __name__ == "__main__":
    sys.exit(main())
