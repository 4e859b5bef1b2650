"""Measurements behind docs/results/REPRODUCTION.md: run with
`.venv/bin/python -m bench.reproduction.reproduction_study OUT.json`.

1. deterministic-case variants (R = 0 with Q > 0; Q = R = ε) on users 1–8;
2. the stochastic case for each model, for the stream's Δt (1/30 s) and the paper's Δt = 0.01 s;
3. the full-state filterpy UKF (n = 162) against the fast UKF over an α sweep, with filterpy's own
   plain weighted mean and with the centred mean, on user 1 video 1 (300 frames);
4. EKF and UKF fed *different* noise draws (as two separate runs would be) against the 95 % CI;
5. (``--only realism``) the stochastic headline with Student-t and paired intervals over
   realizations, the same with AR(1) measurement noise (ρ = 0.5, 0.9), and the fraction of frames
   at rest in the generator.

Intervals are Student-t (``core.metrics``); a difference gets the paired interval of its
per-realization differences (``paired_difference_interval``).
"""

import json
import sys
import time

import numpy as np

from face_filter.core.filters.reference import ReferenceUKF
from face_filter.core.metrics import mean_confidence_interval, mse_mm2, paired_difference_interval
from face_filter.core.tracker import frame_stamps_ns
from face_filter.data.corruption import CorruptionConfig, corrupt_measurements
from face_filter.data.noise import gaussian_measurements
from face_filter.data.sequence import ground_truth_m, open_database
from face_filter.research.paper import (
    CaseSetup,
    default_case_setup,
    run_experiment,
    run_filter_sequence,
    summarize,
)

USERS = range(1, 9)


def case_means(setup: CaseSetup, realizations: int, seed: int = 0, dt_s: float = 0.0) -> dict:
    result = run_experiment(setup, DB, USERS, None, realizations, seed, dt_s=dt_s)
    summary = summarize(result, "all", -1)
    return {
        name: {k: v[k] for k in ("mean_mse_mm2", "ci95_half_width_mm2", "max_frame_mse_mm2")}
        for name, v in summary["filters"].items()
    } | {"wall_s": round(result.wall_s, 1)}


def deterministic_variants() -> dict:
    base = default_case_setup("deterministic")
    eps = 1e-6  # σ = 1 µm: Q = R = 1e-12 m²
    return {
        "R=0, sigma_w=0.5mm (ours)": case_means(base, 1),
        "Q=R=eps (1 um std)": case_means(
            CaseSetup(
                "deterministic",
                base.filter_config.with_changes(
                    measurement_noise_std=eps, process_noise_std=eps, initial_covariance=eps**2
                ),
                0.0,
            ),
            1,
        ),
    }


def stochastic_models() -> dict:
    base = default_case_setup("stochastic")
    out = {}
    for model in ("random_walk", "constant_velocity", "static"):
        setup = CaseSetup(
            "stochastic", base.filter_config.with_changes(model=model), base.data_noise_std_m
        )
        out[f"{model}, dt from stamps (1/30 s)"] = case_means(setup, 20)
    out["random_walk, paper dt = 0.01 s"] = case_means(base, 20, dt_s=0.01)
    return out


def alpha_sweep() -> dict:
    setup = default_case_setup("stochastic")
    truth = ground_truth_m(DB, 1, 1)
    z = gaussian_measurements(truth, setup.data_noise_std_m, 0, 1, 1, [0])[0]
    stamps = frame_stamps_ns(len(truth), 30.0)
    ekf = run_filter_sequence("ekf", setup.filter_config, z, stamps)
    rows = {}
    for alpha in (1e-3, 1e-2, 1e-1, 1.0):
        config = setup.filter_config.with_changes(alpha=alpha)
        fast = run_filter_sequence("ukf", config, z, stamps)
        row = {
            "fast_ukf_vs_ekf_max_abs_m": float(np.nanmax(np.abs(fast - ekf))),
            "mse_fast_ukf_mm2": float(mse_mm2(fast, truth).mean()),
            "mse_ekf_mm2": float(mse_mm2(ekf, truth).mean()),
        }
        for label, plain in (("filterpy_plain_mean", True), ("filterpy_centred_mean", False)):
            started = time.perf_counter()
            ref = ReferenceUKF(config, truth.shape[1], plain_mean=plain)
            estimates = np.empty_like(z)
            ref.initialize(z[0])
            estimates[0] = ref.positions
            for k in range(1, len(z)):
                ref.predict((stamps[k] - stamps[k - 1]) / 1e9)
                ref.update(z[k])
                estimates[k] = ref.positions
            per_frame_gap = mse_mm2(estimates, truth) - mse_mm2(ekf, truth)
            row[label] = {
                "max_abs_vs_ekf_m": float(np.nanmax(np.abs(estimates - ekf))),
                "max_abs_mse_gap_mm2": float(np.max(np.abs(per_frame_gap))),
                "ms_per_step": 1e3 * (time.perf_counter() - started) / (len(z) - 1),
                "sqrt_fallbacks": ref.sqrt_fallbacks,
            }
        rows[str(alpha)] = row
    return rows


def different_draws() -> dict:
    setup = default_case_setup("stochastic")
    a = summarize(run_experiment(setup, DB, USERS, None, 20, seed=0), "all", -1)["filters"]
    b = summarize(run_experiment(setup, DB, USERS, None, 20, seed=1), "all", -1)["filters"]
    return {
        "ekf_seed0": a["ekf"]["mean_mse_mm2"],
        "ukf_seed1": b["ukf"]["mean_mse_mm2"],
        "gap_mm2": b["ukf"]["mean_mse_mm2"] - a["ekf"]["mean_mse_mm2"],
        "ci95_half_width_ekf": a["ekf"]["ci95_half_width_mm2"],
        "ci95_half_width_ukf": b["ukf"]["ci95_half_width_mm2"],
        "max_user_gap_mm2": max(
            abs(b["ukf"]["per_user_mean_mse_mm2"][u] - a["ekf"]["per_user_mean_mse_mm2"][u])
            for u in a["ekf"]["per_user_mean_mse_mm2"]
        ),
    }


def _interval_report(per_realization: dict) -> dict:
    """Mean ± Student-t half-width per filter, and paired intervals of EKF − raw, UKF − raw,
    UKF − EKF over realizations, from {name: (R,) mean MSE of each realization}."""
    out = {}
    for name, values in per_realization.items():
        mean, half = mean_confidence_interval(values)
        out[name] = {"mean_mse_mm2": float(mean), "t95_half_width_mm2": float(half)}
    for a, b in (("ekf", "raw"), ("ukf", "raw"), ("ukf", "ekf")):
        mean, half = paired_difference_interval(per_realization[a], per_realization[b])
        out[f"{a}-{b}"] = {"mean_mm2": float(mean), "t95_half_width_mm2": float(half)}
    return out


def gaussian_headline(realizations: int) -> dict:
    """The stochastic case's table (users 1–8, Δt from the stamps) with t and paired intervals."""
    result = run_experiment(default_case_setup("stochastic"), DB, USERS, None, realizations, 0)
    per = {
        name: np.mean([v for k, v in result.realization_mse.items() if k[0] == name], axis=0)
        for name in ("ekf", "ukf", "raw")
    }
    return _interval_report(per) | {"realizations": realizations}


def ar1_headline(rho: float, realizations: int) -> dict:
    """The stochastic case with AR(1) noise of the same stationary σ_m = 1 mm (the filters still
    assume white noise of that σ)."""
    setup = default_case_setup("stochastic")
    corruption = CorruptionConfig(noise="ar1", ar1_rho=rho, std_m=setup.data_noise_std_m)
    sums = {name: [] for name in ("ekf", "ukf", "raw")}
    for user in USERS:
        for video in DB.videos(user):
            truth = ground_truth_m(DB, user, video)
            stamps = frame_stamps_ns(len(truth), 30.0)
            z = corrupt_measurements(truth, corruption, 0, user, video, range(realizations))
            sums["raw"].append(mse_mm2(z, truth[None]).mean(axis=1))
            for kind in ("ekf", "ukf"):
                est = run_filter_sequence(kind, setup.filter_config, z, stamps)
                sums[kind].append(mse_mm2(est, truth[None]).mean(axis=1))
    per = {name: np.mean(v, axis=0) for name, v in sums.items()}  # (R,) over videos
    return _interval_report(per) | {"rho": rho, "realizations": realizations}


def rest_fraction() -> dict:
    """Frames whose landmarks do not move from the previous frame, over the embedded database:
    exactly (every landmark within 1e-9 m: the pose is constant) and nearly (< 0.1 mm, 3 mm/s)."""
    still, nearly, frames, tail = 0, 0, 0, []
    for user in DB.users():
        for video in DB.videos(user):
            truth = ground_truth_m(DB, user, video)
            step = np.linalg.norm(np.diff(truth, axis=0), axis=-1).max(axis=-1)  # (T−1,) m
            still += int(np.sum(step < 1e-9))
            nearly += int(np.sum(step < 1e-4))
            frames += len(step)
            moving = np.flatnonzero(step >= 1e-9)
            tail.append(len(step) - 1 - int(moving[-1]) if moving.size else len(step))
    return {
        "frames": frames,
        "still_fraction": still / frames,
        "below_0.1mm_per_frame_fraction": nearly / frames,
        "still_tail_frames_min_max": [int(min(tail)), int(max(tail))],
    }


def realism(realizations: int) -> dict:
    return {
        "gaussian": gaussian_headline(realizations),
        "ar1_rho_0.5": ar1_headline(0.5, realizations),
        "ar1_rho_0.9": ar1_headline(0.9, realizations),
        "rest": rest_fraction(),
    }


if __name__ == "__main__":
    DB = open_database()
    if "--only" in sys.argv:  # --only realism [--realizations R] OUT.json
        args = sys.argv[1:]
        r = int(args[args.index("--realizations") + 1]) if "--realizations" in args else 20
        report = realism(r)
        text = json.dumps(report, indent=2)
        print(text)
        open(args[-1], "w").write(text + "\n")
        sys.exit(0)
    report = {
        "deterministic": deterministic_variants(),
        "stochastic_models": stochastic_models(),
        "alpha_sweep_user1_video1": alpha_sweep(),
        "different_noise_draws": different_draws(),
    }
    text = json.dumps(report, indent=2)
    print(text)
    if len(sys.argv) > 1:
        open(sys.argv[1], "w").write(text + "\n")
