"""The degraded astronaut (issue #23, item 8): real-sized noise, and the default filter on it.

The detector environment renders the astronaut sequence turned and damaged as a low-light webcam
would (``face_filter.detector.astronaut --degrade``, 180 frames: the part before the face leaves
the image), the main environment replays it through the default filter (``replay --filter ukf``,
profile ``auto`` -> ``real_faces``) and scores both against the known motion with the bench's
own functions (``bench.real_video.astronaut_degraded``). Skipped without the detector
environment.
"""

from __future__ import annotations

import subprocess

import numpy as np
import pytest

from bench.real_video.astronaut_degraded import (
    decompose,
    ensemble_decompose,
    filter_estimates,
    score,
)
from face_filter.detector.command import default_detector_python

DETECTOR_PYTHON = default_detector_python()

pytestmark = pytest.mark.skipif(
    not DETECTOR_PYTHON.exists(),
    reason="no detector environment (.venv-detector): run `make detector`",
)

FRAMES = 180
# MediaPipe's 2D white noise on the three shared real clips, σ̂ = 1.4826 MAD(Δ²u)/√6, px
# (docs/results/REAL_VIDEO.md, "Head pose on real faces")
REAL_WHITE_PX = (0.34, 1.23)


def render(work, seed: int):
    """The degraded sequence's detections (sensor noise ``seed``) through the default filter:
    (truth, scored frames, {name: estimate})."""
    npz = work / f"degraded_{seed}.npz"
    command = [str(DETECTOR_PYTHON), "-m", "face_filter.detector.astronaut", "--out", str(npz)]
    subprocess.run(
        [*command, "--frames", str(FRAMES), "--degrade", "--seed", str(seed)],
        check=True,
        timeout=900,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    (work / str(seed)).mkdir()
    return filter_estimates(npz, {"default": ("ukf", {})}, work / str(seed))


@pytest.fixture(scope="module")
def renders(tmp_path_factory):
    work = tmp_path_factory.mktemp("astronaut_degraded")
    return [render(work, seed) for seed in (23, 24)]


@pytest.fixture(scope="module")
def scored(renders):
    """{name: score} of the detector and the default filter, and the scored errors."""
    truth, frames, estimates = renders[0]
    rows = {name: score(estimate, truth, frames) for name, estimate in estimates.items()}
    errors = {name: (estimate - truth)[frames] for name, estimate in estimates.items()}
    return rows, errors, frames


def test_every_frame_is_scored(scored):
    _, _, frames = scored
    # the face stays in view for the first 180 frames; the detector and the filter answer each
    assert frames.sum() == FRAMES


def test_the_detector_noise_is_real_sized(scored):
    rows, _, _ = scored
    low, high = REAL_WHITE_PX
    assert low <= rows["detector (raw)"]["white_px"] <= high
    assert low <= rows["detector (raw)"]["white_raw_px"] <= high


def test_mse_is_bias_squared_plus_variance(scored):
    rows, errors, _ = scored
    for name, r in rows.items():
        # three float64 means of ~2e4 terms of O(1) px²: rounding ~1e-12 relative
        assert r["mse_px2"] == pytest.approx(r["bias2_px2"] + r["variance_px2"], rel=1e-9), name
        assert r["variance_px2"] > 0 and r["bias2_px2"] > 0
        # the variance part is the per-coordinate variance over time, summed over u, v
        variance = float(np.mean(np.sum(errors[name].var(axis=0), axis=-1)))
        assert r["variance_px2"] == pytest.approx(variance, rel=1e-9)
    shifted = decompose(errors["detector (raw)"] + np.array([3.0, -4.0]))
    # a constant offset only moves bias²
    assert shifted["variance_px2"] == pytest.approx(rows["detector (raw)"]["variance_px2"])


def test_default_filter_is_not_worse_in_mse_and_takes_white_noise(scored):
    rows, _, _ = scored
    raw, default = rows["detector (raw)"], rows["default"]
    assert default["mse_px2"] <= raw["mse_px2"]
    assert default["white_px"] < raw["white_px"]


def test_the_renders_split_the_error_into_pose_dependent_bias_and_noise(renders):
    (truth, frames, first), (truth2, frames2, second) = renders
    assert np.array_equal(truth, truth2)  # one motion, two noises
    both = frames & frames2
    split = {
        name: ensemble_decompose(np.stack([(e[name] - truth)[both] for e in (first, second)]))
        for name in first
    }
    for name, r in split.items():
        # two float64 means of ~4e4 O(1) terms: rounding ~1e-12 relative
        assert r["ens_mse_px2"] == pytest.approx(r["ens_bias2_px2"] + r["ens_variance_px2"])
    raw, default = split["detector (raw)"], split["default"]
    # the camera's noise varies between the renders, the detector's answer to the frames'
    # geometry does not: both are there, and the filter takes some of the first only
    assert raw["ens_variance_px2"] > 0 and raw["ens_bias2_pose_px2"] > 0
    assert default["ens_variance_px2"] < raw["ens_variance_px2"]
