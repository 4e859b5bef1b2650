"""``face-filter bag ...`` and ``face-filter analyze`` on awkward bags, one table row per case.

Each row runs the command in a child process and states its exit code, the first line of its
stderr (progress-bar redraws aside) and, where the command succeeds, what it must have printed or
written. Every row also checks that no traceback or raw Python warning reaches the user and that
the input (and, for a failing command, the output folder) is left as it was, unless the row says
what the command repairs.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml
from awkward_bags import (
    FRAMES,
    MEASURED,
    MESSAGES,
    TRUTH,
    write_inputs,
)
from rosbags.highlevel import AnyReader


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Path:
    return write_inputs(tmp_path_factory.mktemp("inputs"))


def _tree(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (relative path -> bytes): what a row must leave unchanged."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def _rosbags_count(folder: Path) -> int:
    with AnyReader([folder]) as reader:
        return sum(1 for _ in reader.messages())


def _scored_every_frame(stdout: str, root: Path) -> None:
    """analyze wrote one mse.csv row per frame, each 1 mm off on x: MSE = 1/3 mm²."""
    rows = (root / "out" / "mse.csv").read_text().splitlines()[1:]
    assert len(rows) == FRAMES
    assert [float(r.split(",")[3]) for r in rows] == pytest.approx([1 / 3] * FRAMES, rel=1e-4)


def _prints(*texts: str) -> Callable[[str, Path], None]:
    """A check that stdout holds every one of ``texts``."""

    def check(stdout: str, root: Path) -> None:
        missing = [text for text in texts if text not in stdout]
        assert not missing, (missing, stdout)

    return check


COMPLETE_INFO = _prints("Storage id:        mcap\n", f"Messages:          {MESSAGES}\n")


@dataclass(frozen=True)
class Row:
    """One case: the input (copied to the row's folder), the arguments (``{in}``, ``{out}``),
    the expected exit code and first stderr line (a regular expression matched at its start,
    None: stderr is empty), and a check of stdout and the row's folder after the run."""

    name: str
    input: str
    args: tuple[str, ...]
    exit_code: int
    stderr: str | None
    check: Callable[[str, Path], None] = lambda stdout, root: None
    changes_input: bool = False  # the command repairs the input (recover)
    stdout_closed: bool = False  # the reader of stdout has gone (``| head`` that exited)
    out_exists: bool = False  # the output folder exists, with a file in it, before the run


def _check_garbled_recovered(stdout: str, root: Path) -> None:
    folder = root / "garbled"
    assert stdout.startswith(f"recovered {MESSAGES} messages"), stdout
    assert (folder / "good_0.mcap").read_bytes() == (root / "good_0.mcap.original").read_bytes()
    assert (
        (folder / "metadata.yaml.damaged").read_text().startswith("rosbag2_bagfile_information: [")
    )
    info = yaml.safe_load((folder / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == MESSAGES and info["relative_file_paths"] == ["good_0.mcap"]
    assert _rosbags_count(folder) == MESSAGES


def _check_flipped_recovered(stdout: str, root: Path) -> None:
    folder = root / "flipped_folder"
    assert stdout.startswith(f"recovered {MESSAGES} messages"), stdout
    assert "summary is unusable" in stdout and "kept the original" in stdout
    kept = folder / "good_0.mcap.damaged"
    assert kept.read_bytes() == (root / "good_0.mcap.original").read_bytes()
    assert _rosbags_count(folder) == MESSAGES


def _scored_frames(count: int) -> Callable[[str, Path], None]:
    def check(stdout: str, root: Path) -> None:
        rows = (root / "out" / "mse.csv").read_text().splitlines()[1:]
        assert [int(r.split(",")[2]) for r in rows] == list(range(FRAMES - count, FRAMES))

    return check


ROWS = [
    # the MCAP magic then junk: bag info reported a bag of 0 messages with exit code 0
    *[
        Row(
            f"{' '.join(args[:2]).replace(' {in}', '')} on the MCAP magic followed by junk",
            "junk.mcap",
            args,
            2,
            rf"face-filter {args[0]}: error: .*junk\.mcap is not an MCAP file: the magic is "
            "followed by byte 0x00, not a header record$",
        )
        for args in (
            ("bag", "info", "{in}"),
            ("analyze", "{in}", "--out", "{out}"),
            ("bag", "recover", "{in}", "--out", "{out}"),
        )
    ],
    # a 0-byte file: recover wrote an empty bag with exit code 0, which info and analyze refused
    *[
        Row(
            f"{' '.join(args[:2]).replace(' {in}', '')} on a 0-byte file",
            "empty.mcap",
            args,
            2,
            rf"face-filter {args[0]}: error: .*empty\.mcap{tail}",
        )
        for args, tail in (
            (("bag", "info", "{in}"), r" is empty \(0 bytes\), not an MCAP file$"),
            (("analyze", "{in}", "--out", "{out}"), r" is empty \(0 bytes\), not an MCAP file$"),
            (
                ("bag", "recover", "{in}", "--out", "{out}"),
                r": nothing to recover \(empty\.mcap 0",
            ),
        )
    ],
    # an OverflowError traceback (numpy's int64) before the ground truth's count was checked
    # (the scorer refuses such numbers too, when called from Python)
    Row(
        "analyze --landmarks beyond any integer",
        "good",
        ("analyze", "{in}", "--out", "{out}", "--landmarks", "9" * 23),
        2,
        r"face-filter analyze: error: argument --landmarks: expected numbers up to 100000, "
        rf"got '{'9' * 23}'",
    ),
    # the ground truth named as what to score was dropped without a word
    Row(
        "analyze --estimate the ground truth",
        "good",
        ("analyze", "{in}", "--out", "{out}", "--estimate", TRUTH),
        2,
        r"face-filter analyze: error: --estimate /landmarks/ground_truth is the ground truth",
    ),
    Row(
        "analyze --measured the ground truth",
        "good",
        ("analyze", "{in}", "--out", "{out}", "--measured", TRUTH),
        2,
        r"face-filter analyze: error: --measured /landmarks/ground_truth is the ground truth",
    ),
    # analyze said "success" with an empty table when every message was rejected
    Row(
        "analyze, every measurement malformed (nanosec 1.5e9)",
        "all_bad_stamps.mcap",
        ("analyze", "{in}", "--out", "{out}"),
        2,
        rf"face-filter analyze: error: nothing scored: {FRAMES} malformed message\(s\) rejected, "
        r"first: /landmarks/measured: header\.stamp\.nanosec = 1500000000 is outside \[0, 1e9\)",
    ),
    Row(
        "analyze, some measurements malformed: warned, the rest scored",
        "some_bad_stamps.mcap",
        ("analyze", "{in}", "--out", "{out}"),
        0,
        r"face-filter analyze: warning: 4 malformed message\(s\) rejected, first: "
        r"/landmarks/measured: header\.stamp\.nanosec = 1000000000",
        check=_scored_frames(FRAMES - 4),
    ),
    Row(
        "analyze, no measurement has a ground-truth stamp",
        "unmatched.mcap",
        ("analyze", "{in}", "--out", "{out}"),
        2,
        r"face-filter analyze: error: nothing scored: no message of /landmarks/measured has the "
        rf"header stamp of a /landmarks/ground_truth message \({FRAMES} ground-truth frames\)",
    ),
    Row(
        "bag info into a closed pipe",
        "good",
        ("bag", "info", "{in}"),
        1,
        None,
        stdout_closed=True,
    ),
    Row(
        "analyze into a closed pipe",
        "good",
        ("analyze", "{in}", "--out", "{out}"),
        1,
        None,
        check=_scored_every_frame,
        stdout_closed=True,
    ),
    Row(
        "bag info, chunk index offset with a flipped low byte",
        "flip_low.mcap",
        ("bag", "info", "{in}"),
        0,
        r"face-filter bag: warning: .*flip_low\.mcap: the summary section is unusable "
        r"\(a chunk index points at byte \d+, where no chunk of \d+ bytes starts\); "
        r"read by a linear scan$",
        check=_prints(f"Messages:          {MESSAGES}\n", "summary unusable"),
    ),
    Row(
        "bag info, chunk index offset beyond any integer offset",
        "flip_high.mcap",
        ("bag", "info", "{in}"),
        0,
        r"face-filter bag: warning: .*the summary section is unusable \(a chunk index points at "
        r"bytes 922337\d+ \+ \d+, past the \d+-byte file\)",
        check=_prints(f"Messages:          {MESSAGES}\n", "summary unusable"),
    ),
    Row(
        "analyze, chunk index offset beyond any integer offset",
        "flip_high.mcap",
        ("analyze", "{in}", "--out", "{out}"),
        0,
        r"face-filter analyze: warning: .*the summary section is unusable",
        check=_scored_every_frame,
    ),
    Row(
        "bag recover, chunk index offset with a flipped low byte",
        "flipped_folder",
        ("bag", "recover", "{in}"),
        0,
        None,
        check=_check_flipped_recovered,
        changes_input=True,
    ),
    Row(
        "bag recover, garbled metadata.yaml beside an intact .mcap",
        "garbled",
        ("bag", "recover", "{in}"),
        0,
        None,
        check=_check_garbled_recovered,
        changes_input=True,
    ),
    Row(
        "bag info, closed unchunked file from mcap's Writer",
        "unchunked/unchunked.mcap",
        ("bag", "info", "{in}"),
        0,
        None,
        check=COMPLETE_INFO,
    ),
    Row(
        "bag info, closed file without summary from mcap's Writer",
        "no_summary/no_summary.mcap",
        ("bag", "info", "{in}"),
        0,
        None,
        check=COMPLETE_INFO,
    ),
    Row(
        "bag recover, closed unchunked file",
        "unchunked",
        ("bag", "recover", "{in}"),
        0,
        None,
        check=_prints("complete (24 messages); nothing to recover"),
    ),
    Row(
        "bag recover, closed file without summary",
        "no_summary",
        ("bag", "recover", "{in}"),
        0,
        None,
        check=_prints("complete (24 messages); nothing to recover"),
    ),
    Row(
        "analyze, topics stored without a leading slash, named with and without one",
        "no_slash.mcap",
        ("analyze", "{in}", "--out", "{out}", "--truth", TRUTH, "--measured", MEASURED[1:]),
        0,
        None,
        check=_scored_every_frame,
    ),
    Row(
        "analyze, topics stored without a leading slash, chosen by default",
        "no_slash.mcap",
        ("analyze", "{in}", "--out", "{out}"),
        0,
        None,
        check=_scored_every_frame,
    ),
    Row(
        "analyze --landmarks beyond the ground truth's landmarks",
        "good",
        ("analyze", "{in}", "--out", "{out}", "--landmarks", "55"),
        2,
        r"face-filter analyze: error: --landmarks 55: the ground truth has 54 landmarks; "
        r"choose landmarks in 1\.\.54$",
    ),
    Row(
        "analyze a 100-byte cut of an MCAP file",
        "t100.mcap",
        ("analyze", "{in}", "--out", "{out}"),
        2,
        r"face-filter analyze: error: the bag is incomplete: t100\.mcap: truncated, no summary "
        r"\(writer not closed\?\): file ends at byte 100, .*; no ground-truth topic",
    ),
    Row(
        "bag info of a file cut short",
        "truncated.mcap",
        ("bag", "info", "{in}"),
        0,
        r"face-filter bag: warning: .*truncated\.mcap: file ends mid-way \(writer not closed\?\)",
        check=_prints("Storage id:        mcap (truncated.mcap: truncated, no summary"),
    ),
    Row(
        "analyze a chunk that fails its CRC, into an existing folder",
        "corrupt_chunk.mcap",
        ("analyze", "{in}", "--out", "{out}"),
        2,
        r"face-filter analyze: error: .*corrupt data: CRCValidationError",
        out_exists=True,
    ),
]


def _run(args: list[str], stdout_closed: bool) -> tuple[int, str, str]:
    """Run ``face-filter ARGS``; with ``stdout_closed`` its stdout is a pipe nobody reads."""
    command = [sys.executable, "-m", "face_filter.cli", *args]
    if not stdout_closed:
        done = subprocess.run(command, capture_output=True, text=True, timeout=300)
        return done.returncode, done.stdout, done.stderr
    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader is gone before the command writes: EPIPE on every write
    try:
        done = subprocess.run(
            command, stdout=write_end, stderr=subprocess.PIPE, text=True, timeout=300
        )
    finally:
        os.close(write_end)
    return done.returncode, "", done.stderr


@pytest.mark.parametrize("row", ROWS, ids=[row.name for row in ROWS])
def test_row(row: Row, inputs: Path, tmp_path: Path) -> None:
    source = inputs / row.input
    target = tmp_path / source.name
    if source.is_dir():
        shutil.copytree(source, target)
        for mcap in source.glob("*.mcap"):
            shutil.copy(mcap, tmp_path / f"{mcap.name}.original")
    else:
        shutil.copy(source, target)
    out = tmp_path / "out"
    if row.out_exists:
        out.mkdir()
        (out / "notes.txt").write_text("kept\n")
    before = _tree(tmp_path)
    args = [a.replace("{in}", str(target)).replace("{out}", str(out)) for a in row.args]

    code, stdout, stderr = _run(args, row.stdout_closed)

    lines = [
        line for line in stderr.splitlines() if line.strip() and not line.startswith("analyze:")
    ]
    assert "Traceback" not in stderr and "Exception ignored" not in stderr, stderr
    assert not re.search(r"\w*Warning: |warnings\.warn", stderr), stderr  # raw Python warnings
    if row.stderr is None:
        assert lines == [], stderr
    else:
        assert lines and re.match(row.stderr, lines[0]), lines
        assert len(lines) == 1, lines
    assert code == row.exit_code, (code, stderr)
    row.check(stdout, tmp_path)
    after = _tree(tmp_path)
    if code != 0 and not row.stdout_closed:
        assert after == before  # nothing written, nothing lost
    elif not row.changes_input:
        assert {k: v for k, v in after.items() if k in before} == before
        assert all(k.startswith("out/") for k in set(after) - set(before)), sorted(after)
