"""Rosbag2Writer under a write failure (a file-size limit, as a full disk or a quota gives): the
recording ends at the failure, and close() leaves a bag that rosbags reads, holding exactly the
messages of the flushes that reached the disk, with a metadata.yaml that agrees; then BagError.

Each case runs in a child process (RLIMIT_FSIZE and SIGXFSZ belong to the process)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import yaml
from rosbags.highlevel import AnyReader

CHILD = """
import json, resource, signal, sys
from face_filter.io.bag import BagError, Rosbag2Writer
limit, per_flush, messages = (int(v) for v in sys.argv[2:5])
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
if limit:  # 0: no limit (the disk's size is the limit)
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
written, error, closed = 0, "", ""
writer = Rosbag2Writer(sys.argv[1], flush_period_s=3600.0)
writer.add_topic("/t", "std_msgs/msg/String")
try:
    for k in range(messages):
        writer.write("/t", bytes([k % 256]) * 1000, 1000 + k)
        written += 1
        if per_flush and written % per_flush == 0:
            writer.flush()
except (BagError, OSError) as err:
    error = type(err).__name__
try:
    writer.close()
except BagError as err:
    closed = str(err)
print(json.dumps({"written": written, "error": error, "closed": closed}))
"""

# (case, file-size limit in bytes, messages per explicit flush (0: none), messages offered)
CASES = [
    ("a flush fails after several reached the disk", 60_000, 10, 200),
    ("a chunk that fills up fails inside write (no flush)", 1_500_000, 0, 3000),
    ("nothing reached the disk", 2_000, 10, 200),
]


@pytest.mark.parametrize(
    "limit, per_flush, messages", [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_the_bag_is_closed_at_the_last_flush(tmp_path, limit, per_flush, messages):
    folder = tmp_path / "bag"
    done = subprocess.run(
        [sys.executable, "-c", CHILD, str(folder), str(limit), str(per_flush), str(messages)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    assert result["error"] == "BagError" and result["written"] < messages
    assert "File too large; the bag was closed with the" in result["closed"]
    with AnyReader([folder]) as reader:
        got = [(t, bytes(raw)) for _, t, raw in reader.messages()]
    kept = int(result["closed"].split("closed with the ")[1].split()[0])
    assert len(got) == kept <= result["written"]
    assert got == [(1000 + k, bytes([k % 256]) * 1000) for k in range(kept)]  # a prefix
    if per_flush:
        assert kept % per_flush == 0  # whole flushes only
    info = yaml.safe_load((folder / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == kept
    assert (folder / "bag_0.mcap").stat().st_size <= limit


def test_a_full_disk_closes_the_bag_at_the_last_flush(tmp_path):
    """The same on a 64 kB tmpfs (root: a private mount namespace), where metadata.yaml runs out
    of room too."""
    import os
    import shutil

    if os.geteuid() != 0 or shutil.which("unshare") is None:
        pytest.skip("a tmpfs needs root and unshare(1)")
    disk = tmp_path / "disk"
    disk.mkdir()
    script = 'mount -t tmpfs -o size=64k tmpfs "$0"'
    copy = tmp_path / "copy"  # the bag copied out before the mount namespace goes
    runner = f'{sys.executable} -c "$2" "$0/bag" 0 5 1000; cp -r "$0/bag" "$1"'
    done = subprocess.run(
        ["unshare", "-m", "sh", "-c", f"{script} && {runner}", str(disk), str(copy), CHILD],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    assert result["error"] == "BagError" and "No space left on device" in result["closed"]
    kept = int(result["closed"].split("closed with the ")[1].split()[0])
    with AnyReader([copy]) as reader:
        got = [(t, bytes(raw)) for _, t, raw in reader.messages()]
    assert len(got) == kept > 0 and kept % 5 == 0
    assert got == [(1000 + k, bytes([k % 256]) * 1000) for k in range(kept)]
