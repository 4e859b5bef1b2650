"""Crashes: the evaluator's bag is complete after SIGINT/SIGTERM and
recoverable after SIGKILL with at most 1 s lost (CI: KILL_RUNS kills;
``python -m bench.reliability kill`` makes 20); a filter node killed mid-stream is restarted and
re-converges; a restarted publisher resets the filter through the time rules."""

from __future__ import annotations

import signal

import pytest

from bench.reliability.crashes import (
    CLOUD_TOPICS,
    MSE,
    evaluator_sigkill,
    evaluator_signal,
    filter_restart,
    publisher_restart,
)

KILL_RUNS = 3


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_evaluator_bag_is_complete_after_sigint_and_sigterm(ros_env, tmp_path, sig):
    report = evaluator_signal(ros_env, tmp_path, sig, seed=int(sig))
    assert report.exit_code == 0
    for topic in CLOUD_TOPICS:
        assert report.received[topic] > 50
        assert (
            report.metadata[topic]
            == report.rosbags[topic]
            == report.mcap_summary[topic]
            == report.received[topic]
        )
    assert report.metadata[MSE] == report.rosbags[MSE] == report.scored


def test_evaluator_sigkill_bag_is_recovered_with_under_a_second_lost(ros_env, tmp_path):
    runs = evaluator_sigkill(ros_env, tmp_path, KILL_RUNS, seed=8)
    for run in runs:
        assert run.recovered and run.prefix_ok, run
        assert run.lost_s <= 1.0, run
        assert run.lost_frames <= 100, run  # 1 s at 100 Hz
        # A kill within the first second may lose everything (the bound); a later one must not.
        assert run.recovered_truth_frames > 0 or run.killed_after_s < 1.0, run


RECONVERGE_FRAMES = 10  # the stated bound: measured 4–6 (docs/results/RELIABILITY.md)


def test_filter_node_killed_and_restarted_mid_stream(ros_env, tmp_path):
    # half speed: 14 s of stream after the kill. A restart took over 7 s at load 8 on 2 cores
    # (0 frames after it at rate_scale 1.0, a full-suite run beside seven other jobs)
    report = filter_restart(ros_env, tmp_path, rate_scale=0.5)
    assert report.evaluator_alive_throughout and report.evaluator_exit_code == 0
    assert report.frames == 300
    assert (
        report.filtered_before_kill >= 60 and report.filtered_after_restart >= 30
    )  # restart: 0.7–4 s of frames
    assert report.before_equals_clean_run and report.after_equals_restarted_oracle, report
    assert (
        report.reconverged_after_frames is not None
        and report.reconverged_after_frames <= RECONVERGE_FRAMES
    ), report


def test_restarted_publisher_resets_the_filter_through_the_time_rules(ros_env, tmp_path):
    report = publisher_restart(ros_env, tmp_path)
    a, b, c = report.phases
    assert b["jump_s"] > 0.3 and c["jump_s"] < -1.0, (
        report.phases
    )  # a forward gap, then a jump back
    assert a["reinitialised"] and b["reinitialised"] and c["reinitialised"], report.phases
    d = report.diagnostics
    assert (d["initialized"], d["gap_reset"], d["reset"], d["rejected"]) == ("1", "1", "1", "0"), d


def test_a_score_computed_while_the_context_shuts_down_is_recorded_not_raised(
    ros_context, tmp_path
):
    """SIGINT/SIGTERM shut the context down while a callback runs: publishing evaluation/mse then
    raised RCLError, the node exited with 1 and the bag had one score fewer than summary.json
    (2 of 10 stops in ``python -m bench.reliability kill``)."""
    from rclpy.parameter import Parameter
    from rclpy.serialization import serialize_message

    from bench.reliability.crashes import metadata_counts
    from bench.reliability.scenarios import valid_frames
    from face_filter.nodes.evaluator import EvaluatorNode

    node = EvaluatorNode(
        context=ros_context,
        parameter_overrides=[Parameter("output_dir", value=str(tmp_path / "e"))],
    )
    frame = serialize_message(valid_frames(1)[0])
    node._handle_message("/landmarks/ground_truth", frame)
    ros_context.shutdown()
    node._handle_message("/landmarks/filtered", frame)  # scored after the shutdown: must not raise
    node.close()
    assert node.summary()["topics"]["/landmarks/filtered"]["frames"] == 1
    assert metadata_counts(tmp_path / "e" / "bag")[MSE] == 1
