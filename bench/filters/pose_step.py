"""Rigid-head pose filter step cost beside the per-frame baselines, in one interleaved run.

    .venv/bin/python -m bench.filters.pose_step [--repeats R] [--steps S] [--sizes 54 478]

One head, one predict + update per message (the node's case), on a synthetic face model of N
landmarks (normal, 5 cm spread) moving and turning slowly 0.8 m from the camera, 1 mm (3D) or
1 px (2D) noise, every 7th frame with one landmark occluded. Per case (``rigid_head_3d`` beside
Kabsch, ``rigid_head_2d`` beside PnP), ``repeats`` rounds each time the EKF, the UKF and the
baseline (median µs of ``steps`` messages) in a rotated order, so that the machine's load hits
them alike; reported: the median and min–max over the rounds, and the same for each filter's
ratio to its baseline in the round. Single-threaded BLAS (as ``filter_step``).
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from types import SimpleNamespace  # noqa: E402

import numpy as np  # noqa: E402

from bench.common import ratio_summary  # noqa: E402
from face_filter.core.geometry.rotations import exp_quat  # noqa: E402
from face_filter.core.pose.baselines import kabsch_pose, pnp_gauss_newton  # noqa: E402
from face_filter.core.pose.filters import make_pose_filter  # noqa: E402
from face_filter.core.pose.models import HeadState, PoseFilterConfig, make_pose_model  # noqa: E402

DT_S = 1.0 / 30.0
CAMERA = SimpleNamespace(
    focal_length=np.array([600.0, 600.0]), principal_point=np.array([320.0, 240.0])
)
BASELINE = {"rigid_head_3d": "kabsch", "rigid_head_2d": "pnp"}


def scene(model_name: str, n_landmarks: int, n_frames: int, seed: int = 0):
    """(face model (N, 3) m, measurements (T, N, d)) of the module docstring's head."""
    rng = np.random.default_rng(seed)
    face = rng.normal(scale=0.05, size=(n_landmarks, 3))
    model = make_pose_model(PoseFilterConfig(model=model_name), CAMERA)
    noise = 1e-3 if model.measurement_dim == 3 else 1.0
    frames = []
    for k in range(n_frames):
        q = exp_quat(np.array([0.01 * k, 0.2 * np.sin(k / 10.0), 0.0]))
        truth = HeadState.at_rest(q, np.array([0.0, 0.0, 0.8 + 0.001 * k]))
        z = model.measure(truth, face)
        frames.append(z + rng.normal(scale=noise, size=z.shape))
    z = np.array(frames)
    z[::7, 3] = np.nan
    return face, z


def filter_step_us(kind: str, model_name: str, face, z, steps: int) -> float:
    filt = make_pose_filter(kind, PoseFilterConfig(model=model_name), face, CAMERA)
    filt.initialize(z[0])
    times = np.empty(steps)
    for k in range(1, steps + 1):
        t0 = time.perf_counter_ns()
        filt.predict(DT_S)
        filt.update(z[k])
        times[k - 1] = time.perf_counter_ns() - t0
    return float(np.median(times) / 1e3)


def baseline_step_us(model_name: str, face, z, steps: int) -> float:
    if model_name == "rigid_head_3d":
        solve = lambda zk: kabsch_pose(face, zk)  # noqa: E731
    else:
        solve = lambda zk: pnp_gauss_newton(  # noqa: E731
            face, zk, CAMERA.focal_length, CAMERA.principal_point
        )
    times = np.empty(steps)
    for k in range(steps):
        t0 = time.perf_counter_ns()
        solve(z[k + 1])
        times[k] = time.perf_counter_ns() - t0
    return float(np.median(times) / 1e3)


def run(sizes=(54, 478), repeats: int = 5, steps: int = 100, quick: bool = False) -> dict:
    """Every case × size of the module docstring; ``quick``: 3 rounds of 30 messages."""
    if quick:
        repeats, steps = 3, 30
    out = {"repeats": repeats, "steps": steps, "load_average_start": os.getloadavg()}
    for model_name, baseline in BASELINE.items():
        for n in sizes:
            face, z = scene(model_name, n, steps + 1)
            jobs = {
                "ekf": lambda: filter_step_us("ekf", model_name, face, z, steps),
                "ukf": lambda: filter_step_us("ukf", model_name, face, z, steps),
                baseline: lambda: baseline_step_us(model_name, face, z, steps),
            }
            names = list(jobs)
            times = {name: [] for name in names}
            for r in range(repeats):
                for name in names[r % 3 :] + names[: r % 3]:
                    times[name].append(jobs[name]())
            row = {
                name: {"median_us": float(np.median(v)), "min_us": min(v), "max_us": max(v)}
                for name, v in times.items()
            }
            for kind in ("ekf", "ukf"):
                row[f"{kind} / {baseline}"] = ratio_summary(times[kind], times[baseline])
            out[f"{model_name} N={n}"] = row
            for name, v in row.items():
                print(
                    f"{model_name} N={n:4d} {name:14s} "
                    + "  ".join(f"{k} {x:9.2f}" for k, x in v.items()),
                    file=sys.stderr,
                )
    out["load_average_end"] = os.getloadavg()
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--sizes", type=int, nargs="+", default=[54, 478])
    args = parser.parse_args()
    print(json.dumps(run(tuple(args.sizes), args.repeats, args.steps), indent=2))
