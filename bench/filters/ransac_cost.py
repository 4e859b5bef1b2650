"""Cost per message of the RANSAC outlier rule (``core.robust.ransac.RansacGate``) against the
plain and
the χ²-gated EKF, one face of N = 54 landmarks, constant-velocity model (the robustness
experiment's ``KALMAN``), 1 mm noise with 5 % of landmarks spiked by 20 mm.

Run with ``nice .venv/bin/python -m bench.filters.ransac_cost [--messages 300]
[--hypotheses 64]``; prints the best of 3 mean µs per predict + update step of each method.
"""

import argparse
import time

import numpy as np

from face_filter.core.filters import make_filter
from face_filter.core.robust.ransac import RansacGate
from face_filter.core.robust.robust_filter import RobustFilter, RobustOptions
from face_filter.data.corruption import CorruptionConfig, corrupt_measurements
from face_filter.data.sequence import ground_truth_m, open_database
from face_filter.research.robustness import GATE_PROBABILITY, KALMAN


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--messages", type=int, default=300)
    parser.add_argument("--hypotheses", type=int, default=64)
    args = parser.parse_args()
    truth = ground_truth_m(open_database(""), 1, 7)[: args.messages]
    z = corrupt_measurements(truth, CorruptionConfig(outlier_probability=0.05), 0, 1, 7, [0])[0]
    builders = {
        "ekf": lambda: make_filter("ekf", KALMAN, 54, "fast"),
        "gated_ekf": lambda: RobustFilter(
            make_filter("ekf", KALMAN, 54, "fast"), RobustOptions(GATE_PROBABILITY)
        ),
        "ransac_ekf": lambda: RansacGate(
            make_filter("ekf", KALMAN, 54, "fast"), hypotheses=args.hypotheses
        ),
    }
    for name, build in builders.items():
        best = np.inf
        for _ in range(3):
            filt = build()
            filt.initialize(z[0])
            started = time.perf_counter()
            for k in range(1, len(z)):
                filt.predict(1 / 30)
                filt.update(z[k])
            best = min(best, (time.perf_counter() - started) / (len(z) - 1))
        print(f"{name:>11}: {best * 1e6:8.0f} µs per message (N = 54, best of 3 × {len(z) - 1})")


if __name__ == "__main__":
    main()
