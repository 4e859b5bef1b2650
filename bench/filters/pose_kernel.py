"""The pose kernels against a minimal Kabsch fit, interleaved in one process (issue 25).

    .venv/bin/python -m bench.filters.pose_kernel [--rounds R] [--steps S] [--sizes 70 478]
        [--json PATH]

The limit: a minimal numpy Kabsch fit of N points (centroids, the 3 × 3 SVD of the cross
covariance, the sign fix), the per-frame pose a filter competes with. Cases, one predict + update
per message through the filters' public API (``predict``, ``update``): the pose EKF and UKF, 3D and
2D, numpy (``implementation="numpy"``) and compiled (numba, ``"compiled"``), one head; and a batch
of 8 heads (``batch_shape=(8,)``) per head. The scene is ``bench/filters/pose_step.py``'s (a head
0.8 m from the camera, turning slowly, 1 mm or 1 px noise, one landmark hidden every 7th frame).

Each round times every case (median µs over ``steps`` messages) in a rotated order, so the
machine's load hits them alike; a case's ratio to Kabsch is taken within each round and reported
as the median [min–max] over the rounds. Single-threaded BLAS. The load average is recorded.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from bench.filters.pose_step import CAMERA, DT_S, scene  # noqa: E402
from face_filter.core.pose.filters import make_pose_filter  # noqa: E402
from face_filter.core.pose.models import PoseFilterConfig  # noqa: E402

BATCH = 8
LIMITS = {"ekf": 1.0, "ukf": 2.0, "batch8_per_head": 0.25}
#: The issue's prototype (µs per head-step, its machine): lean numpy one head, numpy batched
#: over 64, numba one head, numba batched over 64.
PROTOTYPE_US = {"numpy_1": 86.0, "numpy_64": 13.5, "numba_1": 4.0, "numba_64": 2.8}


def minimal_kabsch(model: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R, T minimising Σ |R m_i + T − z_i|²: centroids, SVD of the 3 × 3 cross covariance, sign
    fix (no occlusion handling: the limit, not a baseline)."""
    mc, zc = model.mean(axis=0), z.mean(axis=0)
    U, _, Vt = np.linalg.svd((model - mc).T @ (z - zc))
    d = np.sign(np.linalg.det(U @ Vt))
    R = (Vt.T * np.array([1.0, 1.0, d])) @ U.T
    return R, zc - R @ mc


def median_us(fn, steps: int) -> float:
    times = np.empty(steps)
    for k in range(steps):
        t0 = time.perf_counter()
        fn(k)
        times[k] = time.perf_counter() - t0
    return float(np.median(times) * 1e6)


def cases(n: int, steps: int) -> dict:
    """name → (set-up, timed step(k)) for size n."""
    out = {}
    face, z3 = scene("rigid_head_3d", n, steps + 1)
    _, z2 = scene("rigid_head_2d", n, steps + 1)
    zk = np.nan_to_num(z3, nan=0.0)
    out["kabsch"] = lambda k: minimal_kabsch(face, zk[k % len(zk)])
    for model, z in (("rigid_head_3d", z3), ("rigid_head_2d", z2)):
        for kind in ("ekf", "ukf"):
            for impl in ("numpy", "compiled"):
                for batch in (1, BATCH):
                    shape = () if batch == 1 else (batch,)
                    filt = make_pose_filter(
                        kind, PoseFilterConfig(model=model), face, CAMERA, impl, shape
                    )
                    zz = z if batch == 1 else np.repeat(z[:, None], batch, axis=1)
                    filt.initialize(zz[0])

                    def step(k, filt=filt, zz=zz, batch=batch):
                        filt.predict(DT_S)
                        filt.update(zz[1 + k % (len(zz) - 1)])

                    step(0)  # compile / warm
                    out[f"{kind} {model[-2:]} {impl} x{batch}"] = (step, batch)
    return out


def run(rounds: int, steps: int, sizes) -> dict:
    result = {"benchmark": "pose_kernel", "rounds": rounds, "steps": steps, "sizes": {}}
    result["load_avg_1_5_15"] = list(os.getloadavg())
    for n in sizes:
        table = cases(n, steps)
        names = list(table)
        per_round = {name: [] for name in names}
        for r in range(rounds):
            order = names[r % len(names) :] + names[: r % len(names)]
            got = {}
            for name in order:
                entry = table[name]
                fn, batch = (entry, 1) if callable(entry) else entry
                got[name] = median_us(fn, steps) / batch
            for name in names:
                per_round[name].append(
                    got[name] / got["kabsch"] if name != "kabsch" else got[name]
                )
        rows = {}
        for name in names:
            v = np.array(per_round[name])
            rows[name] = {
                "median": float(np.median(v)),
                "min": float(v.min()),
                "max": float(v.max()),
            }
        result["sizes"][str(n)] = rows
    result["load_avg_1_5_15_end"] = list(os.getloadavg())
    return result


def report(result: dict) -> str:
    lines = [
        f"load average at start {result['load_avg_1_5_15']}, end {result['load_avg_1_5_15_end']}"
    ]
    for n, rows in result["sizes"].items():
        k = rows["kabsch"]
        lines.append(
            f"N = {n}: minimal Kabsch {k['median']:.1f} us [{k['min']:.1f}-{k['max']:.1f}]"
        )
        for name, v in rows.items():
            if name != "kabsch":
                spread = f"[{v['min']:.3f}-{v['max']:.3f}]"
                lines.append(f"  {name:28s} {v['median']:7.3f} x Kabsch {spread} per head")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--sizes", type=int, nargs="+", default=[70, 478])
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    result = run(args.rounds, args.steps, args.sizes)
    print(report(result))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
