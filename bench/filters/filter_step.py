"""Filter step cost: fast vs filterpy reference vs a plain dense numpy Kalman filter.

    .venv/bin/python -m bench.filters.filter_step [--quick] [--only-ratios] [--repeats R]

One predict + update per step, all landmarks visible, median over many steps (1000 for the fast
filters; fewer for the slow ones, stated in the output). Every figure in a row comes from the same
run, so the ratios are the meaningful numbers on a shared machine. Also reports the arithmetic a
step needs (flop counts below) and the fraction of the machine's measured numpy peak it reaches.

Flop counts per coordinate and step (m = 1 models, counted from
``ScalarAxisEKF``/``ScalarAxisUKF``): EKF 15 (predict 1; y, S, K, x 5; Joseph p 6; NIS 3), UKF 48
(two square roots 3+3, two 3-point unscented transforms 14+14, mean/variance updates 9, NIS 3, x/p
update 2). For ``constant_velocity`` (m = 2, counted from ``VelocityAxisEKF``/``VelocityAxisUKF``
on (p00, p01, p11)): EKF 26 (predict: state 2, covariance 9; update: y, S, K 4; x, v 4; p00, p01,
p11 4; NIS 3), UKF 45 (the EKF's 26, the floor G = P + εI and its positive-definiteness test 8
twice, the floor removed from p00, p01 and p00 clipped 3). ``--only-ratios`` times the
constant-velocity and random-walk filters interleaved (and the general 2 × 2 path that the closed
form replaced), which is how their ratio is measured on a loaded machine. The dense filter on
n = 3N·m states costs ≈ 14 n³ (predict F P Fᵀ: 4n³; update H P Hᵀ, solve, K: ≈ 4n³; Joseph form:
6n³).
"""

from __future__ import annotations

import os

# Single-threaded BLAS before numpy loads: on this 2-core machine a multi-threaded OpenBLAS under
# any other load made filterpy's 162-state steps 10-15x slower (22.6 -> 372 ms a UKF step,
# measured), which would flatter the fast path. A robot's busy CPU is the same situation.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from bench.common import ratio_summary  # noqa: E402
from face_filter.core.filters import BatchedEKF, BatchedUKF, make_filter  # noqa: E402
from face_filter.core.filters.models import MODEL_NAMES, FilterConfig, make_model  # noqa: E402

DT_S = 1.0 / 30.0
FLOPS_PER_COORDINATE = {("ekf", 1): 15, ("ukf", 1): 48, ("ekf", 2): 26, ("ukf", 2): 45}


class DenseNumpyKF:
    """The plain full-state Kalman filter one would write with numpy (the linear models make it
    the EKF and the UKF at once): x (n,), P (n, n)."""

    def __init__(self, config: FilterConfig, n_landmarks: int, z0: np.ndarray) -> None:
        model = make_model(config)
        blocks = np.eye(n_landmarks)
        self.F = np.kron(blocks, model.transition_matrix(DT_S))
        self.Q = np.kron(blocks, model.process_covariance(DT_S))
        n = self.F.shape[0]
        self.H = np.eye(n)[[i * model.state_dim + a for i in range(n_landmarks) for a in range(3)]]
        self.R = model.measurement_variance() * np.eye(len(self.H))
        self.x = np.zeros(n)
        self.x[[i * model.state_dim + a for i in range(n_landmarks) for a in range(3)]] = (
            z0.ravel()
        )
        self.P = np.kron(blocks, model.initial_covariance())
        self.I = np.eye(n)

    def step(self, z: np.ndarray) -> None:
        self.x = self.F @ self.x
        self.P = self.F @ self.P @ self.F.T + self.Q
        PHt = self.P @ self.H.T
        S = self.H @ PHt + self.R
        K = np.linalg.solve(S, PHt.T).T
        self.x = self.x + K @ (z.ravel() - self.H @ self.x)
        I_KH = self.I - K @ self.H
        self.P = I_KH @ self.P @ I_KH.T + K @ self.R @ K.T


def median_step_us(step, steps: int) -> float:
    """Median wall time of ``step()`` in µs over ``steps`` calls (after 3 warm-up calls)."""
    for _ in range(3):
        step()
    times = np.empty(steps)
    for i in range(steps):
        t0 = time.perf_counter_ns()
        step()
        times[i] = time.perf_counter_ns() - t0
    return float(np.median(times) / 1e3)


def measurement(n_landmarks: int) -> np.ndarray:
    return 0.6 + np.random.default_rng(n_landmarks).normal(scale=1e-3, size=(n_landmarks, 3))


def fast_step_us(kind: str, config: FilterConfig, n_landmarks: int, steps: int) -> float:
    filt = make_filter(kind, config, n_landmarks)
    z = measurement(n_landmarks)
    filt.initialize(z)
    return median_step_us(lambda: (filt.predict(DT_S), filt.update(z)), steps)


def reference_step_us(kind: str, config: FilterConfig, n_landmarks: int, steps: int) -> float:
    filt = make_filter(kind, config, n_landmarks, "reference")
    z = measurement(n_landmarks)
    filt.initialize(z)
    return median_step_us(lambda: (filt.predict(DT_S), filt.update(z)), steps)


def dense_step_us(config: FilterConfig, n_landmarks: int, steps: int) -> float:
    z = measurement(n_landmarks)
    kf = DenseNumpyKF(config, n_landmarks, z)
    return median_step_us(lambda: kf.step(z), steps)


def numpy_peaks() -> dict:
    """Measured GFLOP/s of numpy here: a 1000×1000 matrix product (BLAS peak) and a fused
    elementwise a·b + c over 1e6 doubles (the kind of work the fast filters do)."""
    a = np.random.rand(1000, 1000)
    gemm_s = min(_timed(lambda: a @ a) for _ in range(5))
    x, y, out = np.random.rand(3, 1_000_000)
    elem_s = min(_timed(lambda: np.add(np.multiply(x, y, out=out), y, out=out)) for _ in range(20))
    small = np.random.rand(54 * 3)
    call_s = min(_timed(lambda: np.multiply(small, small)) for _ in range(200))
    return {
        "gemm_gflops": 2e9 / gemm_s / 1e9,
        "elementwise_gflops": 2e6 / elem_s / 1e9,
        "small_array_call_us": call_s * 1e6,
    }


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def run(quick: bool = False) -> dict:
    fast_steps = 200 if quick else 1000
    sizes = (10, 54) if quick else (10, 54, 200, 1000)
    peaks = numpy_peaks()
    rows = []
    for model in MODEL_NAMES:
        config = FilterConfig(model=model)
        m = make_model(config).axis_dim
        for n in sizes:
            dense = dense_step_us(config, n, 5 if n >= 200 else 50) if n <= 200 else None
            for kind in ("ekf", "ukf"):
                row = {
                    "model": model,
                    "kind": kind,
                    "n_landmarks": n,
                    "fast_us": fast_step_us(kind, config, n, fast_steps),
                    "dense_numpy_us": dense,
                }
                slow = n <= 54 and not (quick and kind == "ukf" and model == "constant_velocity")
                row["filterpy_us"] = (
                    reference_step_us(kind, config, n, 20 if kind == "ukf" else 100)
                    if slow
                    else None
                )
                flops = FLOPS_PER_COORDINATE[(kind, m)] * 3 * n
                row["flops_per_step"] = flops
                row["gflops"] = flops / row["fast_us"] / 1e3
                row["fraction_of_elementwise_peak"] = row["gflops"] / peaks["elementwise_gflops"]
                for other in ("filterpy_us", "dense_numpy_us"):
                    if row[other]:
                        row[f"speedup_vs_{other[:-3]}"] = row[other] / row["fast_us"]
                rows.append(row)
                print(
                    f"{model:18s} {kind} N={n:5d} fast {row['fast_us']:9.1f} us  filterpy "
                    f"{row['filterpy_us'] or float('nan'):10.1f} us  "
                    f"dense {dense or float('nan'):10.1f} us",
                    file=sys.stderr,
                )
    return {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "numpy": np.__version__,
        "blas_threads": os.environ["OPENBLAS_NUM_THREADS"],
        "fast_steps": fast_steps,
        "reference_steps": {"ekf": 100, "ukf": 20},
        "dense_steps": {"N<=54": 50, "N=200": 5},
        "numpy_peaks": peaks,
        "rows": rows,
        "rigid_head": rigid_head_steps(quick),
        "interleaved": interleaved_ratios(repeats=3 if quick else 7),
    }


INTERLEAVED = (
    ("random_walk", "ekf"),
    ("random_walk", "ukf"),
    ("constant_velocity", "ekf"),
    ("constant_velocity", "ukf"),
    ("constant_velocity_2x2", "ekf"),
    ("constant_velocity_2x2", "ukf"),
)


#: The general 2 × 2 path (the "before" of the closed form) is timed up to this N only: at N = 478
# its 5–15 ms steps took 40 s of `make bench`, and its ratio at N = 54 already makes the point.
GENERAL_2X2_MAX_N = 54


def _interleaved_filter(model: str, kind: str, n_landmarks: int):
    """``make_filter``'s fast filter, or (``constant_velocity_2x2``) the general m × m filter the
    closed-form constant-velocity path replaced."""
    if model == "constant_velocity_2x2":
        cls = {"ekf": BatchedEKF, "ukf": BatchedUKF}[kind]
        return cls(FilterConfig(model="constant_velocity"), n_landmarks)
    return make_filter(kind, FilterConfig(model=model), n_landmarks)


def interleaved_ratios(sizes=(54, 478), repeats: int = 7, steps: int = 200) -> dict:
    """The constant-velocity step against the random-walk step on a loaded machine: ``repeats``
    rounds, each timing every filter of ``INTERLEAVED`` (median of ``steps`` steps) in a rotated
    order, so that load changes hit all of them alike. Per filter: the median and the min–max of
    the rounds' medians; per round the ratio constant_velocity / random_walk of each kind, and the
    median and min–max of those ratios."""
    out = {}
    for n in sizes:
        filters = [
            (m, k) for m, k in INTERLEAVED if n <= GENERAL_2X2_MAX_N or not m.endswith("2x2")
        ]
        times = {f"{m}/{k}": [] for m, k in filters}
        for r in range(repeats):
            order = filters[r % len(filters) :] + filters[: r % len(filters)]
            for model, kind in order:
                filt = _interleaved_filter(model, kind, n)
                z = measurement(n)
                filt.initialize(z)
                us = median_step_us(lambda: (filt.predict(DT_S), filt.update(z)), steps)
                times[f"{model}/{kind}"].append(us)
        summary = {
            name: {"median_us": float(np.median(v)), "min_us": min(v), "max_us": max(v)}
            for name, v in times.items()
        }
        for kind in ("ekf", "ukf"):
            for model in ("constant_velocity", "constant_velocity_2x2"):
                if f"{model}/{kind}" not in times:
                    continue
                summary[f"{model}/{kind} / random_walk/{kind}"] = ratio_summary(
                    times[f"{model}/{kind}"], times[f"random_walk/{kind}"]
                )
        out[f"N={n}"] = summary
        for name, v in summary.items():
            print(
                f"N={n:4d} {name:45s} " + "  ".join(f"{k} {x:8.2f}" for k, x in v.items()),
                file=sys.stderr,
            )
    return {"repeats": repeats, "steps": steps, "load_average": os.getloadavg(), **out}


def rigid_head_steps(quick: bool) -> list[dict]:
    """µs of one predict + update of the rigid-head filters on one head, N = 54 landmarks (the
    node's case; ``research.pose.measure_step_us``): fast EKF and UKF, filterpy's UKF with the
    same hooks, and the per-frame baseline (Kabsch in 3D, PnP in 2D)."""
    from face_filter.data.sequence import open_database
    from face_filter.research.pose import POSE_CASES, default_pose_setup, measure_step_us

    db = open_database()
    rows = []
    for case in POSE_CASES:
        timings = measure_step_us(
            default_pose_setup(case),
            db,
            steps=50 if quick else 299,
            reference_steps=5 if quick else 15,
        )
        rows.append(
            {
                "case": case,
                **timings,
                "ukf_speedup_vs_filterpy": timings["ukf_filterpy"] / timings["ukf"],
            }
        )
        print(
            f"rigid head {case}: "
            + ", ".join(f"{k} {v:.1f}" for k, v in rows[-1].items() if k != "case"),
            file=sys.stderr,
        )
    return rows


if __name__ == "__main__":
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true")
    parser.add_argument(
        "--only-ratios",
        action="store_true",
        help="only the interleaved constant-velocity / random-walk rounds",
    )
    parser.add_argument("--repeats", type=int, default=7, help="rounds of --only-ratios")
    args = parser.parse_args()
    if args.only_ratios:
        print(json.dumps(interleaved_ratios(repeats=args.repeats), indent=2))
    else:
        print(json.dumps(run(args.quick), indent=2))
