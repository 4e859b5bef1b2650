"""Live fuzz of a running ukf_node: malformed messages interleaved
with a valid sequence. The node stays alive, its estimates for the valid messages are
byte-identical to a clean run (a second ukf_node fed only the valid frames) and to the offline
step, and its /diagnostics reject counter equals the number of malformed messages sent. CI sends
``FUZZ_MESSAGES``; ``python -m bench.reliability fuzz`` sends the issue's 10 000."""

from __future__ import annotations

from bench.reliability.scenarios import fuzz_filter_node

FUZZ_MESSAGES = 2000
FRAMES = 120


def test_ukf_node_survives_malformed_messages_and_answers_the_valid_ones_as_a_clean_run(
    ros_env, tmp_path
):
    report = fuzz_filter_node(
        ros_env, tmp_path, n_malformed=FUZZ_MESSAGES, n_frames=FRAMES, seed=8
    )
    assert report.alive_at_end and report.exit_code == 0
    assert report.estimates_equal_clean_run and report.estimates_equal_offline, (
        report.mismatched_frames
    )
    d = report.fuzzed_diagnostics
    assert int(d["rejected"]) == FUZZ_MESSAGES
    assert int(d["received"]) == FUZZ_MESSAGES + FRAMES
    assert (int(d["initialized"]), int(d["updated"]), int(d["dropped_stale"])) == (
        1,
        FRAMES - 1,
        0,
    )
    assert report.clean_diagnostics["rejected"] == "0"
    assert len(report.kinds) >= 12  # most defect kinds were exercised
    assert report.warning_lines <= 2 + report.wall_s / 5.0  # throttled: one warning per 5 s
