"""The paper's two experiments, offline: EKF vs UKF vs the raw measurement on UPNA-layout data.

deterministic (Example 1)
    Measurements are the exact landmarks, f(x) = x, h(x) = x. Taken literally (Q = R = 0) the
    filter is singular after its first update; here R = 0 with a stated model uncertainty
    Q = σ_w² I > 0, so K = P⁻(P⁻ + 0)⁻¹ = I and the estimate is the measurement itself.
stochastic (Example 2)
    z_k = x_k + n_k, n_k ~ N(0, σ_m² I) around the dataset's landmarks x_k; both filters assume
    the random-velocity model x_{k+1} = x_k + v_k Δt + w_k (``models.RandomWalkModel``).

Each (user, video) is filtered for R realizations of the noise at once (the fast filters batch
over videos × realizations); per-frame MSE (mm²) is averaged over realizations.
"""

from __future__ import annotations

import multiprocessing
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from face_filter.core.filters import make_filter
from face_filter.core.filters.models import FilterConfig
from face_filter.core.metrics import mean_confidence_interval, mse_mm2, rmse_mm
from face_filter.core.tracker import LandmarkTracker, frame_stamps_ns
from face_filter.data.noise import gaussian_measurements
from face_filter.data.sequence import ground_truth_m
from face_filter.data.upna import UpnaDatabase
from face_filter.outputs import output_folder, write_json
from face_filter.research.frames import FRAME_MODES, PAPER_FRAMES, frame_indices

CASES = ("deterministic", "stochastic")
RAW = "raw"
REALIZATION_CHUNK = 20
VIDEO_CHUNK = 4  # videos per task: progress every few videos, and load balance across workers


@dataclass(frozen=True)
class CaseSetup:
    """What one case runs: the filters' configuration and the noise σ_m [m] put on the data."""

    case: str
    filter_config: FilterConfig
    data_noise_std_m: float


def default_case_setup(case: str) -> CaseSetup:
    """The stated settings of each case (module docstring; docs/results/REPRODUCTION.md)."""
    if case == "deterministic":
        config = FilterConfig(model="static", measurement_noise_std=0.0, process_noise_std=0.0005)
        return CaseSetup(case, config, data_noise_std_m=0.0)
    if case == "stochastic":
        config = FilterConfig(model="random_walk")
        return CaseSetup(case, config, data_noise_std_m=config.measurement_noise_std)
    raise ValueError(f"case must be one of {CASES}, got {case!r}")


def run_filter_sequence(
    kind: str,
    config: FilterConfig,
    measurements_m: np.ndarray,
    stamps_ns: np.ndarray,
    dt_s: float = 0.0,
    reset_jump_s: float = 1.0,
    implementation: str = "fast",
    float32_messages: bool = False,
) -> np.ndarray:
    """Filter measurements (..., T, N, 3) stamped ``stamps_ns`` (T,) → estimates of the same shape.

    Frame by frame through ``LandmarkTracker``, exactly as the filter node handles messages.
    ``float32_messages`` rounds measurements to float32 before filtering and estimates after, as
    PointCloud2 transport does. The fast filters run the leading axes as one batch; the
    reference (filterpy) runs one sequence at a time.
    """
    z = np.asarray(measurements_m, dtype=float)
    if float32_messages:
        z = z.astype(np.float32).astype(float)
    batch_shape, (n_frames, n_landmarks) = z.shape[:-3], z.shape[-3:-1]
    if implementation == "reference" and batch_shape:
        flat = z.reshape((-1,) + z.shape[-3:])
        out = [
            run_filter_sequence(kind, config, s, stamps_ns, dt_s, reset_jump_s, implementation)
            for s in flat
        ]
        return _rounded(np.stack(out).reshape(z.shape), float32_messages)
    shared = (
        {"shared_covariance": True} if implementation == "fast" else {}
    )  # same numbers, O(1) covariance work
    tracker = LandmarkTracker(
        make_filter(kind, config, n_landmarks, implementation, batch_shape, **shared),
        dt_s,
        reset_jump_s,
    )
    estimates = np.empty_like(z)
    for k in range(n_frames):
        tracker.process(z[..., k, :, :], stamps_ns[k])
        estimates[..., k, :, :] = tracker.filter.positions
    return _rounded(estimates, float32_messages)


def _rounded(estimates: np.ndarray, float32_messages: bool) -> np.ndarray:
    return estimates.astype(np.float32).astype(float) if float32_messages else estimates


@dataclass
class ExperimentResult:
    """Per-frame MSE (mm²) averaged over realizations, per (filter, user, video), and
    per-realization means for confidence intervals."""

    setup: CaseSetup
    frame_mse: dict = field(default_factory=dict)  # (filter, user, video) -> (T,)
    realization_mse: dict = field(
        default_factory=dict
    )  # (filter, user, video) -> (R,) mean over frames
    example_tracks: dict = field(
        default_factory=dict
    )  # user -> {"truth", "raw", filter...} (T, N, 3) m
    wall_s: float = 0.0


def run_experiment(
    setup: CaseSetup,
    db: UpnaDatabase,
    users: Sequence[int],
    videos: Sequence[int] | None,
    realizations: int,
    seed: int,
    filters: Sequence[str] = ("ekf", "ukf"),
    implementation: str = "fast",
    fps: float = 30.0,
    dt_s: float = 0.0,
    progress: Callable | None = None,
    workers: int = 1,
) -> ExperimentResult:
    """Run one case over users × videos × realizations (``videos`` None: all of each user), in
    tasks of up to ``VIDEO_CHUNK`` videos of one user, ``workers`` tasks at a time in separate
    processes (results do not depend on it). ``progress(n)`` is called with the number of videos
    of each task as it finishes."""
    if realizations < 1:
        raise ValueError(f"realizations must be >= 1, got {realizations}")
    started = time.perf_counter()
    jobs = []
    for user in users:
        user_videos = list(videos) if videos else db.videos(user)
        for first in range(0, len(user_videos), VIDEO_CHUNK):
            jobs.append(
                (
                    setup,
                    db.root,
                    db.face_model_path,
                    user,
                    user_videos[first : first + VIDEO_CHUNK],
                    min(user_videos),
                    realizations,
                    seed,
                    tuple(filters),
                    implementation,
                    fps,
                    dt_s,
                )
            )
    result = ExperimentResult(setup)
    if workers > 1 and len(jobs) > 1:
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(min(workers, len(jobs)), mp_context=context) as pool:
            for job, part in zip(jobs, pool.map(_run_videos, jobs)):
                _merge(result, part, len(job[4]), progress)
    else:
        for job in jobs:
            _merge(result, _run_videos(job), len(job[4]), progress)
    result.wall_s = time.perf_counter() - started
    return result


def _merge(
    result: ExperimentResult, part: ExperimentResult, n_videos: int, progress: Callable | None
) -> None:
    result.frame_mse.update(part.frame_mse)
    result.realization_mse.update(part.realization_mse)
    result.example_tracks.update(part.example_tracks)
    if progress:
        progress(n_videos)


def _run_videos(job: tuple) -> ExperimentResult:
    """Some videos of one user (a process-pool task: arguments are plain, picklable values);
    ``example_video`` is the user's video whose realization 0 the figures show."""
    (
        setup,
        root,
        face_model_path,
        user,
        user_videos,
        example_video,
        realizations,
        seed,
        filters,
        implementation,
        fps,
        dt_s,
    ) = job
    db = UpnaDatabase(root, face_model_path=face_model_path)
    result = ExperimentResult(setup)
    truths = {v: ground_truth_m(db, user, v) for v in user_videos}
    for group in _equal_length_groups(truths):
        _run_group(
            result,
            setup,
            user,
            group,
            truths,
            realizations,
            seed,
            filters,
            implementation,
            fps,
            dt_s,
            example_video,
        )
    return result


def _equal_length_groups(truths: dict) -> list[list[int]]:
    """Videos grouped by frame count, so each group filters as one batch."""
    groups: dict[int, list[int]] = {}
    for video, truth in truths.items():
        groups.setdefault(len(truth), []).append(video)
    return list(groups.values())


def _run_group(
    result: ExperimentResult,
    setup: CaseSetup,
    user: int,
    group: list[int],
    truths: dict,
    realizations: int,
    seed: int,
    filters: Sequence[str],
    implementation: str,
    fps: float,
    dt_s: float,
    example_video: int,
) -> None:
    """Filter one user's equal-length videos, realizations in chunks of ``REALIZATION_CHUNK``
    (memory stays ~100 MB an array however many realizations are asked for)."""
    truth = np.stack([truths[v] for v in group])  # (V, T, N, 3)
    stamps = frame_stamps_ns(truth.shape[1], fps)
    chunks: dict[str, list[np.ndarray]] = {}
    for first in range(0, realizations, REALIZATION_CHUNK):
        chunk = range(first, min(first + REALIZATION_CHUNK, realizations))
        z = np.stack(
            [
                gaussian_measurements(truths[v], setup.data_noise_std_m, seed, user, v, chunk)
                for v in group
            ]
        )  # (V, r, T, N, 3)
        estimates = {RAW: z}
        for kind in filters:
            estimates[kind] = run_filter_sequence(
                kind, setup.filter_config, z, stamps, dt_s, implementation=implementation
            )
        for name, est in estimates.items():
            chunks.setdefault(name, []).append(mse_mm2(est, truth[:, None]))  # (V, r, T)
        if first == 0:
            _keep_example_tracks(result, user, group, example_video, truth, estimates)
    for name, parts in chunks.items():
        mse = np.concatenate(parts, axis=1)  # (V, R, T)
        for i, video in enumerate(group):
            result.frame_mse[(name, user, video)] = mse[i].mean(axis=0)
            result.realization_mse[(name, user, video)] = mse[i].mean(axis=1)


def _keep_example_tracks(
    result: ExperimentResult,
    user: int,
    group: list[int],
    example_video: int,
    truth: np.ndarray,
    estimates: dict,
) -> None:
    """Realization 0 of the user's first video, for the real-vs-estimated figure."""
    if example_video in group:
        i = group.index(example_video)
        result.example_tracks[user] = {
            "video": example_video,
            "truth": truth[i],
            **{n: e[i, 0] for n, e in estimates.items()},
        }


# -- outputs -----------------------------------------------------------------------------------


def snapshot_range_error(lengths: dict, snapshot_frame: int, frame_mode: str = "snapshot"):
    """Why ``frame_mode`` cannot select its frames of every sequence, given {(user, video): frame
    count} (``snapshot``: ``snapshot_frame`` must be a valid 0-based index, negative from the end;
    ``first12`` needs 13 frames, ``spread12`` 12); None if it can."""
    (user, video), shortest = min(lengths.items(), key=lambda kv: (kv[1], kv[0]))
    if frame_mode in ("first12", "spread12"):
        needed = PAPER_FRAMES + (frame_mode == "first12")
        if shortest >= needed:
            return None
        return (
            f"--frames {frame_mode} needs videos of at least {needed} frames: the shortest "
            f"selected one (user {user}, video {video}) has {shortest}"
        )
    if frame_mode != "snapshot" or -shortest <= snapshot_frame < shortest:
        return None
    return (
        f"--snapshot-frame {snapshot_frame} is outside the videos: the shortest selected one "
        f"(user {user}, video {video}) has {shortest} frames, so use "
        f"{-shortest}..{shortest - 1}"
    )


def check_snapshot_frame(
    db: UpnaDatabase,
    users: Sequence[int],
    videos: Sequence[int] | None,
    snapshot_frame: int,
    frame_mode: str = "snapshot",
) -> None:
    """Raise ValueError (naming ``--snapshot-frame`` or ``--frames`` and what is valid) unless
    ``frame_mode`` can select its frames of every selected video; reads only the pose files."""
    lengths = {
        (user, video): len(db.pose(user, video))
        for user in users
        for video in (videos or db.videos(user))
    }
    error = snapshot_range_error(lengths, snapshot_frame, frame_mode)
    if error:
        raise ValueError(error)


def _check_result_snapshot(result: ExperimentResult, frame_mode: str, snapshot_frame: int):
    if frame_mode not in FRAME_MODES:
        raise ValueError(f"--frames must be one of {', '.join(FRAME_MODES)}, got {frame_mode!r}")
    if frame_mode != "all":
        lengths = {(u, v): len(m) for (_, u, v), m in result.frame_mse.items()}
        error = snapshot_range_error(lengths, snapshot_frame, frame_mode)
        if error:
            raise ValueError(error)


def mse_rows(result: ExperimentResult, frame_mode: str = "all", snapshot_frame: int = -1):
    """Rows (case, filter, user, video, frame, mse_mm2) for OUT/mse.csv, the frames of
    ``frame_indices(frame_mode, T, snapshot_frame)`` of each video."""
    _check_result_snapshot(result, frame_mode, snapshot_frame)
    for (name, user, video), mse in sorted(
        result.frame_mse.items(), key=lambda kv: (kv[0][1], kv[0][2], kv[0][0])
    ):
        for k in frame_indices(frame_mode, len(mse), snapshot_frame):
            yield result.setup.case, name, user, video, int(k), float(mse[k])


def write_mse_csv(path: Path, rows) -> None:
    """OUT/mse.csv with the columns of docs/DESIGN.md: case,filter,user,video,frame,mse_mm2."""
    with open(path, "w") as f:
        f.write("case,filter,user,video,frame,mse_mm2\n")
        for case, name, user, video, frame, mse in rows:
            f.write(f"{case},{name},{user},{video},{frame},{mse:.9e}\n")


def summarize(result: ExperimentResult, frame_mode: str, snapshot_frame: int) -> dict:
    """summary.json: settings, per-filter mean/RMSE/95 % CI over realizations (NaN with one
    realization: written as null), per-user means."""
    _check_result_snapshot(result, frame_mode, snapshot_frame)
    names = sorted({key[0] for key in result.frame_mse})
    per_filter = {}
    for name in names:
        keys = [k for k in result.frame_mse if k[0] == name]
        frame_values = np.concatenate(
            [_selected(result.frame_mse[k], frame_mode, snapshot_frame) for k in keys]
        )
        by_realization = np.mean([result.realization_mse[k] for k in keys], axis=0)
        _, ci = mean_confidence_interval(by_realization)
        users = sorted({k[1] for k in keys})
        per_filter[name] = {
            "mean_mse_mm2": float(frame_values.mean()),
            "rmse_mm": float(rmse_mm(frame_values.mean())),
            "max_frame_mse_mm2": float(frame_values.max()),
            "ci95_half_width_mm2": float(ci),
            "per_user_mean_mse_mm2": {
                str(u): float(
                    np.mean(
                        [
                            _selected(result.frame_mse[(name, u, v)], frame_mode, snapshot_frame)
                            for (_, uu, v) in keys
                            if uu == u
                        ]
                    )
                )
                for u in users
            },
        }
    n_frames = sum(len(v) for k, v in result.frame_mse.items() if k[0] == RAW)
    realizations = len(next(iter(result.realization_mse.values())))
    return {
        "case": result.setup.case,
        "filter_config": asdict(result.setup.filter_config),
        "data_noise_std_m": result.setup.data_noise_std_m,
        "frames_mode": frame_mode,
        "realizations": realizations,
        "filters": per_filter,
        "wall_s": result.wall_s,
        "filtered_frames_per_s": n_frames
        * realizations
        * (len(names) - 1)
        / max(result.wall_s, 1e-9),
    }


def _selected(mse: np.ndarray, frame_mode: str, snapshot_frame: int) -> np.ndarray:
    return mse[frame_indices(frame_mode, len(mse), snapshot_frame)]


def format_summary_table(summary: dict) -> str:
    """A plain-text table: per user and overall mean MSE (mm²) of each filter and the raw data."""
    names = [n for n in ("ekf", "ukf", RAW) if n in summary["filters"]] + sorted(
        set(summary["filters"]) - {"ekf", "ukf", RAW}
    )
    users = sorted(summary["filters"][names[0]]["per_user_mean_mse_mm2"], key=int)
    lines = [
        f"case {summary['case']}: mean MSE (mm²) over frames, "
        f"averaged over {summary['realizations']} realizations",
        "user  " + "".join(f"{n:>14}" for n in names),
    ]
    for u in users:
        lines.append(
            f"{u:>4}  "
            + "".join(f"{summary['filters'][n]['per_user_mean_mse_mm2'][u]:>14.6g}" for n in names)
        )
    lines.append(
        " all  " + "".join(f"{summary['filters'][n]['mean_mse_mm2']:>14.6g}" for n in names)
    )
    half_widths = [summary["filters"][n]["ci95_half_width_mm2"] for n in names]
    lines.append(
        "±95%  "
        + "".join(f"{h:>14.2g}" if np.isfinite(h) else f"{'n/a':>14}" for h in half_widths)
    )
    lines.append(f"wall time {summary['wall_s']:.1f} s")
    return "\n".join(lines)


def write_outputs(
    result: ExperimentResult,
    out_dir: Path,
    frame_mode: str = "all",
    snapshot_frame: int = -1,
    figures: bool = True,
) -> dict:
    """OUT/mse.csv, OUT/summary.json and OUT/figures/*.png (without ``figures``: no figures, and
    an earlier run's figures/ removed), all moved into ``out_dir`` together once written
    (``outputs.output_folder``); returns the summary."""
    from face_filter.research.figures import plot_landmark_tracks, plot_mse_panels

    summary = summarize(result, frame_mode, snapshot_frame)
    with output_folder(out_dir, drops=("figures",)) as stage:
        write_mse_csv(stage / "mse.csv", mse_rows(result, frame_mode, snapshot_frame))
        write_json(stage / "summary.json", summary)
        if figures:
            (stage / "figures").mkdir()
            plot_mse_panels(result, stage / "figures", frame_mode, snapshot_frame)
            plot_landmark_tracks(result, stage / "figures")
    return summary
