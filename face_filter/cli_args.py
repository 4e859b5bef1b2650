"""What every ``face-filter`` command shares: the argparse parser with one-line errors, the
argument types (ranges, bounded numbers, topic names), the options several commands take (the
database selection, --no-figures, the batch options) and the one-line reporting helpers.

Each command's parser lives beside its tool as ``add_parser(subparsers)`` (registers the
sub-command with ``func=run``) and ``run(args) -> int``; ``face_filter.cli`` only dispatches.
"""

from __future__ import annotations

import argparse
import errno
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


# parse_range's bounds: no command selects more numbers, or a larger one, than this (users and
# videos are two-digit in the UPNA layout, landmarks at most a node's n_landmarks, 100000).
MAX_RANGE_NUMBER = 100_000


def parse_range(text: str) -> list[int]:
    """'1-8' → [1..8], '1,3,5' → [1, 3, 5], '2' → [2]; 1-based, each number at most
    ``MAX_RANGE_NUMBER``, checked before the list is built (``1-1000000000`` would fill the
    memory first)."""
    bounds: list[tuple[int, int]] = []
    try:
        for part in text.split(","):
            low, _, high = part.partition("-")
            bounds.append((int(low), int(high or low)))
    except ValueError:
        bounds = []
    if not bounds or any(low < 1 or high < low for low, high in bounds):
        raise argparse.ArgumentTypeError(
            f"expected 1-based numbers like 1-8 or 1,3,5, got {text!r}"
        )
    if max(high for _, high in bounds) > MAX_RANGE_NUMBER:
        raise argparse.ArgumentTypeError(
            f"expected numbers up to {MAX_RANGE_NUMBER}, got {text!r}"
        )
    return [n for low, high in bounds for n in range(low, high + 1)]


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
        if name == "seed":  # numpy's generators take any integer >= 0
            parser.add_argument(
                "--seed", type=int_in(0), default=0, help=f"seed of the {spec} (default 0)"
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
    except OSError as exc:
        if exc.errno != errno.EPIPE:
            raise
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


# Errors of a write that found no room (disk, quota, file size) or a read-only filesystem.
WRITE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS})


def os_error_line(args, exc: OSError) -> tuple[str, int]:
    """One line and an exit code for an OSError a command let through.

    In order: a failure concerning ``--out`` (:func:`output_failure`, exit 1); stdout that
    cannot take the report (:class:`StdoutError`: a full device, ``> /dev/full``, one line; a
    closed pipe, quietly; exit 1, stdout pointed at devnull so the flush at exit cannot fail
    again); a write without a filename (inside PIL or mcap) that
    found no room, while writing OUT (exit 1); a path that cannot be read (an unreadable bag
    folder: ``PATH: Permission denied``, exit 2); anything else, its text (exit 1).
    """
    message = output_failure(args, exc)
    if message is not None:
        return message, OUTPUT_ERROR
    reason = exc.strerror or " ".join(str(exc).split()) or type(exc).__name__
    if isinstance(exc, StdoutError):
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        # a reader that stopped early (``| head``) ends the command quietly, as print_report does
        return ("" if exc.errno == errno.EPIPE else f"cannot write to stdout: {reason}"), 1
    out = getattr(args, "out", None)
    if exc.filename is None and exc.errno in WRITE_ERRNOS and out is not None:
        return f"cannot write {os.path.abspath(out)}: {reason}", OUTPUT_ERROR
    if exc.filename is not None:
        return f"{exc.filename}: {reason}", USAGE_ERROR
    return reason, OUTPUT_ERROR


class StdoutError(OSError):
    """A write to stdout failed (a full device, a closed pipe): raised by :class:`_Stdout`, so
    that the error is not taken for one of an output file's (which also carry no filename when
    written inside PIL or mcap)."""


class _Stdout:
    """``sys.stdout`` whose failed writes and flushes raise :class:`StdoutError`."""

    def __init__(self, stream) -> None:
        self._stream = stream

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except OSError as exc:
            raise StdoutError(exc.errno, exc.strerror) from None

    def flush(self) -> None:
        try:
            self._stream.flush()
        except OSError as exc:
            raise StdoutError(exc.errno, exc.strerror) from None

    def __getattr__(self, name: str):
        return getattr(self._stream, name)


@contextmanager
def marked_stdout():
    """Within the block, ``sys.stdout`` raises :class:`StdoutError` on a failed write; the
    stream in place before comes back afterwards (a test's capture, say)."""
    previous = sys.stdout
    sys.stdout = _Stdout(previous)
    try:
        yield
    finally:
        sys.stdout = previous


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
