"""The scale of the stochastic MSE traces against σ_m, Δt and the reading of "12 time frames".

Run with ``nice .venv/bin/python -m bench.reproduction.noise_scale_sweep OUT.json [--users 1-8]
[--realizations 5]``. For σ_m ∈ {0.05, 0.1, 0.3, 1} mm (data noise = the filters' R, as in the
stochastic case) and Δt ∈ {0.01 s, 1/30 s}, the random-walk EKF/UKF (σ_w = 0.5 mm, σ_v =
0.05 m/s) over users × 12 videos × 300 frames, and per frame mode (``paper.FRAME_MODES``) the
curves the figures draw, one per user (``figures._user_series``). Per setting and mode:

- ``mean``: mean of the curves' points (mm²);
- ``base``: the median over users of each curve's median point (the level a figure's eye reads);
- ``peak``: the largest point of any user's curve;
- ``above_0.4``: the fraction of points above 0.4 mm² (the paper's smaller spike).

The paper's figures show a base "close to zero" with sparse spikes of 0.4–1.

``--figures DIR`` instead writes the per-user MSE figures of users 1–4 in every frame mode for
(σ_m, Δt) = (1 mm, 0.01 s) and (0.3 mm, 0.01 s), as DIR/frames_<mode>_sigma<σ>mm.png.
"""

import argparse
import json
import time

import numpy as np

from face_filter.cli_args import parse_range
from face_filter.data.sequence import open_database
from face_filter.research.figures import _user_series
from face_filter.research.paper import (
    FRAME_MODES,
    CaseSetup,
    default_case_setup,
    run_experiment,
)

SIGMAS_MM = (0.05, 0.1, 0.3, 1.0)
DTS_S = {"0.01": 0.01, "1/30": 0.0}  # 0.0: Δt from the 30 fps stamps


def curve_stats(result, name: str, users, mode: str) -> dict:
    curves = [_user_series(result, name, u, mode, -1)[1] for u in users]
    points = np.concatenate(curves)
    return {
        "mean": float(points.mean()),
        "base": float(np.median([np.median(c) for c in curves])),
        "peak": float(points.max()),
        "above_0.4": float(np.mean(points > 0.4)),
    }


def write_figures(db, base: CaseSetup, args) -> None:
    import shutil
    import tempfile
    from pathlib import Path

    from face_filter.research.figures import plot_mse_panels

    out = Path(args.figures)
    out.mkdir(parents=True, exist_ok=True)
    for sigma_mm in (1.0, 0.3):
        sigma_m = sigma_mm / 1000.0
        setup = CaseSetup(
            "stochastic", base.filter_config.with_changes(measurement_noise_std=sigma_m), sigma_m
        )
        result = run_experiment(setup, db, [1, 2, 3, 4], None, args.realizations, 0, dt_s=0.01)
        for mode in FRAME_MODES:
            with tempfile.TemporaryDirectory() as tmp:
                (path,) = plot_mse_panels(result, Path(tmp), mode, -1)
                target = out / f"frames_{mode}_sigma{sigma_mm:g}mm.png"
                shutil.move(path, target)
                print(f"wrote {target}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("out")
    parser.add_argument("--users", type=parse_range, default=parse_range("1-8"))
    parser.add_argument("--realizations", type=int, default=5)
    parser.add_argument("--figures", default="")
    args = parser.parse_args()
    db = open_database("")
    base = default_case_setup("stochastic")
    if args.figures:
        write_figures(db, base, args)
        return
    rows = []
    started = time.perf_counter()
    for dt_name, dt_s in DTS_S.items():
        for sigma_mm in SIGMAS_MM:
            sigma_m = sigma_mm / 1000.0
            setup = CaseSetup(
                "stochastic",
                base.filter_config.with_changes(measurement_noise_std=sigma_m),
                sigma_m,
            )
            result = run_experiment(setup, db, args.users, None, args.realizations, 0, dt_s=dt_s)
            row = {"sigma_m_mm": sigma_mm, "dt_s": dt_name, "modes": {}}
            for mode in FRAME_MODES:
                row["modes"][mode] = {
                    name: curve_stats(result, name, args.users, mode)
                    for name in ("ekf", "ukf", "raw")
                }
            rows.append(row)
            ekf = row["modes"]["all"]["ekf"]
            print(
                f"sigma {sigma_mm} mm dt {dt_name}: EKF all mean {ekf['mean']:.4g} "
                + " ".join(
                    f"{m} base {row['modes'][m]['ekf']['base']:.3g} "
                    f"peak {row['modes'][m]['ekf']['peak']:.3g}"
                    for m in FRAME_MODES
                ),
                flush=True,
            )
    summary = {
        "users": list(args.users),
        "videos": "all 12",
        "frames": 300,
        "realizations": args.realizations,
        "seed": 0,
        "model": "random_walk, sigma_w 0.5 mm, sigma_v 0.05 m/s, R = sigma_m^2",
        "rows": rows,
        "wall_s": round(time.perf_counter() - started, 1),
    }
    with open(args.out, "w") as f:
        json.dump(summary, f, indent=1)
    print(f"wrote {args.out} in {summary['wall_s']} s")


if __name__ == "__main__":
    main()
