"""`face-filter`: offline tools of face_filter — the paper's experiments, a synthetic UPNA-like
database, offline annotation, and rosbag2 analysis, replay and repair."""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

from face_filter import __version__
from face_filter.core.filters import FILTER_TYPES
from face_filter.core.models import MODEL_NAMES
from face_filter.detector.command import add_detect_parser, run_detect_command

USAGE_ERROR = 2
OUTPUT_ERROR = 1


class ArgumentParser(argparse.ArgumentParser):
    """argparse with one-line usage errors: ``PROG: error: MESSAGE (see PROG --help)``, exit 2
    (argparse's own error prints the whole usage first)."""

    def error(self, message: str):
        for action in self._actions:
            required = message.startswith("the following arguments are required")
            if required and isinstance(action, argparse._SubParsersAction):
                names = ", ".join(action.choices)
                message = message.replace(action.dest, f"a subcommand ({names})")
        self.exit(USAGE_ERROR, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def parse_range(text: str) -> list[int]:
    """'1-8' → [1..8], '1,3,5' → [1, 3, 5], '2' → [2]; 1-based."""
    values: list[int] = []
    try:
        for part in text.split(","):
            low, _, high = part.partition("-")
            values.extend(range(int(low), int(high or low) + 1))
    except ValueError:
        values = []
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(
            f"expected 1-based numbers like 1-8 or 1,3,5, got {text!r}"
        )
    return values


def int_in(low: int, high: int | None = None):
    """An argparse type: an integer in [low, high] (no upper bound if ``high`` is None)."""
    wanted = f"an integer >= {low}" if high is None else f"an integer in {low}..{high}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < low or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"expected {wanted}, got {text!r}")
        return value

    parse.__name__ = f"int_in_{low}_{high}"
    return parse


def float_in(low: float, high: float = math.inf, low_open: bool = False, high_open: bool = True):
    """An argparse type: a finite number in the interval from ``low`` to ``high``."""
    interval = f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        inside = (
            math.isfinite(value)
            and (value > low if low_open else value >= low)
            and (value < high if high_open else value <= high)
        )
        if not inside:
            raise argparse.ArgumentTypeError(f"expected a number in {interval}, got {text!r}")
        return value

    parse.__name__ = f"float_in_{interval}"
    return parse


non_negative = float_in(0.0)
positive = float_in(0.0, low_open=True)


def topic_name(text: str) -> str:
    """An argparse type: a ROS topic name as a bag stores it, absolute ('/' added to a relative
    one); rcl's own validation (``rclpy.validate_full_topic_name``) decides what is valid."""
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.validate_full_topic_name import validate_full_topic_name

    name = text if text.startswith("/") else "/" + text
    try:
        validate_full_topic_name(name)
    except InvalidTopicNameException as err:
        reason = str(err).splitlines()[0].removeprefix("Invalid topic name: ").rstrip(":")
        raise argparse.ArgumentTypeError(f"expected a ROS topic name, got {text!r}: {reason}")
    return name


def _add_dataset_generate(sub) -> None:
    p = sub.add_parser("dataset", help="synthetic UPNA-like database")
    dsub = p.add_subparsers(dest="dataset_command", required=True, title="subcommands")
    g = dsub.add_parser("generate", help="write a synthetic database in UPNA's exact layout")
    g.add_argument(
        "--out", required=True, type=Path, help="new folder for the database (absent or empty)"
    )
    g.add_argument(
        "--users", type=int_in(1, 99), default=10, help="number of users, 1..99 (default 10)"
    )
    g.add_argument(
        "--videos",
        type=int_in(1, 99),
        default=12,
        help="videos per user, 1..99 (default 12; 1-6 guided, 7+ free motion)",
    )
    g.add_argument(
        "--frames",
        type=int_in(2),
        default=300,
        help="frames per video, >= 2 (default 300, i.e. 10 s at 30 fps)",
    )
    g.add_argument("--seed", type=int, default=0, help="seed of the faces and motions (default 0)")


def _add_experiment(sub) -> None:
    from face_filter.core.models import FilterConfig

    p = sub.add_parser("experiment", help="the paper's offline EKF vs UKF experiments")
    p.add_argument(
        "--case",
        required=True,
        choices=("deterministic", "stochastic", "pose3d", "pose2d", "robustness"),
        help="deterministic/stochastic: the paper's Examples 1 and 2 on landmarks; pose3d/pose2d: "
        "head pose from 3D or 2D landmarks; robustness: corrupted data x robust filters",
    )
    p.add_argument(
        "--dataset", default="", help="UPNA-layout root (default: the embedded synthetic database)"
    )
    p.add_argument(
        "--users",
        type=parse_range,
        default=parse_range("1-8"),
        help="1-based users, like 1-8 or 1,3,5 (default 1-8)",
    )
    p.add_argument(
        "--videos",
        type=parse_range,
        default=None,
        help="1-based videos of each user, like 1-12 or 2 (default: all of each user)",
    )
    p.add_argument(
        "--realizations",
        type=int_in(1),
        default=20,
        help="noise realizations per video, >= 1 (default 20)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the data noise (default 0)")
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
    _add_no_figures(p)
    _add_pose_arguments(p)
    _add_robustness_arguments(p)


def _add_no_figures(p) -> None:
    p.add_argument(
        "--no-figures",
        dest="figures",
        action="store_false",
        help="write the tables only, no figures/ (an earlier run's figures/ in OUT is removed, "
        "since it would describe other numbers); default: figures",
    )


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
    from face_filter.research.robustness import METHODS

    methods = tuple(part.strip() for part in text.split(",") if part.strip())
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods:
        raise argparse.ArgumentTypeError(
            f"unknown method(s) {','.join(unknown) or repr(text)}; choose from {','.join(METHODS)}"
        )
    return methods


def parse_floats(text: str) -> tuple[float, ...]:
    """'30,15,10' → (30.0, 15.0, 10.0), each finite and > 0."""
    try:
        values = tuple(float(part) for part in text.split(","))
    except ValueError:
        values = ()
    if not values or not all(math.isfinite(v) and v > 0 for v in values):
        raise argparse.ArgumentTypeError(
            f"expected positive numbers like 30,15,10, got {text!r}"
        ) from None
    return values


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
    from face_filter.core.pose_models import PoseFilterConfig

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


def _add_demo(sub) -> None:
    p = sub.add_parser(
        "demo", help="the ROS pipeline on the embedded dataset, as separate processes"
    )
    p.add_argument("--out", required=True, type=Path, help="folder for the bag, logs and figures")
    p.add_argument(
        "--user", type=int_in(1, 99), default=1, help="1-based user to play (default 1)"
    )
    p.add_argument(
        "--video", type=int_in(1, 99), default=1, help="1-based video to play (default 1)"
    )
    p.add_argument(
        "--rate-scale",
        type=non_negative,
        default=1.0,
        help="playback speed, x real time; 0 = as fast as delivery allows (default 1)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the measurement noise (default 0)")
    p.add_argument(
        "--domain-id",
        type=int,
        default=None,
        help="ROS_DOMAIN_ID of the nodes; default: $ROS_DOMAIN_ID, else a free one in 1..100",
    )


def _add_batch_arguments(p) -> None:
    """--workers and --scheduler of a batch (tools.batch); a single input ignores them."""
    p.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="batch: items run in parallel processes (default: one per core; 1: in this process)",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="batch: run the items on this Dask distributed scheduler (tcp://host:port), "
        "or 'local' for a LocalCluster of --workers processes (default: none, a process pool)",
    )


def _add_analyze(sub) -> None:
    p = sub.add_parser(
        "analyze", help="per-topic MSE against ground truth in a rosbag2 folder or .mcap"
    )
    p.add_argument(
        "bag",
        type=Path,
        nargs="+",
        help="rosbag2 folder (MCAP storage) or bare .mcap file; several, or a folder of bags: "
        "a batch, one OUT/NAME per bag and OUT/batch.json",
    )
    p.add_argument(
        "--out", required=True, type=Path, help="folder for mse.csv, summary.json, figures/"
    )
    _add_no_figures(p)
    _add_batch_arguments(p)
    p.add_argument(
        "--truth", help="ground-truth topic (default: the one ending in landmarks/ground_truth)"
    )
    p.add_argument(
        "--measured", help="raw baseline topic (default: the one ending in landmarks/measured)"
    )
    p.add_argument(
        "--estimate",
        action="append",
        dest="estimates",
        metavar="TOPIC",
        help="estimate topic to score; repeatable "
        "(default: the other PointCloud2 topics under landmarks/)",
    )
    p.add_argument(
        "--landmarks",
        type=parse_range,
        default=[1, 11, 30, 38],
        help="1-based landmarks whose x, y, z are plotted (default 1,11,30,38)",
    )
    p.add_argument(
        "--max-pending",
        type=int_in(1),
        default=2000,
        help="messages buffered per topic while waiting for a match, >= 1 (default 2000)",
    )


def _add_replay(sub) -> None:
    p = sub.add_parser("replay", help="run the filter node offline over a bag's measurements")
    p.add_argument(
        "bag", type=Path, help="rosbag2 folder or bare .mcap with the measurement topic"
    )
    p.add_argument(
        "--filter",
        required=True,
        choices=FILTER_TYPES,
        help="the node's filter_type (hybrid, one_euro: as filter_node runs them)",
    )
    p.add_argument(
        "--params-file",
        type=Path,
        help="the node's ROS parameter YAML (as --ros-args --params-file)",
    )
    p.add_argument(
        "-p",
        "--param",
        action="append",
        default=[],
        metavar="NAME:=VALUE",
        help="a parameter as on the node's command line (after --params-file; repeatable), "
        "e.g. -p profile:=paper",
    )
    p.add_argument(
        "--node-name",
        help="node whose entries apply in the file (default: ekf_node / ukf_node; "
        "filter_node for hybrid and one_euro)",
    )
    p.add_argument(
        "--measured-topic",
        type=topic_name,
        help="default /landmarks/measured (/landmarks/measured_2d for model rigid_head_2d)",
    )
    p.add_argument(
        "--output-topic",
        type=topic_name,
        default="/landmarks/filtered",
        help="topic of the estimates in the new bag (default /landmarks/filtered)",
    )
    p.add_argument("--out", required=True, type=Path, help="new rosbag2 folder (must not exist)")


def _add_bag(sub) -> None:
    p = sub.add_parser("bag", help="rosbag2 / MCAP utilities")
    bsub = p.add_subparsers(dest="bag_command", required=True, title="subcommands")
    info = bsub.add_parser(
        "info", help="duration, start/end, messages, topics, storage, compression"
    )
    info.add_argument("bag", type=Path, help="rosbag2 folder or bare .mcap file")
    recover = bsub.add_parser(
        "recover",
        help="rewrite the readable prefix of a damaged bag (writer killed) "
        "as a complete MCAP + metadata.yaml",
    )
    recover.add_argument(
        "bag",
        type=Path,
        help="rosbag2 folder (repaired in place, the original kept as "
        "*.mcap.damaged) or bare .mcap file (needs --out)",
    )
    recover.add_argument(
        "--out", type=Path, help="write the recovered bag to this new folder instead"
    )


def _add_annotate(sub) -> None:
    from face_filter.research.robustness import SCENARIOS

    p = sub.add_parser(
        "annotate", help="offline labels: an RTS smoother over whole sequences, UPNA layout out"
    )
    p.add_argument(
        "--dataset", default="", help="UPNA-layout root (default: the embedded synthetic database)"
    )
    p.add_argument(
        "--users", type=parse_range, default=None, help="1-based users, like 1-8 (default: all)"
    )
    p.add_argument(
        "--videos",
        type=parse_range,
        default=None,
        help="1-based videos of each user, like 1-12 (default: all of each user)",
    )
    p.add_argument(
        "--scenario",
        choices=("none",) + tuple(SCENARIOS),
        default="gaussian",
        help="corruption of the dataset's landmarks before smoothing (none: as they are; "
        "default gaussian)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the corruption (default 0)")
    p.add_argument(
        "--fps", type=positive, default=30.0, help="frame rate of the sequences, Hz (default 30)"
    )
    p.add_argument(
        "--out",
        required=True,
        type=Path,
        help="output folder (UPNA layout): written only if the run succeeds",
    )
    p.add_argument(
        "datasets",
        type=Path,
        nargs="*",
        metavar="DATASET",
        help="batch: UPNA-layout roots or folders of them, one OUT/NAME each and OUT/batch.json",
    )
    _add_batch_arguments(p)


def run_annotate_command(args) -> int:
    from face_filter.tools.batch import check_workers, is_dataset, run_batch_command

    check_workers(args.workers)
    inputs = args.datasets + ([Path(args.dataset)] if args.dataset and args.datasets else [])
    if len(inputs) > 1 or (inputs and not is_dataset(inputs[0])):
        return run_batch_command("annotate", inputs, args)
    if inputs:
        args.dataset = str(inputs[0])
    from face_filter.tools.annotate import run_annotate_command as run

    return run(args)


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(prog="face-filter", description=__doc__)
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, title="commands")
    _add_dataset_generate(sub)
    _add_experiment(sub)
    _add_demo(sub)
    _add_analyze(sub)
    _add_replay(sub)
    _add_bag(sub)
    _add_annotate(sub)
    add_detect_parser(sub)
    return parser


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


def _with_options(make):
    """``make()``, its ValueError re-worded with the options the user typed."""
    try:
        return make()
    except ValueError as exc:
        text = str(exc)
        for name, option in OPTION_OF_FIELD.items():
            text = re.sub(rf"\b{name}\b", option, text)
        raise ValueError(text) from None


def _case_setup(args):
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


def _changed(config, overrides: dict):
    """``config.with_changes(**overrides)``; a rejected value is reported by its option."""
    return _with_options(lambda: config.with_changes(**overrides))


def _progress(args, total: int, unit: str):
    from face_filter.progress import Progress

    return Progress(total, f"face-filter {args.command} {args.case}", unit)


def _count_videos(db, users, videos) -> int:
    return sum(len(videos) if videos else len(db.videos(user)) for user in users)


def run_experiment_command(args) -> int:
    from face_filter.outputs import check_writable

    if args.case in ("pose3d", "pose2d"):
        return run_pose_experiment_command(args)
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

    setup = _case_setup(args)
    db = open_database(args.dataset)
    if args.frames != "all":
        check_snapshot_frame(db, args.users, args.videos, args.snapshot_frame, args.frames)
    check_writable(args.out)
    with _progress(args, _count_videos(db, args.users, args.videos), "videos") as bar:
        result = run_experiment(
            setup,
            db,
            args.users,
            args.videos,
            args.realizations,
            args.seed,
            implementation=args.implementation,
            fps=args.fps,
            dt_s=args.dt,
            progress=bar.update,
            workers=args.workers,
        )
    summary = write_outputs(
        result, args.out, args.frames, args.snapshot_frame, figures=args.figures
    )
    print(format_summary_table(summary))
    figures = f", {args.out / 'figures'}" if args.figures else ""
    print(f"wrote {args.out / 'mse.csv'}, {args.out / 'summary.json'}{figures}")
    return 0


def _pose_setup(args):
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


def run_pose_experiment_command(args) -> int:
    from face_filter.data.sequence import open_database
    from face_filter.outputs import check_writable
    from face_filter.research.pose import (
        format_pose_table,
        measure_step_us,
        run_pose_experiment,
        write_pose_outputs,
    )

    setup = _pose_setup(args)
    db = open_database(args.dataset)
    if args.case == "pose2d":
        db.camera()  # a bad camera file is reported before any work
    check_writable(args.out)
    with _progress(args, _count_videos(db, args.users, args.videos), "videos") as bar:
        result = run_pose_experiment(
            setup,
            db,
            args.users,
            args.videos,
            args.realizations,
            args.seed,
            progress=bar.update,
        )
    step_us = measure_step_us(
        setup, db, user=args.users[0], video=(args.videos or db.videos(args.users[0]))[0]
    )
    summary = write_pose_outputs(result, args.out, step_us, figures=args.figures)
    print(format_pose_table(summary))
    figures = ", figures/" if args.figures else ""
    print(f"wrote {args.out / 'pose_error.csv'}, mse.csv, sweep.csv, summary.json{figures}")
    return 0


def run_dataset_generate(args) -> int:
    from face_filter.data.synthetic import generate_database

    root = generate_database(
        args.out, users=args.users, videos=args.videos, frames=args.frames, seed=args.seed
    )
    print(f"wrote a synthetic UPNA-layout database to {root}")
    return 0


def run_demo_command(args) -> int:
    from face_filter.tools.demo import DemoError, run_demo
    from face_filter.tools.processes import Stopped

    try:
        run_demo(
            args.out,
            user=args.user,
            video=args.video,
            rate_scale=args.rate_scale,
            seed=args.seed,
            domain_id=args.domain_id,
        )
    except DemoError as exc:
        print(f"face-filter demo: error: {exc}", file=sys.stderr)
        return 1
    except Stopped as stop:
        print(f"face-filter demo: {stop}; every node stopped", file=sys.stderr)
        return stop.exit_code
    return 0


@contextmanager
def _message_progress(desc: str):
    """A ``progress(read, total)`` callback reporting on stderr (``progress.Progress``: a bar on
    a terminal, lines in a log), created at the first report (so an input error before any
    message prints nothing) and closed at the end."""
    from face_filter.progress import Progress

    bars: list[Progress] = []

    def progress(read: int, total: int) -> None:
        if not bars:
            bars.append(Progress(total, desc, "messages"))
        bars[0].set(read)

    try:
        yield progress
    finally:
        for bar in bars:
            bar.close()


def run_analyze_command(args) -> int:
    from face_filter.tools.batch import check_workers, is_bag, run_batch_command

    check_workers(args.workers)
    if len(args.bag) > 1 or (args.bag[0].is_dir() and not is_bag(args.bag[0])):
        return run_batch_command("analyze", args.bag, args)
    args.bag = args.bag[0]
    from face_filter.tools.bag_analysis import analyze_bag, format_table, format_topics

    with _message_progress("analyze") as progress:
        result = analyze_bag(
            args.bag,
            args.out,
            args.truth,
            args.measured,
            args.estimates,
            args.landmarks,
            args.max_pending,
            progress=progress,
            on_warning=lambda text: print(
                f"face-filter analyze: warning: {text}", file=sys.stderr
            ),
            figures=args.figures,
        )
    figures = f", {args.out / 'figures'}" if args.figures else ""
    _print_report(
        f"topics in {args.bag}:\n{format_topics(result.topics)}\n{format_table(result.summary)}\n"
        f"wrote {args.out / 'mse.csv'}, {args.out / 'summary.json'}{figures}"
    )
    return 0


def run_replay_command(args) -> int:
    from face_filter.tools.replay import (
        default_node_name,
        read_params_file,
        replay_bag,
        replay_settings,
    )

    node_name = args.node_name or default_node_name(args.filter)
    for rule in args.param:
        if ":=" not in rule or not rule.split(":=", 1)[0]:
            raise ValueError(f"-p {rule!r}: expected NAME:=VALUE (e.g. -p profile:=paper)")
    entries = read_params_file(args.params_file, node_name, rules=args.param)
    settings = replay_settings(args.filter, entries, node_name, measured_topic=args.measured_topic)
    print(f"face-filter replay: {settings.profile.log_line}")
    with _message_progress("replay") as progress:
        result = replay_bag(
            args.bag, args.out, settings, args.measured_topic, args.output_topic, progress
        )
    counts = result.tracker_counts
    pose = " (+ /head_pose, /head_pose/transform)" if settings.pose_model else ""
    print(
        f"{args.filter} ({settings.model_summary}, {settings.implementation}, profile "
        f"{settings.profile.name}): "
        f"{result.measurements} measurements -> {result.estimates} estimates on "
        f"{args.output_topic}{pose} ({counts.initialized} initialised, {counts.reset} resets, "
        f"{counts.gap_reset} gap resets, {counts.dropped_stale} stale dropped, "
        f"{result.rejected} rejected)"
    )
    if result.rejected:
        print(
            f"face-filter replay: warning: {result.rejected} malformed measurement(s) rejected, "
            f"first: {result.first_rejection}",
            file=sys.stderr,
        )
    print(f"wrote {args.out} ({result.copied} input messages copied)")
    return 0


def run_bag_command(args) -> int:
    with _one_line_warnings("bag"):
        if args.bag_command == "recover":
            from face_filter.io.bag_recover import format_report, recover_bag

            _print_report(format_report(recover_bag(args.bag, args.out)))
            return 0
        from face_filter.io.bag import describe_bag
        from face_filter.tools.bag_info import format_bag_info

        _print_report(format_bag_info(describe_bag(args.bag)))
    return 0


def _print_report(text: str) -> None:
    """Print a command's report to stdout; a reader that stops early (``| head``) ends it
    quietly with exit code 1 (stdout is pointed at devnull so the flush at exit cannot fail)."""
    try:
        print(text, flush=True)
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        raise SystemExit(1) from None


@contextmanager
def _one_line_warnings(command: str):
    """Show the bag reader's warnings (BagWarning) as ``face-filter COMMAND: warning: TEXT``."""
    import warnings

    from face_filter.io.bag import BagWarning

    show = warnings.showwarning

    def one_line(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, BagWarning):
            print(f"face-filter {command}: warning: {message}", file=sys.stderr)
        else:
            show(message, category, filename, lineno, file, line)

    warnings.showwarning = one_line
    try:
        yield
    finally:
        warnings.showwarning = show


COMMANDS = {
    "experiment": run_experiment_command,
    "dataset": run_dataset_generate,
    "demo": run_demo_command,
    "analyze": run_analyze_command,
    "replay": run_replay_command,
    "bag": run_bag_command,
    "annotate": run_annotate_command,
    "detect": run_detect_command,
}


def _output_failure(args, exc: OSError) -> str | None:
    """ "cannot write OUT: <reason>" if ``exc`` concerns the command's ``--out`` (the path itself,
    something under it, or a parent that cannot hold it); None for any other OSError."""
    out = getattr(args, "out", None)
    if out is None or exc.filename is None:
        return None
    out, failed = Path(os.path.abspath(out)), Path(os.path.abspath(exc.filename))
    if failed == out or out in failed.parents or failed in out.parents:
        from face_filter.outputs import unwritable_reason

        return f"cannot write {out}: {unwritable_reason(out, exc)}"
    return None


def main(argv: list[str] | None = None) -> int:
    """Entry point of `face-filter`. Every error is one line on stderr,
    ``face-filter COMMAND: error: ...``: bad input (options, dataset files) exits 2, an output
    folder that cannot be written exits 1."""
    from face_filter.data.upna import DatasetError
    from face_filter.outputs import OutputError

    args = build_parser().parse_args(argv)
    prefix = f"face-filter {args.command}: error:"
    try:
        return COMMANDS[args.command](args)
    except OutputError as exc:
        print(f"{prefix} {exc}", file=sys.stderr)
        return OUTPUT_ERROR
    except (DatasetError, ValueError, FileExistsError) as exc:
        print(f"{prefix} {exc}", file=sys.stderr)
        return USAGE_ERROR
    except OSError as exc:
        message = _output_failure(args, exc)
        if message is None:
            raise
        print(f"{prefix} {message}", file=sys.stderr)
        return OUTPUT_ERROR


if __name__ == "__main__":
    sys.exit(main())
