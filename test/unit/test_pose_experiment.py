"""The pose experiments: files and schema of `face-filter experiment --case pose3d|pose2d`, paired
noise across frame rates, the estimated-model gauge, and errors that scale with the noise."""

import numpy as np
import pytest

from face_filter.cli import main
from face_filter.data.sequence import open_database
from face_filter.data.synthetic import generate_database
from face_filter.research.pose import default_pose_setup, run_pose_experiment


@pytest.fixture(scope="module")
def tiny_db(tmp_path_factory):
    return open_database(
        generate_database(tmp_path_factory.mktemp("db") / "upna", users=1, videos=2, frames=40)
    )


def test_frame_rates_share_the_noise_draws(tiny_db):
    """10 fps keeps frames 0, 3, 6, …: its per-frame baseline is the 30 fps one on those frames."""
    setup = default_pose_setup("pose3d", sweep_fps=(30.0, 10.0), sweep_noise_std=(1.0,))
    result = run_pose_experiment(setup, tiny_db, [1], [1], realizations=2, seed=0)
    full, sub = result.points[(30.0, 1.0)], result.points[(10.0, 1.0)]
    np.testing.assert_array_equal(sub.frames[(1, 1)], np.arange(0, 40, 3))
    np.testing.assert_array_equal(
        sub.rot_err_deg[("kabsch", 1, 1)], full.rot_err_deg[("kabsch", 1, 1)][:, ::3]
    )
    assert sub.rot_err_deg[("ekf", 1, 1)].shape == (2, 14)


@pytest.mark.parametrize("case", ["pose3d", "pose2d"])
def test_estimated_model_gauge_gives_zero_error_without_noise(tiny_db, case):
    """A model estimated from exact landmarks sits in another frame; mapped back by the Kabsch
    gauge, the per-frame pose errors vanish (pose2d's enrollment is noisy 3D, so only its own frame
    counts)."""
    setup = default_pose_setup(
        case, sweep_fps=(30.0,), sweep_noise_std=(), noise_std=1e-9, face_model="estimated"
    )
    result = run_pose_experiment(setup, tiny_db, [1], [1], realizations=1, seed=0, filters=())
    baseline = "kabsch" if case == "pose3d" else "pnp"
    rot = result.primary.rot_err_deg[(baseline, 1, 1)]
    if case == "pose3d":
        assert rot.max() < 1e-6
    else:  # model error only: ≈ 1 mm / face size
        assert 0.0 < np.median(rot) < 0.5


def test_bad_sweep_is_a_clear_error(tiny_db, tmp_path, capsys):
    code = main(
        [
            "experiment",
            "--case",
            "pose3d",
            "--dataset",
            str(tiny_db.root),
            "--sweep-fps",
            "7",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 2 and "does not divide" in capsys.readouterr().err


def test_ukf_minus_ekf_percentage_has_the_sign_of_the_difference(tiny_db):
    from face_filter.research.pose_outputs import format_pose_table, summarize_pose, ukf_minus_ekf

    setup = default_pose_setup("pose3d", sweep_fps=(30.0,), sweep_noise_std=(2.0,), noise_std=2.0)
    result = run_pose_experiment(setup, tiny_db, [1], [1, 2], realizations=2, seed=0)
    for metric in ("rot_err_deg", "trans_err_mm"):
        gap = ukf_minus_ekf(result.primary, metric)
        assert gap["mean_difference"] != 0.0
        assert np.sign(gap["relative_difference_percent"]) == np.sign(gap["mean_difference"])
    line = next(
        x for x in format_pose_table(summarize_pose(result)).splitlines() if "UKF−EKF" in x
    )
    difference, percent = line.split("rotation ")[1].split(" ")[0], line.split("(")[1][0]
    assert difference[0] == percent  # both + or both -


@pytest.mark.parametrize("sweep", [(-1.0,), (0.0, 1.0)])
def test_non_positive_noise_is_an_error_naming_the_option(sweep):
    with pytest.raises(ValueError, match="--noise-std and --sweep-noise-std must be > 0 mm"):
        default_pose_setup("pose3d", sweep_noise_std=sweep)
