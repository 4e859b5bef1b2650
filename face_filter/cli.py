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
    marked_stdout,
    os_error_line,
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
    ``face-filter COMMAND: error: ...``: bad input (options, dataset files, an unreadable path)
    exits 2, an output that cannot be written (OUT, stdout) exits 1, SIGINT/SIGTERM/SIGHUP exit
    128 + the signal with one line (``stopped by SIGINT``), OUT as it was."""
    from face_filter.data.upna import DatasetError
    from face_filter.outputs import OutputError
    from face_filter.tools.processes import Stopped, raise_on_signals, stop_behind

    args = build_parser().parse_args(argv)
    prefix = f"face-filter {args.command}: error:"
    try:
        # SIGINT, SIGTERM, SIGHUP unwind the command (an output folder's staging is removed)
        with raise_on_signals(), marked_stdout():
            code = args.func(args)
            sys.stdout.flush()  # here, not at exit, so that a full stdout is one line too
        return code
    except Stopped as stop:
        print(f"face-filter {args.command}: {stop}", file=sys.stderr)
        return stop.exit_code
    except OutputError as exc:
        print(f"{prefix} {exc}", file=sys.stderr)
        return OUTPUT_ERROR
    except (DatasetError, ValueError, FileExistsError) as exc:
        print(f"{prefix} {exc}", file=sys.stderr)
        return USAGE_ERROR
    except OSError as exc:  # not tied to a known input: a disk, stdout, an unreadable path
        message, code = os_error_line(args, exc)
        if message:
            print(f"{prefix} {message}", file=sys.stderr)
        return code
    except Exception as exc:  # a signal wrapped by a C extension on its way out (stop_behind)
        stop = stop_behind(exc)
        if stop is None:
            raise
        print(f"face-filter {args.command}: {stop}", file=sys.stderr)
        return stop.exit_code


if __name__ == "__main__":
    sys.exit(main())
