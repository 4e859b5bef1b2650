"""``face-filter annotate VIDEO|BAG|DATASET... --out OUT``: offline labels, RTS smoothers over
whole sequences: real video or bags (:mod:`face_filter.tools.annotate_video`) or UPNA-layout
databases (:mod:`face_filter.tools.annotate`), one input or a batch
(:mod:`face_filter.tools.batch`, which every video or bag goes through)."""

from __future__ import annotations

from pathlib import Path

from face_filter.cli_args import (
    add_batch_arguments,
    add_selection_arguments,
    parse_range,
    positive,
)


def add_parser(subparsers) -> None:
    """Add the ``annotate`` subcommand (``func=run``) to ``face-filter``'s subparsers."""
    from face_filter.research.robustness import SCENARIOS

    p = subparsers.add_parser(
        "annotate",
        help="offline labels: RTS smoothers over whole sequences (videos, bags: labels.csv, "
        "overlay.mp4, bag/; UPNA datasets: UPNA layout out)",
    )
    p.set_defaults(func=run)
    p.add_argument(
        "--dataset", default="", help="UPNA-layout root (default: the embedded synthetic database)"
    )
    add_selection_arguments(
        p,
        users=(parse_range, None, "1-based users, like 1-8 (default: all)"),
        videos=(
            parse_range,
            None,
            "1-based videos of each user, like 1-12 (default: all of each user)",
        ),
    )
    p.add_argument(
        "--scenario",
        choices=("none",) + tuple(SCENARIOS),
        default="gaussian",
        help="corruption of the dataset's landmarks before smoothing (none: as they are; "
        "default gaussian)",
    )
    add_selection_arguments(p, seed="corruption")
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
        metavar="VIDEO|BAG|DATASET",
        help="videos, bags (face-filter detect, recorded streams) or UPNA-layout roots, or "
        "folders of them: one OUT/NAME each (labels.csv, overlay.mp4, bag/, summary.json for a "
        "video or bag) and OUT/batch.json",
    )
    add_batch_arguments(p)
    from face_filter.tools.annotate_video import add_arguments

    add_arguments(p)


def run(args) -> int:
    """Annotate one database (``--dataset`` or one DATASET) or hand a batch to ``tools.batch``."""
    from face_filter.tools.batch import check_workers, is_dataset, run_batch_command

    check_workers(args.workers)
    inputs = args.datasets + ([Path(args.dataset)] if args.dataset and args.datasets else [])
    if len(inputs) > 1 or (inputs and not is_dataset(inputs[0])):
        return run_batch_command("annotate", inputs, args)
    if inputs:
        args.dataset = str(inputs[0])
    from face_filter.tools.annotate import run_annotate_command

    return run_annotate_command(args)
