"""``face-filter bag ...`` and ``face-filter analyze`` meeting OS errors not tied to --out (a full
stdout, an unreadable bag folder, a full disk) and stop signals mid-analysis: one line and an exit
code each, no traceback, nothing left behind. The awkward-bag table: test_bag_user_errors.py."""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from awkward_bags import (
    CLOUD,
    MEASURED,
    N_LANDMARKS,
    TRUTH,
    write_folder,
)
from rclpy.serialization import serialize_message

from face_filter.io.bag import Rosbag2Writer
from face_filter.io.pointcloud import landmarks_to_cloud


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Path:
    """The good bag folder of the table's inputs."""
    folder = tmp_path_factory.mktemp("inputs") / "good"
    write_folder(folder)
    return folder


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
def test_os_error_row(good: Path, tmp_path: Path, args, how, code, stderr) -> None:
    target = tmp_path / "good"
    shutil.copytree(good, target)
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
