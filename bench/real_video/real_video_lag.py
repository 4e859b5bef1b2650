"""Jitter against lag of every estimator on real video, tuned on one clip, reported on the others.

    .venv/bin/python -m bench.real_video.real_video_lag CLIP_DIR [--tune liveportrait_d3.mp4]
        [--out out/real_video_lag] [--figures docs/results/figures]

Needs the detector environment (``make detector``). Each ``*.mp4`` of CLIP_DIR goes through the
pipeline of ``bench/real_video/real_video_study.py`` (face mesh, upna54, default intrinsics,
63 mm prior); the face with the most detections is the signal z_t (54 × 3, m; NaN when unseen).
Every estimator runs in-process through the nodes' own builder (``pipeline.landmarks``:
``landmark_settings`` → ``make_landmark_tracker``, stamps from the container), so a row is what
the node would publish with those parameters; RTS is ``core.filters.smoother.rts_smooth`` over the
constant-velocity EKF (offline, it sees the future).

- **Jitter** J = mean (Δ²x)² over every coordinate and every three consecutive frames with the
  face, Δ²x_t = x_{t+1} − 2x_t + x_{t−1}, mm²; white noise of σ gives 6σ², real motion adds.
- **Lag** τ̂, frames: the shift minimising mean (x̂_t − r(t − τ))² over the seen frames, where r
  is the centred (zero-phase) moving average of the raw signal over 2W + 1 = 9 frames and r(t − τ)
  its linear interpolation, on a grid of 0.05 frame in [−3, 12]. Its 95 % interval comes from a
  moving-block bootstrap (blocks of 30 frames, 400 resamples of the per-block squared-error sums).
  The smoothing of r biases no shift (it is symmetric) but attenuates fast motion; a causal
  filter's τ̂ is its delay on the clip's motion, and raw's τ̂ is 0 up to that interval.
- **Tuning** on the tuning clip only: the constant-velocity σ_a ∈ {0.1, 0.3, 1, 3, 10, 30} m/s²
  and One Euro (min_cutoff ∈ {0.3, 1, 3, 10, 30} Hz × β ∈ {0, 10, 100, 1000} per m/s): the
  setting of least jitter whose lag is within the budget, one frame or the default
  constant-velocity EKF's lag on that clip if larger (the least-lag setting if none is). The tuned
  settings are then reported, unchanged, on the other clips.

Writes ``OUT/real_video_lag.json``, prints Markdown tables, and with ``--figures`` writes
``real_video_jitter_lag.png`` (every estimator and sweep point per clip) and
``real_video_traces.png`` (one landmark's x on the tuning clip).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from bench.real_video.real_video_study import _detect_into_bag

MM = 1e3
HALF_WINDOW = 4
LAG_GRID = np.arange(-3.0, 12.0 + 1e-9, 0.05)
BLOCK_FRAMES = 30
RESAMPLES = 400
SIGMA_A_GRID = (0.1, 0.3, 1.0, 3.0, 10.0, 30.0)
ONE_EURO_GRID = [(c, b) for c in (0.3, 1.0, 3.0, 10.0, 30.0) for b in (0.0, 10.0, 100.0, 1000.0)]
TRACE_LANDMARK = 14  # 0-based upna54 index plotted in the traces figure
TRACE_FRAMES = slice(100, 250)
DEFAULTS = {
    "ekf random_walk": ("ekf", {"model": "random_walk"}),
    "ukf random_walk": ("ukf", {"model": "random_walk"}),
    "ekf constant_velocity": ("ekf", {"model": "constant_velocity"}),
    "ukf constant_velocity": ("ukf", {"model": "constant_velocity"}),
    "one_euro default": ("one_euro", {}),
}


def run_node_filter(kind: str, values: dict, z: np.ndarray, stamps_ns: np.ndarray) -> np.ndarray:
    """The estimates a node running ``kind`` with parameters ``values`` publishes for z (T, N, 3)
    m; NaN before a landmark is first seen."""
    from face_filter.pipeline.landmarks import landmark_settings, make_landmark_tracker

    preset = kind if kind in ("ekf", "ukf") else None
    values = {**values, "n_landmarks": z.shape[1]}
    if preset is None:
        values["filter_type"] = kind
    tracker = make_landmark_tracker(landmark_settings(values, preset))
    out = np.full(z.shape, np.nan)
    for k, (zk, stamp) in enumerate(zip(z, stamps_ns)):
        outcome = tracker.process(zk, int(stamp))
        if outcome.has_estimate:
            out[k] = tracker.filter.positions
    return out


def run_rts(z: np.ndarray, stamps_ns: np.ndarray) -> np.ndarray:
    """RTS smoothing through the node's constant-velocity EKF (one pass, then backwards)."""
    from face_filter.core.filters.smoother import rts_smooth
    from face_filter.pipeline.landmarks import landmark_settings, make_landmark_tracker

    settings = landmark_settings({"model": "constant_velocity", "n_landmarks": z.shape[1]}, "ekf")
    filt = make_landmark_tracker(settings).filter
    smoothed, _ = rts_smooth(filt, z, np.diff(stamps_ns) / 1e9)
    return smoothed


def jitter_mm2(x: np.ndarray) -> float:
    """Mean squared second difference over complete triples of frames, mm²."""
    second = (x[2:] - 2 * x[1:-1] + x[:-2]) * MM
    valid = np.isfinite(second).all(axis=(1, 2))
    return float(np.mean(second[valid] ** 2))


def centred_reference(raw: np.ndarray) -> np.ndarray:
    """Zero-phase moving average of raw over 2W + 1 frames; NaN unless all of them are seen."""
    T = raw.shape[0]
    ref = np.full(raw.shape, np.nan)
    for t in range(HALF_WINDOW, T - HALF_WINDOW):
        window = raw[t - HALF_WINDOW : t + HALF_WINDOW + 1]
        if np.isfinite(window).all():
            ref[t] = window.mean(axis=0)
    return ref


def shifted(ref: np.ndarray, tau: float) -> np.ndarray:
    """r(t − τ) by linear interpolation between frames (NaN where either neighbour is)."""
    T = ref.shape[0]
    source = np.arange(T) - tau
    low = np.floor(source).astype(int)
    frac = (source - low)[:, None, None]
    inside = (low >= 0) & (low + 1 < T)
    out = np.full(ref.shape, np.nan)
    lo, hi = ref[low[inside]], ref[low[inside] + 1]
    out[inside] = (1 - frac[inside]) * lo + frac[inside] * hi
    return out


def lag_frames(estimate: np.ndarray, ref: np.ndarray, seed: int = 0) -> tuple[float, float, float]:
    """τ̂ and its 95 % moving-block bootstrap interval, frames (module docstring)."""
    T = ref.shape[0]
    blocks = np.arange(T) // BLOCK_FRAMES
    n_blocks = blocks.max() + 1
    sums = np.zeros((n_blocks, LAG_GRID.size))
    counts = np.zeros((n_blocks, LAG_GRID.size))
    for j, tau in enumerate(LAG_GRID):
        d2 = ((estimate - shifted(ref, tau)) * MM) ** 2
        per_frame = np.where(np.isfinite(d2), d2, 0.0).sum(axis=(1, 2))
        per_count = np.isfinite(d2).sum(axis=(1, 2))
        sums[:, j] = np.bincount(blocks, per_frame, n_blocks)
        counts[:, j] = np.bincount(blocks, per_count, n_blocks)
    best = LAG_GRID[np.argmin(sums.sum(0) / np.maximum(counts.sum(0), 1))]
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, n_blocks, size=(RESAMPLES, n_blocks))
    boot_err = sums[draws].sum(1) / np.maximum(counts[draws].sum(1), 1)
    boot = LAG_GRID[np.argmin(boot_err, axis=1)]
    low, high = np.percentile(boot, [2.5, 97.5])
    return float(best), float(low), float(high)


def clip_signal(video: Path, work: Path, python: Path, max_frames):
    """(raw z (T, 54, 3) m of the face with most detections, stamps ns, fps)."""
    detections, _, _, _, tracks = _detect_into_bag(
        video, work, python, max_frames, f"{video.stem}_bag"
    )
    main_id = max(tracks, key=lambda i: int(np.isfinite(tracks[i][0][:, 0, 0]).sum()))
    stamps = detections.stamps_ns.astype(np.int64)
    fps = 1e9 / float(np.median(np.diff(stamps)))
    return tracks[main_id][0], stamps, fps


def score(estimate: np.ndarray, raw: np.ndarray, ref: np.ndarray, fps: float) -> dict:
    estimate = np.where(np.isfinite(raw[:, :1, :1]), estimate, np.nan)  # the seen frames
    tau, low, high = lag_frames(estimate, ref)
    ms = 1e3 / fps
    return {
        "jitter_mm2": jitter_mm2(estimate),
        "lag_frames": tau,
        "lag_ms": tau * ms,
        "lag_ms_ci95": [low * ms, high * ms],
    }


def estimators(tuned: dict | None) -> dict[str, tuple[str, dict]]:
    rows = dict(DEFAULTS)
    if tuned:
        rows["ekf constant_velocity tuned"] = (
            "ekf",
            {"model": "constant_velocity", "acceleration_noise_std": tuned["sigma_a"]},
        )
        rows["one_euro tuned"] = (
            "one_euro",
            {"one_euro.min_cutoff": tuned["min_cutoff"], "one_euro.beta": tuned["beta"]},
        )
    return rows


def study(z, stamps, fps, tuned: dict | None) -> dict:
    ref = centred_reference(z)
    rows = {"raw": score(z, z, ref, fps)}
    for name, (kind, values) in estimators(tuned).items():
        rows[name] = score(run_node_filter(kind, values, z, stamps), z, ref, fps)
    rows["rts constant_velocity (offline)"] = score(run_rts(z, stamps), z, ref, fps)
    return rows


def sweeps(z, stamps, fps) -> dict:
    """Jitter and lag of the σ_a and One Euro grids (the tuning candidates)."""
    ref = centred_reference(z)
    out = {"sigma_a": [], "one_euro": []}
    for sigma_a in SIGMA_A_GRID:
        values = {"model": "constant_velocity", "acceleration_noise_std": sigma_a}
        row = score(run_node_filter("ekf", values, z, stamps), z, ref, fps)
        out["sigma_a"].append({"sigma_a": sigma_a, **row})
    for cutoff, beta in ONE_EURO_GRID:
        values = {"one_euro.min_cutoff": cutoff, "one_euro.beta": beta}
        row = score(run_node_filter("one_euro", values, z, stamps), z, ref, fps)
        out["one_euro"].append({"min_cutoff": cutoff, "beta": beta, **row})
    return out


def tune(sweep: dict, lag_bound_frames: float) -> dict:
    """Least jitter at lag ≤ the bound, per family; the least lag if no setting is within it."""

    def best(rows):
        allowed = [r for r in rows if r["lag_frames"] <= lag_bound_frames + 1e-9]
        if not allowed:
            return min(rows, key=lambda r: r["lag_frames"])
        return min(allowed, key=lambda r: r["jitter_mm2"])

    cv, oe = best(sweep["sigma_a"]), best(sweep["one_euro"])
    return {"sigma_a": cv["sigma_a"], "min_cutoff": oe["min_cutoff"], "beta": oe["beta"]}


def markdown(clip: str, rows: dict) -> str:
    raw = rows["raw"]["jitter_mm2"]
    lines = [
        f"**{clip}**",
        "",
        "| estimator | jitter mm² (× raw) | lag ms [95 % interval] |",
        "|---|---:|---:|",
    ]
    for name, r in rows.items():
        low, high = r["lag_ms_ci95"]
        lines.append(
            f"| {name} | {r['jitter_mm2']:.4f} ({r['jitter_mm2'] / raw:.2f}) "
            f"| {r['lag_ms']:.1f} [{low:.1f}, {high:.1f}] |"
        )
    return "\n".join(lines)


def figures(result: dict, folder: Path, traces: dict) -> None:
    from face_filter.plotting import plt, save_figure

    clips = list(result["clips"])
    fig, axes = plt.subplots(1, len(clips), figsize=(5 * len(clips), 4), squeeze=False)
    for ax, clip in zip(axes[0], clips):
        entry = result["clips"][clip]
        raw = entry["rows"]["raw"]["jitter_mm2"]
        sweep = entry["sweeps"]
        ax.plot(
            [r["lag_ms"] for r in sweep["sigma_a"]],
            [r["jitter_mm2"] / raw for r in sweep["sigma_a"]],
            "o-",
            color="tab:blue",
            label="EKF constant velocity, σ_a sweep",
        )
        ax.plot(
            [r["lag_ms"] for r in sweep["one_euro"]],
            [r["jitter_mm2"] / raw for r in sweep["one_euro"]],
            "s",
            color="tab:green",
            alpha=0.6,
            label="One Euro grid",
        )
        for name, r in entry["rows"].items():
            ax.plot(r["lag_ms"], r["jitter_mm2"] / raw, "k*", ms=8)
            ax.annotate(name, (r["lag_ms"], r["jitter_mm2"] / raw), fontsize=6)
        ax.set_yscale("log")
        ax.set_xlabel("lag, ms")
        ax.set_ylabel("jitter / raw jitter")
        ax.set_title(
            f"{clip}{' (tuning clip)' if clip == result['tuning_clip'] else ''}", fontsize=9
        )
    axes[0, 0].legend(fontsize=7)
    save_figure(fig, folder / "real_video_jitter_lag.png", dpi=90, title="Jitter against lag")
    fig, ax = plt.subplots(figsize=(10, 4))
    for name, (series, style) in traces.items():
        ax.plot(np.arange(TRACE_FRAMES.start, TRACE_FRAMES.stop), series, label=name, **style)
    ax.set_xlabel("frame")
    ax.set_ylabel("x, mm")
    ax.legend(fontsize=8)
    save_figure(
        fig,
        folder / "real_video_traces.png",
        dpi=90,
        title=f"{result['tuning_clip']}: landmark {TRACE_LANDMARK + 1} x",
    )


def main(argv: list[str] | None = None) -> int:
    from face_filter.detector.command import default_detector_python

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("clips", type=Path)
    p.add_argument("--tune", default="liveportrait_d3.mp4", help="the tuning clip's file name")
    p.add_argument("--out", type=Path, default=Path("out/real_video_lag"))
    p.add_argument("--figures", type=Path)
    p.add_argument("--max-frames", type=int)
    args = p.parse_args(argv)
    python = default_detector_python()
    videos = sorted(args.clips.glob("*.mp4"))
    if not python.exists() or args.tune not in [v.name for v in videos]:
        print("real_video_lag: needs `make detector` and the tuning clip in CLIP_DIR")
        return 2
    signals = {}
    with tempfile.TemporaryDirectory(prefix="real_video_lag_") as tmp:
        for video in videos:
            signals[video.name] = clip_signal(video, Path(tmp), python, args.max_frames)
            print(f"{video.name}: detected", file=sys.stderr)
    z, stamps, fps = signals[args.tune]
    tuning_sweep = sweeps(z, stamps, fps)
    default_cv = score(
        run_node_filter("ekf", {"model": "constant_velocity"}, z, stamps),
        z,
        centred_reference(z),
        fps,
    )
    budget = max(1.0, default_cv["lag_frames"])
    tuned = tune(tuning_sweep, budget)
    result = {"tuning_clip": args.tune, "lag_budget_frames": budget, "tuned": tuned, "clips": {}}
    for name, (z, stamps, fps) in signals.items():
        result["clips"][name] = {
            "rows": study(z, stamps, fps, tuned),
            "sweeps": tuning_sweep if name == args.tune else sweeps(z, stamps, fps),
        }
        print(markdown(name, result["clips"][name]["rows"]) + "\n")
    print(f"tuned on {args.tune}: {tuned}")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "real_video_lag.json").write_text(json.dumps(result, indent=2) + "\n")
    if args.figures:
        z, stamps, fps = signals[args.tune]
        window = TRACE_FRAMES
        ekf = run_node_filter("ekf", {"model": "constant_velocity"}, z, stamps)
        one_euro = run_node_filter(
            "one_euro",
            {"one_euro.min_cutoff": tuned["min_cutoff"], "one_euro.beta": tuned["beta"]},
            z,
            stamps,
        )
        traces = {
            "raw": (z[window, TRACE_LANDMARK, 0] * MM, {"color": "0.6", "lw": 1}),
            "EKF constant velocity": (ekf[window, TRACE_LANDMARK, 0] * MM, {"color": "tab:blue"}),
            "One Euro tuned": (one_euro[window, TRACE_LANDMARK, 0] * MM, {"color": "tab:green"}),
            "RTS (offline)": (
                run_rts(z, stamps)[window, TRACE_LANDMARK, 0] * MM,
                {"color": "k", "ls": "--"},
            ),
        }
        figures(result, args.figures, traces)
    return 0


if __name__ == "__main__":
    sys.exit(main())
