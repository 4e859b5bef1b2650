"""What every ``face-filter`` command shares: the argparse parser with one-line errors, the
argument types (ranges, bounded numbers, topic names), the options several commands take (the
database selection, --no-figures, the batch options) and the one-line reporting helpers.

Each command's parser lives beside its tool as ``add_parser(subparsers)`` (registers the
sub-command with ``func=run``) and ``run(args) -> int``; ``face_filter.cli`` only dispatches.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from contextlib import contextmanager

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


def add_selection_arguments(parser, **options) -> None:
    """The options that pick what a command reads or makes (--users, --videos, --frames,
    --user, --video, --realizations, --seed), in the order given: ``name=(type, default, help)``
    adds ``--name`` (underscores as dashes); ``seed=WHAT`` adds ``--seed``, an integer, default
    0, help "seed of the WHAT (default 0)"."""
    for name, spec in options.items():
        if name == "seed":
            parser.add_argument(
                "--seed", type=int, default=0, help=f"seed of the {spec} (default 0)"
            )
        else:
            kind, default, text = spec
            option = "--" + name.replace("_", "-")
            parser.add_argument(option, type=kind, default=default, help=text)


def add_no_figures(parser) -> None:
    """--no-figures (``args.figures``) of a command that writes tables and figures."""
    parser.add_argument(
        "--no-figures",
        dest="figures",
        action="store_false",
        help="write the tables only, no figures/ (an earlier run's figures/ in OUT is removed, "
        "since it would describe other numbers); default: figures",
    )


def add_batch_arguments(parser) -> None:
    """--workers and --scheduler of a batch (tools.batch); a single input ignores them."""
    parser.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="batch: items run in parallel processes (default: one per core; 1: in this process)",
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="batch: run the items on this Dask distributed scheduler (tcp://host:port), "
        "or 'local' for a LocalCluster of --workers processes (default: none, a process pool)",
    )


@contextmanager
def message_progress(desc: str):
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


def print_report(text: str) -> None:
    """Print a command's report to stdout; a reader that stops early (``| head``) ends it
    quietly with exit code 1 (stdout is pointed at devnull so the flush at exit cannot fail)."""
    try:
        print(text, flush=True)
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        raise SystemExit(1) from None


@contextmanager
def one_line_warnings(command: str):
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


def output_failure(args, exc: OSError) -> str | None:
    """ "cannot write OUT: <reason>" if ``exc`` concerns the command's ``--out`` (the path itself,
    something under it, or a parent that cannot hold it); None for any other OSError."""
    from pathlib import Path

    out = getattr(args, "out", None)
    if out is None or exc.filename is None:
        return None
    out, failed = Path(os.path.abspath(out)), Path(os.path.abspath(exc.filename))
    if failed == out or out in failed.parents or failed in out.parents:
        from face_filter.outputs import unwritable_reason

        return f"cannot write {out}: {unwritable_reason(out, exc)}"
    return None
