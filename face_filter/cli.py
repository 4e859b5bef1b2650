"""`face-filter`: offline tools of face_filter — the paper's experiments, a synthetic UPNA-like
database, offline annotation, and rosbag2 analysis, replay and repair."""

from __future__ import annotations

import argparse
import sys

from face_filter import __version__
from face_filter.cli_args import (
    OUTPUT_ERROR,
    USAGE_ERROR,
    ArgumentParser,
    output_failure,
)
from face_filter.data import command as dataset_command
from face_filter.detector import command as detect_command
from face_filter.research import command as experiment_command
from face_filter.tools import (
    analyze_command,
    annotate_command,
    bag_info,
    demo,
    replay_command,
)

# Each command's module: ``add_parser(subparsers)`` registers it with ``func=run``; in the order
# of ``face-filter --help``.
COMMAND_MODULES = (
    dataset_command,
    experiment_command,
    demo,
    analyze_command,
    replay_command,
    bag_info,
    annotate_command,
    detect_command,
)


def build_parser() -> argparse.ArgumentParser:
    """The ``face-filter`` parser: ``--version`` and one subcommand per module of
    ``COMMAND_MODULES``."""
    parser = ArgumentParser(prog="face-filter", description=__doc__)
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, title="commands")
    for module in COMMAND_MODULES:
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of `face-filter`. Every error is one line on stderr,
    ``face-filter COMMAND: error: ...``: bad input (options, dataset files) exits 2, an output
    folder that cannot be written exits 1."""
    from face_filter.data.upna import DatasetError
    from face_filter.outputs import OutputError

    args = build_parser().parse_args(argv)
    prefix = f"face-filter {args.command}: error:"
    try:
        return args.func(args)
    except OutputError as exc:
        print(f"{prefix} {exc}", file=sys.stderr)
        return OUTPUT_ERROR
    except (DatasetError, ValueError, FileExistsError) as exc:
        print(f"{prefix} {exc}", file=sys.stderr)
        return USAGE_ERROR
    except OSError as exc:
        message = output_failure(args, exc)
        if message is None:
            raise
        print(f"{prefix} {message}", file=sys.stderr)
        return OUTPUT_ERROR


if __name__ == "__main__":
    sys.exit(main())
