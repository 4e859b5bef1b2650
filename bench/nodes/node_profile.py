"""Where a filter node's time goes: py-spy samples ``ukf_node`` (or ``ekf_node``, the relay) under
load.

Starts the target node in an isolated domain, drives it from the probe at ``--rate`` Hz for
``--duration-s``, and meanwhile runs ``py-spy record --pid PID --format raw`` on it (py-spy is not
a project dependency: ``.venv/bin/pip install py-spy``). The collapsed stacks are summarised as the
share of samples (``--idle`` included, so the share of *busy* samples is given as well) spent in
each function, self and inclusive, plus the main steps of the node's callback. One JSON object on
stdout, a table on stderr, the raw stacks kept with ``--out``.

    .venv/bin/python -m bench.nodes.node_profile [--target ukf] [--rate 300] [--duration-s 20]
    [--out FILE]
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

# noqa: E402
from bench.common import Probe, bench_session, latency_stats, log, machine, main_for, ros_context

# Frames that mark a step of the node's per-message work (substring of the collapsed frame).
STEPS = {
    "callback total (_handle_measurement / relay)": ("_handle_measurement ", "_relay "),
    "parse: parse_pointcloud2": ("parse_pointcloud2 ",),
    "decode: cloud_to_points": ("cloud_to_points ",),
    "tracker.process (predict + update)": ("process (face_filter/core/tracker.py",),
    "encode: estimate_cdr": ("estimate_cdr ",),
    "publish (serialize + rmw)": ("publish (rclpy/publisher.py",),
    "diagnostics window": ("add_processed ",),
    "rclpy executor (wait, take, dispatch)": ("rclpy/executors.py",),
    "waiting (rcl wait, idle)": ("_wait_for_ready_callbacks", "wait (rclpy"),
}


def py_spy() -> str:
    """Path of py-spy (next to this interpreter, or on PATH)."""
    local = Path(sys.prefix) / "bin" / "py-spy"
    path = str(local) if local.is_file() else shutil.which("py-spy")
    if not path:
        raise SystemExit(
            "py-spy not found: .venv/bin/pip install py-spy (not a project dependency)"
        )
    return path


def summarise(raw: str, top: int = 25) -> dict[str, Any]:
    """Collapsed stacks ('f1;f2;f3 count' lines) → sample shares per function and per step."""
    total, busy = 0, 0
    self_counts, incl_counts, step_counts = Counter(), Counter(), Counter()
    for line in raw.splitlines():
        stack, _, count_text = line.rpartition(" ")
        if not stack or not count_text.isdigit():
            continue
        count = int(count_text)
        frames = stack.split(";")
        total += count
        idle = (
            any("_wait_for_ready_callbacks" in f or "wait (rclpy" in f for f in frames[-3:])
            or "wait_for_ready_callbacks" in frames[-1]
        )
        if not idle:
            busy += count
        self_counts[frames[-1]] += count
        for f in set(frames):
            incl_counts[f] += count
        for step, marks in STEPS.items():
            if any(m in f for f in frames for m in marks):
                step_counts[step] += count
    share = (lambda c: round(100.0 * c / total, 2)) if total else (lambda c: 0.0)
    return {
        "samples": total,
        "busy_samples": busy,
        "busy_percent": share(busy),
        "steps_percent_of_samples": {s: share(step_counts[s]) for s in STEPS},
        "top_self_percent": [[f, share(c)] for f, c in self_counts.most_common(top)],
        "top_inclusive_percent": [[f, share(c)] for f, c in incl_counts.most_common(top)],
    }


def run(
    quick: bool = False,
    target: str = "ukf",
    rate: float = 300.0,
    duration_s: float | None = None,
    sample_rate: int = 500,
    out: str | None = None,
    native: bool = False,
    keep: bool = False,
) -> dict[str, Any]:
    """Profile ``target`` under a ``rate`` Hz load for ``duration_s`` (quick: 6 s)."""
    duration_s = duration_s or (6.0 if quick else 20.0)
    spy = py_spy()
    result: dict[str, Any] = {
        "benchmark": "node_profile",
        "machine": machine(),
        "target": target,
        "rate_hz": rate,
        "duration_s": duration_s,
        "py_spy_rate_hz": sample_rate,
    }
    with bench_session(keep) as session:
        node = session.start_target(target)
        with ros_context(session) as context:
            probe = Probe(context, [target])
            try:
                probe.wait_matched(session)
                events = [(k / rate, target) for k in range(int(rate * 1.0))]
                probe.play(events)  # warm-up
                probe.drain()
                probe.clear()
                raw_path = session.work / "py-spy.raw"
                spy_proc = subprocess.Popen(
                    [
                        spy,
                        "record",
                        "--pid",
                        str(node.pid),
                        "--rate",
                        str(sample_rate),
                        "--format",
                        "raw",
                        *(["--native"] if native else ["--nonblocking"]),
                        "--idle",
                        "--duration",
                        str(int(duration_s) + 1),
                        "--output",
                        str(raw_path),
                    ],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.PIPE,
                )
                time.sleep(0.5)
                try:
                    probe.play([(k / rate, target) for k in range(int(rate * duration_s))])
                    probe.drain()
                    _, err = spy_proc.communicate(timeout=duration_s + 30)
                finally:
                    if spy_proc.poll() is None:
                        spy_proc.kill()
                        spy_proc.wait()
                result["latency_under_profiler"] = latency_stats(probe.records[target])
            finally:
                probe.destroy()
        if not raw_path.is_file():
            raise SystemExit(f"py-spy wrote nothing: {err.decode(errors='replace')[-500:]}")
        raw = raw_path.read_text()
        if out:
            Path(out).write_text(raw)
            result["raw_stacks"] = str(Path(out).resolve())
    result["profile"] = summarise(raw)
    log(format_profile(result))
    return result


def format_profile(result: dict[str, Any]) -> str:
    p = result["profile"]
    lines = [
        f"{result['target']} at {result['rate_hz']:g} Hz: {p['samples']} samples, "
        f"busy {p['busy_percent']:.1f} %"
    ]
    lines += [f"  {pct:6.2f} %  {step}" for step, pct in p["steps_percent_of_samples"].items()]
    lines.append("  top self:")
    lines += [f"  {pct:6.2f} %  {f}" for f, pct in p["top_self_percent"][:15]]
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--target", default="ukf", choices=["ukf", "ekf", "relay", "relay_raw"])
    parser.add_argument("--rate", type=float, default=300.0, help="load, Hz")
    parser.add_argument("--duration-s", type=float)
    parser.add_argument("--sample-rate", type=int, default=500, help="py-spy samples per second")
    parser.add_argument("--out", help="keep the raw collapsed stacks here")
    parser.add_argument("--native", action="store_true", help="py-spy --native: C/C++ frames too")
    parser.add_argument("--keep", action="store_true")
    return parser


if __name__ == "__main__":
    main_for(run, build_parser)
