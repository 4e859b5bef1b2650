"""What the head-pose experiment (:mod:`face_filter.research.pose`) writes: per sweep point the
pooled error statistics and the paired UKF − EKF gaps, ``summary.json``, ``pose_error.csv``,
``mse.csv``, ``sweep.csv``, the figures, and the plain-text table ``face-filter experiment``
prints.

Statistics pool users, videos, realizations and frames; a paired gap takes one sequence (user,
video, realization) as its unit: d = mean_k(e_UKF,k − e_EKF,k), then the mean of d and its 95 %
half-width over sequences.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np

from face_filter.core.metrics import mean_confidence_interval
from face_filter.outputs import output_folder, write_json
from face_filter.research.paper import write_mse_csv
from face_filter.research.pose import NOISE_UNIT, PointResult, PoseExperimentResult


def _pooled(values: dict, name: str) -> np.ndarray:
    return np.concatenate([v.ravel() for k, v in sorted(values.items()) if k[0] == name])


def point_statistics(point: PointResult, name: str) -> dict:
    """Pooled over users, videos, realizations and frames: median, mean, 95th percentile of the
    rotation (deg) and translation (mm) errors, and the mean landmark MSE (mm²)."""
    stats = {}
    if any(k[0] == name for k in point.rot_err_deg):
        for metric, values in (
            ("rot_err_deg", point.rot_err_deg),
            ("trans_err_mm", point.trans_err_mm),
        ):
            pooled = _pooled(values, name)
            stats |= {
                f"median_{metric}": float(np.median(pooled)),
                f"mean_{metric}": float(pooled.mean()),
                f"p95_{metric}": float(np.percentile(pooled, 95)),
            }
    stats["mean_mse_mm2"] = float(_pooled(point.mse_mm2, name).mean())
    return stats


def ukf_minus_ekf(point: PointResult, metric: str) -> dict:
    """Paired UKF − EKF difference of ``metric`` (same noise, same frames). Unit: one sequence
    (user, video, realization), its frame-mean difference; mean and 95 % half-width over sequences,
    the share of sequences where the UKF is lower, and the relative difference of the pooled means
    (UKF − EKF)/EKF in % (the sign of the difference: negative, the UKF is better)."""
    values = point.rot_err_deg if metric == "rot_err_deg" else point.trans_err_mm
    keys = sorted(k for k in values if k[0] == "ekf")
    diff = np.concatenate([(values[("ukf",) + k[1:]] - values[k]).mean(axis=-1) for k in keys])
    mean, half = mean_confidence_interval(diff)
    ekf, ukf = _pooled(values, "ekf").mean(), _pooled(values, "ukf").mean()
    return {
        "mean_difference": float(mean),
        "ci95_half_width": float(half),
        "ukf_better_share": float(np.mean(diff < 0)),
        "relative_difference_percent": float((ukf - ekf) / ekf * 100),
    }


def _point_label(fps: float, noise_std: float) -> str:
    return f"{fps:g}fps_{noise_std:g}"


def summarize_pose(result: PoseExperimentResult, step_us: dict | None = None) -> dict:
    """summary.json: settings, every sweep point's statistics and UKF − EKF gaps, timing."""
    setup, names = result.setup, result.estimators()
    points = {}
    for (fps, noise_std), point in result.points.items():
        entry = {
            "fps": fps,
            "noise_std": noise_std,
            "estimators": {n: point_statistics(point, n) for n in names},
        }
        if {"ekf", "ukf"} <= set(names):
            entry["ukf_minus_ekf"] = {
                m: ukf_minus_ekf(point, m) for m in ("rot_err_deg", "trans_err_mm")
            }
        points[_point_label(fps, noise_std)] = entry
    realizations = len(next(iter(result.primary.rot_err_deg.values())))
    return {
        "case": setup.case,
        "noise_unit": NOISE_UNIT[setup.case],
        "face_model": setup.face_model,
        "model_frames": setup.model_frames,
        "filter_config": asdict(setup.filter_config),
        "primary_point": _point_label(*setup.points[0]),
        "realizations": realizations,
        "points": points,
        "wall_s": result.wall_s,
        "batched_us_per_head_step": {
            n: result.busy_s[n] / result.head_steps[n] * 1e6 for n in result.busy_s
        },
        "single_head_us_per_step": step_us or {},
    }


def pose_error_rows(result: PoseExperimentResult):
    """Rows (case, filter, user, video, frame, rot_err_deg, trans_err_mm) of the primary point,
    each error the mean over realizations; ``frame`` is the 30 fps frame index."""
    point = result.primary
    for key in sorted(
        point.rot_err_deg, key=lambda k: (k[1], k[2], result.estimators().index(k[0]))
    ):
        name, user, video = key
        rot, trans = point.rot_err_deg[key].mean(axis=0), point.trans_err_mm[key].mean(axis=0)
        for frame, r, t in zip(point.frames[(user, video)], rot, trans):
            yield result.setup.case, name, user, video, int(frame), float(r), float(t)


def mse_rows(result: PoseExperimentResult):
    """Rows (case, filter, user, video, frame, mse_mm2) of the primary point for OUT/mse.csv."""
    point = result.primary
    for key in sorted(point.mse_mm2, key=lambda k: (k[1], k[2], result.estimators().index(k[0]))):
        name, user, video = key
        for frame, mse in zip(point.frames[(user, video)], point.mse_mm2[key].mean(axis=0)):
            yield result.setup.case, name, user, video, int(frame), float(mse)


def write_pose_error_csv(path: Path, rows) -> None:
    """OUT/pose_error.csv: case,filter,user,video,frame,rot_err_deg,trans_err_mm."""
    with open(path, "w") as f:
        f.write("case,filter,user,video,frame,rot_err_deg,trans_err_mm\n")
        for case, name, user, video, frame, rot, trans in rows:
            f.write(f"{case},{name},{user},{video},{frame},{rot:.9e},{trans:.9e}\n")


SWEEP_COLUMNS = (
    "median_rot_err_deg",
    "mean_rot_err_deg",
    "p95_rot_err_deg",
    "median_trans_err_mm",
    "mean_trans_err_mm",
    "p95_trans_err_mm",
    "mean_mse_mm2",
)


def write_sweep_csv(path: Path, summary: dict) -> None:
    """OUT/sweep.csv: one row per (estimator, fps, σ) with the pooled statistics."""
    with open(path, "w") as f:
        f.write("case,filter,fps,noise_std,noise_unit," + ",".join(SWEEP_COLUMNS) + "\n")
        for entry in summary["points"].values():
            for name, stats in entry["estimators"].items():
                values = ",".join(f"{stats[c]:.9e}" if c in stats else "" for c in SWEEP_COLUMNS)
                f.write(
                    f"{summary['case']},{name},{entry['fps']:g},{entry['noise_std']:g},"
                    f"{summary['noise_unit']},{values}\n"
                )


def write_pose_outputs(
    result: PoseExperimentResult,
    out_dir: Path,
    step_us: dict | None = None,
    figures: bool = True,
) -> dict:
    """OUT/pose_error.csv, OUT/mse.csv (primary point), OUT/sweep.csv, OUT/summary.json and
    OUT/figures/*.png (without ``figures``: none, an earlier figures/ removed), moved into
    ``out_dir`` together once written (``outputs.output_folder``); returns the summary."""
    from face_filter.research.pose_figures import plot_error_timelines, plot_sweep

    summary = summarize_pose(result, step_us)
    with output_folder(out_dir, drops=("figures",)) as stage:
        write_pose_error_csv(stage / "pose_error.csv", pose_error_rows(result))
        write_mse_csv(stage / "mse.csv", mse_rows(result))
        write_sweep_csv(stage / "sweep.csv", summary)
        write_json(stage / "summary.json", summary)
        if figures:
            (stage / "figures").mkdir()
            plot_error_timelines(result, stage / "figures")
            plot_sweep(summary, stage / "figures")
    return summary


def format_pose_table(summary: dict) -> str:
    """Plain text: per sweep point, median/mean rotation and translation error of each estimator,
    and the UKF − EKF gap; then the µs per step."""
    unit = summary["noise_unit"]
    lines = [
        f"case {summary['case']} (face model {summary['face_model']}), "
        f"{summary['realizations']} realizations",
        f"{'fps':>4} {'σ/' + unit:>6}  {'estimator':<8} {'rot med/mean (deg)':>20} "
        f"{'trans med/mean (mm)':>21} {'MSE (mm²)':>10}",
    ]
    for entry in summary["points"].values():
        for name, st in entry["estimators"].items():
            rot = (
                f"{st['median_rot_err_deg']:.4f} / {st['mean_rot_err_deg']:.4f}"
                if "median_rot_err_deg" in st
                else ""
            )
            trans = (
                f"{st['median_trans_err_mm']:.4f} / {st['mean_trans_err_mm']:.4f}" if rot else ""
            )
            lines.append(
                f"{entry['fps']:>4g} {entry['noise_std']:>6g}  {name:<8} {rot:>20} {trans:>21}"
                f" {st['mean_mse_mm2']:>10.4g}"
            )
        if "ukf_minus_ekf" in entry:
            g = entry["ukf_minus_ekf"]["rot_err_deg"]
            lines.append(
                f"{'':>12}UKF−EKF rotation {g['mean_difference']:+.2e} "
                f"± {g['ci95_half_width']:.1e} deg "
                f"({g['relative_difference_percent']:+.2f} %, "
                f"UKF lower in {g['ukf_better_share']:.0%} of sequences)"
            )
    timing = summary["single_head_us_per_step"] or summary["batched_us_per_head_step"]
    lines.append("µs per step: " + ", ".join(f"{n} {v:.0f}" for n, v in timing.items()))
    lines.append(f"wall time {summary['wall_s']:.1f} s")
    return "\n".join(lines)
