"""filter_node with filter_type hybrid / one_euro and the gating, Huber and adaptive parameters.

The oracle is the core object itself (HybridFilter, OneEuroLandmarks, RobustFilter), built here
directly, not through make_tracker, and fed the same float32 measurements: the node must publish
exactly its positions and variances as float32 (docs/results/ROBUSTNESS.md › In the node).
"""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from test_node_filter import Harness, N, assert_one_line_startup_error, stamp

from face_filter.core.filters import make_filter
from face_filter.core.filters.hybrid import HybridFilter
from face_filter.core.filters.models import FilterConfig
from face_filter.core.filters.one_euro import OneEuroConfig, OneEuroLandmarks
from face_filter.core.robust.robust_filter import (
    RobustFilter,
    RobustOptions,
    sigmas_to_probability,
)
from face_filter.core.tracker import LandmarkTracker

OUTLIER_FRAME, OUTLIER_LANDMARK, OUTLIER_M = 12, 5, 0.02
TUNED_ONE_EURO = {
    "one_euro__min_cutoff": 0.5,
    "one_euro__beta": 60.0,
    "one_euro__d_cutoff": 1.0,
    "one_euro__scale_by_face_size": True,
}  # docs/results/ROBUSTNESS.md's tuning
CV = FilterConfig(model="constant_velocity", acceleration_noise_std=0.25)


def truth(k: int) -> np.ndarray:
    """A face 0.5 m away moving 3 mm/frame in x (m)."""
    base = np.random.default_rng(1234).normal(scale=0.05, size=(N, 3)) + [0.0, 0.0, 0.5]
    return base + [0.003 * k, 0.0, 0.0]


def measured(k: int) -> np.ndarray:
    """truth + N(0, (1 mm)²), a 20 mm spike on one landmark at OUTLIER_FRAME, landmark 9 hidden
    in frames 6–8; float32-exact (m)."""
    z = truth(k) + np.random.default_rng(k).normal(scale=0.001, size=(N, 3))
    if k == OUTLIER_FRAME:
        z[OUTLIER_LANDMARK] += OUTLIER_M
    if 6 <= k <= 8:
        z[9] = np.nan
    return z.astype(np.float32).astype(float)


def offline_outputs(landmark_filter, n_frames: int) -> list[np.ndarray]:
    """(N, 6) float32 positions and variances of the core object driven by a LandmarkTracker."""
    tracker = LandmarkTracker(landmark_filter)
    outputs = []
    for k in range(n_frames):
        tracker.process(measured(k), stamp(k))
        outputs.append(
            np.hstack([landmark_filter.positions, landmark_filter.position_variances]).astype(
                np.float32
            )
        )
    return outputs


def node_outputs(h: Harness, n_frames: int) -> list[np.ndarray]:
    for k in range(n_frames):
        h.send_points(measured(k), stamp(k))
    return [h.output(k) for k in range(n_frames)]


@pytest.fixture
def harness(ros_context):
    return lambda preset=None, **params: Harness(ros_context, preset, **params)


CASES = {
    "hybrid": ({"filter_type": "hybrid"}, lambda: HybridFilter(FilterConfig(), N)),
    "hybrid_band": (
        {
            "filter_type": "hybrid",
            "hybrid__switch_to_ekf_nis": 1.2,
            "hybrid__switch_to_ukf_nis": 0.9,
        },
        lambda: HybridFilter(FilterConfig(), N, switch_to_ekf_nis=1.2, switch_to_ukf_nis=0.9),
    ),
    "one_euro": (
        {"filter_type": "one_euro", **TUNED_ONE_EURO},
        lambda: OneEuroLandmarks(OneEuroConfig(0.5, 60.0, 1.0, True), N),
    ),
    "gated_hybrid_cv": (
        {
            "filter_type": "hybrid",
            "model": "constant_velocity",
            "acceleration_noise_std": 0.25,
            "gating__probability": 0.9999,
            "robust__huber_k": 1.5,
        },
        lambda: RobustFilter(
            HybridFilter(CV, N), RobustOptions(gate_probability=0.9999, huber_k=1.5)
        ),
    ),
    "ekf_sigmas": (
        {"filter_type": "ekf", "gating__sigmas": 3.0},
        lambda: RobustFilter(
            make_filter("ekf", FilterConfig(), N),
            RobustOptions(gate_probability=sigmas_to_probability(3.0)),
        ),
    ),
    "adaptive_ukf": (
        {"filter_type": "ukf", "adaptive__forgetting": 0.02},
        lambda: RobustFilter(
            make_filter("ukf", FilterConfig(), N), RobustOptions(adaptive_forgetting=0.02)
        ),
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_node_equals_the_core_object(harness, case):
    params, build = CASES[case]
    n_frames = 20
    h = harness(None, **params)
    expected = offline_outputs(build(), n_frames)
    got = node_outputs(h, n_frames)
    for k in range(n_frames):
        np.testing.assert_array_equal(got[k], expected[k], err_msg=f"frame {k}")
    plain = offline_outputs(make_filter("ekf", FilterConfig(), N), n_frames)
    if case not in (
        "hybrid",
        "hybrid_band",
    ):  # the plain hybrid *is* the EKF to float32 (ROBUSTNESS.md)
        assert not np.array_equal(
            got[-1][:, :3], plain[-1][:, :3]
        )  # not the default EKF in disguise
    diagnostics = h.wait_diagnostics(received=n_frames)
    assert diagnostics["filter_type"] == params["filter_type"]
    if "gated" in case or "sigmas" in case:
        assert int(diagnostics["gated_landmarks"]) >= 1
    if params["filter_type"] == "hybrid":
        core = build()
        offline_outputs(core, n_frames)
        core = core.inner if isinstance(core, RobustFilter) else core
        assert diagnostics["hybrid_ukf_steps"] == str(core.ukf_steps)
        assert diagnostics["hybrid_switches"] == str(core.switches)
        assert float(diagnostics["hybrid_ukf_fraction"]) == pytest.approx(
            core.ukf_steps / (n_frames - 1)
        )
        # the band reached the core: UKF steps / switches of 19 updates, default band vs (1.2, 0.9)
        assert (core.ukf_steps, core.switches) == {
            "hybrid": (17, 2),
            "hybrid_band": (2, 1),
            "gated_hybrid_cv": (19, 0),
        }[case]
    if params["filter_type"] == "one_euro":
        assert np.isnan(got[-1][:, 3:]).all()  # no covariance: NaN var_*


def test_gated_node_rejects_an_injected_outlier(harness):
    """One 20 mm spike (constant velocity, sigma_a 0.25 m/s²): the gated node's estimate of that
    landmark stays within 2 mm of the truth (measured 0.98 mm), the ungated node's jumps by more
    than 10 mm (21.6 mm); both live, same messages."""
    n_frames = OUTLIER_FRAME + 1
    cv = {"model": "constant_velocity", "acceleration_noise_std": 0.25}
    gated = harness(None, filter_type="ekf", gating__probability=0.9999, **cv)
    true_position = truth(OUTLIER_FRAME)[OUTLIER_LANDMARK]
    gated_error = (
        node_outputs(gated, n_frames)[OUTLIER_FRAME][OUTLIER_LANDMARK, :3] - true_position
    )
    assert gated.wait_diagnostics(received=n_frames)["gated_landmarks"] == "1"
    gated.node.destroy_node()
    gated.client.destroy_node()
    ungated = harness(None, filter_type="ekf", **cv)
    ungated_error = (
        node_outputs(ungated, n_frames)[OUTLIER_FRAME][OUTLIER_LANDMARK, :3] - true_position
    )
    assert np.linalg.norm(gated_error) < 2e-3
    assert np.linalg.norm(ungated_error) > 10e-3
    assert "gated_landmarks" not in ungated.wait_diagnostics(received=n_frames)


@pytest.mark.parametrize(
    "params, words",
    [
        ({"filter_type": "kalman"}, ["filter_type", "'hybrid', 'one_euro'"]),
        (
            {"gating__probability": 1.5},
            ["gating.probability", "[0.0, 0.999999]", "not together with gating.sigmas"],
        ),
        (
            {"gating__probability": 0.99, "gating__sigmas": 3.0},
            ["gating.probability", "gating.sigmas", "not both"],
        ),
        ({"gating__max_fraction": 0.0}, ["gating.max_fraction", "[0.001, 1.0]"]),
        ({"robust__huber_k": -1.0}, ["robust.huber_k", "[0.0, 100.0]"]),
        ({"robust__iterations": 0}, ["robust.iterations", "[1, 100]"]),
        (
            {"adaptive__forgetting": 0.02, "implementation": "reference"},
            ["adaptive.forgetting", "'fast'"],
        ),
        (
            {"filter_type": "hybrid", "implementation": "reference"},
            ["implementation", "'hybrid'", "'fast'"],
        ),
        (
            {"filter_type": "hybrid", "hybrid__switch_to_ukf_nis": 2.5},
            ["hybrid.switch_to_ukf_nis", "hybrid.switch_to_ekf_nis", "hysteresis"],
        ),
        ({"filter_type": "one_euro", "gating__probability": 0.997}, ["gating.", "'one_euro'"]),
        (
            {"filter_type": "one_euro", "one_euro__min_cutoff": 0.0},
            ["one_euro.min_cutoff", "[1e-06, 10000.0]"],
        ),
        (
            {"filter_type": "one_euro", "one_euro__scale_by_face_size": 1},
            ["one_euro.scale_by_face_size", "BOOL"],
        ),
    ],
)
def test_startup_validation_of_the_new_parameters(ros_context, params, words):
    assert_one_line_startup_error(ros_context, None, params, words)


def test_live_one_euro_change_takes_effect(harness):
    h = harness(None, filter_type="one_euro")
    core, unchanged = OneEuroLandmarks(OneEuroConfig(), N), OneEuroLandmarks(OneEuroConfig(), N)
    oracle, same = LandmarkTracker(core), LandmarkTracker(unchanged)
    for k in range(3):
        oracle.process(measured(k), stamp(k))
        same.process(measured(k), stamp(k))
        h.send_points(measured(k), stamp(k))
    h.wait_estimates(3)
    client = AsyncParameterClient(h.client, "filter_node")
    assert client.wait_for_services(timeout_sec=5.0)
    result = h.call(
        client.set_parameters(
            [
                Parameter("one_euro.beta", value=60.0),
                Parameter("one_euro.scale_by_face_size", value=True),
            ]
        )
    )
    assert all(r.successful for r in result.results)
    core.set_config(OneEuroConfig(beta=60.0, scale_by_face_size=True))
    oracle.process(measured(3), stamp(3))
    same.process(measured(3), stamp(3))
    h.send_points(measured(3), stamp(3))
    np.testing.assert_array_equal(h.output(3)[:, :3], core.positions.astype(np.float32))
    assert not np.array_equal(h.output(3)[:, :3], unchanged.positions.astype(np.float32))


def test_live_hybrid_band_change_and_rejections(harness):
    h = harness(None, filter_type="hybrid", gating__probability=0.9999)
    ok = h.node.set_parameters(
        [
            Parameter("hybrid.switch_to_ekf_nis", value=5.0),
            Parameter("hybrid.switch_to_ukf_nis", value=4.0),
        ]
    )
    assert all(r.successful for r in ok)
    hybrid = h.node.tracker.filter.inner
    assert (hybrid.high, hybrid.low) == (5.0, 4.0)
    crossed = h.node.set_parameters([Parameter("hybrid.switch_to_ukf_nis", value=6.0)])[0]
    assert (
        not crossed.successful
        and "hysteresis" in crossed.reason
        and "hybrid.switch_to_ukf_nis" in crossed.reason
    )
    assert (hybrid.high, hybrid.low) == (5.0, 4.0)
    assert h.node.get_parameter("hybrid.switch_to_ukf_nis").value == 4.0
    for params, reason in [
        ([Parameter("gating.probability", value=0.997)], "read-only"),
        ([Parameter("robust.huber_k", value=1.5)], "read-only"),
        ([Parameter("one_euro.min_cutoff", value=-1.0)], "out of range"),
    ]:
        result = h.node.set_parameters(params)[0]
        assert not result.successful and reason in result.reason.lower(), (
            params[0].name,
            result.reason,
        )


ODD_CASES = {
    "one_euro": (
        {"filter_type": "one_euro", **TUNED_ONE_EURO},
        lambda: OneEuroLandmarks(OneEuroConfig(0.5, 60.0, 1.0, True), N),
    ),
    "robust_hybrid": (
        {
            "filter_type": "hybrid",
            "model": "constant_velocity",
            "gating__probability": 0.9999,
            "robust__huber_k": 1.5,
            "adaptive__forgetting": 0.02,
        },
        lambda: RobustFilter(
            HybridFilter(FilterConfig(model="constant_velocity"), N),
            RobustOptions(gate_probability=0.9999, huber_k=1.5, adaptive_forgetting=0.02),
        ),
    ),
}


def odd_frame(k: int) -> np.ndarray:
    """Valid but odd frames: all hidden (a dropped frame), one landmark visible (face size 0),
    one landmark 1000 km away (valid only with max_abs_coordinate_m above it), two landmarks at the
    same point; else ``measured(k)``."""
    z = measured(k)
    if k == 3:
        z[:] = np.nan
    elif k == 4:
        z[1:] = np.nan
    elif k == 5:
        z[7] = [1.0e6, -1.0e6, 1.0e6]
    elif k == 6:
        z[8] = z[9]
    return z


@pytest.mark.parametrize("case", list(ODD_CASES))
def test_valid_but_odd_frames_keep_the_node_alive_and_finite(harness, case):
    params, build = ODD_CASES[case]
    n_frames = 14
    # 1000 km is beyond the default plausibility bound (100 m): lift it to keep that frame valid
    h = harness(None, max_abs_coordinate_m=1.0e7, **params)
    tracker = LandmarkTracker(build())
    for k in range(n_frames):
        tracker.process(odd_frame(k), stamp(k))
        h.send_points(odd_frame(k), stamp(k))
    last = h.output(n_frames - 1)
    expected = np.hstack([tracker.filter.positions, tracker.filter.position_variances]).astype(
        np.float32
    )
    np.testing.assert_array_equal(last, expected)
    assert np.isfinite(last[:, :3]).all()
    assert np.abs(last[:, :3] - truth(n_frames - 1)).max() < 0.05  # back on the face within 5 cm
    assert h.wait_diagnostics(received=n_frames)["rejected"] == "0"
