"""Choose head_pose's real-face noise setting on two clips, score it on the held-out third.

    .venv/bin/python -m bench.real_video.pose_noise_tuning BAG BAG BAG... \\
        [--out out/pose_noise_tuning.json] [--summary SUMMARY.json] [--filter ekf]
        [--jitter-bound 0.25]

Each BAG is a ``face-filter detect`` bag. Every setting of the grid (:data:`GRID`: process noise
σ_a, σ_α shared by both models; 2D: ``noise_scale`` face_size with k and the floor σ_px; 3D:
face_size with k_z and σ_m) runs ``pose_jitter.measure`` (head_pose_node's step, the real_faces
profile under the setting) on every clip. For each held-out clip the setting is chosen on the
others by one rule, fixed before any held-out number was read:

- feasible: on every tuning clip and for both models, jitter ratio ≤ ``--jitter-bound`` (the
  issue's 0.25 by default) and NIS/dof in [0.7, 1.4];
- among those, the least worst-case lag (frames) over tuning clips and models, ties broken by
  the least worst-case jitter ratio.

(A bound of 0.125, half the issue's as a margin for unseen clips, was run first: it kept σ_α at
1.2-2 rad/s² and its held-out lag missed on two clips; docs/results/REAL_VIDEO.md has both.)
The setting chosen on all the clips is the real_faces profile's (``pipeline/profiles.py``).

The per-model settings (k, σ_px; k_z, σ_m) are chosen by the same rule for each (σ_a, σ_α), on
that model's rows. Prints the chosen setting and the held-out clip's jitter / lag / NIS per dof
per model; writes every run to ``--out``.
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

from bench.real_video.pose_jitter import measure, read_face

JITTER_BOUND = 0.25
NIS_RANGE = (0.7, 1.4)
GRID = {
    "process": [
        {"pose.acceleration_noise_std": a, "pose.angular_acceleration_noise_std": alpha}
        for a, alpha in itertools.product((0.3, 1.0, 3.0), (1.2, 2.0, 3.0, 4.0, 6.0))
    ],
    "rigid_head_2d": [
        {"pose.noise_scale": "face_size", "pose.relative_noise_std": k, "pose.pixel_noise_std": f}
        for k, f in itertools.product((0.06, 0.08, 0.1), (0.5, 1.0, 2.0))
    ],
    "rigid_head_3d": [
        {
            "pose.noise_scale": "face_size",
            "pose.depth_noise_per_m": kz,
            "pose.measurement_noise_std": sm,
        }
        for kz, sm in itertools.product((0.01, 0.02, 0.04), (0.005, 0.007))
    ],
}
MODELS = ("rigid_head_2d", "rigid_head_3d")


def key(setting: dict) -> str:
    return json.dumps(setting, sort_keys=True)


def rank(rows: list[dict], bound: float = JITTER_BOUND) -> tuple:
    """The rule's order (module docstring) of one setting's rows (clips × models): feasible
    first, then worst lag, then worst jitter."""
    feasible = all(
        r["jitter_ratio"] <= bound and NIS_RANGE[0] <= r["nis_per_dof"] <= NIS_RANGE[1]
        for r in rows
    )
    return (
        not feasible,
        max(r["lag_frames"] for r in rows),
        max(r["jitter_ratio"] for r in rows),
    )


def choose(runs: dict, clips: list[str], bound: float = JITTER_BOUND) -> dict:
    """The setting the rule picks on ``clips``: {process, rigid_head_2d, rigid_head_3d}."""
    best = None
    for process in GRID["process"]:
        chosen, rows = {"process": process}, []
        for model in MODELS:
            options = [
                (rank([runs[c][model][key({**process, **m})] for c in clips], bound), m)
                for m in GRID[model]
            ]
            order, m = min(options, key=lambda o: o[0])
            chosen[model] = m
            rows += [runs[c][model][key({**process, **m})] for c in clips]
        candidate = (rank(rows, bound), chosen)
        if best is None or candidate[0] < best[0]:
            best = candidate
    return {"rank": list(best[0]), **best[1]}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("bags", nargs="+", type=Path)
    p.add_argument("--out", type=Path, default=Path("out/pose_noise_tuning.json"))
    p.add_argument("--summary", type=Path, help="also write the held-out table alone here")
    p.add_argument("--filter", default="ekf")
    p.add_argument("--jitter-bound", type=float, default=JITTER_BOUND)
    args = p.parse_args(argv)
    runs: dict = {}
    for bag in args.bags:
        face = read_face(bag)
        runs[bag.name] = {}
        for model in MODELS:
            runs[bag.name][model] = {}
            for process, m in itertools.product(GRID["process"], GRID[model]):
                setting = {**process, **m}
                runs[bag.name][model][key(setting)] = measure(face, model, args.filter, setting)
        print(f"{bag.name}: {sum(len(v) for v in runs[bag.name].values())} runs", flush=True)
    held_out = {}
    print("| held out | chosen on | setting | model | jitter ratio | lag frames | NIS/dof |")
    print("|---|---|---|---|---|---|---|")
    for clip in runs:
        tuning = [c for c in runs if c != clip]
        chosen = choose(runs, tuning, args.jitter_bound)
        held_out[clip] = {"tuned_on": tuning, "setting": chosen, "scores": {}}
        for model in MODELS:
            setting = {**chosen["process"], **chosen[model]}
            r = runs[clip][model][key(setting)]
            held_out[clip]["scores"][model] = r
            shown = {
                k.removeprefix("pose."): v for k, v in setting.items() if k != "pose.noise_scale"
            }
            print(
                f"| {clip} | {', '.join(tuning)} | {shown} | {model} | {r['jitter_ratio']:.3f} | "
                f"{r['lag_frames']:.2f} | {r['nis_per_dof']:.2f} |",
                flush=True,
            )
    everywhere = choose(runs, list(runs), args.jitter_bound)
    print(f"chosen on all clips: {everywhere}")
    summary = {"jitter_bound": args.jitter_bound, "held_out": held_out, "all_clips": everywhere}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({**summary, "runs": runs}, indent=1) + "\n")
    if args.summary is not None:
        args.summary.parent.mkdir(parents=True, exist_ok=True)
        args.summary.write_text(json.dumps(summary, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
