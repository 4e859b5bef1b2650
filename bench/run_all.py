"""`make bench`: every benchmark in one run; prints one JSON object and writes BENCHMARKS.md.

    .venv/bin/python -m bench.run_all [--quick] [--out BENCHMARKS.md] [--json bench.json]

Each part is a module of bench/ (``MODULES``: group.name) with ``run(quick) -> dict``. A part
that fails is reported with its error instead of silently missing. Run it from the repository root
(``-m``: bench/ is a package).
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # see filter_step.py: multi-threaded BLAS under load misleads

import argparse  # noqa: E402
import importlib  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402
from pathlib import Path  # noqa: E402

from bench.common import machine  # noqa: E402

BENCH_DIR = Path(__file__).resolve().parent
# part -> its module under bench/ (grouped by what it measures)
MODULES = {
    "filter_step": "filters.filter_step",
    "pose_step": "filters.pose_step",
    "reproduction": "reproduction.reproduction",
    "node_latency": "nodes.node_latency",
    "node_throughput": "nodes.node_throughput",
    "many_faces": "nodes.many_faces",
    "batch_throughput": "tools.batch_throughput",
    "node_rss": "nodes.node_rss",
}
PARTS = tuple(MODULES)
BACKGROUND = ("node_rss",)
# What `make bench` asks of a part beyond run(quick), so that the whole run stays under 10
# minutes on the shared 2-core machine: both executors side by side in shorter latency phases;
# 2 s throughput trials at 10 % resolution; many faces on the corners of its grid (1 and 8 faces,
# 54 and 478 landmarks; the full grid: bench/nodes/many_faces.py); an RSS soak of 5 minutes in the
# background (the script's own default is 10).
PART_KWARGS: dict[str, dict] = {
    "node_latency": {"executors": ("single_threaded", "events"), "duration_s": (25.0, 8.0)},
    "node_throughput": {"trial_s": 2.0, "resolution": 0.10},
    "many_faces": {"faces": (1, 8), "landmarks": (54, 478), "duration_s": 5.0},
}
FULL_ONLY = ("duration_s", "trial_s", "resolution")  # --quick keeps the parts' own short ones
BACKGROUND_ARGS: dict[str, list[str]] = {"node_rss": ["--duration-s", "300"]}


def run_part(name: str, quick: bool) -> dict:
    """Import the part's module, call its run(quick); time it; catch and report failures."""
    started = time.perf_counter()
    try:
        module = importlib.import_module(f"bench.{MODULES[name]}")
        kwargs = {
            k: v for k, v in PART_KWARGS.get(name, {}).items() if not quick or k not in FULL_ONLY
        }
        result = module.run(quick=quick, **kwargs)
    except Exception as exc:  # a broken benchmark must show in the report, not abort the others
        result = {"error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}
    result["bench_wall_s"] = round(time.perf_counter() - started, 1)
    print(f"bench: {name} done in {result['bench_wall_s']} s", file=sys.stderr)
    return result


def run_parts(parts: list[str], quick: bool) -> dict[str, dict]:
    """Every part in turn, except the 10-minute RSS soak (``BACKGROUND``), which runs from the
    start alongside the others, as its own process (each part owns its ROS environment): a
    30 Hz pipeline in the background is the busy robot CPU the other figures are meant for, and
    it keeps `make bench` under 10 minutes."""
    background = {name: _start_in_background(name, quick) for name in parts if name in BACKGROUND}
    results = {name: run_part(name, quick) for name in parts if name not in BACKGROUND}
    for name, (proc, started) in background.items():
        results[name] = _background_result(proc, started)
        print(
            f"bench: {name} (background) done in {results[name]['bench_wall_s']} s",
            file=sys.stderr,
        )
    return results


def _start_in_background(name: str, quick: bool) -> tuple[subprocess.Popen, float]:
    """bench/<group>/<name>.py as a process that prints its JSON result on stdout."""
    extra = [] if quick else BACKGROUND_ARGS.get(name, [])
    command = [sys.executable, "-m", f"bench.{MODULES[name]}", *(["--quick"] if quick else extra)]
    return (
        subprocess.Popen(command, stdout=subprocess.PIPE, text=True, cwd=BENCH_DIR.parent),
        time.perf_counter(),
    )


def _background_result(proc: subprocess.Popen, started: float) -> dict:
    """The JSON a background part printed, or its failure."""
    stdout, _ = proc.communicate()
    try:
        result = (
            json.loads(stdout)
            if proc.returncode == 0
            else {"error": f"exit code {proc.returncode}"}
        )
    except json.JSONDecodeError as exc:
        result = {"error": f"unreadable output: {exc}", "stdout": stdout[-2000:]}
    result["bench_wall_s"] = round(time.perf_counter() - started, 1)
    result["ran_in_background"] = True
    return result


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--quick", action="store_true", help="short runs (a smoke test, not figures to quote)"
    )
    parser.add_argument("--out", type=Path, default=BENCH_DIR.parent / "BENCHMARKS.md")
    parser.add_argument("--json", type=Path, default=None, help="also write the JSON here")
    parser.add_argument("--parts", nargs="*", default=list(PARTS), choices=PARTS)
    args = parser.parse_args()
    report = {"machine": machine(), "quick": args.quick}
    started = time.perf_counter()
    results = run_parts(args.parts, args.quick)
    report["wall_s"] = round(time.perf_counter() - started, 1)
    report["load_average_end"] = [round(x, 2) for x in os.getloadavg()]
    report.update({name: results[name] for name in args.parts})
    text = json.dumps(report, indent=2)
    print(text)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text + "\n")
    from bench.benchmarks_md import render

    args.out.write_text(render(report))
    print(f"bench: wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
