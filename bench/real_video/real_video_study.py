"""The detector and the filters on real video clips: faces found, face-mesh time, noise, jitter.

    .venv/bin/python -m bench.real_video.real_video_study CLIP_DIR [--out out/real_video]
        [--max-frames N]

Needs the detector environment (``make detector``). For every ``*.mp4`` in CLIP_DIR (sorted) it
runs ``face-filter detect``'s pipeline (face mesh in tracking mode, upna54 layout, default
intrinsics f = image width, 63 mm interpupillary prior) into a bag, then for the face with the
most detections it reports:

- frames, frames with a face, face ids, face-mesh wall and CPU time per frame (median);
- the robust white-noise estimate of the 3D landmarks: with Δ²x_t = x_{t+1} − 2x_t + x_{t−1}
  over three consecutive detected frames, white noise of σ gives var(Δ²x) = 6σ², so
  σ̂ = 1.4826 · median|Δ²x − median Δ²x| / √6 per landmark coordinate; the table gives the median
  over the 54 × 3 coordinates, mm. Real motion adds to Δ²x too, so σ̂ bounds the noise from above;
- the jitter of raw and filtered landmarks: the same σ̂ of each ``face-filter replay`` output
  (EKF and UKF, random-walk and constant-velocity models, the node's default parameters), mm,
  and its ratio to raw.

Writes ``OUT/real_video.json`` and prints a Markdown table (docs/results/REAL_VIDEO.md quotes it).

``--robustness`` instead measures what the tracker (``face-filter replay`` at the node's default
parameters, EKF constant velocity, one replay per face id) does at the events of real streams,
with e_t = mean over the landmarks of ‖filtered_t − raw_t‖ (mm) on the frames the face is seen:

- shot cuts, found in the video (mean absolute difference of consecutive 64 × 36 grey frames
  above 20 grey levels and 4 × its median): which ids end and start at the cut and whether an id
  is carried across it (the association joined faces of two shots), and per face seen after it
  the spike max e_t over the 5 frames from the cut and the frames until e_t stays below
  2 × that face's median e for 3 frames (re-converged);
- faces entering (an id's first detection): the largest e and raw step ‖raw_t − raw_{t−1}‖
  (mean over landmarks, mm) over its first 5 frames and the frames to converge;
- dropouts (a face id unseen for 1 … ``max_missed`` frames, then seen again): the error at its
  return and the frames to re-converge; the clips have none, so they are also made: on every
  face seen for at least 200 frames, the detections of frames t0 … t0 + g − 1 are removed
  (g = 1, 3, 10; t0 = 60, 120, 180 frames after its first detection) and the filtered output is
  compared with the undisturbed one: the largest difference in the gap and from the return on
  (up to the next gap), mm, and the frames from the return until it is below 0.5 mm;
- faces leaving (an id's last detection): how far the constant-velocity prediction drifts from
  the last detection 5 and 15 frames later, mm (the bag has a message every frame, all-NaN once
  the face is gone);
- two faces crossing: a video made here in the detector environment (two 200 × 200 crops of
  scikit-image's astronaut photograph sliding past each other, one drawn over the other, 60
  frames at 30 fps), the ids over the crossing (an id switch is an id whose centroid jumps
  between the two faces' paths) and the same spike and re-convergence after the overlap.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

FILTERS = (
    ("ekf", "random_walk"),
    ("ukf", "random_walk"),
    ("ekf", "constant_velocity"),
    ("ukf", "constant_velocity"),
)
MAD_TO_SIGMA = 1.4826


def robust_sigma_mm(points_m: np.ndarray) -> float:
    """Median over coordinates of the MAD white-noise estimate from second differences, mm."""
    second = points_m[2:] - 2 * points_m[1:-1] + points_m[:-2]  # (T-2, N, 3)
    valid = np.isfinite(second).all(axis=(1, 2))
    second = second[valid]
    if second.shape[0] < 10:
        return float("nan")
    deviation = np.abs(second - np.median(second, axis=0))
    sigma = MAD_TO_SIGMA * np.median(deviation, axis=0) / np.sqrt(6.0)
    return float(1e3 * np.median(sigma))


def _filtered(bag: Path, out: Path, measured: str, kind: str, model: str, n_frames, frame_of):
    from face_filter.io.bag import iter_bag_messages
    from face_filter.io.pointcloud import cloud_to_points
    from face_filter.io.pointcloud_cdr import parse_pointcloud2
    from face_filter.tools.replay import default_node_name, replay_bag, replay_settings

    node = default_node_name(kind)
    settings = replay_settings(kind, {"model": model}, node)
    replay_bag(bag, out, settings, measured, "/landmarks/filtered")
    estimate = np.full((n_frames, settings.settings.n_landmarks, 3), np.nan)
    for message in iter_bag_messages(out, ["/landmarks/filtered"]):
        cloud = parse_pointcloud2(message.data)
        stamp = cloud.header.stamp.sec * 1_000_000_000 + cloud.header.stamp.nanosec
        estimate[frame_of[stamp]] = cloud_to_points(cloud)
    return estimate


def _detect_into_bag(video: Path, work: Path, python: Path, max_frames, bag_name: str):
    """Face mesh on ``video`` in the detector environment, its detections written as a bag
    ``work/bag_name`` (upna54, default intrinsics); returns (detections, bag, summary, ids,
    tracks)."""
    from face_filter.core.layouts import UPNA54
    from face_filter.detector.command import (
        BagSettings,
        associate,
        face_tracks,
        write_detection_bag,
    )
    from face_filter.detector.geometry import Intrinsics
    from face_filter.detector.mesh import load_detections

    raw_dir = work / f"{video.stem}_raw"
    command = [str(python), "-m", "face_filter.detector", str(video), "--out-dir", str(raw_dir)]
    command += ["--no-progress"] + (["--max-frames", str(max_frames)] if max_frames else [])
    subprocess.run(command, check=True, stderr=subprocess.DEVNULL)
    detections = load_detections(raw_dir / "0.npz")
    camera = Intrinsics.default(detections.width, detections.height)
    settings = BagSettings(UPNA54)
    bag = work / bag_name
    summary = write_detection_bag(bag, [detections], [camera], settings)[0]
    ids = associate(detections, settings.gate, settings.max_missed)
    tracks = face_tracks(detections, ids, settings, camera)
    return detections, bag, summary, ids, tracks


def study_clip(video: Path, work: Path, python: Path, max_frames: int | None) -> dict:
    from face_filter.detector.command import face_topic

    detections, bag, summary, ids, tracks = _detect_into_bag(
        video, work, python, max_frames, f"{video.stem}_bag"
    )
    main_id = max(tracks, key=lambda i: int(np.isfinite(tracks[i][0][:, 0, 0]).sum()))
    raw = tracks[main_id][0]
    n_frames = detections.stamps_ns.size
    frame_of = {int(s): k for k, s in enumerate(detections.stamps_ns)}
    row = {
        "clip": video.name,
        "size": f"{detections.width}x{detections.height}",
        "frames": n_frames,
        "frames_with_face": summary.frames_with_face,
        "face_ids": len(summary.face_ids),
        "main_face_frames": int(np.isfinite(raw[:, 0, 0]).sum()),
        "mesh_wall_ms_median": float(np.median(detections.process_ms)),
        "mesh_cpu_ms_median": float(np.median(detections.cpu_ms)),
        "sigma_raw_mm": robust_sigma_mm(raw),
        "depth_median_m": float(np.nanmedian(raw[:, :, 2])),
        "filters": {},
    }
    measured = face_topic(main_id, "landmarks/measured")
    for kind, model in FILTERS:
        out = work / f"{video.stem}_{kind}_{model}"
        estimate = _filtered(bag, out, measured, kind, model, n_frames, frame_of)
        estimate[~np.isfinite(raw[:, 0, 0])] = np.nan  # score the frames the face was seen
        row["filters"][f"{kind} {model}"] = robust_sigma_mm(estimate)
    return row


CUT_SCRIPT = """
import sys, cv2, numpy as np
capture, previous, diffs = cv2.VideoCapture(sys.argv[1]), None, []
while True:
    ok, frame = capture.read()
    if not ok:
        break
    grey = cv2.resize(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY), (64, 36)).astype(float)
    diffs.append(0.0 if previous is None else float(np.abs(grey - previous).mean()))
    previous = grey
print(" ".join(f"{d:.3f}" for d in diffs))
"""

CROSSING_SCRIPT = """
import sys, cv2, numpy as np, skimage.data
face = cv2.cvtColor(skimage.data.astronaut(), cv2.COLOR_RGB2BGR)[25:225, 125:325]
out = cv2.VideoWriter(sys.argv[1], cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (640, 240))
for k in range(60):
    frame = np.zeros((240, 640, 3), np.uint8)
    a, b = 20 + 6 * k, 420 - 6 * k
    frame[20:220, b:b + 200] = face
    frame[20:220, a:a + 200] = face
    out.write(frame)
out.release()
"""
CROSSING_FRAMES = 60
SPIKE_WINDOW = 5
SETTLED_RUN = 3


def shot_cuts(video: Path, python: Path) -> list[int]:
    """Frames that start a new shot (module docstring's rule)."""
    result = subprocess.run(
        [str(python), "-c", CUT_SCRIPT, str(video)], capture_output=True, text=True, check=True
    )
    diffs = np.array([float(v) for v in result.stdout.split()])
    threshold = max(20.0, 4 * float(np.median(diffs[1:])))
    return [int(k) for k in np.flatnonzero(diffs > threshold)]


def _error_mm(filtered: np.ndarray, raw: np.ndarray) -> np.ndarray:
    """e_t (mm) of each frame, NaN where the face is not seen."""
    return 1e3 * np.linalg.norm(filtered - raw, axis=-1).mean(axis=-1)


def _settle(error: np.ndarray, start: int, level: float) -> int | None:
    """Frames from ``start`` until e stays below ``level`` for SETTLED_RUN seen frames."""
    run = 0
    for t in range(start, error.size):
        if not np.isfinite(error[t]):
            continue
        run = run + 1 if error[t] <= level else 0
        if run == SETTLED_RUN:
            return t - SETTLED_RUN + 1 - start
    return None


def _filtered_faces(video: Path, work: Path, python: Path, max_frames: int | None):
    """Detections, per-frame ids, and {id: (raw (F, N, 3), filtered (F, N, 3))} at defaults."""
    from face_filter.detector.command import face_topic

    detections, bag, _, ids, tracks = _detect_into_bag(
        video, work, python, max_frames, f"{video.stem}_robust_bag"
    )
    n_frames = detections.stamps_ns.size
    frame_of = {int(s): k for k, s in enumerate(detections.stamps_ns)}
    faces = {}
    for face_id, (raw, _) in tracks.items():
        out = work / f"{video.stem}_{face_id}_cv"
        measured = face_topic(face_id, "landmarks/measured")
        estimate = _filtered(bag, out, measured, "ekf", "constant_velocity", n_frames, frame_of)
        faces[face_id] = (raw, estimate)
    return detections, ids, faces


def robustness_clip(video: Path, work: Path, python: Path, max_frames: int | None) -> dict:
    """The events of one clip (module docstring) and what the tracker did at each."""
    from face_filter.detector.association import DEFAULT_MAX_MISSED

    detections, ids, faces = _filtered_faces(video, work, python, max_frames)
    n_frames = detections.stamps_ns.size
    seen = {f: np.isfinite(raw[:, 0, 0]) for f, (raw, _) in faces.items()}
    error = {f: _error_mm(est, raw) for f, (raw, est) in faces.items()}
    level = {
        f: 2 * float(np.nanmedian(e)) if np.isfinite(e).any() else np.nan for f, e in error.items()
    }
    cuts = shot_cuts(video, python) if max_frames is None else []
    row = {"clip": video.name, "frames": n_frames, "cuts": [], "dropouts": [], "leaving": []}
    for cut in cuts:
        before = {f for f in faces if seen[f][cut - 1]}
        after = {f for f in faces if seen[f][cut : cut + SPIKE_WINDOW].any()}
        event = {
            "frame": cut,
            "ids_before": sorted(before),
            "ids_after": sorted(after),
            "carried": sorted(before & after),
            "faces": {},
        }
        for f in sorted(after):
            window = error[f][cut : cut + SPIKE_WINDOW]
            event["faces"][f] = {
                "new_id": f not in before,
                "spike_mm": float(np.nanmax(window)),
                "frames_to_converge": _settle(error[f], cut, level[f]),
            }
        row["cuts"].append(event)
    for f in faces:
        frames = np.flatnonzero(seen[f])
        for a, b in zip(frames[:-1], frames[1:], strict=True):
            if 1 < b - a <= DEFAULT_MAX_MISSED + 1:
                row["dropouts"].append(
                    {
                        "id": f,
                        "after_frame": int(a),
                        "missed": int(b - a - 1),
                        "error_at_return_mm": float(error[f][b]),
                        "frames_to_converge": _settle(error[f], int(b), level[f]),
                    }
                )
        last = int(frames[-1])
        raw, estimate = faces[f]
        drift = {}
        for k in (5, 15):
            if last + k < n_frames:
                drift[f"drift_{k}_mm"] = float(
                    1e3 * np.linalg.norm(estimate[last + k] - raw[last], axis=-1).mean()
                )
        row["leaving"].append({"id": f, "last_frame": last, **drift})
    row["entering"] = []
    for f in faces:
        raw = faces[f][0]
        first = int(np.flatnonzero(seen[f])[0])
        head = slice(first, first + SPIKE_WINDOW)
        step = 1e3 * np.linalg.norm(np.diff(raw[head], axis=0), axis=-1).mean(axis=-1)
        row["entering"].append(
            {
                "id": f,
                "first_frame": first,
                "at_cut": first in cuts,
                "frames_seen": int(seen[f].sum()),
                "max_error_mm": float(np.nanmax(error[f][head])),
                "max_raw_step_mm": float(np.nanmax(step)) if np.isfinite(step).any() else None,
                "frames_to_converge": _settle(error[f], first, level[f]),
            }
        )
    row["steady_error_mm"] = {f: level[f] / 2 for f in faces}
    row["made_dropouts"] = made_dropouts(detections, ids, faces, work, video.stem)
    return row


def made_dropouts(detections, ids, faces, work: Path, stem: str) -> list[dict]:
    """Whole-frame dropouts cut into the long faces' detections (module docstring)."""
    from face_filter.core.layouts import UPNA54
    from face_filter.detector.command import BagSettings, face_topic, write_detection_bag
    from face_filter.detector.geometry import Intrinsics
    from face_filter.detector.mesh import Detections

    camera = Intrinsics.default(detections.width, detections.height)
    n_frames = detections.stamps_ns.size
    frame_of = {int(s): k for k, s in enumerate(detections.stamps_ns)}
    results = []
    for face_id, (raw, reference) in faces.items():
        seen = np.flatnonzero(np.isfinite(raw[:, 0, 0]))
        if seen.size < 200:
            continue
        for gap in (1, 3, 10):
            starts = [int(seen[0]) + k for k in (60, 120, 180)]
            drop = np.zeros(len(ids), bool)
            for t0 in starts:
                drop |= (np.array(ids) == face_id) & (
                    (detections.det_frame >= t0) & (detections.det_frame < t0 + gap)
                )
            keep = ~drop
            cut = Detections(
                detections.source,
                detections.width,
                detections.height,
                detections.fps,
                detections.stamps_ns,
                detections.process_ms,
                detections.cpu_ms,
                detections.det_frame[keep],
                detections.det_points[keep],
            )
            bag = work / f"{stem}_{face_id}_gap{gap}"
            write_detection_bag(bag, [cut], [camera], BagSettings(UPNA54))
            # the gaps are shorter than max_missed: the face keeps its id
            estimate = _filtered(
                bag,
                work / f"{stem}_{face_id}_gap{gap}_cv",
                face_topic(face_id, "landmarks/measured"),
                "ekf",
                "constant_velocity",
                n_frames,
                frame_of,
            )
            difference = 1e3 * np.linalg.norm(estimate - reference, axis=-1).mean(axis=-1)
            for t0 in starts:
                back = t0 + gap
                after = difference[back : t0 + 60]  # up to the next gap
                settled = np.flatnonzero(after < 0.5)
                results.append(
                    {
                        "id": face_id,
                        "gap": gap,
                        "frame": t0,
                        "drift_in_gap_mm": float(np.max(difference[t0:back])),
                        "max_after_return_mm": float(np.max(after)),
                        "frames_to_0_5_mm": int(settled[0]) if settled.size else None,
                    }
                )
    return results


def crossing(work: Path, python: Path) -> dict:
    """Two real faces crossing (module docstring): ids, switches, spikes."""
    from face_filter.detector.association import centroid_and_size

    video = work / "crossing.mp4"
    subprocess.run([str(python), "-c", CROSSING_SCRIPT, str(video)], check=True, timeout=300)
    detections, ids, faces = _filtered_faces(video, work, python, None)
    n = detections.stamps_ns.size
    per_frame = np.bincount(detections.det_frame, minlength=n)
    # the two faces' paths: left face moving right (u = 120 + 6k), right face moving left
    paths = {}
    for row, face_id in enumerate(ids):
        frame = int(detections.det_frame[row])
        u = float(centroid_and_size(detections.det_points[row])[0][0])
        left, right = 120 + 6 * frame, 520 - 6 * frame
        paths.setdefault(face_id, []).append(
            (frame, "A" if abs(u - left) < abs(u - right) else "B")
        )
    switches = sum(len({p for _, p in track}) > 1 for track in paths.values())
    result = {
        "frames": n,
        "ids": sorted(faces),
        "switched_ids": switches,
        "frames_with_2_faces": int((per_frame == 2).sum()),
        "frames_with_1_face": int((per_frame == 1).sum()),
        "frames_with_0_faces": int((per_frame == 0).sum()),
        "faces": {},
    }
    for face_id, track in paths.items():
        raw, estimate = faces[face_id]
        e = _error_mm(estimate, raw)
        segments = []
        for frame, path in track:
            if segments and segments[-1][0] == path:
                segments[-1][2] = frame
            else:
                segments.append([path, frame, frame])
        result["faces"][face_id] = {
            "frames": [track[0][0], track[-1][0]],
            "path": " ".join(f"{p} {a}-{b}" for p, a, b in segments),
            "error_mm_by_frame": [None if not np.isfinite(v) else round(float(v), 2) for v in e],
            "max_error_mm": float(np.nanmax(e)),
            "median_error_mm": float(np.nanmedian(e)),
        }
    return result


def markdown(rows: list[dict]) -> str:
    names = [f"{k} {m}" for k, m in FILTERS]
    lines = [
        "| clip | size | frames | with a face | face ids | mesh ms/frame (wall, CPU) "
        "| depth m | σ̂ raw mm | " + " | ".join(f"σ̂ {n} mm (× raw)" for n in names) + " |",
        "|---" * (8 + len(names)) + "|",
    ]
    for r in rows:
        cells = [
            r["clip"],
            r["size"],
            str(r["frames"]),
            str(r["frames_with_face"]),
            str(r["face_ids"]),
            f"{r['mesh_wall_ms_median']:.1f}, {r['mesh_cpu_ms_median']:.1f}",
            f"{r['depth_median_m']:.2f}",
            f"{r['sigma_raw_mm']:.3f}",
        ]
        for n in names:
            value = r["filters"][n]
            cells.append(f"{value:.3f} ({value / r['sigma_raw_mm']:.2f})")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from face_filter.detector.command import default_detector_python

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("clips", type=Path, help="folder of .mp4 clips")
    p.add_argument("--out", type=Path, default=Path("out/real_video"))
    p.add_argument("--max-frames", type=int)
    p.add_argument("--detector-python", type=Path, default=None)
    p.add_argument("--robustness", action="store_true", help="cuts, dropouts, leaving, crossing")
    args = p.parse_args(argv)
    python = args.detector_python or default_detector_python()
    if not python.exists():
        print(f"real_video_study: no detector environment at {python}: run `make detector`")
        return 2
    videos = sorted(args.clips.glob("*.mp4"))
    if not videos:
        print(f"real_video_study: no .mp4 clip in {args.clips}")
        return 2
    if args.robustness:
        with tempfile.TemporaryDirectory(prefix="real_video_robust_") as tmp:
            result = {
                "clips": [robustness_clip(v, Path(tmp), python, args.max_frames) for v in videos],
                "crossing": crossing(Path(tmp), python),
            }
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "robustness.json").write_text(json.dumps(result, indent=2) + "\n")
        print(json.dumps(result, indent=2))
        return 0
    rows = []
    with tempfile.TemporaryDirectory(prefix="real_video_study_") as tmp:
        for video in videos:
            rows.append(study_clip(video, Path(tmp), python, args.max_frames))
            print(f"{video.name}: done", file=sys.stderr)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "real_video.json").write_text(json.dumps(rows, indent=2) + "\n")
    print(markdown(rows))
    print(f"wrote {args.out / 'real_video.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
