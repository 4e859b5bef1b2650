"""``face-filter annotate VIDEO|BAG... --out OUT``: labels, an overlay and a bag for real video.

For each input (a video file, a bag of ``face-filter detect`` or a recorded
``landmark_detector_node`` stream; :mod:`face_filter.tools.annotate_input`), ``OUT/<input
stem>/`` gets:

- ``labels.csv`` and ``README.txt`` (units and frames), ``bag/`` (the input's messages plus the
  smoothed landmarks and head pose), ``summary.json`` (per face: frames, jitter and lag against
  raw; the coverage of the frames; the seconds of each stage): :mod:`.annotate_outputs`;
- ``overlay.mp4``: every input frame with the raw and smoothed landmarks, head axes and face id
  (:mod:`.overlay`).

The estimates are those of :mod:`.annotate_smoothing` (``--smoother rts|fixed-lag|none``, the
``real_faces`` profile). Each input's folder is written whole or not at all, and several inputs
(or folders of them) run as a batch (``tools.batch``: ``--workers``, ``--scheduler``,
``OUT/batch.json``); a UPNA dataset still goes to ``tools.annotate``.
"""

from __future__ import annotations

import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from face_filter.tools.annotate_smoothing import DEFAULT_LAG_FRAMES, SMOOTHERS

#: annotate_item's options after the paths, as the batch passes them (picklable).
VIDEO_OPTIONS = ("smoother", "lag_frames", "detector_python", "max_faces", "show_progress")


def annotate_item(
    source: Path,
    out: Path,
    smoother: str = "rts",
    lag_frames: int = DEFAULT_LAG_FRAMES,
    detector_python: str | None = None,
    max_faces: int = 4,
    show_progress: bool = True,
) -> dict:
    """Annotate one video or bag into the new folder ``out`` (module docstring); returns the
    summary. The caller makes ``out`` appear whole (``tools.batch.run_item``)."""
    from face_filter.tools.annotate_input import (
        detect_video,
        is_video,
        read_recording,
    )
    from face_filter.tools.annotate_input import (
        detector_python as python_of,
    )

    source, out = Path(source), Path(out)
    seconds: dict[str, float] = {}
    start = time.perf_counter()
    out.mkdir(parents=True)
    with tempfile.TemporaryDirectory(prefix="face_filter_annotate_") as work:
        video = source if is_video(source) else None
        bag = source
        if video is not None:
            bag = detect_video(video, Path(work), python_of(detector_python), max_faces)
            seconds["detect"] = time.perf_counter() - start
        recording = read_recording(bag, source.stem, video)
        return _annotate_recording(recording, out, smoother, lag_frames, show_progress, seconds)


def _annotate_recording(recording, out, smoother, lag_frames, show_progress, seconds) -> dict:
    from face_filter.progress import Progress
    from face_filter.tools.annotate_outputs import (
        write_bag,
        write_labels,
        write_readme,
        write_summary,
    )
    from face_filter.tools.annotate_smoothing import estimate_face, face_summary
    from face_filter.tools.overlay import render_overlay

    tick = time.perf_counter()
    estimates = {}
    for face_id, face in recording.faces.items():
        estimate = estimate_face(face, recording.stamps_ns, smoother, lag_frames)
        if estimate is not None:
            estimates[face_id] = estimate
    seconds["smooth"] = time.perf_counter() - tick
    # The overlay (mostly FFmpeg and Pillow, which release the GIL) renders in a thread while
    # this one writes the labels and the bag.
    stream = sys.stderr if show_progress else _Null()
    with (
        Progress(recording.n_frames, f"annotate {recording.name}", "frames", stream) as bar,
        ThreadPoolExecutor(1, thread_name_prefix="overlay") as pool,
    ):
        tick = time.perf_counter()
        overlay = pool.submit(
            _timed, render_overlay, out / "overlay.mp4", recording, estimates, bar.update
        )
        rows = write_labels(out / "labels.csv", recording, estimates)
        write_readme(out / "README.txt", recording, estimates, smoother)
        write_bag(out / "bag", recording, estimates)
        seconds["labels_and_bag"] = time.perf_counter() - tick
        overlay_frames, seconds["overlay"] = overlay.result()
    faces = [
        face_summary(recording.faces[i], e, recording.stamps_ns) for i, e in estimates.items()
    ]
    extra = {
        "smoother": smoother,
        "settings": settings_summary(),
        "lag_frames_of_fixed_lag": lag_frames if smoother == "fixed-lag" else None,
        "profile": "real_faces",
        "label_rows": rows,
        "overlay_frames": overlay_frames,
        "intrinsics": recording.intrinsics.source,
        "seconds": seconds,
    }
    return write_summary(out / "summary.json", recording, faces, extra)


def settings_summary() -> dict:
    """The filters' settings the estimates used (summary.json's ``settings``)."""
    from face_filter.tools.annotate_smoothing import real_face_settings

    landmarks, pose = real_face_settings()
    return {
        "landmarks": {"filter_type": landmarks.filter_type, **vars(landmarks.config)},
        "head_pose": {"filter_type": pose.filter_type, **vars(pose.config)},
    }


def _timed(function, *args):
    start = time.perf_counter()
    return function(*args), time.perf_counter() - start


class _Null:
    def write(self, text: str) -> int:
        return len(text)

    def flush(self) -> None:
        pass

    def isatty(self) -> bool:
        return False


# --- the command line ---------------------------------------------------------------------------


def add_arguments(p) -> None:
    """The options of the VIDEO|BAG path on ``face-filter annotate``'s parser."""
    p.add_argument(
        "--smoother",
        choices=SMOOTHERS,
        default="rts",
        help="VIDEO|BAG: rts (whole track, default), fixed-lag (the --lag-frames after each "
        "frame), none (the filter)",
    )
    p.add_argument(
        "--lag-frames",
        type=int,
        default=DEFAULT_LAG_FRAMES,
        help=f"VIDEO|BAG: frames of --smoother fixed-lag (default {DEFAULT_LAG_FRAMES})",
    )
    p.add_argument(
        "--detector-python",
        type=Path,
        default=None,
        help="VIDEO: python of the detector environment (default $FACE_FILTER_DETECTOR_PYTHON, "
        "else .venv-detector/bin/python)",
    )
    p.add_argument(
        "--max-faces", type=int, default=4, help="VIDEO: faces the face mesh looks for (default 4)"
    )


def video_options(args) -> dict:
    """``annotate_item``'s keyword arguments from the command line."""
    python = getattr(args, "detector_python", None)
    return {
        "smoother": getattr(args, "smoother", "rts"),
        "lag_frames": getattr(args, "lag_frames", DEFAULT_LAG_FRAMES),
        "detector_python": str(python) if python else None,
        "max_faces": getattr(args, "max_faces", 4),
        "show_progress": True,
    }


def check_video_options(args, items) -> None:
    """ValueError naming the option, before any work: --lag-frames, --max-faces, and the
    detector environment when an item is a video."""
    from face_filter.tools.annotate_input import detector_python, is_video

    options = video_options(args)
    if options["lag_frames"] < 0:
        raise ValueError(f"--lag-frames must be >= 0, got {options['lag_frames']}")
    if options["max_faces"] < 1:
        raise ValueError(f"--max-faces must be >= 1, got {options['max_faces']}")
    if any(is_video(Path(item)) for item in items):
        python = detector_python(options["detector_python"])
        if not python.exists():
            raise ValueError(
                f"no detector environment ({python} is missing): run `make detector` first, "
                f"or pass --detector-python"
            )
