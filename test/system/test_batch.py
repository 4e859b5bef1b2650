"""Batch `face-filter annotate` / `analyze` over many inputs: serial, spawned pool and a Dask
LocalCluster give the single-input command's outputs, failures are reported and isolated."""

from __future__ import annotations

import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from face_filter.cli import main
from face_filter.data.sequence import ground_truth_m, open_database
from face_filter.data.synthetic import generate_database
from face_filter.data.upna import sequence_path
from face_filter.io.bag import Rosbag2Writer
from face_filter.io.pointcloud import landmarks_to_cloud
from face_filter.tools import batch

CLOUD = "sensor_msgs/msg/PointCloud2"
FRAME_NS = 33_333_333
T0_NS = 1_700_000_000_000_000_000


def _tree(folder: Path) -> dict[str, bytes]:
    """Every file below ``folder`` by relative path, with its bytes."""
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _hidden(folder: Path) -> list[str]:
    """Leftover partial or temporary entries of a batch output folder."""
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def _dataset(path: Path, seed: int, users: int = 1) -> Path:
    return generate_database(path, users=users, videos=1, frames=30, seed=seed)


def _bag(folder: Path, video: int, frames: int = 8) -> Path:
    """A rosbag2 folder: the embedded database's ground truth of user 1 / ``video`` and a
    measurement 1 mm noisier, ``frames`` frames."""
    truth = ground_truth_m(open_database(), 1, video)[:frames]
    measured = truth + np.random.default_rng(video).normal(0.0, 0.001, truth.shape)
    with Rosbag2Writer(folder) as writer:
        for topic in ("/landmarks/ground_truth", "/landmarks/measured"):
            writer.add_topic(topic, CLOUD)
        for k in range(frames):
            stamp = T0_NS + k * FRAME_NS
            for topic, points in (
                ("/landmarks/ground_truth", truth),
                ("/landmarks/measured", measured),
            ):
                cloud = landmarks_to_cloud(points[k], stamp, "cam")
                writer.write(topic, serialize_message(cloud), stamp)
    return folder


def _stderr_lines(capsys) -> list[str]:
    return [line for line in capsys.readouterr().err.splitlines() if line.strip()]


def test_annotate_serial_pool_and_local_cluster_write_the_single_input_outputs(tmp_path, capsys):
    corpus = tmp_path / "corpus"
    datasets = [_dataset(corpus / "site_a" / "d1", 1), _dataset(corpus / "site_b" / "d1", 2)]
    loose = _dataset(tmp_path / "loose", 3)
    expected = {}
    for name, root in zip(("d1", "d1-2", "loose"), (*datasets, loose)):
        assert (
            main(["annotate", "--dataset", str(root), "--out", str(tmp_path / "one" / name)]) == 0
        )
        expected[name] = _tree(tmp_path / "one" / name)
    capsys.readouterr()
    runs = {
        "serial": ["--workers", "1"],
        "pool": ["--workers", "2"],
        "dask": ["--workers", "2", "--scheduler", "local"],
    }
    for engine, options in runs.items():
        out = tmp_path / engine
        assert main(["annotate", str(corpus), str(loose), "--out", str(out), *options]) == 0
        summary = json.loads((out / "batch.json").read_text())
        assert summary["engine"] == engine
        assert [(i["name"], i["status"]) for i in summary["items"]] == [
            ("d1", "ok"),
            ("d1-2", "ok"),
            ("loose", "ok"),
        ]
        assert [i["input"] for i in summary["items"]] == [str(p) for p in (*datasets, loose)]
        assert all(
            i["output"] == str(out / i["name"]) and i["seconds"] > 0 for i in summary["items"]
        )
        for name, files in expected.items():
            assert _tree(out / name) == files, (engine, name)
        assert _hidden(out) == []
        lines = _stderr_lines(capsys)
        assert len(lines) == 3 and all(" ok (" in line for line in lines), lines


def test_a_failing_item_is_reported_and_leaves_the_others_and_earlier_outputs(tmp_path, capsys):
    good = _dataset(tmp_path / "in" / "good", 1)
    bad = _dataset(tmp_path / "in" / "bad", 2, users=2)
    out = tmp_path / "out"
    assert main(["annotate", str(tmp_path / "in"), "--out", str(out), "--workers", "1"]) == 0
    before = _tree(out / "bad")
    capsys.readouterr()
    # user 1 is written before user 2's missing file is found: the item fails half-way
    sequence_path(bad, 2, 1, "groundtruth3D").unlink()
    assert main(["annotate", str(tmp_path / "in"), "--out", str(out), "--workers", "2"]) == 1
    errors = [line for line in _stderr_lines(capsys) if "error" in line]
    assert len(errors) == 1 and errors[0].startswith(f"face-filter annotate: error: {bad}: ")
    assert "groundtruth3D" in errors[0]
    summary = json.loads((out / "batch.json").read_text())
    assert (summary["ok"], summary["failed"]) == (1, 1)
    status = {i["name"]: i for i in summary["items"]}
    assert status["good"]["status"] == "ok" and status["bad"]["status"] == "failed"
    assert status["bad"]["output"] is None and "groundtruth3D" in status["bad"]["error"]
    assert _tree(out / "bad") == before  # the earlier complete output, not a half-written one
    assert json.loads((out / "good" / "summary.json").read_text())["videos"]
    assert _hidden(out) == []
    assert good.is_dir()


def test_analyze_batch_in_a_pool_matches_single_runs_and_isolates_a_broken_bag(tmp_path, capsys):
    corpus = tmp_path / "corpus"
    _bag(corpus / "day1" / "take", 1)
    (corpus / "day2" / "broken").mkdir(parents=True)
    (corpus / "day2" / "broken" / "metadata.yaml").write_text("not: [rosbag2\n")
    loose = tmp_path / "loose.mcap"
    shutil.copyfile(_bag(tmp_path / "src", 3) / "src_0.mcap", loose)
    out = tmp_path / "out"
    args = ["--landmarks", "1", "--workers", "2"]
    assert main(["analyze", str(corpus), str(loose), "--out", str(out), *args]) == 1
    errors = [line for line in _stderr_lines(capsys) if "error" in line]
    broken = corpus / "day2" / "broken"
    assert len(errors) == 1 and errors[0].startswith(f"face-filter analyze: error: {broken}: ")
    summary = json.loads((out / "batch.json").read_text())
    assert (summary["engine"], summary["ok"], summary["failed"]) == ("pool", 2, 1)
    assert [(i["name"], i["status"]) for i in summary["items"]] == [
        ("take", "ok"),
        ("broken", "failed"),
        ("loose", "ok"),
    ]
    assert not (out / "broken").exists() and _hidden(out) == []
    assert main(["analyze", str(loose), "--out", str(tmp_path / "one"), "--landmarks", "1"]) == 0
    assert _tree(out / "loose") == _tree(tmp_path / "one")
    scored = json.loads((out / "take" / "summary.json").read_text())["topics"]
    assert scored["/landmarks/measured"]["frames_matched"] == 8
    assert 0.5 < scored["/landmarks/measured"]["mean_mse_mm2"] < 2.0


@pytest.mark.parametrize(
    "options, message",
    [
        (["--workers", "0"], "--workers must be a whole number >= 1, got 0"),
        (["--scheduler", "nonsense://x"], "--scheduler nonsense://x: "),
        (["--scheduler", "tcp://127.0.0.1:9"], "--scheduler tcp://127.0.0.1:9: "),
        (["--scheduler", "127.0.0.1:notaport"], "--scheduler 127.0.0.1:notaport: "),
    ],
)
def test_bad_workers_or_scheduler_is_one_line_naming_the_option(
    tmp_path, capsys, monkeypatch, options, message
):
    monkeypatch.setattr(batch, "CONNECT_TIMEOUT_S", 0.5)
    first, second = _dataset(tmp_path / "a", 1), _dataset(tmp_path / "b", 2)
    out = tmp_path / "out"
    assert main(["annotate", str(first), str(second), "--out", str(out), *options]) == 2
    lines = _stderr_lines(capsys)
    assert len(lines) == 1 and lines[0].startswith("face-filter annotate: error: "), lines
    assert message in lines[0]
    assert not out.exists()


def test_progress_bar_keeps_the_failure_line():
    stream = io.StringIO()
    progress = batch.Progress("analyze", 2, stream=stream, bar=True)
    progress.finished("a", "in/a", {"status": "ok", "seconds": 0.1, "warnings": []})
    failed = {"status": "failed", "seconds": 0.1, "warnings": ["cut"], "error": "no such bag"}
    progress.finished("b", "in/b", failed)
    progress.close()
    lines = stream.getvalue().splitlines()
    assert "face-filter analyze: warning: b: cut" in lines
    assert "face-filter analyze: error: in/b: no such bag" in lines
    assert progress.bar.n == 2 and "2/2" in lines[-1]


def test_inputs_expand_to_unique_items_without_hidden_folders_or_the_output(tmp_path):
    corpus = tmp_path / "corpus"
    first = _dataset(corpus / "x" / "run", 1)
    second = _dataset(corpus / "y" / "run", 2)
    _dataset(corpus / ".trash" / "run", 3)
    _dataset(corpus / "labels" / "old", 4)  # the --out folder of an earlier batch
    (corpus / "notes").mkdir()
    items = batch.expand_inputs("annotate", [corpus, first], exclude=corpus / "labels")
    assert items == [first, second]
    assert batch.item_names(items + [tmp_path / "batch.json", tmp_path / "run.mcap"]) == [
        "run",
        "run-2",
        "batch.json-2",
        "run-3",
    ]
    with pytest.raises(ValueError, match="no such input"):
        batch.expand_inputs("annotate", [tmp_path / "missing"])
    with pytest.raises(ValueError, match="no video, bag or UPNA-layout dataset"):
        batch.expand_inputs("annotate", [corpus / "notes"])
    with pytest.raises(ValueError, match="no bag"):
        batch.expand_inputs("analyze", [corpus])
