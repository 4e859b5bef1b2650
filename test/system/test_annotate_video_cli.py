"""``face-filter annotate VIDEO`` as a user runs it, detector included, on a video made here.

The video is made by the detector environment: scikit-image's astronaut photograph, slowly
shifted, for 20 frames, then 5 black frames (no face), 25 fps. Skipped without the detector
environment.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

from face_filter.detector.command import default_detector_python

DETECTOR_PYTHON = default_detector_python()
needs_detector = pytest.mark.skipif(
    not DETECTOR_PYTHON.exists(),
    reason="no detector environment (.venv-detector): run `make detector`",
)
FACE_FRAMES, BLANK_FRAMES = 20, 5

MAKE_VIDEO = textwrap.dedent(
    """
    import sys, cv2, numpy as np, skimage.data
    image = cv2.cvtColor(skimage.data.astronaut(), cv2.COLOR_RGB2BGR)
    out = cv2.VideoWriter(sys.argv[1], cv2.VideoWriter_fourcc(*"mp4v"), 25.0, (512, 512))
    for k in range({face}):
        shift = np.float32([[1, 0, 2 * k], [0, 1, k]])
        out.write(cv2.warpAffine(image, shift, (512, 512)))
    for _ in range({blank}):
        out.write(np.zeros_like(image))
    out.release()
    """
).format(face=FACE_FRAMES, blank=BLANK_FRAMES)


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    folder = tmp_path_factory.mktemp("corpus")
    for name in ("a", "b"):
        subprocess.run(
            [str(DETECTOR_PYTHON), "-c", MAKE_VIDEO, str(folder / f"{name}.mp4")],
            check=True,
            timeout=120,
        )
    return folder


def annotate(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "face_filter.cli", "annotate", *args],
        capture_output=True,
        text=True,
        timeout=900,
    )


@needs_detector
def test_annotate_a_folder_of_videos_in_two_workers(corpus, tmp_path):
    from face_filter.tools.overlay import count_frames

    out = tmp_path / "out"
    result = annotate(str(corpus), "--out", str(out), "--workers", "2")
    assert result.returncode == 0, result.stderr
    assert "annotate: 2 items, 2 ok, 0 failed" in result.stdout
    assert "annotate a: 25/25 frames" in result.stderr  # the item's own progress lines
    for name in ("a", "b"):
        folder = out / name
        summary = json.loads((folder / "summary.json").read_text())
        n = FACE_FRAMES + BLANK_FRAMES
        assert count_frames(corpus / f"{name}.mp4") == n
        assert count_frames(folder / "overlay.mp4") == n == summary["overlay_frames"]
        assert summary["frames"] == n and summary["frames_with_detection"] == FACE_FRAMES
        assert summary["coverage_of_detected_frames"] == 1.0
        (face,) = summary["faces"]
        assert face["frames"] == FACE_FRAMES and face["landmarks"]["jitter_ratio"] < 1.0
        rows = (folder / "labels.csv").read_text().splitlines()[1:]
        assert [int(r.split(",")[0]) for r in rows] == list(range(FACE_FRAMES))
        assert summary["seconds"]["detect"] > 0
    batch = json.loads((out / "batch.json").read_text())
    assert batch["engine"] == "pool" and batch["ok"] == 2


def _children(pid: int) -> list[int]:
    from pathlib import Path

    found = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        found += [int(c) for c in (task / "children").read_text().split()]
    return found


@needs_detector
def test_a_killed_annotate_leaves_no_detector_running(corpus, tmp_path):
    """SIGKILL annotate as soon as its face mesh child starts: the child must end too, before it
    finishes the video (it writes its detections, DIR/0.npz, only when the video is done)."""
    import os
    import signal
    import time

    work = tmp_path / "tmp"
    work.mkdir()
    parent = subprocess.Popen(
        [sys.executable, "-m", "face_filter.cli", "annotate", str(corpus / "a.mp4")]
        + ["--out", str(tmp_path / "out"), "--workers", "1"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, "TMPDIR": str(work)},
    )
    deadline, child = time.monotonic() + 120, None
    while child is None and time.monotonic() < deadline and parent.poll() is None:
        kids = _children(parent.pid)
        child = kids[0] if kids else None
        time.sleep(0.01)
    assert child is not None, "the detector child never started"
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait()
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and _running(child):
        time.sleep(0.1)
    assert not _running(child), "the detector outlived annotate"
    assert not list(work.rglob("0.npz")), "the detector ran to the end of the video"
    assert not (tmp_path / "out" / "a").exists()  # nothing half-written in place


def _running(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/status") as status:
            return "State:\tZ" not in status.read()
    except FileNotFoundError:
        return False
