"""``face-filter experiment --case robustness``: corrupted measurements × robust filters.

Scenarios (``SCENARIOS``, data.corruption) × methods (``METHODS``) on UPNA-layout data; each (user,
video) is run for R realizations as one batch through ``LandmarkTracker`` (the node's semantics).
The Kalman methods use the ``constant_velocity`` model (σ_m = 1 mm, σ_a = 0.25 m/s² tuned; the only
model that beats the raw data on every frame class, docs/results/REPRODUCTION.md); ``ekf_rw`` is
the paper's random-walk EKF for reference; ``ransac_ekf`` is the paper's proposed RANSAC, as an
outlier rule beside the χ² gate (``gated_*``) and the Huber update (``robust``): the EKF update
skips the landmarks that rigid-head RANSAC against the predicted landmarks flags
(``core.robust.ransac.RansacGate``). Columns (all over frames × landmarks × realizations):

- ``mse_mm2``: mean of the paper's per-frame MSE over the finite coordinates: a filter is scored on
  every landmark it has seen (hidden ones are predictions), the raw data only on the visible ones;
- ``mse_visible_mm2``: the same over the landmarks visible in that frame's measurement only, the
  raw data's own set (the like-for-like comparison with raw under occlusion);
- ``p95_mm``: 95th percentile of the landmark error |x̂ − x| (histogram, 0.01 mm bins);
- ``jitter_mm2``: mean squared second difference (x̂_{k+1} − 2x̂_k + x̂_{k−1})², per coordinate;
- ``lag_ms``: the peak of the cross-correlation Σ_k Δx̂_{k+L} Δx_k of the estimate's and the
  truth's frame-to-frame steps over L ∈ [−10, 10] frames (parabolic interpolation), in ms; > 0 =
  lags;
- ``nees``: mean of (x̂ − x)²/σ̂² per coordinate (1 when the stated variances are right);
- ``nis``: mean of the update's NIS / 3 (1 when consistent);
- ``us_per_frame``: wall time per face-frame (the batch of R realizations amortised).
"""

from __future__ import annotations

import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from face_filter.core.filters import make_filter
from face_filter.core.filters.hybrid import HybridFilter
from face_filter.core.filters.models import FilterConfig
from face_filter.core.filters.one_euro import OneEuroConfig, OneEuroLandmarks
from face_filter.core.filters.smoother import rts_smooth
from face_filter.core.metrics import MM_PER_M, mse_mm2, paired_difference_interval
from face_filter.core.robust.ransac import DEFAULT_GATE_THRESHOLD_M, RansacGate
from face_filter.core.robust.robust_filter import RobustFilter, RobustOptions
from face_filter.core.tracker import NS_PER_S, LandmarkTracker, frame_stamps_ns
from face_filter.data.corruption import CorruptionConfig, corrupt_measurements
from face_filter.data.sequence import ground_truth_m
from face_filter.data.upna import UpnaDatabase
from face_filter.outputs import check_writable, output_folder, write_json

SCENARIOS = {
    "gaussian": CorruptionConfig(),
    "heavy_tailed": CorruptionConfig(noise="student_t", student_nu=3.0),
    "outliers": CorruptionConfig(outlier_probability=0.05, outlier_size_m=0.02),
    "occlusion": CorruptionConfig(occlusion_start_probability=0.01),
    "mixed": CorruptionConfig(
        noise="student_t",
        student_nu=3.0,
        outlier_probability=0.02,
        occlusion_start_probability=0.01,
        drop_probability=0.02,
    ),
}
# Tuned on the held-out users 9-10 only (bench/reproduction/robustness_tuning.py,
# ROBUSTNESS.md › Tuning).
KALMAN = FilterConfig(model="constant_velocity", acceleration_noise_std=0.25)
GATE_PROBABILITY = 0.999999
ONE_EURO = OneEuroConfig(min_cutoff_hz=0.5, beta=60.0, d_cutoff_hz=1.0, scale_by_face_size=True)
METHODS = (
    "raw",
    "one_euro",
    "ekf_rw",
    "ekf",
    "ukf",
    "hybrid",
    "gated_ekf",
    "gated_ukf",
    "robust",
    "adaptive",
    "rts",
    "rts_ungated",
    "ransac_ekf",
)
# What a run does unless --methods says otherwise: every method but ransac_ekf, which runs a RANSAC
# (64 rigid fits) per face and frame, far more work than the EKF step (ROBUSTNESS.md › RANSAC);
# it runs when asked for.
DEFAULT_METHODS = tuple(m for m in METHODS if m != "ransac_ekf")
MAX_LAG = 10
HIST_BINS_MM = np.arange(0.0, 200.0 + 1e-9, 0.01)


def make_method(
    name: str,
    n_landmarks: int,
    batch_shape: tuple[int, ...],
    gate_probability: float = GATE_PROBABILITY,
):
    """The causal filter behind each method name (raw and the RTS methods are handled apart)."""

    def fast(kind: str, config: FilterConfig = KALMAN):
        return make_filter(kind, config, n_landmarks, "fast", batch_shape)

    gate = RobustOptions(gate_probability=gate_probability)
    builders = {
        "one_euro": lambda: OneEuroLandmarks(ONE_EURO, n_landmarks, batch_shape),
        "ekf_rw": lambda: fast("ekf", FilterConfig()),
        "ekf": lambda: fast("ekf"),
        "ukf": lambda: fast("ukf"),
        "hybrid": lambda: HybridFilter(KALMAN, n_landmarks, batch_shape),
        "gated_ekf": lambda: RobustFilter(fast("ekf"), gate),
        "gated_ukf": lambda: RobustFilter(fast("ukf"), gate),
        "robust": lambda: RobustFilter(fast("ekf"), RobustOptions(huber_k=1.5)),
        "adaptive": lambda: RobustFilter(fast("ekf"), RobustOptions(adaptive_forgetting=0.02)),
        "rts": lambda: RobustFilter(fast("ekf"), gate),
        "rts_ungated": lambda: fast("ekf"),
        "ransac_ekf": lambda: RansacGate(fast("ekf"), DEFAULT_GATE_THRESHOLD_M),
    }
    return builders[name]()


def run_method(
    name: str, z: np.ndarray, stamps_ns: np.ndarray, gate_probability: float = GATE_PROBABILITY
):
    """Estimates (R, T, N, 3) m, variances (same, m², NaN if none), NIS/3 (R, T, N) for z (R, T, N,
    3)."""
    batch, n_landmarks = z.shape[:1], z.shape[2]
    nan = np.full(z.shape, np.nan)
    if name == "raw":
        return z, nan, nan[..., 0]
    filt = make_method(name, n_landmarks, batch, gate_probability)
    if name.startswith("rts"):
        est, var = rts_smooth(filt, z, np.diff(stamps_ns) / NS_PER_S)
        return est, var, nan[..., 0]
    tracker = LandmarkTracker(filt)
    est, var, nis = np.empty_like(z), np.empty_like(z), np.full(z.shape[:-1], np.nan)
    for k in range(z.shape[1]):
        outcome = tracker.process(z[:, k], stamps_ns[k])
        est[:, k], var[:, k] = filt.positions, filt.position_variances
        if outcome.nis is not None:
            nis[:, k] = outcome.nis / 3.0
    return est, var, nis


def empty_stats() -> dict:
    return {
        "mse_sum": 0.0,
        "frames": 0,
        "hist": np.zeros(len(HIST_BINS_MM) - 1),
        "jitter_sum": 0.0,
        "jitter_n": 0,
        "xcorr": np.zeros(2 * MAX_LAG + 1),
        "mse_visible_sum": 0.0,
        "frames_visible": 0,
        "nees_sum": 0.0,
        "nees_n": 0,
        "nis_sum": 0.0,
        "nis_n": 0,
        "wall_s": 0.0,
        "face_frames": 0,
        "unit_mse": [],
    }


def accumulate(
    stats: dict,
    est: np.ndarray,
    var: np.ndarray,
    nis: np.ndarray,
    truth: np.ndarray,
    z: np.ndarray,
    wall_s: float,
) -> None:
    """Add one batch's sums to ``stats`` (the columns of the module docstring)."""
    mse = mse_mm2(est, truth[None])
    stats["mse_sum"] += float(np.nansum(mse))
    stats["frames"] += int(np.isfinite(mse).sum())
    with np.errstate(all="ignore"):  # a realization without a scored frame is NaN
        stats["unit_mse"] = stats["unit_mse"] + np.nanmean(mse, axis=1).tolist()
    mse_visible = mse_mm2(np.where(np.isfinite(z), est, np.nan), truth[None])
    stats["mse_visible_sum"] += float(np.nansum(mse_visible))
    stats["frames_visible"] += int(np.isfinite(mse_visible).sum())
    err = np.linalg.norm(est - truth[None], axis=-1) * MM_PER_M
    stats["hist"] += np.histogram(err[np.isfinite(err)], HIST_BINS_MM)[0]
    d2 = (est[:, 2:] - 2 * est[:, 1:-1] + est[:, :-2]) * MM_PER_M
    stats["jitter_sum"] += float(np.nansum(d2**2))
    stats["jitter_n"] += int(np.isfinite(d2).sum())
    stats["xcorr"] += cross_correlation(est, truth)
    nees = (est - truth[None]) ** 2 / var
    stats["nees_sum"] += float(np.nansum(nees))
    stats["nees_n"] += int(np.isfinite(nees).sum())
    stats["nis_sum"] += float(np.nansum(nis))
    stats["nis_n"] += int(np.isfinite(nis).sum())
    stats["wall_s"] += wall_s
    stats["face_frames"] += est.shape[0] * est.shape[1]


def cross_correlation(est: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """c(L) = Σ Δx̂_{k+L} Δx_k for L = −MAX_LAG…MAX_LAG over all tracks, on first differences
    (velocities: a sharp peak, where positions' slow trends give a flat one); NaN terms count 0."""
    e = np.diff(est, axis=1)
    e = np.where(np.isfinite(e), e, 0.0)
    t = np.diff(truth, axis=0)
    n = e.shape[1]
    return np.array(
        [
            np.einsum("rknd,knd->", e[:, max(L, 0) : n + min(L, 0)], t[max(-L, 0) : n - max(L, 0)])
            for L in range(-MAX_LAG, MAX_LAG + 1)
        ]
    )


def peak_lag_frames(c: np.ndarray) -> float:
    """The argmax of c over lags, refined by a parabola through it and its neighbours."""
    i = int(np.argmax(c))
    if 0 < i < len(c) - 1:
        a, b, d = c[i - 1], c[i], c[i + 1]
        return i - MAX_LAG + 0.5 * (a - d) / (a - 2 * b + d)
    return float(i - MAX_LAG)


def _run_video(job: tuple) -> dict:
    """All scenarios × methods for one (user, video) (a process-pool task); example tracks of
    realization 0 when ``keep_examples``."""
    (
        root,
        face_model_path,
        user,
        video,
        keep_examples,
        realizations,
        seed,
        fps,
        scenarios,
        methods,
        gate_probability,
    ) = job
    db = UpnaDatabase(root, face_model_path=face_model_path)
    stats = {(s, m): empty_stats() for s in scenarios for m in methods}
    examples = {}
    truth = ground_truth_m(db, user, video)
    stamps = frame_stamps_ns(len(truth), fps)
    for scenario in scenarios:
        z = corrupt_measurements(
            truth, SCENARIOS[scenario], seed, user, video, range(realizations)
        )
        for method in methods:
            started = time.perf_counter()
            est, var, nis = run_method(method, z, stamps, gate_probability)
            accumulate(
                stats[(scenario, method)], est, var, nis, truth, z, time.perf_counter() - started
            )
            if keep_examples:
                examples[(scenario, method)] = est[0, :, 0]
        if keep_examples:
            examples[(scenario, "truth")] = truth[:, 0]
            examples[(scenario, "measured")] = z[0, :, 0]
    return {"stats": stats, "examples": examples, "user": user, "video": video}


def run_robustness(
    db: UpnaDatabase,
    users,
    videos,
    realizations: int,
    seed: int,
    fps: float = 30.0,
    scenarios=tuple(SCENARIOS),
    methods=DEFAULT_METHODS,
    workers: int = 1,
    progress=None,
    gate_probability: float = GATE_PROBABILITY,
) -> dict:
    """Accumulated statistics per (scenario, method) and example tracks of the first user's first
    video. One task per (user, video), ``workers`` at a time in separate processes (results do
    not depend on it); ``progress(1)`` is called as each video finishes."""
    if realizations < 1:
        raise ValueError(f"realizations must be >= 1, got {realizations}")
    if not 0.0 < gate_probability < 1.0:
        raise ValueError(f"gate_probability must be in (0, 1), got {gate_probability}")
    jobs = []
    for u in users:
        for v in videos or db.videos(u):
            jobs.append(
                (
                    db.root,
                    db.face_model_path,
                    u,
                    v,
                    not jobs,
                    realizations,
                    seed,
                    fps,
                    tuple(scenarios),
                    tuple(methods),
                    gate_probability,
                )
            )
    total = {(s, m): empty_stats() for s in scenarios for m in methods}
    examples = {}
    example_of = None
    if workers > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(
            min(workers, len(jobs)), mp_context=multiprocessing.get_context("spawn")
        ) as pool:
            for part in pool.map(_run_video, jobs):
                _add(total, part, progress)
                examples, example_of = examples or part["examples"], example_of or part
    else:
        for job in jobs:
            part = _run_video(job)
            _add(total, part, progress)
            examples, example_of = examples or part["examples"], example_of or part
    example = {"user": example_of["user"], "video": example_of["video"]} if example_of else {}
    return {"stats": total, "examples": examples, "example": example, "fps": fps}


def _add(total: dict, part: dict, progress) -> None:
    for key, s in part["stats"].items():
        for field, value in s.items():
            total[key][field] = total[key][field] + value
    if progress:
        progress(1)


def paired_differences(result: dict, reference: str = "ekf") -> list[dict]:
    """Per scenario, each method's MSE minus ``reference``'s (mm²), paired over the units (one
    video × one realization, the same noise for both), with the 95 % Student-t half-width
    (``core.metrics.paired_difference_interval``); the methods of the run other than the
    reference. Units are not fully independent (the videos of a user share a face), so the
    interval is a lower bound on the uncertainty between users."""
    rows = []
    for (scenario, method), s in result["stats"].items():
        base = result["stats"].get((scenario, reference))
        if method == reference or base is None:
            continue
        a, b = np.array(s["unit_mse"]), np.array(base["unit_mse"])
        keep = np.isfinite(a) & np.isfinite(b)
        mean, half = paired_difference_interval(a[keep], b[keep])
        rows.append(
            {
                "scenario": scenario,
                "method": method,
                "reference": reference,
                "units": int(keep.sum()),
                "difference_mm2": float(mean),
                "ci95_half_width_mm2": float(half),
                "relative": float(mean / np.mean(b[keep])),
            }
        )
    return rows


def format_paired(paired: list[dict]) -> str:
    """Markdown: each method's MSE minus the reference's, ± the 95 % half-width, and relative."""
    lines = [
        "| scenario | method | − reference (mm²) | ± 95 % | relative | units |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for r in paired:
        lines.append(
            f"| {r['scenario']} | {r['method']} − {r['reference']} | {r['difference_mm2']:+.4f} "
            f"| {r['ci95_half_width_mm2']:.4f} | {100 * r['relative']:+.1f} % | {r['units']} |"
        )
    return "\n".join(lines)


def table_rows(result: dict) -> list[dict]:
    """One row per (scenario, method) with the module docstring's columns."""
    rows = []
    for (scenario, method), s in result["stats"].items():
        cdf = np.cumsum(s["hist"]) / max(s["hist"].sum(), 1)
        rows.append(
            {
                "scenario": scenario,
                "method": method,
                "mse_mm2": s["mse_sum"] / max(s["frames"], 1),
                "p95_mm": float(HIST_BINS_MM[1:][np.searchsorted(cdf, 0.95)]),
                "jitter_mm2": s["jitter_sum"] / max(s["jitter_n"], 1),
                "mse_visible_mm2": s["mse_visible_sum"] / max(s["frames_visible"], 1),
                "lag_ms": peak_lag_frames(s["xcorr"]) * 1000.0 / result["fps"],
                "nees": s["nees_sum"] / s["nees_n"] if s["nees_n"] else float("nan"),
                "nis": s["nis_sum"] / s["nis_n"] if s["nis_n"] else float("nan"),
                "us_per_frame": 1e6 * s["wall_s"] / max(s["face_frames"], 1),
            }
        )
    return rows


COLUMNS = (
    "mse_mm2",
    "mse_visible_mm2",
    "p95_mm",
    "jitter_mm2",
    "lag_ms",
    "nees",
    "nis",
    "us_per_frame",
)


def format_table(rows: list[dict]) -> str:
    """A markdown table, scenario by scenario."""
    lines = [
        "| scenario | method | " + " | ".join(COLUMNS) + " |",
        "|---|---|" + "---:|" * len(COLUMNS),
    ]
    for r in rows:
        lines.append(
            f"| {r['scenario']} | {r['method']} | "
            + " | ".join(f"{r[c]:.4g}" for c in COLUMNS)
            + " |"
        )
    return "\n".join(lines)


def write_robustness_outputs(
    result: dict, out_dir: Path, settings: dict, figures: bool = True
) -> list[dict]:
    """OUT/robustness.csv, OUT/robustness.md, OUT/summary.json, OUT/figures/*.png (without
    ``figures``: none, an earlier figures/ removed), moved into ``out_dir`` together once
    written (``outputs.output_folder``)."""
    rows = table_rows(result)
    with output_folder(out_dir, drops=("figures",)) as stage:
        with open(stage / "robustness.csv", "w") as f:
            f.write("scenario,method," + ",".join(COLUMNS) + "\n")
            for r in rows:
                values = ",".join(f"{r[c]:.9g}" for c in COLUMNS)
                f.write(f"{r['scenario']},{r['method']},{values}\n")
        paired = paired_differences(result)
        (stage / "robustness.md").write_text(
            format_table(rows) + "\n\n" + format_paired(paired) + "\n"
        )
        write_json(
            stage / "summary.json",
            {"settings": settings, "rows": rows, "paired_differences": paired},
        )
        if figures:
            _figures(result, rows, stage / "figures")
    return rows


# One distinct (colour, hatch) per method, in METHODS order: tab20's pairs would put a method and
# its variant (ekf, gated_ekf) in near-identical shades, so colours are spread and hatches added.
METHOD_STYLE = {
    name: dict(color=f"C{i % 10}" if i < 10 else ("0.25", "0.6", "0.45")[i - 10], hatch=hatch)
    for i, (name, hatch) in enumerate(
        zip(METHODS, ("", "", "", "", "", "", "//", "//", "..", "..", "xx", "xx", "++"))
    )
}
# Track lines: dashes and widths so that coinciding estimates (ekf and gated_ekf agree wherever the
# gate accepts every measurement) stay visible, as in the demo figure.
TRACK_STYLE = {
    "one_euro": dict(color="tab:green", lw=1.0, ls="-."),
    "ekf": dict(color="tab:blue", lw=1.8),
    "gated_ekf": dict(color="tab:orange", lw=1.0, ls="--"),
    "rts": dict(color="tab:red", lw=1.0, ls=":"),
}


def _figures(result: dict, rows: list[dict], figures: Path) -> None:
    from face_filter.plotting import plt, save_figure

    figures.mkdir(exist_ok=True)
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    methods = list(dict.fromkeys(r["method"] for r in rows))
    fig, ax = plt.subplots(figsize=(12, 4.5))
    width = 0.8 / len(methods)
    for j, m in enumerate(methods):
        values = [
            next(r["mse_mm2"] for r in rows if r["scenario"] == s and r["method"] == m)
            for s in scenarios
        ]
        ax.bar(
            np.arange(len(scenarios)) + j * width,
            values,
            width,
            label=m,
            edgecolor="white",
            linewidth=0.3,
            **METHOD_STYLE.get(m, {}),
        )
    ax.set_xticks(np.arange(len(scenarios)) + 0.4 - width / 2, scenarios)
    ax.set_yscale("log")
    ax.set_ylabel("MSE (mm²)")
    ax.legend(ncol=6, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.08))
    title = "robustness: landmark MSE per corruption scenario and method (lower is better)"
    save_figure(fig, figures / "mse_by_scenario.png", dpi=110, title=title)
    example = result.get("example") or {"user": "?", "video": "?"}
    ex = result["examples"]
    for scenario in scenarios:
        fig, ax = plt.subplots(figsize=(10, 3.5))
        t = np.arange(len(ex[(scenario, "truth")])) / result["fps"]
        ax.plot(
            t,
            ex[(scenario, "measured")][:, 0] * MM_PER_M,
            ".",
            ms=2,
            color="0.6",
            label="measured",
        )
        for m in ("one_euro", "ekf", "gated_ekf", "rts"):
            if (scenario, m) in ex:
                ax.plot(t, ex[(scenario, m)][:, 0] * MM_PER_M, label=m, **TRACK_STYLE[m])
        ax.plot(t, ex[(scenario, "truth")][:, 0] * MM_PER_M, "k", lw=0.8, label="truth")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("landmark 1 x (mm)")
        ax.set_title(f"{scenario}: user {example['user']} video {example['video']}, realization 0")
        ax.legend(ncol=6, fontsize=8)
        save_figure(fig, figures / f"track_{scenario}.png", dpi=110)


def run_robustness_command(args) -> int:
    """The CLI entry (research.command.run dispatches --case robustness here)."""
    from face_filter.data.sequence import open_database
    from face_filter.progress import Progress

    db = open_database(args.dataset)
    started = time.perf_counter()
    methods = tuple(args.methods)
    unknown = sorted(set(methods) - set(METHODS))
    if unknown:
        raise ValueError(f"unknown --methods {','.join(unknown)}; choose from {','.join(METHODS)}")
    n_videos = sum(len(args.videos) if args.videos else len(db.videos(u)) for u in args.users)
    check_writable(args.out)
    with Progress(n_videos, "face-filter experiment robustness", "videos") as bar:
        result = run_robustness(
            db,
            args.users,
            args.videos,
            args.realizations,
            args.seed,
            args.fps,
            methods=methods,
            workers=args.workers,
            progress=bar.update,
            gate_probability=args.gate_probability,
        )
    settings = {
        "users": list(args.users),
        "videos": args.videos,
        "realizations": args.realizations,
        "seed": args.seed,
        "fps": args.fps,
        "wall_s": time.perf_counter() - started,
        "kalman": KALMAN.__dict__,
        "gate_probability": args.gate_probability,
        "one_euro": ONE_EURO.__dict__,
        "scenarios": {k: v.__dict__ for k, v in SCENARIOS.items()},
    }
    rows = write_robustness_outputs(result, args.out, settings, figures=args.figures)
    print(format_table(rows))
    figures = ", figures/" if args.figures else ""
    print(f"wrote {args.out / 'robustness.csv'}, robustness.md, summary.json{figures}")
    return 0
