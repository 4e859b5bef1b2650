"""``face-filter analyze BAG... --out OUT``: per-topic MSE against ground truth
(:mod:`face_filter.tools.bag_analysis`), one bag or a batch (:mod:`face_filter.tools.batch`)."""

from __future__ import annotations

import sys
from pathlib import Path

from face_filter.cli_args import (
    add_batch_arguments,
    add_no_figures,
    int_in,
    message_progress,
    parse_range,
    print_report,
)


def add_parser(subparsers) -> None:
    """Add the ``analyze`` subcommand (``func=run``) to ``face-filter``'s subparsers."""
    p = subparsers.add_parser(
        "analyze", help="per-topic MSE against ground truth in a rosbag2 folder or .mcap"
    )
    p.set_defaults(func=run)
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
    add_no_figures(p)
    add_batch_arguments(p)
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


def run(args) -> int:
    """Analyze one bag (print its topics and table) or hand a batch to ``tools.batch``."""
    from face_filter.tools.batch import check_workers, is_bag, run_batch_command

    check_workers(args.workers)
    if len(args.bag) > 1 or (args.bag[0].is_dir() and not is_bag(args.bag[0])):
        return run_batch_command("analyze", args.bag, args)
    args.bag = args.bag[0]
    from face_filter.tools.bag_analysis import analyze_bag, format_table, format_topics

    with message_progress("analyze") as progress:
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
    print_report(
        f"topics in {args.bag}:\n{format_topics(result.topics)}\n{format_table(result.summary)}\n"
        f"wrote {args.out / 'mse.csv'}, {args.out / 'summary.json'}{figures}"
    )
    return 0
