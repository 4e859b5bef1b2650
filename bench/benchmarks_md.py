"""Render `make bench`'s JSON report as BENCHMARKS.md: the targets, the generated tables
(bench/benchmark_tables.py), then the hand-written analysis of bench/analysis.md (where the time
goes, from the profiles), which a re-run keeps.

    .venv/bin/python -m bench.benchmarks_md REPORT.json [--out BENCHMARKS.md]

re-renders a saved report (``make bench`` writes out/bench.json) without re-running it.
"""

from __future__ import annotations

from pathlib import Path

from bench.benchmark_tables import RENDERERS, get, verdict

BENCH_DIR_NOTES = Path(__file__).with_name("analysis.md")

TARGET_WALL_S = 600.0


def _row_us(part: dict | None, model: str, kind: str, n: int) -> float | None:
    for r in get(part, "rows") or []:
        if (r["model"], r["kind"], r["n_landmarks"]) == (model, kind, n):
            return r["fast_us"]
    return None


#: The per-frame Kabsch baseline (``filter_step``'s rigid-head rows) when the speed targets were
# set (main ca207b7, load ≈ 0.5): the unit by which an absolute target is carried to this run's
# machine speed (``speed_factor``).
KABSCH_WHEN_SET_US = 59.0

Row = tuple[str, str, str, str, bool | None, str, bool | None]


def speed_factor(report: dict) -> float | None:
    """This run's Kabsch step over its 59 µs when the targets were set (> 1: a slower machine)."""
    rows = get(report.get("filter_step"), "rigid_head") or []
    kabsch = next((r.get("kabsch") for r in rows if r.get("case") == "pose3d"), None)
    return None if kabsch is None else kabsch / KABSCH_WHEN_SET_US


def _absolute(what: str, limit_us: float, before: str, us: float | None, k: float | None) -> Row:
    """A row with an absolute µs target, judged as set and at this run's speed (× k)."""
    scaled = "—" if k is None else f"≤ {limit_us * k:,.0f} µs"
    return (
        what,
        f"≤ {limit_us:.0f} µs",
        before,
        "—" if us is None else f"{us:,.1f} µs",
        None if us is None else us <= limit_us,
        scaled,
        None if us is None or k is None else us <= limit_us * k,
    )


def targets_rows(report: dict) -> list[Row]:
    """(what, target, before, measured, met, target at this run's speed, met at it) for the speed
    issue's targets, then the earlier ones."""
    fs, ps, lat = report.get("filter_step"), report.get("pose_step"), report.get("node_latency")
    k = speed_factor(report)
    rows: list[Row] = []
    for kind, before, before_rw in (("ukf", 313.0, 36.0), ("ekf", 122.0, 14.0)):
        cv = get(fs, "interleaved", "N=54", f"constant_velocity/{kind}", "median_us")
        rw = get(fs, "interleaved", "N=54", f"random_walk/{kind}", "median_us")
        ratio = get(
            fs, "interleaved", "N=54", f"constant_velocity/{kind} / random_walk/{kind}", "median"
        )
        rows.append(
            (
                f"constant-velocity {kind.upper()} step over random walk's, N = 54",
                "≤ 2 ×",
                f"{before:.0f} µs / {before_rw:.0f} µs = {before / before_rw:.1f} ×",
                "—"
                if cv is None
                else f"{cv:,.1f} µs / {rw:,.1f} µs = {ratio:.2f} × (interleaved rounds)",
                None if ratio is None else ratio <= 2.0,
                "(a ratio)",
                None if ratio is None else ratio <= 2.0,
            )
        )
    rows.append(
        _absolute(
            "constant-velocity UKF step, N = 54",
            40.0,
            "313 µs",
            _row_us(fs, "constant_velocity", "ukf", 54),
            k,
        )
    )
    for name, limit, before in (("ekf", 150.0, 345.0), ("ukf", 300.0, 752.0)):
        us = get(ps, "rigid_head_3d N=54", name, "median_us")
        ratio = get(ps, "rigid_head_3d N=54", f"{name} / kabsch", "median")
        rows.append(
            (
                f"pose {name.upper()} step, rigid_head_3d, N = 54",
                f"≤ {limit:.0f} µs",
                f"{before:.0f} µs ({before / KABSCH_WHEN_SET_US:.1f} × Kabsch's 59 µs)",
                "—" if us is None else f"{us:,.1f} µs ({ratio:.2f} × Kabsch in the same rounds)",
                None if us is None else us <= limit,
                f"≤ {limit / KABSCH_WHEN_SET_US:.2f} × Kabsch",
                None if ratio is None else ratio <= limit / KABSCH_WHEN_SET_US,
            )
        )
    for key, added in (get(lat, "summary") or {}).items():
        if not key.split("@")[1].startswith("30Hz"):
            continue
        low, high = added["added_p99_ci90_ms"]
        executor = "events" if key.split("@")[0].endswith("_ev") else "single-threaded"
        rows.append(
            (
                f"{key.split('@')[0]} p99 over the relay's at 30 Hz ({executor} executor)",
                "≤ +0.2 ms (upper end of the 90 % interval)",
                "+0.5–0.7 ms",
                f"{added['added_p99_ms']:+.2f} ms [{low:+.2f}, {high:+.2f}] (relay p99 "
                f"{added['relay_p99_ms']:.1f} ms)",
                high <= 0.2,
                "(not scalable)",
                None,
            )
        )
    mf = get(report.get("many_faces"), "target")
    if mf:
        rows.append(
            (
                "landmark node, 8 faces × 478 landmarks at 30 Hz",
                "0 lost, ≤ 30 % of one core",
                "",
                f"{mf['lost']} lost, {100 * mf['cpu_fraction']:.1f} % of a core",
                mf["met"],
                "(a share: see the relay's CPU per message in node latency)",
                None,
            )
        )
    if report.get("wall_s") is not None and not report.get("quick"):
        rows.append(
            (
                "`make bench` wall time",
                "< 10 min",
                "≈ 11 min",
                f"{report['wall_s'] / 60:.1f} min",
                report["wall_s"] < TARGET_WALL_S,
                "(as set)",
                report["wall_s"] < TARGET_WALL_S,
            )
        )
    rows += earlier_target_rows(report, k)
    return rows


def earlier_target_rows(report: dict, k: float | None) -> list[Row]:
    """The targets of earlier work that `make bench` keeps measuring."""
    fs = report.get("filter_step")
    rows: list[Row] = [
        _absolute(
            f"(earlier) fast {kind.upper()} step (random walk), N = 54",
            limit,
            "",
            _row_us(fs, "random_walk", kind, 54),
            k,
        )
        for kind, limit in (("ukf", 50.0), ("ekf", 30.0))
    ]
    wall = get(report.get("reproduction"), "total_wall_s")
    rows.append(
        (
            "(earlier) full offline reproduction",
            "≤ 60 s",
            "",
            "—" if wall is None else f"{wall} s",
            None if wall is None else wall <= 60.0,
            "—" if k is None else f"≤ {60 * k:.0f} s",
            None if wall is None or k is None else wall <= 60.0 * k,
        )
    )
    for name, met in (get(report.get("node_throughput"), "meets_target") or {}).items():
        ratio = get(report, "node_throughput", "ratio_to_relay", name)
        rows.append(
            (
                f"(earlier) {name} lossless rate",
                "≥ 90 % of the relay's",
                "",
                "—" if ratio is None else f"{ratio:.2f} × the relay",
                met,
                "(a ratio)",
                met,
            )
        )
    for name, met in (get(report.get("node_rss"), "meets_target") or {}).items():
        drift = get(report, "node_rss", "nodes", name, "drift_percent")
        minutes = (get(report, "node_rss", "duration_s") or 0) / 60
        rows.append(
            (
                f"(earlier) {name} RSS drift over {minutes:.0f} min at 30 Hz",
                "< 5 %",
                "",
                "—" if drift is None else f"{drift:+.2f} %",
                met,
                "(a ratio)",
                met,
            )
        )
    return rows


def render(report: dict) -> str:
    m, k = report["machine"], speed_factor(report)
    lines = [
        "# Benchmarks",
        "",
        "Generated by `make bench` "
        f"(`bench/run_all.py`{' --quick' if report.get('quick') else ''}) on "
        f"{m['cpu']}, {m['cores']} cores, Python {m['python']}, {m['date']}; load average at the "
        "start "
        f"{m['load_avg_1_5_15']}. The machine is shared: read ratios taken in one run, not "
        "absolute "
        "figures. Re-run: `make bench`."
        + (
            f" Whole run {report['wall_s'] / 60:.1f} min; load average at the end "
            f"{report.get('load_average_end')}."
            if report.get("wall_s") is not None
            else ""
        ),
        "",
        "## Targets",
        "",
        "Before = the figures the speed issue started from (main ca207b7, load ≈ 0.5); measured "
        "= this run. An absolute target was set on the machine of that time; the last two "
        "columns carry it to this run's speed by the per-frame Kabsch step, "
        + (
            f"{k * KABSCH_WHEN_SET_US:,.0f} µs here against {KABSCH_WHEN_SET_US:.0f} µs then "
            f"(× {k:.1f})."
            if k
            else "not measured in this run."
        ),
        "",
        "| what | target as set | before | measured | met | target at this run's speed | met |",
        "|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {what} | {target} | {before} | {measured} | {verdict(met)} | {scaled} | "
        f"{verdict(met_scaled)} |"
        for what, target, before, measured, met, scaled, met_scaled in targets_rows(report)
    ]
    for name, (title, renderer) in RENDERERS.items():
        if name not in report:
            continue
        part = report[name]
        lines += ["", f"## {title}", ""]
        if "error" in part:
            lines += [f"**failed:** `{part['error']}`"]
            continue
        lines += renderer(part)
        separate = f"; {part['separate_run']}" if part.get("separate_run") else ""
        lines += ["", f"(took {part.get('bench_wall_s')} s{separate})"]
    notes = BENCH_DIR_NOTES.read_text() if BENCH_DIR_NOTES.exists() else ""
    lines += ["", notes.rstrip()] if notes else []
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Render the JSON report named on the command line; exit code."""
    import argparse
    import json

    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("report", type=Path, help="JSON report of `make bench` (--json)")
    parser.add_argument("--out", type=Path, default=BENCH_DIR_NOTES.parents[1] / "BENCHMARKS.md")
    args = parser.parse_args(argv)
    try:
        report = json.loads(args.report.read_text())
    except (OSError, ValueError) as exc:
        parser.error(f"report {args.report}: {exc}")
    args.out.write_text(render(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
