"""Speed of ``face-filter annotate VIDEO`` end to end, detection included, against the clip's
duration (target: ≤ 2 × on 2 cores), and the overlay's two candidate libraries.

1. ``face-filter annotate CLIP --out TMP --workers 1`` as a user runs it (a child process, the
   detector its grandchild), ``--repeats`` times; wall seconds over the clip's duration (frames /
   the container's average rate, PyAV), with the stages' seconds from summary.json, and the CPU
   seconds of the command and its children (``RUSAGE_CHILDREN``): the wall time a loaded machine
   gives depends on its load, the CPU seconds much less (CPU / duration ≤ 2 cores × 2 is what
   the ≤ 2 × target needs of a free machine; below 2 × 1 it fits on one free core).
2. The overlay's work alone, interleaved in rounds so the shared machine's load hits both alike:
   decode every frame, draw 2 × 54 dots, 3 lines and a label, encode, with
   - PyAV + Pillow in the main environment (libx264 ``ultrafast``, H.264 yuv420p: what
     ``tools.overlay`` does), and
   - OpenCV in the detector environment (``cv2.VideoCapture``, ``cv2.circle``/``line``/
     ``putText``, ``cv2.VideoWriter`` with ``mp4v``: the pip wheel has no H.264 encoder).

3. With ``--pass-rounds K``: the detector child alone (``python -m face_filter.detector CLIP``)
   with and without the small-face pass (``--no-small-faces``), interleaved K times: its wall
   and CPU seconds (what the pass costs on the clip).

The machine is shared with other work: ``os.getloadavg()`` is recorded before and after; compare
figures within one run only.

    .venv/bin/python -m bench.real_video.annotate_speed CLIP [--repeats 1] [--rounds 2] [--json F]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

OPENCV_OVERLAY = textwrap.dedent(
    """
    import sys, time, cv2, numpy as np
    source, target = sys.argv[1], sys.argv[2]
    start = time.perf_counter()
    capture = cv2.VideoCapture(source)
    fps = capture.get(cv2.CAP_PROP_FPS) or 30.0
    writer, n = None, 0
    rng = np.random.default_rng(0)
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        if writer is None:
            h, w = frame.shape[:2]
            writer = cv2.VideoWriter(target, cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
        points = rng.uniform(100, 400, (108, 2)).astype(int)
        for u, v in points[:54]:
            cv2.circle(frame, (int(u), int(v)), 3, (52, 64, 235), 1)
        for u, v in points[54:]:
            cv2.circle(frame, (int(u), int(v)), 2, (90, 220, 60), -1)
        for k in range(3):
            cv2.line(frame, (256, 256), (300 + 10 * k, 200), (255, 0, 0), 2)
        cv2.putText(frame, "f00000", (100, 90), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 255, 255))
        writer.write(frame)
        n += 1
    writer.release()
    print(n, time.perf_counter() - start)
    """
)


def clip_duration(clip: Path) -> tuple[int, float]:
    """(frames, seconds) of the clip: decoded frames over the container's average rate."""
    import av

    with av.open(str(clip)) as container:
        stream = container.streams.video[0]
        rate = float(stream.average_rate)
        frames = sum(1 for _ in container.decode(stream))
    return frames, frames / rate


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def time_annotate(clip: Path, work: Path, k: int) -> dict:
    """Wall and CPU seconds (the command, its detector child and their threads) of one run."""
    out = work / f"annotate_{k}"
    cpu = _children_cpu_s()
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "face_filter.cli", "annotate", str(clip), "--out", str(out)]
        + ["--workers", "1"],
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    wall = time.perf_counter() - start
    cpu = _children_cpu_s() - cpu
    summary = json.loads((out / clip.stem / "summary.json").read_text())
    return {
        "wall_s": wall,
        "cpu_s": cpu,
        "stages_s": summary["seconds"],
        "overlay_frames": summary["overlay_frames"],
    }


def pyav_overlay(clip: Path, target: Path) -> tuple[int, float, float]:
    """The overlay's work with PyAV + Pillow (module docstring); (frames, wall s, CPU s)."""
    import av
    import numpy as np
    from PIL import ImageDraw

    from face_filter.tools.overlay import _encode, _video_stream

    start, cpu = time.perf_counter(), time.process_time()
    rng = np.random.default_rng(0)
    n = 0
    with av.open(str(clip)) as source, av.open(str(target), "w") as output:
        stream_in = source.streams.video[0]
        stream_in.thread_type = "AUTO"
        stream = _video_stream(
            output, stream_in.average_rate, stream_in.width, stream_in.height, 23
        )
        for frame in source.decode(stream_in):
            image = frame.to_image()
            draw = ImageDraw.Draw(image)
            points = rng.uniform(100, 400, (108, 2))
            for u, v in points[:54]:
                draw.ellipse((u - 3, v - 3, u + 3, v + 3), outline=(235, 64, 52))
            for u, v in points[54:]:
                draw.ellipse((u - 2, v - 2, u + 2, v + 2), fill=(60, 220, 90))
            for k in range(3):
                draw.line((256, 256, 300 + 10 * k, 200), fill=(0, 0, 255), width=2)
            draw.text((100, 80), "f00000", fill=(255, 255, 0))
            _encode(output, stream, image, n)
            n += 1
        for packet in stream.encode(None):
            output.mux(packet)
    return n, time.perf_counter() - start, time.process_time() - cpu


def opencv_overlay(clip: Path, target: Path) -> tuple[int, float, float]:
    from face_filter.detector.command import default_detector_python

    cpu = _children_cpu_s()
    done = subprocess.run(
        [str(default_detector_python()), "-c", OPENCV_OVERLAY, str(clip), str(target)],
        check=True,
        capture_output=True,
        text=True,
    )
    frames, seconds = done.stdout.split()
    return int(frames), float(seconds), _children_cpu_s() - cpu  # CPU includes the start-up


def time_detector(clip: Path, work: Path, small_faces: bool) -> dict:
    """Wall and CPU seconds of the detector child on ``clip`` (with or without the pass)."""
    from face_filter.detector.command import child_environment, default_detector_python

    command = [str(default_detector_python()), "-m", "face_filter.detector", str(clip)]
    command += ["--out-dir", str(work), "--no-progress"]
    command += [] if small_faces else ["--no-small-faces"]
    cpu_before, start = _children_cpu_s(), time.perf_counter()
    subprocess.run(command, check=True, env=child_environment(), stderr=subprocess.DEVNULL)
    return {"wall_s": time.perf_counter() - start, "cpu_s": _children_cpu_s() - cpu_before}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("clip", type=Path)
    p.add_argument("--repeats", type=int, default=1, help="annotate runs (default 1)")
    p.add_argument("--rounds", type=int, default=2, help="overlay library rounds (default 2)")
    p.add_argument(
        "--pass-rounds", type=int, default=0, help="detector with/without the small-face pass"
    )
    p.add_argument("--json", type=Path, help="write the results here")
    args = p.parse_args(argv)
    frames, duration = clip_duration(args.clip)
    result = {
        "clip": args.clip.name,
        "frames": frames,
        "duration_s": duration,
        "cpus": os.cpu_count(),
        "load_before": os.getloadavg(),
    }
    with tempfile.TemporaryDirectory(prefix="annotate_speed_") as tmp:
        work = Path(tmp)
        runs = [time_annotate(args.clip, work, k) for k in range(args.repeats)]
        result["annotate"] = runs
        result["ratio_to_duration"] = [r["wall_s"] / duration for r in runs]
        libraries = {"pyav_pillow_libx264": [], "opencv_mp4v": []}
        for k in range(args.rounds):
            libraries["pyav_pillow_libx264"].append(pyav_overlay(args.clip, work / f"a{k}.mp4"))
            libraries["opencv_mp4v"].append(opencv_overlay(args.clip, work / f"b{k}.mp4"))
        result["overlay_ms_per_frame"] = {
            name: [1000 * s / n for n, s, _ in values] for name, values in libraries.items()
        }
        result["overlay_cpu_ms_per_frame"] = {
            name: [1000 * c / n for n, _, c in values] for name, values in libraries.items()
        }
        passes = {"with_pass": [], "without_pass": []}
        for k in range(args.pass_rounds):
            for name, small in (("with_pass", True), ("without_pass", False)):
                passes[name].append(time_detector(args.clip, work / f"d{k}{name}", small))
        result["detector"] = passes
        result["overlay_bytes"] = {
            "pyav_pillow_libx264": (work / "a0.mp4").stat().st_size,
            "opencv_mp4v": (work / "b0.mp4").stat().st_size,
        }
    result["load_after"] = os.getloadavg()
    for run, ratio in zip(runs, result["ratio_to_duration"]):
        stages = ", ".join(f"{k} {v:.1f} s" for k, v in run["stages_s"].items())
        print(
            f"{args.clip.name}: {frames} frames, {duration:.1f} s; annotate {run['wall_s']:.1f} s "
            f"wall = {ratio:.2f} x the duration ({stages}); CPU {run['cpu_s']:.1f} s = "
            f"{run['cpu_s'] / duration:.2f} core-seconds per second of video; overlay "
            f"{run['overlay_frames']} frames"
        )
    for name, values in result["overlay_ms_per_frame"].items():
        cpu = result["overlay_cpu_ms_per_frame"][name]
        print(
            f"overlay work with {name}: wall {', '.join(f'{v:.1f}' for v in values)} ms/frame, "
            f"CPU {', '.join(f'{v:.1f}' for v in cpu)} ms/frame"
        )
    for name, values in result["detector"].items():
        wall = ", ".join(f"{v['wall_s']:.1f}" for v in values)
        cpu = ", ".join(f"{v['cpu_s']:.1f}" for v in values)
        print(f"detector {name}: wall {wall} s, CPU {cpu} s")
    print(f"load average before {result['load_before']}, after {result['load_after']}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
