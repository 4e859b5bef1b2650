"""The jitter–latency frontier of every causal landmark filter on real video.

    .venv/bin/python -m bench.real_video.frontier BAG_OR_CLIP... [--out docs/results/data]
        [--figure docs/results/figures/real_video_frontier.png]

Each argument is a bag written by ``face-filter detect`` (a folder) or a video (``*.mp4``, run
through ``face-filter detect`` first: needs ``make detector``). The signal is the face topic
``/humans/faces/<id>/landmarks/measured`` seen in the most frames, one message per frame (NaN
when the face is unseen), and ``/camera/camera_info``'s K for the pixel figures.

Every estimator runs in-process through the nodes' own builder (``pipeline.landmarks``:
``landmark_settings`` → ``make_landmark_tracker``, stamps from the bag), so a point is what a
node publishes with those parameters. The figures are those of issue #23 (and of the external
``real-faces-check``):

- **J** = mean (Δ²x̂)² / mean (Δ²z)² over every x, y, z of every landmark and every frame triple
  where both second differences are finite (x̂ scored on the measured frames only); **J_px** the
  same on the pinhole projections u, v.
- **Lag** = the shift k (frames, −15…30) maximising the mean over coordinates of the Pearson
  correlation of x̂(t + k) with z(t), refined by a parabola through the peak, times the median
  frame period, **plus the publication delay**: a fixed-lag smoother's answer to frame t is
  published L frames later and counts L frame periods; **lag_px** the same on u, v (a filter
  can follow the depth quickly and the image slowly: J_px is compared at equal lag_px).

Methods and their sweeps (``SWEEPS``): the paper's default (EKF random walk), the
constant-velocity EKF over σ_a, One Euro over min_cutoff × β, ``coordinates: image_depth``
(``core.filters.image_depth``) over σ_ab, the same with the fixed-lag smoother
(``core.filters.fixed_lag``) at L = 1 and 2 frames, and with ``image_model: rigid_offsets``
(``core.filters.rigid_image``) over σ_ab, and the still/moving IMM of the image coordinates
(``core.filters.still_moving``) over its moving mode's σ_ab. **Tuning rotates**: for each clip,
every method's setting is chosen on the *other* clips only (least mean J among the settings whose
lag is at most one frame, plus the fixed lag's L frames, on every tuning clip; the least-lag
setting if none is) and reported on the clip.

The filters' mean NIS per degree of freedom (innovations over the variances they state; NaN for
One Euro, which states none) comes with every point.

Writes ``OUT/real_video_frontier.json`` (every point, the rotated picks), prints a Markdown table
and, with ``--figure``, J against lag per clip (log J). One core: the clips run one after the
other.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from face_filter.pipeline.profiles import profile_values
from face_filter.tools.annotate_smoothing import pearson_lag_frames

FACE_PREFIX, FACE_SUFFIX = "/humans/faces/", "/landmarks/measured"
ONE_FRAME = 1.0
SWEEPS: dict[str, list[tuple[str, dict, int]]] = {
    "paper default (ekf random_walk)": [("ekf", {}, 0)],
    # what `replay --filter ukf` runs on a detect bag without a params file (profile real_faces)
    "real_faces profile default (ukf)": [("ukf", profile_values("real_faces", "landmarks"), 0)],
    "ekf constant_velocity": [
        ("ekf", {"model": "constant_velocity", "acceleration_noise_std": s}, 0)
        for s in (0.03, 0.1, 0.3, 1.0, 3.0, 10.0)
    ],
    "one_euro": [
        ("one_euro", {"one_euro.min_cutoff": c, "one_euro.beta": b}, 0)
        for c in (0.1, 0.3, 1.0, 3.0)
        for b in (0.0, 10.0, 100.0, 1000.0)
    ],
    **{
        name: [
            (
                "ukf",
                {"coordinates": "image_depth", "image_depth.image_acceleration_std": s},
                lag,
            )
            for s in (0.1, 0.2, 0.5, 1.0, 2.0, 5.0)
        ]
        for name, lag in (
            ("image_depth", 0),
            ("image_depth + fixed lag L=1", 1),
            ("image_depth + fixed lag L=2", 2),
        )
    },
    # the rigid head plus slow offsets (core.filters.rigid_image) at the profile's σ_def, over σ_ab
    "image_depth rigid_offsets": [
        (
            "ukf",
            {
                "coordinates": "image_depth",
                "image_depth.image_model": "rigid_offsets",
                "image_depth.image_acceleration_std": s,
            },
            0,
        )
        for s in (0.1, 0.2, 0.5, 1.0, 2.0, 5.0)
    ],
    # the still/moving IMM of the image coordinates (core.filters.still_moving) over the moving
    # mode's σ_ab, the still mode's at 0.1
    "image_depth still/moving": [
        (
            "ukf",
            {
                "coordinates": "image_depth",
                "image_depth.image_acceleration_std": 0.1,
                "image_depth.moving_acceleration_std": m,
                "image_depth.mode_dwell_s": 1.0,
                "image_depth.mode_pooling": 20.0,
            },
            0,
        )
        for m in (0.5, 1.0, 1.5, 2.0, 3.0)
    ],
}


# -- the figures (issue #23's definitions) --------------------------------------------------------
def second_diff(x: np.ndarray) -> np.ndarray:
    return x[2:] - 2.0 * x[1:-1] + x[:-2]


def jitter(est: np.ndarray, raw: np.ndarray) -> float:
    """J: mean (Δ²est)² / mean (Δ²raw)² where both are finite."""
    de, dr = second_diff(est), second_diff(raw)
    ok = np.isfinite(de) & np.isfinite(dr)
    return float(np.mean(de[ok] ** 2) / np.mean(dr[ok] ** 2)) if ok.any() else float("nan")


def project(points: np.ndarray, K: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * points[..., 0] / points[..., 2] + K[0, 2]
        v = K[1, 1] * points[..., 1] / points[..., 2] + K[1, 2]
    return np.stack([u, v], axis=-1)


def score(est: np.ndarray, raw: np.ndarray, period_s: float, K, delay_frames: int) -> dict:
    est = np.where(np.isfinite(raw), est, np.nan)
    lag = pearson_lag_frames(est, raw) + delay_frames
    out = {"J": jitter(est, raw), "lag_frames": lag, "lag_ms": lag * period_s * 1e3}
    out["J_px"] = out["lag_px_ms"] = float("nan")
    if K is not None:
        est_px, raw_px = project(est, K), project(raw, K)
        out["J_px"] = jitter(est_px, raw_px)
        out["lag_px_ms"] = (pearson_lag_frames(est_px, raw_px) + delay_frames) * period_s * 1e3
    return out


# -- clips ---------------------------------------------------------------------------------------
def read_clip(bag: Path) -> dict:
    """The face seen in the most frames of a detect bag: z (T, N, 3) m, stamps ns, K."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import CameraInfo, PointCloud2

    from face_filter.io.bag import bag_topic_info, iter_bag_messages
    from face_filter.io.pointcloud import cloud_stamp_ns, cloud_to_points

    topics = [
        t for t in bag_topic_info(bag) if t.startswith(FACE_PREFIX) and t.endswith(FACE_SUFFIX)
    ]
    if not topics:
        raise SystemExit(f"frontier: {bag} has no {FACE_PREFIX}<id>{FACE_SUFFIX} topic")
    clouds: dict[str, list] = {t: [] for t in topics}
    K = None
    for message in iter_bag_messages(bag, [*topics, "/camera/camera_info"]):
        if message.topic == "/camera/camera_info":
            if K is None:
                k = np.array(deserialize_message(message.data, CameraInfo).k).reshape(3, 3)
                K = k if k[0, 0] > 0 else None
            continue
        msg = deserialize_message(message.data, PointCloud2)
        clouds[message.topic].append((cloud_stamp_ns(msg), cloud_to_points(msg, ("x", "y", "z"))))
    topic = max(topics, key=lambda t: sum(np.isfinite(p).any() for _, p in clouds[t]))
    stamps = np.array([s for s, _ in clouds[topic]], dtype=np.int64)
    z = np.stack([p for _, p in clouds[topic]]).astype(float)
    return {"z": z, "stamps": stamps, "K": K, "topic": topic}


def clip_bag(path: Path, work: Path) -> Path:
    """``path`` if it is a bag, else the bag ``face-filter detect`` writes for the video."""
    if path.is_dir() or path.suffix == ".mcap":
        return path
    out = work / path.stem
    executable = Path(sys.executable).with_name("face-filter")
    subprocess.run([str(executable), "detect", str(path), "--out", str(out)], check=True)
    return out


# -- the methods ---------------------------------------------------------------------------------
def run(kind: str, values: dict, lag: int, clip: dict) -> np.ndarray:
    """What the node publishes for each frame (fixed lag: the answer L frames later, placed at
    the frame it answers)."""
    from face_filter.core.filters.image_depth import ImageDepthFilter
    from face_filter.core.tracker import LandmarkTracker
    from face_filter.pipeline.landmarks import landmark_settings, make_landmark_tracker

    z, stamps = clip["z"], clip["stamps"]
    preset = kind if kind in ("ekf", "ukf") else None
    values = {**values, "n_landmarks": z.shape[1]}
    if preset is None:
        values["filter_type"] = kind
    settings = landmark_settings(values, preset)
    if lag:
        tracker = LandmarkTracker(ImageDepthFilter(settings.image_depth, z.shape[1], kind, lag))
    else:
        tracker = make_landmark_tracker(settings)
    out = np.full(z.shape, np.nan)
    nis = []
    for k, (zk, stamp) in enumerate(zip(z, stamps)):
        outcome = tracker.process(zk, int(stamp))
        if outcome.nis is not None:
            nis.append(outcome.nis)
        if not outcome.has_estimate:
            continue
        if lag:
            answer = tracker.filter.lagged()
            if answer is not None and k >= lag:
                out[k - lag] = answer[0]
        else:
            out[k] = tracker.filter.positions
    finite = np.concatenate(nis)[np.isfinite(np.concatenate(nis))] if nis else np.array([])
    run.nis_per_dof = float(finite.mean() / 3) if finite.size else float("nan")
    return out


def frontier(clips: dict[str, dict], progress) -> dict:
    """Every point of every sweep on every clip: {method: [{"setting", clip: score}]}."""
    points: dict[str, list] = {}
    for method, settings in SWEEPS.items():
        points[method] = []
        for kind, values, lag in settings:
            row = {"setting": {"filter_type": kind, **values, "fixed_lag_frames": lag}}
            for name, clip in clips.items():
                est = run(kind, values, lag, clip)
                row[name] = score(est, clip["z"], clip["period_s"], clip["K"], lag)
                row[name]["nis_per_dof"] = run.nis_per_dof  # the filter's mean NIS / 3
                progress()
            points[method].append(row)
    return points


def rotated_picks(points: dict, names: list[str]) -> dict:
    """Per clip and method, the setting chosen on the other clips (module docstring), scored on
    the clip."""
    picks: dict[str, dict] = {}
    for held in names:
        tune = [n for n in names if n != held] or [held]
        picks[held] = {}
        for method, rows in points.items():
            budget = ONE_FRAME + rows[0]["setting"]["fixed_lag_frames"]
            within = [r for r in rows if all(r[n]["lag_frames"] <= budget for n in tune)]
            chosen = (
                min(within, key=lambda r: np.mean([r[n]["J"] for n in tune]))
                if within
                else min(rows, key=lambda r: np.mean([r[n]["lag_frames"] for n in tune]))
            )
            picks[held][method] = {"setting": chosen["setting"], **chosen[held]}
    return picks


def markdown(picks: dict) -> str:
    lines = []
    for clip, rows in picks.items():
        lines += [
            f"\n**{clip}** (settings chosen on the other clips)\n",
            "| method | J | J_px | lag ms | lag_px ms | NIS/dof | setting |",
            "|---|---|---|---|---|---|---|",
        ]
        for method, r in rows.items():
            shown = {
                k: v
                for k, v in r["setting"].items()
                if k not in ("filter_type", "coordinates")
                and not (k == "fixed_lag_frames" and not v)
            }
            lines.append(
                f"| {method} | {r['J']:.3f} | {r['J_px']:.3f} | {r['lag_ms']:.1f} | "
                f"{r['lag_px_ms']:.1f} | "
                f"{r['nis_per_dof']:.2f} | "
                f"{', '.join(f'{k} {v}' for k, v in shown.items()) or 'defaults'} |"
            )
    return "\n".join(lines)


def figure(points: dict, picks: dict, names: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(names), figsize=(5.2 * len(names), 4.4), squeeze=False)
    for ax, name in zip(axes[0], names):
        for method, rows in points.items():
            rows = sorted(rows, key=lambda r: r[name]["lag_ms"])
            lag = [r[name]["lag_ms"] for r in rows]
            J = [r[name]["J"] for r in rows]
            style = "o" if len(rows) == 1 else ("x" if method == "one_euro" else ".-")
            line = ax.plot(lag, J, style, label=method, alpha=0.8)[0]
            p = picks[name][method]
            ax.plot(p["lag_ms"], p["J"], "*", ms=12, color=line.get_color(), mec="k")
        ax.axvline(33.3, color="grey", lw=0.8, ls="--")
        ax.axhline(0.2, color="grey", lw=0.8, ls=":")
        ax.set_yscale("log")
        ax.set_xlim(-10, 120)
        ax.set_xlabel("lag, ms (xcorr + publication delay)")
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("J (jitter / raw's)")
    axes[0][0].legend(fontsize=7, loc="lower right")
    fig.suptitle("Real video: jitter against lag (stars: settings chosen on the other clips)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    from face_filter.progress import Progress

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("clips", nargs="+", type=Path, help="detect bags or videos")
    p.add_argument("--out", type=Path, default=Path("out/real_video_frontier"))
    p.add_argument("--figure", type=Path, help="write J against lag per clip here (PNG)")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="frontier_") as tmp:
        clips = {}
        for path in args.clips:
            clip = read_clip(clip_bag(path, Path(tmp)))
            clip["period_s"] = float(np.median(np.diff(clip["stamps"]))) / 1e9
            clips[path.stem] = clip
    names = list(clips)
    total = sum(len(s) for s in SWEEPS.values()) * len(names)
    bar = Progress(total, "frontier", "runs")
    points = frontier(clips, bar.update)
    bar.close()
    picks = rotated_picks(points, names)
    args.out.mkdir(parents=True, exist_ok=True)
    result = {
        "clips": {
            n: {"frames": int(c["z"].shape[0]), "topic": c["topic"]} for n, c in clips.items()
        },
        "points": points,
        "rotated_picks": picks,
    }
    (args.out / "real_video_frontier.json").write_text(json.dumps(result, indent=1) + "\n")
    print(markdown(picks))
    if args.figure:
        figure(points, picks, names, args.figure)
    return 0


if __name__ == "__main__":
    sys.exit(main())
