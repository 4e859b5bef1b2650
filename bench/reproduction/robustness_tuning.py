"""The robustness study's tuned parameters, chosen on the held-out users 9–10 only.

    nice .venv/bin/python -m bench.reproduction.robustness_tuning [--realizations 2] [--out DIR]

The robustness table (docs/results/ROBUSTNESS.md) evaluates users 1–4; nothing here touches them.
On users 9 and 10 (all 12 videos, seed 99, ``research.robustness.run_robustness`` in this process
with the module's settings patched per grid point):

- σ_a of the constant-velocity Kalman methods ∈ {0.1, 0.25, 0.5, 1, 2} m/s²: least MSE of the
  plain EKF on the gaussian scenario;
- One Euro min_cutoff ∈ {0.25, 0.5, 1, 2} Hz × β ∈ {15, 30, 60, 120} per (face size/s), face-size
  scaling on, d_cutoff 1 Hz: least MSE on gaussian;
- the χ²₃ gate probability ∈ {0.99, 0.997, 0.999, 0.9999, 0.99999, 0.999999, 0.9999999} of the
  gated EKF (at the tuned σ_a): least MSE averaged over the five scenarios (a gate trades
  clean-data cost for outlier rejection, so it is chosen on all of them).

Prints each grid and the choice, and writes ``DIR/robustness_tuning.json`` (default
``out/robustness_tuning``).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

import face_filter.research.robustness as robustness
from face_filter.data.sequence import open_database

HELD_OUT_USERS = (9, 10)
SEED = 99
SIGMA_A = (0.1, 0.25, 0.5, 1.0, 2.0)
MIN_CUTOFF = (0.25, 0.5, 1.0, 2.0)
BETA = (15.0, 30.0, 60.0, 120.0)
GATES = (0.99, 0.997, 0.999, 0.9999, 0.99999, 0.999999, 0.9999999)


def mse(db, realizations: int, scenarios, method: str, **kwargs) -> dict[str, float]:
    result = robustness.run_robustness(
        db,
        HELD_OUT_USERS,
        None,
        realizations,
        SEED,
        scenarios=scenarios,
        methods=(method,),
        **kwargs,
    )
    return {row["scenario"]: row["mse_mm2"] for row in robustness.table_rows(result)}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--realizations", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("out/robustness_tuning"))
    args = parser.parse_args()
    db = open_database("")
    shipped = {
        "sigma_a": robustness.KALMAN.acceleration_noise_std,
        "min_cutoff": robustness.ONE_EURO.min_cutoff_hz,
        "beta": robustness.ONE_EURO.beta,
        "gate": robustness.GATE_PROBABILITY,
    }
    kalman, one_euro = robustness.KALMAN, robustness.ONE_EURO
    out = {"users": HELD_OUT_USERS, "seed": SEED, "realizations": args.realizations}
    out["sigma_a"] = {}
    for sigma_a in SIGMA_A:
        robustness.KALMAN = replace(kalman, acceleration_noise_std=sigma_a)
        out["sigma_a"][sigma_a] = mse(db, args.realizations, ("gaussian",), "ekf")["gaussian"]
        print(f"sigma_a {sigma_a:g}: ekf gaussian {out['sigma_a'][sigma_a]:.4f} mm²", flush=True)
    best_sigma_a = min(out["sigma_a"], key=out["sigma_a"].get)
    robustness.KALMAN = replace(kalman, acceleration_noise_std=best_sigma_a)
    out["one_euro"] = {}
    for cutoff in MIN_CUTOFF:
        for beta in BETA:
            robustness.ONE_EURO = replace(one_euro, min_cutoff_hz=cutoff, beta=beta)
            value = mse(db, args.realizations, ("gaussian",), "one_euro")["gaussian"]
            out["one_euro"][f"{cutoff:g},{beta:g}"] = value
            print(f"one_euro {cutoff:g} Hz, beta {beta:g}: gaussian {value:.4f} mm²", flush=True)
    best_one_euro = min(out["one_euro"], key=out["one_euro"].get)
    robustness.ONE_EURO = one_euro
    out["gate"] = {}
    scenarios = tuple(robustness.SCENARIOS)
    for gate in GATES:
        per = mse(db, args.realizations, scenarios, "gated_ekf", gate_probability=gate)
        out["gate"][gate] = {**per, "mean": float(np.mean(list(per.values())))}
        cells = ", ".join(f"{s} {v:.4f}" for s, v in per.items())
        print(f"gate {gate}: {cells}; mean {out['gate'][gate]['mean']:.4f} mm²", flush=True)
    best_gate = min(out["gate"], key=lambda g: out["gate"][g]["mean"])
    cutoff, beta = (float(x) for x in best_one_euro.split(","))
    out["chosen"] = {
        "sigma_a": best_sigma_a,
        "min_cutoff": cutoff,
        "beta": beta,
        "gate": best_gate,
    }
    out["shipped"] = shipped
    print(f"chosen on users 9-10: {out['chosen']}; shipped: {shipped}")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "robustness_tuning.json").write_text(json.dumps(out, indent=2, default=str) + "\n")


if __name__ == "__main__":
    main()
