"""Wall time of the paper's full offline reproduction with the fast path.

Both cases × 10 users × 12 videos × 300 frames × 100 realizations × EKF and UKF:
    .venv/bin/python -m bench.reproduction.reproduction [--quick] [--users 10] [--realizations 100]
Prints one JSON object: wall time per case, filtered frames per second.
"""

import argparse
import json
import os
import platform
import sys
import time

from face_filter.data.sequence import open_database
from face_filter.research.paper import CASES, default_case_setup, run_experiment, summarize


def run(quick: bool = False, users: int | None = None, realizations: int | None = None) -> dict:
    """Both cases at full size (10 users, 100 realizations), or 2 users × 20 with ``quick``."""
    users = users or (2 if quick else 10)
    realizations = realizations or (20 if quick else 100)
    db = open_database()
    out = {
        "users": users,
        "videos_per_user": 12,
        "realizations": realizations,
        "filters": ["ekf", "ukf"],
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "cases": {},
    }
    started = time.perf_counter()
    for case in CASES:
        result = run_experiment(
            default_case_setup(case),
            db,
            range(1, users + 1),
            None,
            realizations,
            seed=0,
            workers=os.cpu_count() or 1,
        )
        summary = summarize(result, "all", -1)
        out["cases"][case] = {
            "wall_s": round(result.wall_s, 2),
            "filtered_frames_per_s": round(summary["filtered_frames_per_s"]),
            "mean_mse_mm2": {k: v["mean_mse_mm2"] for k, v in summary["filters"].items()},
        }
        print(f"{case}: {result.wall_s:.1f} s", file=sys.stderr)
    out["total_wall_s"] = round(time.perf_counter() - started, 2)
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--users", type=int)
    parser.add_argument("--realizations", type=int)
    args = parser.parse_args()
    print(json.dumps(run(args.quick, args.users, args.realizations), indent=2))
