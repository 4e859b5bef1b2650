"""The node-level benchmarks in one call: latency, lossless rate, RSS.

    from bench.nodes.__main__ import run; report = run(quick=True)
    .venv/bin/python -m bench.nodes [--quick] [--parts node_latency node_throughput node_rss]

Each part is its own script beside this one (``node_latency.py``, ``node_throughput.py``,
``node_rss.py``) with ``run(quick: bool = False, ...) -> dict`` and the same command line; they run
one after the other (never together: they would load the same two cores); BENCHMARKS.md has their
run times.
"""

from __future__ import annotations

import argparse
import importlib
import json
import time
import traceback
from typing import Any

PARTS = ("node_latency", "node_throughput", "node_rss")


def run(quick: bool = False, parts: tuple[str, ...] | list[str] = PARTS) -> dict[str, Any]:
    """``{part: part.run(quick)}``; a part that fails is reported with its error."""
    from bench.common import rounded

    report: dict[str, Any] = {"quick": quick}
    for name in parts:
        started = time.perf_counter()
        try:
            report[name] = importlib.import_module(f"bench.nodes.{name}").run(quick=quick)
        except Exception as exc:  # noqa: BLE001 — one broken part must not hide the others
            report[name] = {
                "error": f"{type(exc).__name__}: {exc}",
                "traceback": traceback.format_exc(),
            }
        report[name]["bench_wall_s"] = round(time.perf_counter() - started, 1)
    return rounded(report)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--parts", nargs="+", default=list(PARTS), choices=PARTS)
    args = parser.parse_args()
    print(json.dumps(run(args.quick, args.parts), indent=2))


if __name__ == "__main__":
    main()
