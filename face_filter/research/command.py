"""``face-filter experiment``: the paper's offline cases (deterministic, stochastic: landmarks;
pose3d, pose2d: the rigid head; robustness: corrupted data × robust filters), their options and
the set-up each case's options change (a rejected setting is reported by the option typed)."""

from __future__ import annotations

import math
import os
import re
from dataclasses import replace
from pathlib import Path

from face_filter.cli_args import (
    add_no_figures,
    add_selection_arguments,
    float_in,
    int_in,
    non_negative,
    parse_floats,
    parse_range,
    positive,
)
from face_filter.core.filters.models import MODEL_NAMES

CASES = ("deterministic", "stochastic", "pose3d", "pose2d", "robustness")


def add_parser(subparsers) -> None:
    """Add the ``experiment`` subcommand (``func=run``) to ``face-filter``'s subparsers."""
    from face_filter.core.filters.models import FilterConfig

    p = subparsers.add_parser("experiment", help="the paper's offline EKF vs UKF experiments")
    p.set_defaults(func=run)
    p.add_argument(
        "--case",
        required=True,
        choices=CASES,
        help="deterministic/stochastic: the paper's Examples 1 and 2 on landmarks; pose3d/pose2d: "
        "head pose from 3D or 2D landmarks; robustness: corrupted data x robust filters",
    )
    p.add_argument(
        "--dataset", default="", help="UPNA-layout root (default: the embedded synthetic database)"
    )
    add_selection_arguments(
        p,
        users=(parse_range, parse_range("1-8"), "1-based users, like 1-8 or 1,3,5 (default 1-8)"),
        videos=(
            parse_range,
            None,
            "1-based videos of each user, like 1-12 or 2 (default: all of each user)",
        ),
        realizations=(int_in(1), 20, "noise realizations per video, >= 1 (default 20)"),
        seed="data noise",
    )
    p.add_argument(
        "--frames",
        choices=("all", "snapshot", "first12", "spread12"),
        default="all",
        help="time axis, readings of the paper's 12 'time frames': all (every frame, videos back "
        "to back), snapshot (one frame per video), first12 (frames 1-12 after initialisation) or "
        "spread12 (12 frames spread over each video), the last two averaged over videos in the "
        "figures; default all",
    )
    p.add_argument(
        "--snapshot-frame",
        type=int,
        default=-1,
        help="0-based frame index used by --frames snapshot, -T..T-1 for T-frame videos "
        "(negative: from the end; default -1, the last frame)",
    )
    p.add_argument(
        "--implementation",
        choices=("fast", "reference"),
        default="fast",
        help="fast: batched numpy filters; reference: filterpy, one sequence at a time "
        "(default fast)",
    )
    p.add_argument(
        "--fps",
        type=positive,
        default=30.0,
        help="frame rate of the sequences, Hz; stamps are k/fps (default 30)",
    )
    p.add_argument(
        "--dt",
        type=non_negative,
        default=0.0,
        help="fixed Δt in s for the filter (the paper: 0.01); default 0 = from the stamps",
    )
    p.add_argument(
        "--model",
        choices=MODEL_NAMES,
        help="override the case's filter model (landmark cases; default: static for "
        "deterministic, random_walk for stochastic)",
    )
    defaults = FilterConfig()
    for name, meaning, kind in (
        ("measurement-noise-std", "σ_m of the filter's measurement noise, m", non_negative),
        ("process-noise-std", "σ_w of the random-walk process noise, m", non_negative),
        ("velocity-noise-std", "σ_v of the velocity noise, m/s", non_negative),
        ("acceleration-noise-std", "σ_a of the white acceleration, m/s²", non_negative),
        ("initial-covariance", "p0 of P0 = p0·I, m²", non_negative),
        (
            "alpha",
            "UKF sigma-point spread α in (0, 1], dimensionless",
            float_in(0, 1, True, False),
        ),
        ("beta", "UKF prior-distribution parameter β, dimensionless", non_negative),
        ("kappa", "UKF secondary scaling κ, dimensionless", float_in(-math.inf)),
        ("sqrt-floor", "floor added to P before the UKF's square root, m²", non_negative),
    ):
        default = getattr(defaults, name.replace("-", "_"))
        p.add_argument(
            f"--{name}",
            type=kind,
            help=f"override the case's {meaning} (landmark filters' default {default:g})",
        )
    p.add_argument(
        "--data-noise-std",
        type=non_negative,
        help="σ of the Gaussian noise put on the data, m, >= 0 "
        "(default: the case's, 0 deterministic, 0.001 stochastic)",
    )
    p.add_argument(
        "--workers",
        type=int_in(1),
        default=os.cpu_count() or 1,
        help="parallel processes, each filtering a few videos of one user at a time (default: "
        "one per core, here %(default)s); results do not depend on it",
    )
    p.add_argument(
        "--out",
        required=True,
        type=Path,
        help="output folder: written only if the run succeeds; files of the same names replaced",
    )
    add_no_figures(p)
    _add_pose_arguments(p)
    _add_robustness_arguments(p)


def _add_robustness_arguments(p) -> None:
    from face_filter.research.robustness import DEFAULT_METHODS, GATE_PROBABILITY, METHODS

    g = p.add_argument_group("robustness case")
    g.add_argument(
        "--gate-probability",
        type=float_in(0.0, 1.0, low_open=True),
        default=GATE_PROBABILITY,
        help="χ²₃ probability of the gated methods' gate, in (0, 1) (not sigmas; "
        f"default {GATE_PROBABILITY})",
    )
    g.add_argument(
        "--methods",
        type=parse_methods,
        default=DEFAULT_METHODS,
        help=f"comma-separated subset of {','.join(METHODS)} (default: all but ransac_ekf, "
        "which runs RANSAC per face and frame and is slow)",
    )


def parse_methods(text: str) -> tuple[str, ...]:
    """'ekf,rts' → ('ekf', 'rts'), each a robustness method."""
    import argparse

    from face_filter.research.robustness import METHODS

    methods = tuple(part.strip() for part in text.split(",") if part.strip())
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods:
        raise argparse.ArgumentTypeError(
            f"unknown method(s) {','.join(unknown) or repr(text)}; choose from {','.join(METHODS)}"
        )
    return methods


def _add_pose_arguments(p) -> None:
    """Options of --case pose3d|pose2d; --acceleration-noise-std, --velocity-noise-std, --alpha,
    --beta, --kappa also apply to them."""
    g = p.add_argument_group("pose cases (pose3d, pose2d)")
    g.add_argument(
        "--noise-std",
        type=positive,
        help="σ of the data noise, > 0: mm (pose3d) or px (pose2d); default 1",
    )
    g.add_argument(
        "--sweep-fps",
        type=parse_floats,
        default=(30.0, 15.0, 10.0, 5.0),
        help="frame rates of the sweep, Hz, each dividing --fps (subsampling); default 30,15,10,5",
    )
    g.add_argument(
        "--sweep-noise-std",
        type=parse_floats,
        help="σ values of the sweep, > 0 (mm or px); default 0.5,1,2,5 mm or 0.5,1,2,3 px",
    )
    g.add_argument(
        "--face-model",
        choices=("dataset", "estimated"),
        default="dataset",
        help="the user's model file, or Procrustes over the first --model-frames frames "
        "(default dataset)",
    )
    g.add_argument(
        "--model-frames",
        type=int_in(2),
        default=10,
        help="K frames for --face-model estimated, >= 2 (default 10)",
    )
    from face_filter.core.pose.models import PoseFilterConfig

    defaults = PoseFilterConfig()
    for name, meaning in (
        ("angular-acceleration-noise-std", "σ_α of the white angular acceleration, rad/s²"),
        ("angular-velocity-noise-std", "σ_ω of the initial angular velocity, rad/s"),
    ):
        default = getattr(defaults, name.replace("-", "_"))
        g.add_argument(
            f"--{name}",
            type=non_negative,
            help=f"override the pose filters' {meaning} (default {default:g})",
        )


# Filter-setting fields and the options that set them, to name options in the settings' errors.
OPTION_OF_FIELD = {
    name: "--" + name.replace("_", "-")
    for name in (
        "measurement_noise_std",
        "process_noise_std",
        "velocity_noise_std",
        "acceleration_noise_std",
        "angular_acceleration_noise_std",
        "angular_velocity_noise_std",
        "initial_covariance",
        "alpha",
        "beta",
        "kappa",
        "sqrt_floor",
    )
}


def _changed(config, overrides: dict):
    """``config.with_changes(**overrides)``; a rejected value is reported by its option (the
    ValueError's field names re-worded as the options the user typed)."""
    try:
        return config.with_changes(**overrides)
    except ValueError as exc:
        text = str(exc)
        for name, option in OPTION_OF_FIELD.items():
            text = re.sub(rf"\b{name}\b", option, text)
        raise ValueError(text) from None


def case_setup(args):
    """The landmark case's ``CaseSetup`` with the options' overrides."""
    from face_filter.research.paper import default_case_setup

    setup = default_case_setup(args.case)
    overrides = {
        name: getattr(args, name)
        for name in ("model",) + tuple(OPTION_OF_FIELD)
        if name in setup.filter_config.__dataclass_fields__ and getattr(args, name) is not None
    }
    setup = replace(setup, filter_config=_changed(setup.filter_config, overrides))
    if args.data_noise_std is not None:
        setup = replace(setup, data_noise_std_m=args.data_noise_std)
    return setup


def pose_setup(args):
    """The pose case's ``PoseCaseSetup`` with the options' overrides."""
    from face_filter.research.pose import default_pose_setup

    changes = {
        "sweep_fps": args.sweep_fps,
        "face_model": args.face_model,
        "model_frames": args.model_frames,
        "source_fps": args.fps,
    }
    changes |= {
        name: getattr(args, name)
        for name in ("noise_std", "sweep_noise_std")
        if getattr(args, name) is not None
    }
    setup = default_pose_setup(args.case, **changes)
    overrides = {
        name: getattr(args, name)
        for name in (
            "acceleration_noise_std",
            "velocity_noise_std",
            "angular_acceleration_noise_std",
            "angular_velocity_noise_std",
            "alpha",
            "beta",
            "kappa",
        )
        if getattr(args, name) is not None
    }
    return replace(setup, filter_config=_changed(setup.filter_config, overrides))


def _progress(args, total: int, unit: str):
    from face_filter.progress import Progress

    return Progress(total, f"face-filter {args.command} {args.case}", unit)


def _count_videos(db, users, videos) -> int:
    return sum(len(videos) if videos else len(db.videos(user)) for user in users)


def _run_over_videos(args, experiment, setup, db, **options):
    """``experiment(setup, db, users, videos, realizations, seed, progress=…, **options)`` under a
    progress bar over the videos, once ``--out`` is known to be writable (before any work)."""
    from face_filter.outputs import check_writable

    check_writable(args.out)
    with _progress(args, _count_videos(db, args.users, args.videos), "videos") as bar:
        return experiment(
            setup,
            db,
            args.users,
            args.videos,
            args.realizations,
            args.seed,
            progress=bar.update,
            **options,
        )


def run(args) -> int:
    """Run ``--case``; print the summary table and the files written."""
    if args.case in ("pose3d", "pose2d"):
        return run_pose(args)
    if args.case == "robustness":
        from face_filter.research.robustness import run_robustness_command

        return run_robustness_command(args)

    from face_filter.data.sequence import open_database
    from face_filter.research.paper import (
        check_snapshot_frame,
        format_summary_table,
        run_experiment,
        write_outputs,
    )

    setup = case_setup(args)
    db = open_database(args.dataset)
    if args.frames != "all":
        check_snapshot_frame(db, args.users, args.videos, args.snapshot_frame, args.frames)
    result = _run_over_videos(
        args,
        run_experiment,
        setup,
        db,
        implementation=args.implementation,
        fps=args.fps,
        dt_s=args.dt,
        workers=args.workers,
    )
    summary = write_outputs(
        result, args.out, args.frames, args.snapshot_frame, figures=args.figures
    )
    print(format_summary_table(summary))
    figures = f", {args.out / 'figures'}" if args.figures else ""
    print(f"wrote {args.out / 'mse.csv'}, {args.out / 'summary.json'}{figures}")
    return 0


def run_pose(args) -> int:
    """``--case pose3d|pose2d``: the pose experiment, its tables and the step time."""
    from face_filter.data.sequence import open_database
    from face_filter.research.pose import measure_step_us, run_pose_experiment
    from face_filter.research.pose_outputs import format_pose_table, write_pose_outputs

    setup = pose_setup(args)
    db = open_database(args.dataset)
    if args.case == "pose2d":
        db.camera()  # a bad camera file is reported before any work
    result = _run_over_videos(args, run_pose_experiment, setup, db)
    step_us = measure_step_us(
        setup, db, user=args.users[0], video=(args.videos or db.videos(args.users[0]))[0]
    )
    summary = write_pose_outputs(result, args.out, step_us, figures=args.figures)
    print(format_pose_table(summary))
    figures = ", figures/" if args.figures else ""
    print(f"wrote {args.out / 'pose_error.csv'}, mse.csv, sweep.csv, summary.json{figures}")
    return 0
