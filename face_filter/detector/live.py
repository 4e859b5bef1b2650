"""``python -m face_filter.detector.live --source S`` (detector environment): the face mesh as a
stream, the child process of ``landmark_detector_node``.

It writes one ``FACES`` record (:mod:`face_filter.detector.framing`) to stdout per frame, in
frame order, and nothing else to stdout:

- ``--source FILE``: the frames of a video file, stamped with the container's presentation times
  (:func:`face_filter.detector.mesh.iter_frames`); with ``--rate-scale k`` > 0 frame t is sent
  no earlier than t_stamp / k after the first one, so a file plays like a camera at k × its rate
  (0: as fast as the face mesh goes). Exit status 0 at the end of the file.
- ``--source camera:N``: OpenCV camera N, stamped with the monotonic clock from its first frame.
- ``--source stdin``: ``IMAGE`` records read from stdin, each answered with the ``FACES`` record
  of the same stamp; exit status 0 when stdin closes.

The face mesh runs with its small-face pass (:mod:`face_filter.detector.small_faces`) unless
``--no-small-faces``. Shot cuts are not sent (a ``FACES`` record has no field for them), so
the node's association does not close ids at a cut as ``face-filter detect``'s does.

SIGINT is ignored (the node, which gets the same Ctrl-C, ends the child). A frame on which the
face mesh raises is answered with status ``STATUS_FAILED`` and no face (the
stream goes on). A source that cannot be opened is exit status 2 with one line on stderr.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from collections.abc import Iterator

import numpy as np

from face_filter.detector.framing import (
    STATUS_FAILED,
    STATUS_OK,
    FacesRecord,
    FramingError,
    ImageRecord,
    encode_faces,
    read_record,
)
from face_filter.detector.mesh import MESH_POINTS

CAMERA_PREFIX = "camera:"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m face_filter.detector.live", description=__doc__)
    p.add_argument("--source", required=True, help="video file, camera:N, or stdin")
    p.add_argument("--max-faces", type=int, default=4)
    p.add_argument("--static", action="store_true", help="detect afresh in every frame")
    p.add_argument(
        "--no-small-faces", action="store_true", help="no small-face pass: the face mesh alone"
    )
    p.add_argument("--rate-scale", type=float, default=1.0, help="file pacing; 0 = no pacing")
    return p


def _stdin_frames(stream) -> Iterator[tuple[int, np.ndarray]]:
    while True:
        record = read_record(stream)
        if record is None:
            return
        if not isinstance(record, ImageRecord):
            raise FramingError("stdin carries image records only")
        yield record.stamp_ns, record.image


def _paced(frames, rate_scale: float) -> Iterator[tuple[int, np.ndarray]]:
    start = first = None
    for stamp_ns, frame in frames:
        if rate_scale > 0:
            now = time.monotonic_ns()
            if start is None:
                start, first = now, stamp_ns
            wait_ns = start + (stamp_ns - first) / rate_scale - now
            if wait_ns > 0:
                time.sleep(wait_ns / 1e9)
        yield stamp_ns, frame


def frames_of(source: str, rate_scale: float, stdin) -> Iterator[tuple[int, np.ndarray]]:
    """(stamp ns, RGB frame) of ``source`` (module docstring); ValueError if it cannot open."""
    from face_filter.detector.mesh import iter_frames, open_source

    if source == "stdin":
        return _stdin_frames(stdin)
    if source.startswith(CAMERA_PREFIX):
        index = source[len(CAMERA_PREFIX) :]
        if not index.isdigit():
            raise ValueError(f"source {source}: a camera is camera:N, N an integer")
        open_source(index).release()
        return iter_frames(index)
    open_source(source).release()  # one line now if it cannot be opened
    return _paced(iter_frames(source), rate_scale)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    # Ctrl-C reaches the whole process group: the node stops this child itself (stdin closed,
    # SIGTERM), so a SIGINT here would only add a traceback and a race with the node's shutdown.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.setdefault("GLOG_minloglevel", "2")  # MediaPipe's C++ info lines
    from face_filter.detector.mesh import FaceMeshDetector

    out = sys.stdout.buffer
    try:
        frames = frames_of(args.source, args.rate_scale, sys.stdin.buffer)
    except ValueError as err:
        print(f"face_filter.detector.live: {err}", file=sys.stderr)
        return 2
    with FaceMeshDetector(
        max_faces=args.max_faces, static=args.static, small_faces=not args.no_small_faces
    ) as detector:
        try:
            for index, (stamp_ns, frame) in enumerate(frames):
                height, width = frame.shape[:2]
                start, start_cpu = time.perf_counter(), time.process_time()
                status = STATUS_OK
                try:
                    faces = detector.detect(frame)
                except Exception as err:  # noqa: BLE001 - one bad frame must not end the stream
                    print(f"face_filter.detector.live: frame {index}: {err}", file=sys.stderr)
                    faces, status = [], STATUS_FAILED
                record = FacesRecord(
                    stamp_ns,
                    index,
                    width,
                    height,
                    np.array(faces, dtype=np.float32).reshape(len(faces), MESH_POINTS, 3),
                    (time.perf_counter() - start) * 1e3,
                    (time.process_time() - start_cpu) * 1e3,
                    status,
                )
                out.write(encode_faces(record))
                out.flush()
        except FramingError as err:
            print(f"face_filter.detector.live: stdin: {err}", file=sys.stderr)
            return 2
        except BrokenPipeError:
            return 0  # the node went away
    return 0


if __name__ == "__main__":
    sys.exit(main())
