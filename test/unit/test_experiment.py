"""The offline experiments: deterministic returns the measurement, outputs follow docs/DESIGN.md ›
Files, written whole or not at all, as strict JSON, with progress per video."""

import csv
import json
import re

import numerics
import numpy as np
import pytest

from face_filter.cli import main
from face_filter.core.metrics import mse_mm2
from face_filter.core.tracker import frame_stamps_ns
from face_filter.data.sequence import ground_truth_m, open_database
from face_filter.data.synthetic import generate_database
from face_filter.research.paper import default_case_setup, run_experiment, run_filter_sequence


@pytest.fixture(scope="module")
def small_db(tmp_path_factory):
    root = generate_database(
        tmp_path_factory.mktemp("db") / "upna", users=2, videos=12, frames=40, seed=3
    )
    return open_database(root)


@pytest.mark.parametrize("implementation", ["fast", "reference"])
@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_deterministic_case_returns_the_measurement(small_db, kind, implementation):
    """R = 0 with Q = σ_w² I > 0 gives K = I: the estimate is the exact measurement."""
    truth = ground_truth_m(small_db, 1, 4)[:, :10]  # 10 landmarks keep the reference quick
    setup = default_case_setup("deterministic")
    estimates = run_filter_sequence(
        kind,
        setup.filter_config,
        truth,
        frame_stamps_ns(len(truth), 30.0),
        implementation=implementation,
    )
    np.testing.assert_allclose(estimates, truth, rtol=1e-13, atol=0)
    assert mse_mm2(estimates, truth).max() < 1e-20


def test_deterministic_update_drives_P_to_zero():
    """Why a literal Q = R = 0 is singular: with R = 0 the update leaves P = 0 exactly."""
    from face_filter.core.filters import make_filter

    filt = make_filter("ekf", default_case_setup("deterministic").filter_config, 3)
    filt.initialize(np.full((3, 3), 0.5))
    filt.predict(1 / 30)
    filt.update(np.full((3, 3), 0.501))
    assert np.max(np.abs(filt.P)) < 1e-22


def test_stochastic_filters_agree_and_beat_raw_on_slow_frames(small_db):
    setup = default_case_setup("stochastic")
    result = run_experiment(setup, small_db, [1], [1, 7], realizations=4, seed=0)
    for video in (1, 7):
        ekf, ukf, raw = (result.frame_mse[(n, 1, video)] for n in ("ekf", "ukf", "raw"))
        # equal on this linear model up to the UKF's cancellation, 1/α² of the digits, twice
        # (MSE is quadratic in the estimate's error): numerics.ukf_relative_rounding
        alpha = setup.filter_config.alpha
        np.testing.assert_allclose(ukf, ekf, rtol=2 * numerics.ukf_relative_rounding(alpha))
        assert 0.5 < raw.mean() < 1.6  # σ_m = 1 mm: raw MSE ≈ 1 mm²
    first = result.frame_mse[("ekf", 1, 1)]
    assert first[0] == pytest.approx(
        result.frame_mse[("raw", 1, 1)][0]
    )  # first frame is the measurement
    assert result.realization_mse[("ekf", 1, 1)].shape == (4,)


def test_snapshot_mode_keeps_one_frame_per_video(small_db, tmp_path):
    out = tmp_path / "snap"
    assert (
        main(
            [
                "experiment",
                "--case",
                "deterministic",
                "--dataset",
                str(small_db.root),
                "--users",
                "1",
                "--realizations",
                "1",
                "--frames",
                "snapshot",
                "--no-figures",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    with open(out / "mse.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3 * 12 and {r["frame"] for r in rows} == {"39"}


def test_bad_dataset_is_a_clear_error(tmp_path, capsys):
    code = main(
        [
            "experiment",
            "--case",
            "stochastic",
            "--dataset",
            str(tmp_path / "missing"),
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 2
    assert "error" in capsys.readouterr().err


def test_parse_range():
    from face_filter.cli_args import parse_range

    assert parse_range("1-3,5") == [1, 2, 3, 5]


def test_parallel_users_give_the_same_result(small_db):
    setup = default_case_setup("stochastic")
    serial = run_experiment(setup, small_db, [1, 2], [1], realizations=2, seed=5)
    parallel = run_experiment(setup, small_db, [1, 2], [1], realizations=2, seed=5, workers=2)
    assert serial.frame_mse.keys() == parallel.frame_mse.keys()
    for key, mse in serial.frame_mse.items():
        np.testing.assert_array_equal(parallel.frame_mse[key], mse)


def _stochastic_argv(db, out, *extra):
    return [
        "experiment",
        "--case",
        "stochastic",
        "--dataset",
        str(db.root),
        "--users",
        "1",
        "--videos",
        "1,2",
        "--workers",
        "1",
        "--out",
        str(out),
        *extra,
    ]


def _tree(root):
    return {
        str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns, p.read_bytes())
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def test_a_failed_write_leaves_the_earlier_outputs_whole(small_db, tmp_path, monkeypatch):
    """The figures fail after mse.csv and summary.json are written: OUT keeps the earlier run."""
    import face_filter.research.figures as figures
    from face_filter.research.paper import write_outputs

    out = tmp_path / "out"
    assert main(_stochastic_argv(small_db, out, "--realizations", "2", "--no-figures")) == 0
    before = _tree(out)
    result = run_experiment(default_case_setup("stochastic"), small_db, [1], [3], 2, seed=1)

    def broken(*args, **kwargs):
        raise RuntimeError("figure failed")

    monkeypatch.setattr(figures, "plot_landmark_tracks", broken)
    with pytest.raises(RuntimeError, match="figure failed"):
        write_outputs(result, out)
    assert _tree(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no staging folder left


def test_a_new_run_replaces_the_outputs_and_the_figures_folder_whole(small_db, tmp_path):
    out = tmp_path / "out"
    (out / "figures").mkdir(parents=True)
    (out / "figures" / "mse_users_1-8.png").write_bytes(b"stale figure of an older run")
    (out / "notes.txt").write_text("mine\n")
    assert main(_stochastic_argv(small_db, out, "--realizations", "2")) == 0
    assert sorted(p.name for p in (out / "figures").iterdir()) == [
        "landmarks_user_1.png",
        "mse_users_1-1.png",
    ]
    assert (out / "notes.txt").read_text() == "mine\n"  # not an output: left alone
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_no_figures_writes_the_tables_and_removes_an_earlier_runs_figures(
    small_db, tmp_path, capsys
):
    out = tmp_path / "out"
    (out / "figures").mkdir(parents=True)
    (out / "figures" / "mse_users_1-1.png").write_bytes(b"figure of an older run")
    assert main(_stochastic_argv(small_db, out, "--realizations", "1", "--no-figures")) == 0
    assert sorted(p.name for p in out.iterdir()) == ["mse.csv", "summary.json"]
    assert (
        capsys.readouterr().out.splitlines()[-1]
        == f"wrote {out / 'mse.csv'}, {out / 'summary.json'}"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_one_realization_gives_strict_json_with_null_interval(small_db, tmp_path):
    out = tmp_path / "out"
    assert main(_stochastic_argv(small_db, out, "--realizations", "1", "--no-figures")) == 0

    def no_constants(name):
        raise AssertionError(f"summary.json holds {name}")

    summary = json.loads((out / "summary.json").read_text(), parse_constant=no_constants)
    assert summary["realizations"] == 1
    for stats in summary["filters"].values():
        assert stats["ci95_half_width_mm2"] is None  # one realization: no interval
        assert stats["mean_mse_mm2"] > 0


def test_progress_is_one_line_per_video_when_stderr_is_not_a_terminal(small_db, tmp_path, capsys):
    argv = _stochastic_argv(small_db, tmp_path / "out", "--realizations", "1", "--no-figures")
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "\r" not in err
    # two videos of one user: one task, so one line when it finishes
    assert len(err.splitlines()) == 1
    assert re.fullmatch(r"face-filter experiment stochastic: 2/2 videos \(100 %\), \d+ s\n", err)


def test_mse_figure_grid_is_sized_to_the_users(small_db, tmp_path):
    """One user: a single panel (495 × 360 px at 90 dpi), not a 2×2 grid three quarters blank."""
    import struct

    out = tmp_path / "out"
    assert main(_stochastic_argv(small_db, out, "--realizations", "1")) == 0
    header = (out / "figures" / "mse_users_1-1.png").read_bytes()[16:24]
    assert struct.unpack(">II", header) == (495, 360)


@pytest.mark.parametrize(
    "text, message",
    [
        ("a-b", "expected 1-based numbers like 1-8 or 1,3,5, got 'a-b'"),
        ("0-3", "expected 1-based numbers like 1-8 or 1,3,5, got '0-3'"),
        ("", "expected 1-based numbers like 1-8 or 1,3,5, got ''"),
        ("5-3", "expected 1-based numbers like 1-8 or 1,3,5, got '5-3'"),
        # refused before the list is built: it was a MemoryError
        ("1-1000000000", "expected numbers up to 100000, got '1-1000000000'"),
        ("2,100001", "expected numbers up to 100000, got '2,100001'"),
    ],
)
def test_parse_range_rejects_with_the_text_as_typed(text, message):
    import argparse

    from face_filter.cli_args import parse_range

    with pytest.raises(argparse.ArgumentTypeError) as err:
        parse_range(text)
    assert str(err.value) == message


def test_snapshot_frame_range_is_checked_before_the_run(small_db):
    from face_filter.research.paper import check_snapshot_frame

    check_snapshot_frame(small_db, [1], [1], 39)
    check_snapshot_frame(small_db, [1], [1], -40)
    for frame in (40, -41):
        with pytest.raises(
            ValueError, match=r"--snapshot-frame .* has 40 frames, so use -40\.\.39"
        ):
            check_snapshot_frame(small_db, [1], [1], frame)


def test_paper_frame_readings_select_their_frames():
    from face_filter.research.paper import frame_indices

    assert frame_indices("first12", 300).tolist() == list(range(1, 13))
    spread = frame_indices("spread12", 300)
    assert spread.tolist() == [12, 37, 62, 87, 112, 137, 162, 187, 212, 237, 262, 287]
    assert frame_indices("snapshot", 300, -1).tolist() == [299]
    assert len(frame_indices("all", 300)) == 300


@pytest.mark.parametrize("mode", ["first12", "spread12"])
def test_twelve_frame_modes_write_twelve_frames_per_video(small_db, tmp_path, mode):
    out = tmp_path / mode
    figures = ["--no-figures"] if mode == "first12" else []
    argv = _stochastic_argv(small_db, out, "--realizations", "2", "--frames", mode, *figures)
    assert main(argv) == 0
    with open(out / "mse.csv") as f:
        rows = list(csv.DictReader(f))
    frames = sorted({int(r["frame"]) for r in rows})
    expected = [1, 5, 8, 11, 15, 18, 21, 25, 28, 31, 35, 38]  # ⌊(j + ½)·40/12⌋
    assert frames == (expected if mode == "spread12" else list(range(1, 13)))
    assert len(rows) == 3 * 2 * 12  # raw, ekf, ukf × 2 videos × 12 frames
    summary = json.loads((out / "summary.json").read_text())
    ekf = [float(r["mse_mm2"]) for r in rows if r["filter"] == "ekf"]
    assert summary["frames_mode"] == mode
    assert summary["filters"]["ekf"]["mean_mse_mm2"] == pytest.approx(np.mean(ekf), rel=1e-9)
    assert (out / "figures" / "mse_users_1-1.png").is_file() == (mode == "spread12")


def test_twelve_frame_modes_need_long_enough_videos():
    from face_filter.research.paper import snapshot_range_error

    assert snapshot_range_error({(1, 1): 13}, -1, "first12") is None
    assert "at least 13 frames" in snapshot_range_error({(1, 1): 12}, -1, "first12")
    assert snapshot_range_error({(1, 1): 12}, -1, "spread12") is None
    assert "(user 2, video 3) has 11" in snapshot_range_error({(2, 3): 11}, -1, "spread12")
