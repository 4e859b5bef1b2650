"""Node latency: probe → filter node (ukf_node, ekf_node) → probe, against a pass-through relay.

One run starts ``relay_node`` (bench/nodes/relay_node.py: same QoS, same executor, deserializes and
republishes the same message), ``ukf_node`` and ``ekf_node`` in an isolated domain, each in its own
namespace, and one probe process (this one) that publishes 54-point PointCloud2 clouds at ``rate``
Hz and receives ``landmarks/filtered``. Each rate is measured in one phase per filter, the filter
and the relay driven together (pairs, not all three at once: on a 2-core machine three Python nodes
and the probe at 300 Hz each would measure CPU starvation, not the nodes). The latency of a message
is receive time − header stamp (stamp = ``time.time_ns()`` at send, same clock, same process), i.e.
publisher → node → probe: two DDS hops plus the node's work. The targets are interleaved: tick k of
period 1/rate sends one message to each target, spaced 1/(rate·targets) apart, the order rotated
every tick, so drift and the machine's noise fall on all of them alike; the filter figures are
given as differences from the relay measured in the same run (``added_*``), with a bootstrap
interval over ticks for the p99 difference. Node CPU per message comes from ``/proc/PID/stat`` (10
ms ticks).

``--executors single_threaded events`` runs every target once per executor (``relay``/``ukf``
and ``relay_ev``/``ukf_ev``: ``FACE_FILTER_EXECUTOR``), all four in the same phase, interleaved;
each filter is compared with the relay of its own executor, and each events-executor target with
the same target under the single-threaded one (``vs_single``). ``--repeats`` repeats every phase
in the same session, in turn, for the spread between repeats.

Target: the filter node adds ≤ 0.2 ms to p99 at 30 Hz; ``meets_target`` asks the upper
end of the 90 % interval to be within it (a p99 difference alone can come out negative by chance).

    .venv/bin/python -m bench.nodes.node_latency [--quick] [--rates 30 300] [--duration-s 60 20]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from bench.common import (
    EXECUTOR_SUFFIXES,
    Probe,
    bench_session,
    latency_stats,
    log,
    machine,
    main_for,  # noqa: E402
    ros_context,
)

TARGET_P99_ADDED_MS_AT_30HZ = 0.2
DEFAULT_RATES = (30.0, 300.0)
FULL_DURATION_S = {30.0: 40.0, 300.0: 15.0}  # per phase (one phase per filter)
QUICK_DURATION_S = {30.0: 8.0, 300.0: 4.0}
WARMUP_S = 3.0
BOOTSTRAP = 1000


def interleaved_events(
    rate_hz: float, duration_s: float, targets: Sequence[str]
) -> list[tuple[float, str]]:
    """(offset_s, target) for ``duration_s`` at ``rate_hz`` per target, staggered and rotated."""
    n = len(targets)
    events = []
    for k in range(int(round(rate_hz * duration_s))):
        for slot in range(n):
            events.append(((k + slot / n) / rate_hz, targets[(slot + k) % n]))
    return events


def tick_latencies_ms(record) -> np.ndarray:
    """Latency of the k-th message sent to a target (ms), NaN when it never came back."""
    answered = {}
    for stamp_ns, received_ns in record.replies:
        answered.setdefault(stamp_ns, received_ns - stamp_ns)
    return np.array([answered.get(s, np.nan) for s in record.sent_ns], dtype=float) / 1e6


def added_latency(filter_ms: np.ndarray, relay_ms: np.ndarray, seed: int = 0) -> dict[str, float]:
    """Filter − relay: median and p99 differences, the median paired (same tick) difference, and a
    90 % bootstrap interval of the p99 difference resampling ticks."""
    count = min(filter_ms.size, relay_ms.size)
    f, r = filter_ms[:count], relay_ms[:count]
    fv, rv = f[np.isfinite(f)], r[np.isfinite(r)]
    if not fv.size or not rv.size:
        return {}
    paired = (f - r)[np.isfinite(f - r)]
    rng = np.random.default_rng(seed)
    diffs = []
    for _ in range(BOOTSTRAP):
        index = rng.integers(0, count, count)
        fb, rb = f[index], r[index]
        diffs.append(np.nanpercentile(fb, 99) - np.nanpercentile(rb, 99))
    return {
        "added_median_ms": float(np.median(fv) - np.median(rv)),
        "added_p99_ms": float(np.percentile(fv, 99) - np.percentile(rv, 99)),
        "added_p99_ci90_ms": [float(np.percentile(diffs, 5)), float(np.percentile(diffs, 95))],
        "paired_median_diff_ms": float(np.median(paired)) if paired.size else float("nan"),
        "p99_ratio": float(np.percentile(fv, 99) / np.percentile(rv, 99)),
    }


def measure_rate(
    probe: Probe,
    session,
    processes: dict,
    targets: Sequence[str],
    rate_hz: float,
    duration_s: float,
) -> dict[str, Any]:
    """Warm up, then one interleaved measurement of ``targets`` at ``rate_hz``; per-target and
    added (filter − relay) figures."""
    probe.play(interleaved_events(rate_hz, WARMUP_S, targets))
    probe.drain()
    probe.clear()
    cpu0 = {t: processes[t].cpu_s() for t in targets}
    play = probe.play(interleaved_events(rate_hz, duration_s, targets))
    probe.drain()
    session.check_alive()
    result: dict[str, Any] = {"rate_hz": rate_hz, "duration_s": duration_s, **play, "targets": {}}
    ticks = {}
    for t in targets:
        stats = latency_stats(probe.records[t])
        sent = max(stats["sent"], 1)
        stats["node_cpu_us_per_msg"] = (processes[t].cpu_s() - cpu0[t]) / sent * 1e6
        result["targets"][t] = stats
        ticks[t] = tick_latencies_ms(probe.records[t])
    result["vs_relay"] = {
        t: added_latency(ticks[t], ticks[relay_of(t)])
        for t in targets
        if not t.startswith("relay") and relay_of(t) in targets
    }
    for t, added in result["vs_relay"].items():
        added["added_cpu_us_per_msg"] = (
            result["targets"][t]["node_cpu_us_per_msg"]
            - result["targets"][relay_of(t)]["node_cpu_us_per_msg"]
        )
    suffix = EXECUTOR_SUFFIXES["events"]
    for t in targets:  # the executor A/B: events minus single-threaded, same target
        single = t.removesuffix(suffix)
        if t.endswith(suffix) and single in targets:
            diff = added_latency(ticks[t], ticks[single])
            diff["added_cpu_us_per_msg"] = (
                result["targets"][t]["node_cpu_us_per_msg"]
                - result["targets"][single]["node_cpu_us_per_msg"]
            )
            result.setdefault("vs_single", {})[t] = diff
    for t in targets:  # the A/B of --base-tree: this tree's node minus the base tree's
        if f"{t}_base" in targets:
            diff = added_latency(ticks[t], ticks[f"{t}_base"])
            diff["added_cpu_us_per_msg"] = (
                result["targets"][t]["node_cpu_us_per_msg"]
                - result["targets"][f"{t}_base"]["node_cpu_us_per_msg"]
            )
            result.setdefault("vs_base", {})[t] = diff
    probe.clear()
    return result


def relay_of(target: str) -> str:
    """The relay a target is compared with: the one spinning the same executor."""
    suffix = EXECUTOR_SUFFIXES["events"]
    return "relay" + (suffix if target.endswith(suffix) else "")


def run(
    quick: bool = False,
    rates: Sequence[float] = DEFAULT_RATES,
    duration_s: Sequence[float] | None = None,
    filters: Sequence[str] = ("ukf", "ekf"),
    base_tree: str | None = None,
    keep: bool = False,
    executors: Sequence[str] = ("single_threaded",),
    repeats: int = 1,
) -> dict[str, Any]:
    """Latency of each filter node against the relay at each rate; see the module docstring.

    ``base_tree``: also run each filter from the ``face_filter`` package in that folder
    (``<kind>_base``), interleaved in the same phase, to measure what a change buys.
    """
    durations = (
        list(duration_s)
        if duration_s
        else [
            (QUICK_DURATION_S if quick else FULL_DURATION_S).get(float(r), 10.0 if quick else 30.0)
            for r in rates
        ]
    )
    suffixes = [EXECUTOR_SUFFIXES[e] for e in executors]
    targets = [
        *(f"relay{s}" for s in suffixes),
        *(f"{k}{s}" for k in filters for s in suffixes),
        *([f"{k}_base" for k in filters] if base_tree else []),
    ]
    start_s = time.monotonic()
    result: dict[str, Any] = {
        "benchmark": "node_latency",
        "quick": quick,
        "machine": machine(),
        "qos": "reliable, KEEP_LAST 100",
        "message": "PointCloud2, 54 points, x y z FLOAT32",
        "targets": targets,
        "executors": list(executors),
        "repeats": repeats,
        "rates": [],
    }
    with bench_session(keep) as session:
        processes = {t: session.start_target(t, base_tree=base_tree) for t in targets}
        with ros_context(session) as context:
            probe = Probe(context, targets)
            try:
                log(
                    f"node_latency: domain {session.domain_id}, targets {targets} up after "
                    f"{probe.wait_matched(session):.1f} s"
                )
                for repeat in range(repeats):
                    for rate, duration in zip(rates, durations):
                        for kind in filters:
                            phase = [
                                *(f"{n}{s}" for s in suffixes for n in ("relay", kind)),
                                *([f"{kind}_base"] if base_tree else []),
                            ]
                            rate_result = measure_rate(
                                probe, session, processes, phase, float(rate), float(duration)
                            )
                            rate_result["repeat"] = repeat
                            result["rates"].append(rate_result)
                            log(f"load {machine()['load_avg_1_5_15']}\n{format_rate(rate_result)}")
            finally:
                probe.destroy()
    result["summary"] = {
        f"{t}@{r['rate_hz']:g}Hz" + (f" #{r['repeat'] + 1}" if repeats > 1 else ""): {
            **{k: r["targets"][t].get(k) for k in ("median_ms", "p99_ms", "lost")},
            "relay_median_ms": r["targets"][relay_of(t)].get("median_ms"),
            "relay_p99_ms": r["targets"][relay_of(t)].get("p99_ms"),
            **{
                k: added.get(k)
                for k in (
                    "added_median_ms",
                    "added_p99_ms",
                    "added_p99_ci90_ms",
                    "added_cpu_us_per_msg",
                )
            },
        }
        for r in result["rates"]
        for t, added in r["vs_relay"].items()
    }
    if "events" in executors and "single_threaded" in executors:
        result["executor_comparison"] = executor_comparison(result["rates"])
    at_30 = [r for r in result["rates"] if r["rate_hz"] == 30.0]
    if at_30:
        result["target_p99_added_ms_at_30hz"] = TARGET_P99_ADDED_MS_AT_30HZ
        # met only if the upper end of the 90 % interval is within the target: on a shared machine
        # a p99 difference can come out negative by chance (the relay hit by a stall)
        result["meets_target"] = {
            t: all(
                r["vs_relay"][t].get("added_p99_ci90_ms", [0.0, float("inf")])[1]
                <= TARGET_P99_ADDED_MS_AT_30HZ
                for r in at_30
                if t in r["vs_relay"]
            )
            for r in at_30
            for t in r["vs_relay"]
        }
    if quick:
        result["note"] = (
            "quick: p99 from a few hundred messages per target; a smoke test, not figures to quote"
        )
    result["wall_s"] = time.monotonic() - start_s
    return result


def executor_comparison(rates: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per rate and target, over the repeats: each repeat's added p99 over the relay of the same
    executor (with its 90 % interval), and the events target's p99 minus the single-threaded
    one's (``events_minus_single_p99_ms``, relays included)."""
    table: dict[str, Any] = {}
    for r in rates:
        for t, added in r["vs_relay"].items():
            row = table.setdefault(f"{t}@{r['rate_hz']:g}Hz", {"added_p99_ms": [], "ci90": []})
            row["added_p99_ms"].append(added.get("added_p99_ms"))
            row["ci90"].append(added.get("added_p99_ci90_ms"))
        for t, diff in r.get("vs_single", {}).items():
            row = table.setdefault(f"{t}@{r['rate_hz']:g}Hz", {"added_p99_ms": [], "ci90": []})
            row.setdefault("events_minus_single_p99_ms", []).append(diff.get("added_p99_ms"))
            row.setdefault("events_minus_single_ci90", []).append(diff.get("added_p99_ci90_ms"))
            row.setdefault("events_minus_single_cpu_us", []).append(
                diff.get("added_cpu_us_per_msg")
            )
    for row in table.values():
        values = [v for v in row["added_p99_ms"] if v is not None]
        row["median_added_p99_ms"] = float(np.median(values)) if values else None
    return table


def format_rate(r: dict[str, Any]) -> str:
    """Human table of one rate."""
    lines = [
        f"{r['rate_hz']:g} Hz x {r['duration_s']:g} s (probe CPU {r['probe_cpu_fraction']:.2f}, "
        f"send lateness p99 {r['send_lateness_p99_ms']:.2f} ms)",
        f"  {'target':<10}{'sent':>7}{'lost':>6}{'median':>9}{'p99':>9}{'max':>9}"
        "  ms   cpu us/msg",
    ]
    for t, s in r["targets"].items():
        lines.append(
            f"  {t:<10}{s['sent']:>7}{s['lost']:>6}{s.get('median_ms', float('nan')):>9.3f}"
            f"{s.get('p99_ms', float('nan')):>9.3f}{s.get('max_ms', float('nan')):>9.3f}"
            f"     {s['node_cpu_us_per_msg']:.0f}"
        )
    comparisons = [(f"{t} - {relay_of(t)}", a) for t, a in r["vs_relay"].items()]
    comparisons += [(f"{t} - {t}_base", a) for t, a in r.get("vs_base", {}).items()]
    comparisons += [
        (f"{t} - {t.removesuffix(EXECUTOR_SUFFIXES['events'])}", a)
        for t, a in r.get("vs_single", {}).items()
    ]
    for label, a in comparisons:
        if a:
            lo, hi = a["added_p99_ci90_ms"]
            lines.append(
                f"  {label}: median {a['added_median_ms']:+.3f} ms, "
                f"p99 {a['added_p99_ms']:+.3f} ms (90% [{lo:+.3f}, {hi:+.3f}]), "
                f"paired median {a['paired_median_diff_ms']:+.3f} ms, "
                f"cpu {a['added_cpu_us_per_msg']:+.0f} us/msg"
            )
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--quick", action="store_true", help="short run (8 s at 30 Hz, 4 s at 300 Hz, per filter)"
    )
    parser.add_argument(
        "--rates", type=float, nargs="+", default=list(DEFAULT_RATES), help="rates, Hz"
    )
    parser.add_argument(
        "--duration-s", type=float, nargs="+", help="measurement time per rate and filter, s"
    )
    parser.add_argument("--filters", nargs="+", default=["ukf", "ekf"], choices=["ukf", "ekf"])
    parser.add_argument(
        "--base-tree",
        help="folder holding another face_filter package: its filters run "
        "beside (as <kind>_base), for an A/B in one run",
    )
    parser.add_argument("--keep", action="store_true", help="keep the node logs")
    parser.add_argument(
        "--executors",
        nargs="+",
        default=["single_threaded"],
        choices=list(EXECUTOR_SUFFIXES),
        help="run every target under each of these executors, side by side",
    )
    parser.add_argument(
        "--repeats", type=int, default=1, help="measure every phase this many times, in turn"
    )
    return parser


if __name__ == "__main__":
    main_for(run, build_parser)
