"""Reliability runs at full size (``make reliability``). CI runs the same
scenarios smaller (test/system/test_fuzz_live.py, test_crashes.py, test/ros/test_numerics.py,
test/unit/test_pointcloud_properties.py); the scenarios live beside this file.

    .venv/bin/python -m bench.reliability [all|properties|fuzz|kill|restart|numerics|load|netns]
    [--out DIR]

Each part writes DIR/<part>.json (default out/reliability) with the machine it ran on, and prints
a summary; docs/results/RELIABILITY.md quotes them.

- properties: the decoder property tests with 20 000 examples per property (pytest + hypothesis)
- fuzz:       10 000 malformed messages interleaved with 300 valid frames into ukf_node
- kill:       evaluator_node SIGKILLed at 20 random moments (0.2–3 s into a 100 Hz stream), each
  bag
              read by rosbags or repaired by `face-filter bag recover`; 5 SIGINT and 5 SIGTERM
              stops
- restart:    ukf_node killed and restarted mid-stream (3 runs), publisher restarts (3 runs)
- numerics:   P of every fast filter over Q/R = 1e-12 … 1e6 (see --numerics-steps)
- load:       publisher → ukf_node → evaluator at 1 kHz for 60 s, reliable QoS (depth 1000, then
              the default 100), and at 500 Hz (depth 100)
- netns:      the pipeline with each node in its own network namespace, DDS over UDP (root)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.common import REPO_ROOT as REPO
from bench.common import machine, percentiles
from face_filter.tools.processes import isolated_environment, reserved_domain_id

PARTS = ("properties", "fuzz", "kill", "restart", "numerics", "load", "netns")


# --- parts --------------------------------------------------------------------------------------


def part_properties(work: Path, args) -> dict:
    examples = args.property_examples
    start = time.monotonic()
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:warnings",
            "--hypothesis-show-statistics",
            str(REPO / "test" / "unit" / "test_pointcloud_properties.py"),
        ],
        env={**os.environ, "FACE_FILTER_PROPERTY_EXAMPLES": str(examples)},
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    tail = proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else proc.stderr[-500:]
    return {
        "examples_per_property": examples,
        "properties": 4,
        "ok": proc.returncode == 0,
        "pytest": tail,
        "statistics": [line.strip() for line in proc.stdout.splitlines() if "%" in line][:20],
        "wall_s": time.monotonic() - start,
    }


def part_fuzz(work: Path, args) -> dict:
    from bench.reliability.scenarios import fuzz_filter_node

    with reserved_domain_id() as domain:
        report = fuzz_filter_node(
            isolated_environment(domain, work / "ros_log"),
            work,
            n_malformed=args.fuzz_messages,
            n_frames=300,
            seed=args.seed,
        )
    result = dataclasses.asdict(report)
    d = report.fuzzed_diagnostics
    result["ok"] = (
        report.alive_at_end
        and report.exit_code == 0
        and report.estimates_equal_clean_run
        and report.estimates_equal_offline
        and int(d["rejected"]) == args.fuzz_messages
    )
    return result


def part_kill(work: Path, args) -> dict:
    from bench.reliability.scenarios import CLOUD_TOPICS, MSE, evaluator_sigkill, evaluator_signal

    with reserved_domain_id() as domain:
        env = isolated_environment(domain, work / "ros_log")
        runs = evaluator_sigkill(
            env, work, args.kills, rate_hz=100.0, max_before_s=3.0, seed=args.seed, use_cli=True
        )
        signals = []
        for i in range(args.signal_stops):
            for sig in (signal.SIGINT, signal.SIGTERM):
                r = evaluator_signal(env, work, sig, seed=100 * i + int(sig))
                complete = (
                    all(
                        r.metadata[t] == r.rosbags[t] == r.mcap_summary[t] == r.received[t]
                        for t in CLOUD_TOPICS
                    )
                    and r.metadata[MSE] == r.rosbags[MSE] == r.scored
                )
                signals.append({**dataclasses.asdict(r), "complete": complete})
    lost = [r.lost_s for r in runs]
    return {
        "kills": len(runs),
        "readable_as_is": sum(r.readable_as_is for r in runs),
        "recovered": sum(r.recovered for r in runs),
        "prefix_ok": sum(r.prefix_ok for r in runs),
        "lost_s": percentiles(lost, (0, 50, 90, 100)),
        "lost_s_mean": statistics.fmean(lost),
        "lost_frames_max": max(r.lost_frames for r in runs),
        "runs": [dataclasses.asdict(r) for r in runs],
        "signal_stops": len(signals),
        "signal_stops_complete": sum(s["complete"] for s in signals),
        "signals": signals,
        "ok": all(r.recovered and r.prefix_ok and r.lost_s <= 1.0 for r in runs)
        and all(s["complete"] and s["exit_code"] == 0 for s in signals),
    }


def part_restart(work: Path, args) -> dict:
    from bench.reliability.scenarios import filter_restart, publisher_restart

    filters, publishers = [], []
    with reserved_domain_id() as domain:
        env = isolated_environment(domain, work / "ros_log")
        for i in range(args.restarts):
            run_dir = work / f"filter_{i}"
            run_dir.mkdir()
            filters.append(
                dataclasses.asdict(filter_restart(env, run_dir, kill_at_frame=60 + 40 * i))
            )
            run_dir = work / f"publisher_{i}"
            run_dir.mkdir()
            report = publisher_restart(env, run_dir)
            publishers.append({"diagnostics": report.diagnostics, "phases": report.phases})
    frames = [f["reconverged_after_frames"] for f in filters]
    return {
        "filter_restarts": filters,
        "reconverged_after_frames": frames,
        "publisher_restarts": publishers,
        "ok": all(
            f["after_equals_restarted_oracle"]
            and f["before_equals_clean_run"]
            and f["evaluator_alive_throughout"]
            for f in filters
        )
        and all(
            p["diagnostics"]["gap_reset"] == "1" and p["diagnostics"]["reset"] == "1"
            for p in publishers
        ),
    }


def _stress_summary(results) -> dict:
    """What every numerics row reports of its ``StressResult`` list: landmark steps, the first bad
    step of each failing ratio, the worst asymmetry, smallest λmin/λmax and variance."""
    return {
        "landmark_steps": sum(r.landmark_steps for r in results),
        "first_bad": [
            (r.ratio, r.first_bad_step) for r in results if r.first_bad_step is not None
        ],
        "max_asymmetry": max(r.max_asymmetry for r in results),
        "min_relative_eigenvalue": min(r.min_relative_eigenvalue for r in results),
        "min_variance_m2": min(r.min_variance_m2 for r in results),
    }


def part_numerics(work: Path, args) -> dict:
    from bench.reliability.covariance_stress import RATIOS, stress, stress_over_ratios

    rows = []
    start = time.monotonic()
    for kind in ("ekf", "ukf"):
        for model in ("static", "random_walk", "constant_velocity"):
            t0 = time.monotonic()
            results = [
                stress(kind, model, ratio, args.numerics_steps, seed=i)
                for i, ratio in enumerate(RATIOS)
            ]
            rows.append(
                {
                    "kind": kind,
                    "model": model,
                    "ratios": len(results),
                    "steps_per_ratio": args.numerics_steps,
                    **_stress_summary(results),
                    "sqrt_fallbacks": sum(r.sqrt_fallbacks for r in results),
                    "us_per_step": (time.monotonic() - t0)
                    / (len(results) * args.numerics_steps)
                    * 1e6,
                }
            )
            print(
                f"  {kind} {model}: {rows[-1]['landmark_steps']:,} landmark steps, "
                f"first bad {rows[-1]['first_bad']}, "
                f"asymmetry {rows[-1]['max_asymmetry']:.1e}, "
                f"λmin/λmax {rows[-1]['min_relative_eigenvalue']:.1e}"
            )
    long_runs = []
    for kind in ("ekf", "ukf"):
        for model in ("static", "random_walk", "constant_velocity"):
            t0 = time.monotonic()
            results = stress_over_ratios(kind, model, args.long_steps, seed=99)
            long_runs.append(
                {
                    "kind": kind,
                    "model": model,
                    "steps": args.long_steps,
                    "ratios": [r.ratio for r in results],
                    **_stress_summary(results),
                    "sqrt_fallbacks": results[0].sqrt_fallbacks,
                    "wall_s": time.monotonic() - t0,
                }
            )
            print(
                f"  long {kind} {model}: {args.long_steps:,} sequential steps "
                f"x {len(results)} Q/R ratios, "
                f"first bad {long_runs[-1]['first_bad']}",
                flush=True,
            )
    return {
        "rows": rows,
        "long_runs": long_runs,
        "wall_s": time.monotonic() - start,
        "ok": not any(row["first_bad"] for row in rows + long_runs),
    }


def _big_dataset(work: Path, frames: int) -> Path:
    """A synthetic database of one user, one video of ``frames`` frames (made once per size)."""
    root = work / f"dataset_{frames}"
    if root.is_dir():
        return root
    subprocess.run(
        [
            str(Path(sys.prefix) / "bin" / "face-filter"),
            "dataset",
            "generate",
            "--out",
            str(root),
            "--users",
            "1",
            "--videos",
            "1",
            "--frames",
            str(frames),
            "--seed",
            "0",
        ],
        check=True,
        capture_output=True,
    )
    return root


def _rss_drift(samples: list[tuple[float, float]], after_s: float = 10.0) -> dict:
    late = [(t, v) for t, v in samples if t >= after_s]
    if len(late) < 2:
        return {}
    t, v = np.array(late).T
    slope = float(np.polyfit(t, v, 1)[0]) * 60.0
    return {
        "rss_at_10s_mib": float(v[0]),
        "rss_end_mib": float(v[-1]),
        "drift_mib": float(v[-1] - v[0]),
        "slope_mib_per_min": slope,
        "peak_mib": float(max(s[1] for s in samples)),
    }


def part_load(work: Path, args) -> dict:
    from bench.reliability.pipeline import run_pipeline

    runs = []
    for rate, depth in args.load_configs:
        frames = int(rate * args.load_seconds)
        dataset = _big_dataset(work, frames)
        with reserved_domain_id() as domain:
            env = isolated_environment(domain, work / "ros_log")
            r = run_pipeline(
                work / f"rate_{rate:g}_depth_{depth}",
                env,
                dataset=str(dataset),
                fps=rate,
                rate_scale=1.0,
                qos_depth=depth,
                latency_topics=("/landmarks/measured", "/landmarks/filtered"),
                timeout_s=args.load_seconds * 5 + 60,
            )
        topics = r.summary["topics"]
        received = {
            "/landmarks/ground_truth": r.summary["ground_truth"]["received"],
            **{t: v["received"] for t, v in topics.items()},
        }
        runs.append(
            {
                "rate_hz": rate,
                "qos_depth": depth,
                "frames": frames,
                "frames_published": r.publisher_frames,
                "play_s": r.play_s,
                "received": received,
                "lost": {t: frames - n for t, n in received.items()},
                "lost_total": sum(frames - n for n in received.values()),
                "latency_ms": {t: percentiles(v) for t, v in r.latency_ms.items()},
                "rss": {name: _rss_drift(s) for name, s in r.rss_mib.items()},
                "exit_codes": r.exit_codes,
                "cpu_cores_while_playing": {
                    name: round(s / r.play_s, 3) for name, s in r.cpu_s.items()
                },
                "load_average_at_end": [round(x, 2) for x in os.getloadavg()],
                "mean_mse_mm2": {t: v["mean_mse_mm2"] for t, v in topics.items()},
            }
        )
        p99_filtered = runs[-1]["latency_ms"].get("/landmarks/filtered", {}).get("p99", math.nan)
        print(
            f"  {rate:g} Hz, depth {depth}: lost {runs[-1]['lost']}, p99 filtered "
            f"{p99_filtered:.1f} ms, "
            f"CPU cores {runs[-1]['cpu_cores_while_playing']}"
        )
        shutil.rmtree(work / f"rate_{rate:g}_depth_{depth}" / "eval" / "bag", ignore_errors=True)
    return {"seconds": args.load_seconds, "runs": runs, "ok": runs[0]["lost_total"] == 0}


def part_netns(work: Path, args) -> dict:
    from bench.reliability.pipeline import (
        NetnsHosts,
        NodeSetup,
        list_leftover_namespaces,
        run_pipeline,
    )

    if os.geteuid() != 0 or shutil.which("ip") is None:
        return {"skipped": "needs root and ip (iproute2)", "ok": False}
    results = {}
    with reserved_domain_id() as domain:
        env = isolated_environment(domain, work / "ros_log")
        single = run_pipeline(work / "single_host", env, rate_scale=0.0)
        results["single_host"] = {"frames": single.publisher_frames, "rows": len(single.mse_rows)}
        reference = _rows_by_topic(single.mse_rows)
        for mode in ("subnet_multicast", "static_peers_unicast"):
            with NetnsHosts() as hosts:
                peers = ";".join(hosts.addresses.values())
                discovery = (
                    {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
                    if mode == "subnet_multicast"
                    else {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_STATIC_PEERS": peers}
                )
                udp_only = {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4", **discovery}
                host_of = {
                    "publisher_node": "pub",
                    "ukf_node": "filt",
                    "evaluator_node": "eval",
                    "graph_wait": "eval",
                }
                setups = {
                    node: NodeSetup(hosts.prefix(host), udp_only) for node, host in host_of.items()
                }
                before = hosts.interface_bytes()
                run = run_pipeline(work / mode, env, setups=setups, rate_scale=0.0)
                after = hosts.interface_bytes()
                namespaces = dict(hosts.names)
            rows = _rows_by_topic(run.mse_rows)
            results[mode] = {
                "namespaces": namespaces,
                "addresses": hosts.addresses,
                "environment": udp_only,
                "frames": run.publisher_frames,
                "rows": len(run.mse_rows),
                "mse_identical_to_single_host": rows == reference,
                "mean_mse_mm2": {t: float(np.mean([v for _, v in r])) for t, r in rows.items()},
                "veth_bytes": {
                    h: {"rx": after[h][0] - before[h][0], "tx": after[h][1] - before[h][1]}
                    for h in after
                },
                "exit_codes": run.exit_codes,
                "wall_s": run.wall_s,
            }
            print(
                f"  {mode}: {run.publisher_frames} frames, MSE identical to one host: "
                f"{results[mode]['mse_identical_to_single_host']}, "
                f"eval rx {results[mode]['veth_bytes']['eval']['rx']:,} B"
            )
    results["leftover_namespaces"] = list_leftover_namespaces(f"ff{os.getpid() % 100000}")
    modes = ("subnet_multicast", "static_peers_unicast")
    results["ok"] = (
        all(results[m]["mse_identical_to_single_host"] for m in modes)
        and not results["leftover_namespaces"]
    )
    return results


def _rows_by_topic(rows) -> dict[str, list[tuple[int, float]]]:
    """mse.csv rows per topic as (frame, mse) sorted by frame: stamps differ between runs, frames
    and values must not."""
    by_topic: dict[str, list[tuple[int, float]]] = {}
    for topic, _, frame, mse in rows:
        by_topic.setdefault(topic, []).append((frame, mse))
    return {t: sorted(v) for t, v in sorted(by_topic.items())}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("parts", nargs="*", default=["all"], choices=("all", *PARTS))
    parser.add_argument("--out", type=Path, default=REPO / "out" / "reliability")
    parser.add_argument("--seed", type=int, default=8)
    parser.add_argument("--property-examples", type=int, default=20000)
    parser.add_argument("--fuzz-messages", type=int, default=10000)
    parser.add_argument("--kills", type=int, default=20)
    parser.add_argument(
        "--signal-stops", type=int, default=5, help="SIGINT and SIGTERM stops each"
    )
    parser.add_argument("--restarts", type=int, default=3)
    parser.add_argument(
        "--numerics-steps",
        type=int,
        default=18519,
        help="sequential steps per (filter, model, Q/R); x 54 landmarks >= 1e6 landmark steps",
    )
    parser.add_argument(
        "--long-steps",
        type=int,
        default=1_000_000,
        help="sequential steps of each (filter, model) with every Q/R ratio in its batch",
    )
    parser.add_argument("--load-seconds", type=float, default=60.0)
    parser.add_argument(
        "--load-configs",
        type=lambda s: [(float(r), int(d)) for r, d in (item.split(":") for item in s.split(","))],
        default=[(1000.0, 1000), (1000.0, 100), (500.0, 100)],
        help="RATE_HZ:QOS_DEPTH,...; the part passes when the first loses nothing",
    )
    args = parser.parse_args()
    parts = PARTS if "all" in args.parts else tuple(args.parts)
    args.out.mkdir(parents=True, exist_ok=True)
    failed = []
    for part in parts:
        print(f"reliability: {part} ...", flush=True)
        work = Path(tempfile.mkdtemp(prefix=f"face_filter_reliability_{part}_"))
        start = time.monotonic()
        info = machine()
        try:
            result = globals()[f"part_{part}"](work, args)
        finally:
            shutil.rmtree(work, ignore_errors=True)
        result = {
            "part": part,
            "machine": info,
            "wall_s_total": time.monotonic() - start,
            **result,
        }
        (args.out / f"{part}.json").write_text(json.dumps(result, indent=1, default=str) + "\n")
        print(
            f"reliability: {part}: {'ok' if result.get('ok') else 'FAILED'} "
            f"in {result['wall_s_total']:.0f} s "
            f"-> {args.out / (part + '.json')}",
            flush=True,
        )
        if not result.get("ok"):
            failed.append(part)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
