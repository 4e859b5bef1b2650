"""Peak RSS and RSS drift of the pipeline's nodes over a run at 30 Hz.

Starts ``evaluator_node`` (recording its bag into a temp folder), ``ukf_node`` (and optionally
``ekf_node``, its output remapped to ``landmarks/filtered_ekf`` and scored too) and then
``publisher_node`` looping the embedded sequence at 30 fps (``loop:=true``, ``rate_scale:=1``) in
an isolated domain, and samples every node's ``VmRSS`` and ``VmHWM`` (peak) from
``/proc/PID/status`` every ``sample_s`` for ``duration_s`` from the start of playback.

Per node: peak RSS (``VmHWM`` at the end: the whole life, start-up included), RSS after warm-up
(median of the samples in the ``window_s`` after ``warmup_s``), RSS at the end (median of the last
``window_s``), drift = end / after-warm-up − 1 in %, the least-squares slope after warm-up
(MiB/min) and the mean CPU use. At the end the publisher, the filters and the evaluator get SIGINT
in that order; the evaluator's summary.json gives the frames scored, to show the pipeline ran
throughout.

Target: drift < 5 % over 10 minutes (the default ``--duration-s 600``; ``--quick`` = 30
s).

    .venv/bin/python -m bench.nodes.node_rss [--quick] [--duration-s 600] [--warmup-s 60] [--ekf]
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np

from bench.common import bench_session, log, machine, main_for  # noqa: E402

TARGET_DRIFT_PERCENT = 5.0
PLAYBACK_TIMEOUT_S = 60.0
KIB_PER_MIB = 1024.0


def wait_for_playback(session, publisher, timeout_s: float = PLAYBACK_TIMEOUT_S) -> float:
    """Seconds until the publisher logs that playback started (its subscribers matched)."""
    start_s = time.monotonic()
    while "playing at rate_scale" not in publisher.tail(50):
        session.check_alive()
        if time.monotonic() - start_s > timeout_s:
            raise RuntimeError(
                f"publisher did not start playing within {timeout_s} s:\n{publisher.tail()}"
            )
        time.sleep(0.05)
    return time.monotonic() - start_s


def rss_summary(
    times_s: np.ndarray, rss_kib: np.ndarray, hwm_kib: int, warmup_s: float, window_s: float
) -> dict[str, Any]:
    """Peak, after-warm-up, end, drift and slope of one node's RSS samples."""
    after = (times_s >= warmup_s) & (times_s < warmup_s + window_s)
    end = times_s >= times_s[-1] - window_s
    settled = times_s >= warmup_s
    base = float(np.median(rss_kib[after])) if after.any() else float(rss_kib[0])
    last = float(np.median(rss_kib[end]))
    slope = (
        float(np.polyfit(times_s[settled] / 60.0, rss_kib[settled], 1)[0]) / KIB_PER_MIB
        if settled.sum() >= 3
        else float("nan")
    )
    return {
        "peak_rss_mib": hwm_kib / KIB_PER_MIB,
        "rss_after_warmup_mib": base / KIB_PER_MIB,
        "rss_end_mib": last / KIB_PER_MIB,
        "max_rss_sampled_mib": float(rss_kib.max()) / KIB_PER_MIB,
        "drift_percent": 100.0 * (last / base - 1.0),
        "slope_mib_per_min": slope,
    }


def run(
    quick: bool = False,
    duration_s: float | None = None,
    warmup_s: float | None = None,
    window_s: float | None = None,
    sample_s: float = 1.0,
    ekf: bool = False,
    keep: bool = False,
) -> dict[str, Any]:
    """RSS of publisher_node (looping), ukf_node (ekf_node), evaluator_node over ``duration_s``."""
    duration_s = duration_s or (30.0 if quick else 600.0)
    warmup_s = warmup_s if warmup_s is not None else min(60.0, max(5.0, duration_s / 6.0))
    window_s = window_s or max(3.0, min(30.0, duration_s / 20.0))
    if warmup_s + 2 * window_s > duration_s:
        raise ValueError(
            f"duration {duration_s} s too short for warm-up {warmup_s} s "
            f"+ 2 windows of {window_s} s"
        )
    start_s = time.monotonic()
    result: dict[str, Any] = {
        "benchmark": "node_rss",
        "quick": quick,
        "machine": machine(),
        "rate_hz": 30.0,
        "duration_s": duration_s,
        "warmup_s": warmup_s,
        "window_s": window_s,
        "sample_s": sample_s,
        "nodes": {},
    }
    with bench_session(keep) as session:
        out_dir = session.work / "evaluator"
        estimates = ["landmarks/filtered"] + (["landmarks/filtered_ekf"] if ekf else [])
        processes = {
            "evaluator_node": session.start(
                "evaluator_node",
                ["@evaluator_node"],
                [
                    "-p",
                    f"output_dir:={out_dir}",
                    "-p",
                    f"estimate_topics:=[{', '.join(estimates)}]",
                ],
            )
        }
        processes["ukf_node"] = session.start("ukf_node", ["@ukf_node"])
        if ekf:
            processes["ekf_node"] = session.start(
                "ekf_node", ["@ekf_node"], ["-r", "landmarks/filtered:=landmarks/filtered_ekf"]
            )
        measured_subscribers = 1 + len(estimates)
        processes["publisher_node"] = session.start(
            "publisher_node",
            ["@publisher_node"],
            [
                "-p",
                "loop:=true",
                "-p",
                "rate_scale:=1.0",
                "-p",
                "fps:=30.0",
                "-p",
                "wait_for_subscribers:=1",
                "-p",
                f"wait_for_measured_subscribers:={measured_subscribers}",
            ],
        )
        result["playback_started_after_s"] = wait_for_playback(
            session, processes["publisher_node"]
        )
        playing_since = time.monotonic()
        log(
            f"node_rss: domain {session.domain_id}, playing; sampling for {duration_s:g} s "
            f"(warm-up {warmup_s:g} s, windows {window_s:g} s)"
        )
        t0 = time.monotonic()
        cpu0 = {name: p.cpu_s() for name, p in processes.items()}
        times, rss = [], {name: [] for name in processes}
        next_report = t0 + 60.0
        while (now := time.monotonic()) - t0 < duration_s:
            session.check_alive()
            times.append(now - t0)
            for name, p in processes.items():
                rss[name].append(p.memory_kib()["VmRSS"])
            if now >= next_report:
                log(
                    f"  {now - t0:5.0f} s: "
                    + ", ".join(f"{n} {v[-1] / KIB_PER_MIB:.1f} MiB" for n, v in rss.items())
                )
                next_report += 60.0
            time.sleep(max(0.0, t0 + len(times) * sample_s - time.monotonic()))
        elapsed = time.monotonic() - t0
        hwm = {name: p.memory_kib()["VmHWM"] for name, p in processes.items()}
        cpu = {name: (p.cpu_s() - cpu0[name]) / elapsed for name, p in processes.items()}
        # stop in pipeline order, so the evaluator sees everything and writes its summary
        played_s = time.monotonic() - playing_since
        for name in ("publisher_node", "ukf_node", "ekf_node", "evaluator_node"):
            if name in processes:
                result.setdefault("exit_codes", {})[name] = processes[name].stop()
        summary_path = out_dir / "summary.json"
        if summary_path.is_file():
            summary = json.loads(summary_path.read_text())
            result["frames_scored"] = {
                topic: stats.get("frames") for topic, stats in summary["topics"].items()
            }
            result["ground_truth_frames"] = summary["ground_truth"]["frames"]
            result["expected_frames_about"] = int(30.0 * played_s)
        bag = out_dir / "bag"
        result["bag_mib"] = (
            (sum(f.stat().st_size for f in bag.glob("*")) / 2**20) if bag.is_dir() else None
        )
    t = np.asarray(times)
    for name in processes:
        node = rss_summary(t, np.asarray(rss[name], dtype=float), hwm[name], warmup_s, window_s)
        node["cpu_percent"] = 100.0 * cpu[name]
        result["nodes"][name] = node
    result["target_drift_percent"] = TARGET_DRIFT_PERCENT
    result["meets_target"] = {
        n: abs(v["drift_percent"]) < TARGET_DRIFT_PERCENT for n, v in result["nodes"].items()
    }
    result["samples"] = len(times)
    result["wall_s"] = time.monotonic() - start_s
    log(format_table(result))
    return result


def format_table(result: dict[str, Any]) -> str:
    lines = [
        f"RSS over {result['duration_s']:g} s at 30 Hz "
        f"(MiB; drift = end vs after {result['warmup_s']:g} s)",
        f"  {'node':<16}{'peak':>8}{'warm':>8}{'end':>8}{'drift %':>9}{'MiB/min':>9}{'cpu %':>7}",
    ]
    for name, v in result["nodes"].items():
        lines.append(
            f"  {name:<16}{v['peak_rss_mib']:>8.1f}{v['rss_after_warmup_mib']:>8.1f}"
            f"{v['rss_end_mib']:>8.1f}"
            f"{v['drift_percent']:>9.2f}{v['slope_mib_per_min']:>9.3f}{v['cpu_percent']:>7.1f}"
        )
    if "frames_scored" in result:
        lines.append(
            f"  frames scored {result['frames_scored']} of ~{result.get('expected_frames_about')}"
        )
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="30 s instead of 600 s")
    parser.add_argument(
        "--duration-s", type=float, help="sampling time from playback start (default 600)"
    )
    parser.add_argument(
        "--warmup-s", type=float, help="drift is measured from here (default duration/6, ≤ 60)"
    )
    parser.add_argument("--window-s", type=float, help="median window at warm-up and at the end")
    parser.add_argument("--sample-s", type=float, default=1.0)
    parser.add_argument("--ekf", action="store_true", help="also run ekf_node")
    parser.add_argument("--keep", action="store_true", help="keep logs and the evaluator's bag")
    return parser


if __name__ == "__main__":
    main_for(run, build_parser)
