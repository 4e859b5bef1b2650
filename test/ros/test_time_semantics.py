"""Time rules of the tracker (docs/DESIGN.md › Message semantics): stale and duplicate stamps are
dropped, a jump back of more than ``reset_jump_s`` resets, a forward gap of more than ``max_gap_s``
re-initialises (0 = never). Offline on ``LandmarkTracker``, with a property test over random stamp
sequences, then the same rules through a live filter node, the replay parameter table and the
shipped config file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.parameter import Parameter
from test_node_filter import Harness, Oracle, landmarks, stamp

from face_filter.core.filters import make_filter
from face_filter.core.filters.models import FilterConfig
from face_filter.core.tracker import (
    DROPPED_STALE,
    GAP_RESET,
    INITIALIZED,
    NS_PER_S,
    RESET,
    UPDATED,
    LandmarkTracker,
)
from face_filter.pipeline.landmarks import landmark_params
from face_filter.tools.replay import read_params_file, replay_settings

N = 54
REPO_CONFIG = Path(__file__).resolve().parents[2] / "config" / "face_filter.yaml"


def tracker(kind: str = "ukf", model: str = "random_walk", **rules: float) -> LandmarkTracker:
    return LandmarkTracker(make_filter(kind, FilterConfig(model=model), N), **rules)


def run(t: LandmarkTracker, stamps_s: list[float]) -> list[str]:
    return [
        t.process(landmarks(k), int(round(s * NS_PER_S))).status for k, s in enumerate(stamps_s)
    ]


# -- offline rules --------------------------------------------------------------------------------


def test_duplicate_and_out_of_order_stamps_are_dropped_and_leave_the_state():
    t = tracker()
    assert run(t, [0.0, 0.1]) == [INITIALIZED, UPDATED]
    x, P = t.filter.x.copy(), t.filter.P.copy()
    for stale_s in (0.1, 0.05, 0.0, -0.5):  # duplicate, then older by less than reset_jump_s
        assert t.process(landmarks(9), int(stale_s * NS_PER_S)).status == DROPPED_STALE
    np.testing.assert_array_equal(t.filter.x, x)
    np.testing.assert_array_equal(t.filter.P, P)
    assert t.last_stamp_ns == int(0.1 * NS_PER_S)
    assert t.counts.dropped_stale == 4


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_backward_jump_beyond_reset_jump_resets_and_reinitialises(kind):
    t = tracker(kind, reset_jump_s=1.0)
    run(t, [10.0, 10.1])
    z = landmarks(7)
    assert t.process(z, int(9.2 * NS_PER_S)).status == DROPPED_STALE  # 0.9 s back: stale
    assert t.process(z, int(8.9 * NS_PER_S)).status == RESET  # 1.2 s back > reset_jump_s: reset
    np.testing.assert_array_equal(t.filter.positions, z)
    assert t.counts.reset == 1


def test_backward_jump_exactly_reset_jump_is_dropped():
    t = tracker(reset_jump_s=1.0)
    run(t, [5.0])
    assert t.process(landmarks(1), 4 * NS_PER_S).status == DROPPED_STALE


@pytest.mark.parametrize(
    "kind, model",
    [
        ("ekf", "random_walk"),
        ("ukf", "random_walk"),
        ("ukf", "constant_velocity"),
        ("ekf", "static"),
    ],
)
def test_forward_gap_beyond_max_gap_reinitialises(kind, model):
    t = tracker(kind, model, max_gap_s=0.5)
    assert run(t, [0.0, 0.033, 0.533]) == [
        INITIALIZED,
        UPDATED,
        UPDATED,
    ]  # exactly 0.5 s: extrapolate
    z = landmarks(11)
    outcome = t.process(z, int(1.034 * NS_PER_S))  # 0.501 s later
    assert outcome.status == GAP_RESET and outcome.has_estimate and outcome.dt_s == 0.0
    np.testing.assert_array_equal(t.filter.positions, z)
    np.testing.assert_array_equal(t.filter.P, make_filter(kind, FilterConfig(model=model), N).P)
    assert t.counts.gap_reset == 1 and t.last_stamp_ns == int(1.034 * NS_PER_S)
    assert t.process(landmarks(12), int(1.067 * NS_PER_S)).status == UPDATED


def test_max_gap_zero_extrapolates_across_any_gap():
    t = tracker(max_gap_s=0.0)
    assert run(t, [0.0, 1000.0]) == [INITIALIZED, UPDATED]
    assert t.counts.gap_reset == 0


def test_gap_is_measured_on_stamps_even_with_a_fixed_dt():
    t = tracker(dt_s=0.01, max_gap_s=0.2)
    assert run(t, [0.0, 0.1, 0.35]) == [INITIALIZED, UPDATED, GAP_RESET]


@pytest.mark.parametrize(
    "rules",
    [{"max_gap_s": -1.0}, {"reset_jump_s": 0.0}, {"dt_s": -0.1}, {"max_gap_s": float("nan")}],
)
def test_invalid_rules_are_refused(rules):
    with pytest.raises(ValueError):
        tracker(**rules)


stamp_steps_ms = st.lists(st.integers(-3000, 3000), min_size=1, max_size=40)


@settings(max_examples=150, deadline=None)
@given(steps=stamp_steps_ms, reset_jump_ms=st.integers(1, 2000), max_gap_ms=st.integers(0, 2000))
def test_outcomes_follow_the_rules_for_any_stamp_sequence(steps, reset_jump_ms, max_gap_ms):
    """Against a five-line model of the rules: which message initialises, updates, is dropped or
    resets; the filter's state is the one of the last accepted message after a (re)start."""
    t = LandmarkTracker(
        make_filter("ekf", FilterConfig(), 2),
        reset_jump_s=reset_jump_ms / 1e3,
        max_gap_s=max_gap_ms / 1e3,
    )
    last = None
    stamps = np.cumsum(steps) * 1_000_000
    for k, stamp_ns in enumerate(stamps):
        z = np.full((2, 3), float(k))
        if last is None:
            expected = INITIALIZED
        elif stamp_ns <= last:
            expected = RESET if last - stamp_ns > reset_jump_ms * 1_000_000 else DROPPED_STALE
        else:
            expected = (
                GAP_RESET if max_gap_ms and stamp_ns - last > max_gap_ms * 1_000_000 else UPDATED
            )
        assert t.process(z, int(stamp_ns)).status == expected
        if expected != DROPPED_STALE:
            last = int(stamp_ns)
        if expected in (INITIALIZED, RESET, GAP_RESET):
            np.testing.assert_array_equal(t.filter.positions, z)
        assert t.last_stamp_ns == last
    counts = t.counts
    assert (
        counts.initialized
        + counts.updated
        + counts.dropped_stale
        + counts.reset
        + counts.gap_reset
        == len(steps)
    )


# -- the node, replay and the config file
# -----------------------------------------------------------


@pytest.fixture
def harness(ros_context):
    return lambda preset="ukf", **params: Harness(ros_context, preset, **params)


def test_node_drops_out_of_order_and_duplicates_publishes_nothing_for_them(harness):
    h, oracle = harness("ukf"), Oracle("ukf")
    sequence = [(0, 0), (1, 1), (2, 1), (3, 0.5), (4, 2), (5, 2)]  # (frame, stamp in frames)
    expected = [oracle.process(landmarks(k), stamp(s)) for k, s in sequence]
    for k, s in sequence:
        h.send_points(landmarks(k), stamp(s))
    values = h.wait_diagnostics(received=len(sequence))
    assert values["dropped_stale"] == "3" and values["updated"] == "2"
    published = [e for e in expected if e is not None]
    assert len(h.estimates) == len(published) == 3
    for index, out in enumerate(published):
        np.testing.assert_array_equal(h.output(index), out)


def test_node_max_gap_is_live_and_counted(harness):
    h = harness("ukf", max_gap_s=0.5)
    h.send_points(landmarks(0), stamp(0))
    h.send_points(landmarks(1), stamp(1))
    z = landmarks(2)
    h.send_points(z, stamp(1) + int(0.6 * NS_PER_S))
    np.testing.assert_array_equal(h.output(2)[:, :3], z.astype(np.float32))
    assert h.wait_diagnostics(received=3)["gap_reset"] == "1"
    assert h.node.set_parameters([Parameter("max_gap_s", value=0.0)])[0].successful
    assert h.node.tracker.max_gap_s == 0.0
    h.send_points(landmarks(3), stamp(1) + int(5.0 * NS_PER_S))  # now extrapolated
    values = h.wait_diagnostics(received=4)
    assert values["gap_reset"] == "1" and values["updated"] == "2"
    result = h.node.set_parameters([Parameter("max_gap_s", value=-0.1)])[0]
    assert not result.successful and "out of range" in result.reason.lower()


def test_max_gap_parameter_is_declared_documented_and_in_the_replay_table():
    spec = next(s for s in landmark_params("ukf") if s.name == "max_gap_s")
    assert spec.default == 0.0 and (spec.low, spec.high) == (0.0, 1.0e6) and not spec.read_only
    assert " s" in spec.description and "0 = never" in spec.description
    settings_ = replay_settings("ukf", {"max_gap_s": 0.25}, "ukf_node")
    assert settings_.make_step().tracker.max_gap_s == 0.25
    with pytest.raises(ValueError, match="max_gap_s"):
        replay_settings("ukf", {"max_gap_s": -1.0}, "ukf_node")
    from_file = replay_settings("ukf", read_params_file(REPO_CONFIG, "ukf_node"), "ukf_node")
    assert from_file.settings.timing.max_gap_s == 0.0
    assert "max_gap_s: 0.0" in REPO_CONFIG.read_text()
