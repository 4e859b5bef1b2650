"""Maximum lossless rate through a filter node (ukf_node, ekf_node) against the pass-through relay.

All targets (bench/nodes/relay_node.py and the filter nodes, reliable QoS, KEEP_LAST 100, each in
its own namespace) run for the whole benchmark in one isolated domain; the probe (this process)
drives one target at a time with 54-point clouds at a fixed rate for ``trial_s`` and counts what
comes back on ``landmarks/filtered``. A trial passes when nothing is lost, latency does not run
away and the probe kept its schedule (it sends at ≥ 97 % of the asked rate). "Runs away" means a
backlog that grows: the median latency of the last quarter of the trial exceeds the first
quarter's by more than ``backlog_growth_ms`` (a node below its capacity catches up after a stall
of the shared machine, so medians stay put; above capacity the queue, and so the median, grows
linearly, and fails the trial long before the depth-100 histories overflow), or the p99 exceeds
``latency_limit_ms``. Each target's rate is searched by doubling from ``start_hz`` until a trial
fails, then bisection (geometric) down to ``resolution``, a failure counting only when a second
trial at that rate fails too; the searches of all targets advance in lockstep, trial by trial, so
slow drift of the machine falls on all of them. ``repeats`` > 1 repeats the whole search and
reports medians, and the filter/relay ratio of each repeat.

Target: the filter node's lossless rate ≥ 90 % of the relay's.

The probe is a Python process too: its CPU fraction is reported per trial; when the relay's
ceiling coincides with the probe saturating, the relay figure is a lower bound (and the ratio an
upper bound).

    .venv/bin/python -m bench.nodes.node_throughput [--quick] [--targets relay ukf ekf]
        [--trial-s 3]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections.abc import Sequence
from typing import Any

# noqa: E402
from bench.common import Probe, bench_session, latency_stats, log, machine, main_for, ros_context

TARGET_RATIO = 0.9
# The relay is the baseline; relay_raw_drain (bytes, queue drained, like the filter
# node's path) shows how much of the filter node's rate is the drain rather than its own work.
DEFAULT_TARGETS = ("relay", "relay_raw_drain", "ukf", "ekf")
MIN_ACHIEVED_FRACTION = 0.97
SETTLE_S = 0.3
PROBE_BOUND_CPU = 0.85


class RateSearch:
    """Doubling, then geometric bisection between the highest pass and the lowest fail.

    A failed rate is tried once more before it counts (``confirm_failures``): at ~1 kHz a single
    100 ms stall of the shared machine overflows the depth-100 histories, and one such stall
    must not end the search."""

    def __init__(
        self, start_hz: float, max_hz: float, resolution: float, confirm_failures: bool = True
    ) -> None:
        self.passed: float | None = None
        self.failed: float | None = None
        self.next_hz: float | None = start_hz
        self.max_hz = max_hz
        self.resolution = resolution
        self.confirm_failures = confirm_failures
        self._retried: set[float] = set()

    def record(self, rate_hz: float, ok: bool) -> None:
        if not ok and self.confirm_failures and rate_hz not in self._retried:
            self._retried.add(rate_hz)
            self.next_hz = rate_hz
            return
        if ok:
            self.passed = max(self.passed or 0.0, rate_hz)
        else:
            self.failed = min(self.failed or math.inf, rate_hz)
        if self.failed is None:
            self.next_hz = None if rate_hz >= self.max_hz else min(2.0 * rate_hz, self.max_hz)
        elif self.passed is None:
            self.next_hz = rate_hz / 2.0 if rate_hz / 2.0 >= 1.0 else None
        elif self.failed / self.passed <= 1.0 + self.resolution:
            self.next_hz = None
        else:
            self.next_hz = math.sqrt(self.passed * self.failed)


def backlog_growth_ms(record) -> float:
    """Median latency of the last quarter of the sends minus that of the first quarter, ms."""
    answered = dict(record.replies)
    latencies = [answered[s] - s for s in record.sent_ns if s in answered]
    quarter = len(latencies) // 4
    if quarter < 3:
        return math.nan
    return (statistics.median(latencies[-quarter:]) - statistics.median(latencies[:quarter])) / 1e6


def trial(
    probe: Probe,
    session,
    target: str,
    rate_hz: float,
    trial_s: float,
    latency_limit_ms: float,
    max_growth_ms: float,
) -> dict[str, Any]:
    """``trial_s`` at ``rate_hz`` into ``target``; pass/fail and the figures behind it."""
    probe.clear()
    cpu0 = session_processes(session)[target].cpu_s()
    count = max(int(round(rate_hz * trial_s)), 10)
    play = probe.play([(k / rate_hz, target) for k in range(count)])
    probe.drain(quiet_s=1.0, timeout_s=10.0)
    session.check_alive()
    stats = latency_stats(probe.records[target])
    growth_ms = backlog_growth_ms(probe.records[target])
    achieved_hz = count / play["wall_s"] if play["wall_s"] > 0 else 0.0
    probe_kept_up = achieved_hz >= MIN_ACHIEVED_FRACTION * rate_hz
    ok = (
        stats["lost"] == 0
        and stats.get("p99_ms", math.inf) <= latency_limit_ms
        and probe_kept_up
        and growth_ms <= max_growth_ms
    )
    node_cpu = session_processes(session)[target].cpu_s() - cpu0
    result = {
        "target": target,
        "rate_hz": round(rate_hz, 1),
        "achieved_hz": round(achieved_hz, 1),
        "ok": ok,
        "probe_kept_up": probe_kept_up,
        "backlog_growth_ms": growth_ms,
        **play,
        **stats,
        "node_cpu_fraction": node_cpu / play["wall_s"] if play["wall_s"] > 0 else math.nan,
    }
    probe.clear()
    return result


def session_processes(session) -> dict[str, Any]:
    return {p.name: p for p in session.processes}


def run(
    quick: bool = False,
    targets: Sequence[str] = DEFAULT_TARGETS,
    trial_s: float | None = None,
    repeats: int | None = None,
    start_hz: float = 200.0,
    max_hz: float = 6400.0,
    resolution: float | None = None,
    latency_limit_ms: float = 200.0,
    backlog_growth_ms: float = 5.0,
    keep: bool = False,
) -> dict[str, Any]:
    """Max lossless rate of each target; see the module docstring."""
    targets = (
        list(targets) if not quick or list(targets) != list(DEFAULT_TARGETS) else ["relay", "ukf"]
    )
    if "relay" not in targets:
        targets.insert(0, "relay")
    trial_s = trial_s or (1.5 if quick else 3.0)
    repeats = repeats or 1
    resolution = resolution or (0.10 if quick else 0.05)
    start_s = time.monotonic()
    result: dict[str, Any] = {
        "benchmark": "node_throughput",
        "quick": quick,
        "machine": machine(),
        "qos": "reliable, KEEP_LAST 100",
        "message": "PointCloud2, 54 points, x y z FLOAT32",
        "criteria": {
            "trial_s": trial_s,
            "lost": 0,
            "p99_latency_ms_max": latency_limit_ms,
            "backlog_growth_ms_max": backlog_growth_ms,
            "achieved_rate_fraction_min": MIN_ACHIEVED_FRACTION,
            "resolution": resolution,
        },
        "targets": targets,
        "repeats": [],
        "trials": [],
    }
    with bench_session(keep) as session:
        for target in targets:
            session.start_target(target)
        with ros_context(session) as context:
            probe = Probe(context, targets)
            try:
                log(
                    f"node_throughput: domain {session.domain_id}, targets {targets} up after "
                    f"{probe.wait_matched(session):.1f} s"
                )
                for t in targets:  # warm-up: first messages initialise the filters
                    probe.play([(k / 100.0, t) for k in range(50)])
                probe.drain()
                for repeat in range(repeats):
                    searches = {t: RateSearch(start_hz, max_hz, resolution) for t in targets}
                    while any(s.next_hz for s in searches.values()):
                        for t, search in searches.items():
                            if not search.next_hz:
                                continue
                            time.sleep(SETTLE_S)
                            r = trial(
                                probe,
                                session,
                                t,
                                search.next_hz,
                                trial_s,
                                latency_limit_ms,
                                backlog_growth_ms,
                            )
                            r["repeat"] = repeat
                            result["trials"].append(r)
                            search.record(search.next_hz, r["ok"])
                            log(
                                f"  {t:<9}{r['rate_hz']:>8.0f} Hz  "
                                f"{'ok  ' if r['ok'] else 'FAIL'} lost {r['lost']:>5}  "
                                f"p99 {r.get('p99_ms', math.nan):8.2f} ms  "
                                f"growth {r['backlog_growth_ms']:7.2f} ms  "
                                f"achieved {r['achieved_hz']:7.0f} Hz  "
                                f"probe cpu {r['probe_cpu_fraction']:.2f}  "
                                f"node cpu {r['node_cpu_fraction']:.2f}"
                            )
                    rates = {t: s.passed or 0.0 for t, s in searches.items()}
                    result["repeats"].append(
                        {
                            "max_lossless_hz": rates,
                            "ratio_to_relay": {
                                t: rates[t] / rates["relay"] if rates["relay"] else None
                                for t in targets
                                if t != "relay"
                            },
                        }
                    )
            finally:
                probe.destroy()
    result["max_lossless_hz"] = {
        t: statistics.median(r["max_lossless_hz"][t] for r in result["repeats"]) for t in targets
    }
    ratios = {
        t: [
            r["ratio_to_relay"][t] for r in result["repeats"] if r["ratio_to_relay"][t] is not None
        ]
        for t in targets
        if t != "relay"
    }
    result["ratio_to_relay"] = {t: statistics.median(v) if v else None for t, v in ratios.items()}
    result["target_ratio"] = TARGET_RATIO
    result["meets_target"] = {
        t: v is not None and v >= TARGET_RATIO
        for t, v in result["ratio_to_relay"].items()
        if not t.startswith("relay")
    }
    relay_top = [tr for tr in result["trials"] if tr["target"] == "relay" and tr["ok"]]
    if relay_top:
        best = max(relay_top, key=lambda tr: tr["rate_hz"])
        result["probe_cpu_at_relay_max"] = best["probe_cpu_fraction"]
        # the probe near a full core at the relay's best rate: the relay's figure is the probe's
        # ceiling, a lower bound of the relay's, and the ratios are upper bounds
        result["relay_probe_bound"] = best["probe_cpu_fraction"] >= PROBE_BOUND_CPU
    result["wall_s"] = time.monotonic() - start_s
    if quick:
        result["note"] = (
            "quick: short trials, coarse resolution; a smoke test, not figures to quote"
        )
    log(
        "max lossless rate: "
        + ", ".join(f"{t} {v:.0f} Hz" for t, v in result["max_lossless_hz"].items())
        + "; ratio to relay: "
        + ", ".join(f"{t} {v:.2f}" for t, v in result["ratio_to_relay"].items() if v)
        + (
            "  (relay probe-bound: its figure is a lower bound)"
            if result.get("relay_probe_bound")
            else ""
        )
    )
    return result


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--quick", action="store_true", help="relay and ukf only, 1.5 s trials, 10 %% resolution"
    )
    parser.add_argument(
        "--targets",
        nargs="+",
        default=list(DEFAULT_TARGETS),
        choices=["relay", "relay_raw", "relay_raw_drain", "ukf", "ekf"],
    )
    parser.add_argument("--trial-s", type=float, help="seconds per trial (default 3, quick 1.5)")
    parser.add_argument("--repeats", type=int, help="whole searches to repeat (default 1)")
    parser.add_argument("--start-hz", type=float, default=200.0)
    parser.add_argument("--max-hz", type=float, default=6400.0)
    parser.add_argument(
        "--resolution", type=float, help="stop when fail/pass ≤ 1 + this (default 0.05)"
    )
    parser.add_argument(
        "--latency-limit-ms", type=float, default=200.0, help="p99 above this fails a trial"
    )
    parser.add_argument(
        "--backlog-growth-ms",
        type=float,
        default=5.0,
        help="last-quarter minus first-quarter median latency above this fails a trial",
    )
    parser.add_argument("--keep", action="store_true", help="keep the node logs")
    return parser


if __name__ == "__main__":
    main_for(run, build_parser)
