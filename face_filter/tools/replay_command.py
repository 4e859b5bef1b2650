"""``face-filter replay BAG --filter F --out OUT``: the filter node offline over a bag's
measurements (:mod:`face_filter.tools.replay`), its options and its one-line report."""

from __future__ import annotations

import sys
from pathlib import Path

from face_filter.cli_args import message_progress, topic_name
from face_filter.core.filters import FILTER_TYPES


def add_parser(subparsers) -> None:
    """Add the ``replay`` subcommand (``func=run``) to ``face-filter``'s subparsers."""
    p = subparsers.add_parser(
        "replay", help="run the filter node offline over a bag's measurements"
    )
    p.set_defaults(func=run)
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


def run(args) -> int:
    """Replay the bag; print the counts and a warning line for rejected measurements."""
    from face_filter.pipeline.head_pose import face_model_line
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
    if settings.pose_model:
        print(f"face-filter replay: {face_model_line(settings.settings)}")
    with message_progress("replay") as progress:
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
