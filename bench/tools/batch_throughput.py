"""Throughput of batch ``face-filter annotate`` (tools.batch): serial, spawned process pool and a
Dask LocalCluster, 1 and 2 workers, on tiny items; the overhead per item and at start.

Items are tiny UPNA-layout datasets (1 user, 1 video, 30 frames), so the work per item is small
and the engines' costs show. Serial runs in this process with the modules already imported (the
steady state of a serial batch). For each engine and worker count the batch is run on ``n`` items
(and, with 1 worker, also on ``n_small``); a line through the two wall times gives the marginal
seconds per item and the start cost (pool: spawning and importing in the workers; Dask: the
client connection and the workers' first imports, the cluster itself started once and timed
apart). The overhead per item is the engine's wall time minus serial's, per item (start included),
and, from the fit, the engine's marginal seconds per item minus serial's.

The machine is shared: ``os.getloadavg()`` is recorded before and after, and the numbers are
only comparable within one run.

    .venv/bin/python -m bench.tools.batch_throughput [--items 12] [--small 4] [--frames 30]
        [--json F]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one thread per worker process, as the batch runs them

import argparse  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from face_filter.data.synthetic import generate_database  # noqa: E402
from face_filter.tools import annotate as _annotate  # noqa: E402, F401  (imported: steady state)
from face_filter.tools.batch import dask_client, run_batch  # noqa: E402

OPTIONS = {"users": None, "videos": None, "scenario": "gaussian", "seed": 0, "fps": 30.0}


def make_items(root: Path, count: int, frames: int = 30) -> list[Path]:
    """``count`` one-video datasets ``root/d00``… of ``frames`` frames, different seeds."""
    return [
        generate_database(root / f"d{k:02d}", users=1, videos=1, frames=frames, seed=k)
        for k in range(count)
    ]


def timed_batch(items, out: Path, workers: int, engine: str, scheduler: str | None = None) -> dict:
    """Wall seconds of one batch, items per second and the mean item seconds (in the worker)."""
    start = time.perf_counter()
    summary = run_batch("annotate", items, out, OPTIONS, workers, scheduler, engine=engine).summary
    wall = time.perf_counter() - start
    if summary["failed"]:
        raise RuntimeError(f"{summary['failed']} items failed: {summary['items']}")
    item_s = [i["seconds"] for i in summary["items"]]
    return {
        "items": len(items),
        "wall_s": wall,
        "items_per_s": len(items) / wall,
        "mean_item_s": sum(item_s) / len(item_s),
    }


def line_fit(small: dict, large: dict) -> dict:
    """Marginal seconds per item and start seconds from two batch sizes."""
    per_item = (large["wall_s"] - small["wall_s"]) / (large["items"] - small["items"])
    return {
        "marginal_s_per_item": per_item,
        "start_s": small["wall_s"] - small["items"] * per_item,
    }


def run(quick: bool = False, items: int = 8, small: int = 3, frames: int = 150) -> dict:
    """``make bench``'s part: ``items`` items of ``frames`` frames (the line fit's smaller batch
    ``small``), big enough that two workers can show a speed-up; ``quick``: 4 and 2 of 30."""
    if quick:
        items, small, frames = 4, 2, 30
    logging.getLogger("distributed").setLevel(logging.ERROR)
    with tempfile.TemporaryDirectory(prefix="batch_bench_") as work:
        return measure(items, small, Path(work), frames)


def measure(n: int, n_small: int, work: Path, frames: int = 30) -> dict:
    """Every engine and worker count of the module docstring on ``n`` items in ``work``."""
    items = make_items(work / "in", n, frames)
    out = work / "out"
    load_before = os.getloadavg()
    results: dict = {}
    serial = timed_batch(items, out / "serial", 1, "serial")
    serial["marginal_s_per_item"] = serial["wall_s"] / n
    results["serial"] = serial
    for workers in (1, 2):
        pool = timed_batch(items, out / f"pool{workers}", workers, "pool")
        if workers == 1:
            small = timed_batch(items[:n_small], out / "pool1_small", 1, "pool")
            pool |= line_fit(small, pool)
        results[f"pool_{workers}"] = pool
    for workers in (1, 2):
        started = time.perf_counter()
        client = dask_client("local", workers)
        cluster_start_s = time.perf_counter() - started
        address = client.scheduler.address
        try:
            if workers == 1:
                small = timed_batch(items[:n_small], out / "dask1_small", 1, "dask", address)
            dask = timed_batch(items, out / f"dask{workers}", workers, "dask", address)
            if workers == 1:
                dask |= line_fit(small, dask)
        finally:
            client.close()
            client.cluster.close()
        dask["cluster_start_s"] = cluster_start_s
        results[f"dask_{workers}"] = dask
    for name, r in results.items():
        if name != "serial":
            r["overhead_with_start_s_per_item"] = (r["wall_s"] - serial["wall_s"]) / n
        if "marginal_s_per_item" in r and name != "serial":
            r["overhead_s_per_item"] = r["marginal_s_per_item"] - serial["marginal_s_per_item"]
        r["speedup_vs_serial"] = r["items_per_s"] / serial["items_per_s"]
    return {
        "items": n,
        "small_items": n_small,
        "frames_per_item": frames,
        "cpu_count": os.cpu_count(),
        "load_before": [round(v, 2) for v in load_before],
        "load_after": [round(v, 2) for v in os.getloadavg()],
        "results": results,
    }


def table(report: dict) -> str:
    """The results as a Markdown table."""
    rows = [
        "| engine | items/s | × serial | wall s | item s (worker) | overhead s/item "
        "(with start) | marginal overhead s/item | start s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, r in report["results"].items():
        start = r.get("start_s")
        cells = [
            name,
            f"{r['items_per_s']:.2f}",
            f"{r['speedup_vs_serial']:.2f}",
            f"{r['wall_s']:.1f}",
            f"{r['mean_item_s']:.3f}",
            f"{r['overhead_with_start_s_per_item']:.3f}" if name != "serial" else "",
            f"{r['overhead_s_per_item']:.3f}" if "overhead_s_per_item" in r else "",
            "" if start is None else f"{start:.1f}",
        ]
        if "cluster_start_s" in r:
            cells[-1] += f" (+ cluster {r['cluster_start_s']:.1f})"
        rows.append("| " + " | ".join(cells) + " |")
    load = f"load average before {report['load_before']}, after {report['load_after']}"
    size = f"{report['items']} items of {report['frames_per_item']} frames"
    return "\n".join(rows) + f"\n\n{size}, {report['cpu_count']} cores; {load}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--items", type=int, default=12)
    parser.add_argument("--small", type=int, default=4, help="the smaller batch of the line fit")
    parser.add_argument("--frames", type=int, default=30, help="frames per item (video)")
    parser.add_argument("--json", type=Path, help="also write the report here")
    args = parser.parse_args()
    if not 1 <= args.small < args.items:
        parser.error("--small must be >= 1 and below --items")
    report = run(items=args.items, small=args.small, frames=args.frames)
    print(json.dumps(report, indent=2))
    print(table(report))
    if args.json:
        args.json.write_text(json.dumps(report, indent=2) + "\n")


if __name__ == "__main__":
    main()
