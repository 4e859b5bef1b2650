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
import signal
import struct
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap.writer import IndexType
from mcap.writer import Writer as McapWriter
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader

from face_filter.io.bag import Rosbag2Writer, ros2msg_definition
from face_filter.io.pointcloud import landmarks_to_cloud

CLOUD = "sensor_msgs/msg/PointCloud2"
TRUTH, MEASURED = "/landmarks/ground_truth", "/landmarks/measured"
N_LANDMARKS, FRAMES = 54, 12
MESSAGES = 2 * FRAMES


def _clouds(seed: int = 5) -> list[tuple[str, int, bytes]]:
    """(topic, log time, CDR) per frame: ground truth, then a measurement 1 mm off on x."""
    rng = np.random.default_rng(seed)
    messages = []
    for k in range(FRAMES):
        truth = rng.normal(0.0, 0.05, (N_LANDMARKS, 3)) + [0.0, 0.0, 0.6]
        stamp_ns = 1_000_000 * k
        for offset, (topic, points) in enumerate(
            ((TRUTH, truth), (MEASURED, truth + [1e-3, 0, 0]))
        ):
            cdr = serialize_message(landmarks_to_cloud(points, stamp_ns, "camera"))
            messages.append((topic, stamp_ns + offset, cdr))
    return messages


def _write_folder(folder: Path) -> None:
    """A closed rosbag2 folder, flushed every 4 frames: several chunks."""
    with Rosbag2Writer(folder, flush_period_s=3600.0) as writer:
        for topic in (TRUTH, MEASURED):
            writer.add_topic(topic, CLOUD)
        for k, (topic, log_time_ns, cdr) in enumerate(_clouds(), start=1):
            writer.write(topic, cdr, log_time_ns)
            if k % 8 == 0:
                writer.flush()


def _write_with_mcap(path: Path, topics: tuple[str, str] = (TRUTH, MEASURED), **options) -> None:
    """A closed MCAP file from mcap's own Writer, with ``options`` (chunking, indexes...)."""
    names = dict(zip((TRUTH, MEASURED), topics))
    with path.open("wb") as stream:
        writer = McapWriter(stream, **options)
        writer.start(profile="ros2")
        schema = writer.register_schema(CLOUD, "ros2msg", ros2msg_definition(CLOUD).encode())
        channels = {t: writer.register_channel(names[t], "cdr", schema) for t in (TRUTH, MEASURED)}
        for topic, log_time_ns, cdr in _clouds():
            writer.add_message(channels[topic], log_time_ns, cdr, log_time_ns)
        writer.finish()


def _restamped(frames: set[int], nanosec: int | None = None, shift_ns: int = 0):
    """``_clouds()`` with the measurement of each of ``frames`` given header.stamp.nanosec
    ``nanosec`` (malformed when >= 1e9), or its stamp moved by ``shift_ns`` (then unmatched)."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import PointCloud2

    messages = []
    for k, (topic, log_time_ns, cdr) in enumerate(_clouds()):
        if topic == MEASURED and k // 2 in frames:
            msg = deserialize_message(cdr, PointCloud2)
            if nanosec is not None:
                msg.header.stamp.nanosec = nanosec
            else:
                msg.header.stamp.nanosec += shift_ns
            cdr = serialize_message(msg)
        messages.append((topic, log_time_ns, cdr))
    return messages


def _write_messages(path: Path, messages) -> None:
    """A closed bare .mcap of ``messages`` (topic, log time, CDR) on the two cloud topics."""
    with path.open("wb") as stream:
        writer = McapWriter(stream)
        writer.start(profile="ros2")
        schema = writer.register_schema(CLOUD, "ros2msg", ros2msg_definition(CLOUD).encode())
        channels = {t: writer.register_channel(t, "cdr", schema) for t in (TRUTH, MEASURED)}
        for topic, log_time_ns, cdr in messages:
            writer.add_message(channels[topic], log_time_ns, cdr, log_time_ns)
        writer.finish()


def _flip_chunk_offset(path: Path, byte: int, mask: int) -> None:
    """Flip bits of one byte of the second chunk index's ``chunk_start_offset`` field (little
    endian: byte 0 is the lowest) in the summary section."""
    with path.open("rb") as stream:
        chunk = make_reader(stream).get_summary().chunk_indexes[1]
    data = bytearray(path.read_bytes())
    times_and_offset = struct.pack(
        "<QQQ", chunk.message_start_time, chunk.message_end_time, chunk.chunk_start_offset
    )
    data[data.rindex(times_and_offset) + 16 + byte] ^= mask
    path.write_bytes(bytes(data))


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Path:
    """Every input of the table, by name, in one folder (rows work on copies)."""
    root = tmp_path_factory.mktemp("inputs")
    _write_folder(root / "good")
    good_mcap = root / "good" / "good_0.mcap"
    data = good_mcap.read_bytes()
    for name, byte, mask in (("flip_low", 0, 0x01), ("flip_high", 7, 0x80)):
        shutil.copy(good_mcap, root / f"{name}.mcap")
        _flip_chunk_offset(root / f"{name}.mcap", byte, mask)
    shutil.copytree(root / "good", root / "flipped_folder")
    _flip_chunk_offset(root / "flipped_folder" / "good_0.mcap", 0, 0x01)
    shutil.copytree(root / "good", root / "garbled")
    (root / "garbled" / "metadata.yaml").write_text("rosbag2_bagfile_information: [\n ::: no\n")
    (root / "truncated.mcap").write_bytes(data[: len(data) * 2 // 3])
    (root / "t100.mcap").write_bytes(data[:100])
    with good_mcap.open("rb") as stream:
        chunk = make_reader(stream).get_summary().chunk_indexes[1]
    corrupt = bytearray(data)
    corrupt[chunk.chunk_start_offset + chunk.chunk_length - 10] ^= 0xFF  # its CRC fails
    (root / "corrupt_chunk.mcap").write_bytes(bytes(corrupt))
    for name, options in (
        ("unchunked", {"use_chunking": False}),
        (
            "no_summary",
            {
                "index_types": IndexType.NONE,
                "use_statistics": False,
                "repeat_channels": False,
                "repeat_schemas": False,
            },
        ),
    ):
        (root / name).mkdir()
        _write_with_mcap(root / name / f"{name}.mcap", **options)
    _write_with_mcap(root / "no_slash.mcap", topics=(TRUTH[1:], MEASURED[1:]))
    (root / "junk.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 8)
    (root / "empty.mcap").write_bytes(b"")
    every = set(range(FRAMES))
    _write_messages(root / "all_bad_stamps.mcap", _restamped(every, nanosec=1_500_000_000))
    _write_messages(root / "some_bad_stamps.mcap", _restamped({0, 1, 2, 3}, nanosec=10**9))
    _write_messages(root / "unmatched.mcap", _restamped(every, shift_ns=1))
    return root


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


# --- OSErrors not tied to --out: one line and an exit code each (they were tracebacks) ---------


def _unreadable(path: Path) -> list[str]:
    """``path`` made unreadable; the command prefix that makes it so for us (root ignores
    permission bits unless it gives up CAP_DAC_OVERRIDE and CAP_DAC_READ_SEARCH)."""
    path.chmod(0)
    if os.geteuid() != 0:
        return []
    if shutil.which("setpriv") is None:
        pytest.skip("root without setpriv(1): no way to make a folder unreadable for us")
    return ["setpriv", "--bounding-set=-dac_override,-dac_read_search"]


def _tiny_disk(folder: Path) -> list[str]:
    """A 16 kB tmpfs mounted on ``folder`` for the command alone (a private mount namespace)."""
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        pytest.skip("a tmpfs needs root and unshare(1)")
    folder.mkdir()
    script = 'mount -t tmpfs -o size=16k tmpfs "$0" && exec "$@"'
    return ["unshare", "-m", "sh", "-c", script, str(folder)]


# (case, command after ``face-filter``, how: "full stdout" | "unreadable" | "full disk",
#  exit code, stderr's only line as a regular expression)
OS_ROWS = [
    (
        "analyze, stdout a full device",
        ("analyze", "{in}", "--out", "{out}", "--no-figures"),
        "full stdout",
        1,
        r"face-filter analyze: error: cannot write to stdout: No space left on device$",
    ),
    (
        "bag info, stdout a full device",
        ("bag", "info", "{in}"),
        "full stdout",
        1,
        r"face-filter bag: error: cannot write to stdout: No space left on device$",
    ),
    (
        "analyze an unreadable bag folder",
        ("analyze", "{in}", "--out", "{out}"),
        "unreadable",
        2,
        r"face-filter analyze: error: .*good/metadata\.yaml: Permission denied$",
    ),
    (
        "bag info on an unreadable bag folder",
        ("bag", "info", "{in}"),
        "unreadable",
        2,
        r"face-filter bag: error: .*good.*: Permission denied$",
    ),
    (
        "bag recover of an unreadable bag folder",
        ("bag", "recover", "{in}"),
        "unreadable",
        2,
        r"face-filter bag: error: .*good.*: Permission denied$",
    ),
    (
        "analyze into a full disk (the figures' PNG writes carry no filename)",
        ("analyze", "{in}", "--out", "{disk}/out"),
        "full disk",
        1,
        r"face-filter analyze: error: cannot write .*/disk/out: No space left on device$",
    ),
]


@pytest.mark.parametrize(
    "args, how, code, stderr", [r[1:] for r in OS_ROWS], ids=[r[0] for r in OS_ROWS]
)
def test_os_error_row(inputs: Path, tmp_path: Path, args, how, code, stderr) -> None:
    target = tmp_path / "good"
    shutil.copytree(inputs / "good", target)
    disk = tmp_path / "disk"
    prefix = {"unreadable": lambda: _unreadable(target), "full disk": lambda: _tiny_disk(disk)}
    command = prefix.get(how, lambda: [])()
    command += [sys.executable, "-m", "face_filter.cli"]
    command += [
        a.replace("{in}", str(target))
        .replace("{out}", str(tmp_path / "out"))
        .replace("{disk}", str(disk))
        for a in args
    ]
    try:
        with open("/dev/full" if how == "full stdout" else os.devnull, "w") as stdout:
            done = subprocess.run(
                command, stdout=stdout, stderr=subprocess.PIPE, text=True, timeout=300
            )
    finally:
        target.chmod(0o755)
    lines = [
        line
        for line in done.stderr.splitlines()
        if line.strip() and not line.startswith("analyze:")
    ]
    assert "Traceback" not in done.stderr and "Exception ignored" not in done.stderr, done.stderr
    assert len(lines) == 1 and re.match(stderr, lines[0]), done.stderr
    assert done.returncode == code, done.stderr
    if how == "full stdout" and args[0] == "analyze":  # OUT whole, only the report lost
        assert (tmp_path / "out" / "summary.json").is_file()
    else:
        assert not (tmp_path / "out").exists()


@pytest.fixture(scope="module")
def long_bag(tmp_path_factory) -> Path:
    """A bag that takes analyze several seconds (30000 messages): time to signal it mid-way."""
    folder = tmp_path_factory.mktemp("long") / "bag"
    points = np.random.default_rng(0).normal(0.0, 0.05, (N_LANDMARKS, 3))
    with Rosbag2Writer(folder, flush_period_s=3600.0) as writer:
        for topic in (TRUTH, MEASURED):
            writer.add_topic(topic, CLOUD)
        for k in range(15_000):
            for offset, topic in enumerate((TRUTH, MEASURED)):
                cloud = landmarks_to_cloud(points + offset * 1e-3, 10**9 + k * 10**7, "cam")
                writer.write(topic, serialize_message(cloud), 10**9 + k * 10**7 + offset)
    return folder


@pytest.mark.parametrize(
    "sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP], ids=lambda s: s.name
)
def test_a_stop_signal_mid_analysis_is_one_line_and_leaves_no_staging(long_bag, tmp_path, sig):
    """Ctrl-C printed a KeyboardInterrupt traceback; SIGTERM and SIGHUP left the staging folder
    (``.out.partial-*``) beside OUT. Now: one line, exit code 128 + signal, the folder as it
    was, also when the signal lands inside rclpy's deserialiser (pybind11 wraps it)."""
    work = tmp_path / "work"
    work.mkdir()
    command = [sys.executable, "-m", "face_filter.cli", "analyze", str(long_bag)]
    proc = subprocess.Popen(
        [*command, "--out", str(work / "out")], stderr=subprocess.PIPE, text=True
    )
    try:
        for line in proc.stderr:  # the first progress line: the analysis is under way
            if line.startswith("analyze: ") and "/30000 messages" in line:
                break
        proc.send_signal(sig)
        rest = proc.stderr.read()
        code = proc.wait(60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    lines = [
        line for line in rest.splitlines() if line.strip() and not line.startswith("analyze:")
    ]
    assert lines == [f"face-filter analyze: stopped by {sig.name}"], rest
    assert code == 128 + sig
    assert list(work.iterdir()) == []
