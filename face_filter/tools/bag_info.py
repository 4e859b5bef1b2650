"""``face-filter bag info``: a small ``ros2 bag info`` for rosbag2 folders and bare ``.mcap``
files; ``face-filter bag recover`` (:mod:`face_filter.io.bag.recover`) beside it."""

from __future__ import annotations

from datetime import datetime, timezone
from pathlib import Path

from face_filter.cli_args import one_line_warnings, print_report
from face_filter.io.bag import BagDescription

NS_PER_S = 1_000_000_000
_LABEL_WIDTH = 19


def add_parser(subparsers) -> None:
    """Add the ``bag`` subcommand (``info``, ``recover``; ``func=run``)."""
    p = subparsers.add_parser("bag", help="rosbag2 / MCAP utilities")
    p.set_defaults(func=run)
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


def run(args) -> int:
    """Print the bag's description, or recover it and print what was kept."""
    with one_line_warnings("bag"):
        if args.bag_command == "recover":
            from face_filter.io.bag.recover import format_report, recover_bag

            print_report(format_report(recover_bag(args.bag, args.out)))
            return 0
        from face_filter.io.bag import describe_bag

        print_report(format_bag_info(describe_bag(args.bag)))
    return 0


def _stamp(ns: int | None) -> str:
    """``Mon DD YYYY HH:MM:SS.nnnnnnnnn (sec.nsec)`` in UTC, as ros2 bag info prints it."""
    if ns is None:
        return "-"
    sec, nsec = divmod(ns, NS_PER_S)
    when = datetime.fromtimestamp(sec, tz=timezone.utc).strftime("%b %d %Y %H:%M:%S")
    return f"{when}.{nsec:09d} ({sec}.{nsec:09d})"


def _size(size_bytes: int) -> str:
    """Bytes in the largest binary unit that keeps the number >= 1."""
    value = float(size_bytes)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if value < 1024 or unit == "GiB":
            return f"{value:.1f} {unit}" if unit != "B" else f"{size_bytes} B"
        value /= 1024
    raise AssertionError("unreachable")


def _compression(info: BagDescription) -> str:
    """rosbag2 compression (file/message mode) and MCAP chunk compression."""
    chunks = ", ".join(c or "none" for c in info.chunk_compression) or "none"
    mode = (
        f"{info.compression_mode}/{info.compression_format}" if info.compression_mode else "none"
    )
    return f"rosbag2 {mode}; mcap chunks {chunks}"


def _state(info: BagDescription) -> str:
    """What is wrong with the bag's files, after the storage id (``""``: nothing)."""
    return "".join(f" ({problem})" for problem in info.problems)


def format_bag_info(info: BagDescription) -> str:
    """The report: files, size, storage, duration, start/end, messages, compression, topics."""
    duration_ns = (info.end_ns - info.start_ns) if info.start_ns is not None else 0
    rows = [
        ("Files", ", ".join(f.name for f in info.files)),
        ("Bag size", _size(info.size_bytes)),
        ("Storage id", info.storage_identifier + _state(info)),
        ("ROS Distro", info.ros_distro or "-"),
        ("Duration", f"{duration_ns / NS_PER_S:.9f}s"),
        ("Start", _stamp(info.start_ns)),
        ("End", _stamp(info.end_ns)),
        ("Messages", str(info.message_count)),
        ("Compression", _compression(info)),
    ]
    lines = [f"{label + ':':<{_LABEL_WIDTH}}{value}" for label, value in rows]
    topics = [
        f"Topic: {name} | Type: {t.type_name} | Count: {t.message_count} | "
        f"Serialization Format: {t.serialization_format}"
        for name, t in sorted(info.topics.items())
    ]
    label = "Topic information:"
    lines += [
        f"{label if i == 0 else '':<{_LABEL_WIDTH}}{text}" for i, text in enumerate(topics)
    ] or [label]
    return "\n".join(lines)
