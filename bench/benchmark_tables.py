"""The tables of BENCHMARKS.md, one renderer per part of `make bench`'s JSON report
(:data:`RENDERERS`: part name → section title, renderer); bench/benchmarks_md.py puts them on the
page after the targets."""

from __future__ import annotations

from typing import Any


def get(part: dict | None, *keys: Any) -> Any:
    """``part[k0][k1]...``, None when any step is missing (a part not run or failed)."""
    value: Any = part
    for key in keys:
        if not isinstance(value, (dict, list)):
            return None
        try:
            value = value[key]
        except (KeyError, IndexError, TypeError):
            return None
    return value


def verdict(ok: bool | None) -> str:
    return "—" if ok is None else ("met" if ok else "**missed**")


def _num(value: Any, digits: int = 1) -> str:
    if value is None:
        return "—"
    if isinstance(value, float):
        return f"{value:,.{digits}f}"
    return str(value)


def filter_step_table(part: dict) -> list[str]:
    lines = [
        "| model | filter | N | fast µs | filterpy µs | dense numpy µs | × filterpy | × dense | "
        "flops/step | GFLOP/s | of elementwise peak |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in part["rows"]:
        lines.append(
            f"| {r['model']} | {r['kind'].upper()} | {r['n_landmarks']} | {_num(r['fast_us'])} | "
            f"{_num(r['filterpy_us'])} | {_num(r['dense_numpy_us'])} | "
            f"{_num(r.get('speedup_vs_filterpy'), 0)} | "
            f"{_num(r.get('speedup_vs_dense_numpy'), 0)} | "
            f"{r['flops_per_step']:,} | {r['gflops']:.3f} | "
            f"{100 * r['fraction_of_elementwise_peak']:.1f} % |"
        )
    peaks = part["numpy_peaks"]
    lines += [
        "",
        f"numpy peaks measured in the same run: {peaks['gemm_gflops']:.1f} GFLOP/s (1000×1000 "
        "matmul, "
        f"BLAS threads = {part.get('blas_threads')}), {peaks['elementwise_gflops']:.2f} GFLOP/s "
        "(a·b + c over 1e6 "
        f"doubles), {peaks['small_array_call_us']:.2f} µs per numpy call on a 162-element array.",
        f"Steps per median: fast {part['fast_steps']}, filterpy {part['reference_steps']}, dense "
        f"{part['dense_steps']}.",
    ]
    if part.get("interleaved"):
        lines += ["", "Constant velocity against random walk, interleaved:", ""]
        lines += interleaved_table(part)
    if part.get("rigid_head"):
        lines += [
            "",
            "Rigid-head models, one head, N = 54, µs per predict + update (mean over a video):",
            "",
            "| case | fast EKF | fast UKF | filterpy UKF (same hooks) | × filterpy | per-frame "
            "baseline |",
            "|---|---|---|---|---|---|",
        ]
        for r in part["rigid_head"]:
            baseline = next(f"{name} {r[name]:,.1f}" for name in ("kabsch", "pnp") if name in r)
            lines.append(
                f"| {r['case']} | {r['ekf']:,.1f} | {r['ukf']:,.1f} | {r['ukf_filterpy']:,.1f} | "
                f"{r['ukf_speedup_vs_filterpy']:,.0f} | {baseline} |"
            )
    return lines


def reproduction_table(part: dict) -> list[str]:
    lines = [
        f"{part['users']} users × {part['videos_per_user']} videos × 300 frames × "
        f"{part['realizations']} "
        f"realizations × EKF and UKF, fast path:",
        "",
        "| case | wall s | filtered frames / s |",
        "|---|---|---|",
    ]
    for case, c in part["cases"].items():
        lines.append(f"| {case} | {c['wall_s']} | {c['filtered_frames_per_s']:,} |")
    lines.append(f"| **both** | **{part['total_wall_s']}** | |")
    return lines


def latency_table(part: dict) -> list[str]:
    """Per filter and rate: the node's and the relay's median/p99, and what the node adds."""
    lines = [
        f"QoS {part['qos']}, {part['message']}; the relay and the filter nodes run side by side, "
        "the probe "
        "sends each message to all of them.",
        "",
        "| filter @ rate | median ms | p99 ms | relay median | relay p99 | added median | added "
        "p99 [90 % CI] "
        "| added CPU µs/msg | lost |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in part["summary"].items():
        low, high = r["added_p99_ci90_ms"]
        lines.append(
            f"| {name} | {r['median_ms']:.2f} | {r['p99_ms']:.2f} | {r['relay_median_ms']:.2f} | "
            f"{r['relay_p99_ms']:.2f} | {r['added_median_ms']:+.2f} | {r['added_p99_ms']:+.2f} "
            f"[{low:+.2f}, {high:+.2f}] | {r['added_cpu_us_per_msg']:+.0f} | {r['lost']} |"
        )
    met = ", ".join(f"{k}: {'met' if v else 'missed'}" for k, v in part["meets_target"].items())
    return (
        lines
        + [
            "",
            f"Target: added p99 ≤ +{part['target_p99_added_ms_at_30hz']} ms at 30 Hz — {met}.",
        ]
        + executor_table(part)
    )


def throughput_table(part: dict) -> list[str]:
    """Maximum lossless rate per target and the ratio to the relay, per repeat."""
    c = part["criteria"]
    names = part["targets"]
    lines = [
        f"QoS {part['qos']}; a trial of {c['trial_s']} s passes with 0 lost, p99 ≤ "
        f"{c['p99_latency_ms_max']} ms, "
        f"backlog growth ≤ {c['backlog_growth_ms_max']} ms and the probe at ≥ "
        f"{c['achieved_rate_fraction_min']:.0%} "
        f"of the asked rate; resolution {c['resolution']:.0%}.",
        "",
        "| repeat | "
        + " | ".join(f"{n} Hz" for n in names)
        + " | "
        + " | ".join(f"{n} / relay" for n in names if n != "relay")
        + " |",
        "|---|" + "---|" * (2 * len(names) - 1),
    ]
    rows = [*enumerate(part["repeats"], 1), ("**median**", part)]
    for label, r in rows:
        lines.append(
            f"| {label} | "
            + " | ".join(f"{r['max_lossless_hz'][n]:,.0f}" for n in names)
            + " | "
            + " | ".join(f"{r['ratio_to_relay'][n]:.2f}" for n in names if n != "relay")
            + " |"
        )
    bound = (
        " (the probe saturated first: the relay figure is a lower bound)"
        if part.get("relay_probe_bound")
        else ""
    )
    met = ", ".join(f"{k}: {'met' if v else 'missed'}" for k, v in part["meets_target"].items())
    return lines + [
        "",
        f"Probe CPU at the relay's maximum: {part['probe_cpu_at_relay_max']:.0%}{bound}. "
        f"Target: ≥ {part['target_ratio']:.0%} of the relay — {met}.",
    ]


def rss_table(part: dict) -> list[str]:
    """Per node: peak, after warm-up, end, drift."""
    lines = [
        f"{part['duration_s']:.0f} s at {part['rate_hz']:.0f} Hz (drift from "
        f"{part['warmup_s']:.0f} s), "
        f"{part['ground_truth_frames']:,} ground-truth frames scored.",
        "",
        "| node | peak MiB | after warm-up | end | drift | slope MiB/min | CPU | < 5 % |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, n in part["nodes"].items():
        lines.append(
            f"| {name} | {n['peak_rss_mib']:.1f} | {n['rss_after_warmup_mib']:.1f} | "
            f"{n['rss_end_mib']:.1f} | "
            f"{n['drift_percent']:+.2f} % | {n['slope_mib_per_min']:+.3f} | "
            f"{n['cpu_percent']:.1f} % | "
            f"{'yes' if part['meets_target'][name] else 'no'} |"
        )
    background = (
        " It ran in the background, alongside the other parts."
        if part.get("ran_in_background")
        else ""
    )
    return lines + ["", f"bag {part['bag_mib']:.1f} MiB.{background}"]


def interleaved_table(part: dict) -> list[str]:
    """Constant velocity against random walk, timed interleaved (rounds' medians)."""
    inter = part.get("interleaved") or {}
    lines = [
        f"{inter.get('repeats')} rounds of {inter.get('steps')} steps, every filter timed in each "
        f"round in a rotated order (load {_load(inter.get('load_average'))}); median µs "
        "[min–max over rounds]:",
        "",
        "| N | filter | µs | ratio to random walk |",
        "|---|---|---|---|",
    ]
    for size, summary in inter.items():
        if not size.startswith("N="):
            continue
        for name, v in summary.items():
            if "median_us" not in v:
                continue
            model, kind = name.split("/")
            ratio = summary.get(f"{name} / random_walk/{kind}")
            ratio_text = (
                f"{ratio['median']:.2f} [{ratio['min']:.2f}–{ratio['max']:.2f}]" if ratio else ""
            )
            lines.append(
                f"| {size[2:]} | {model} {kind.upper()} | {v['median_us']:,.1f} "
                f"[{v['min_us']:,.1f}–{v['max_us']:,.1f}] | {ratio_text} |"
            )
    return lines


def _load(value: Any) -> str:
    return "—" if not value else " / ".join(f"{x:.1f}" for x in value)


def pose_step_table(part: dict) -> list[str]:
    """Pose filters beside the per-frame baseline, interleaved rounds."""
    lines = [
        "One head, synthetic face model of N points (bench/filters/pose_step.py); "
        f"{part['repeats']} rounds of {part['steps']} messages, rotated order; load "
        f"{_load(part.get('load_average_start'))} → {_load(part.get('load_average_end'))}. "
        "Median µs per message [min–max over rounds]:",
        "",
        "| case | EKF | UKF | baseline | EKF / baseline | UKF / baseline |",
        "|---|---|---|---|---|---|",
    ]
    for case, row in part.items():
        if not isinstance(row, dict) or "ekf" not in row:
            continue
        baseline = next(k for k in ("kabsch", "pnp") if k in row)

        def cell(v: dict) -> str:
            return f"{v['median_us']:,.1f} [{v['min_us']:,.0f}–{v['max_us']:,.0f}]"

        lines.append(
            f"| {case} | {cell(row['ekf'])} | {cell(row['ukf'])} | {baseline} "
            f"{cell(row[baseline])} | {row[f'ekf / {baseline}']['median']:.1f} | "
            f"{row[f'ukf / {baseline}']['median']:.1f} |"
        )
    return lines


def many_faces_table(part: dict) -> list[str]:
    """Per faces × landmarks: each node's CPU share, lost, p99."""
    lines = [
        f"30 Hz, face_id_source frame_id; landmark node: {part['nodes']['landmark']}; head-pose "
        f"node: {part['nodes']['head_pose']} ({part['face_model']}).",
        "",
        "CPU = share of one core taken over the measurement (µs of CPU per message); lost = "
        "sent, never answered.",
        "",
        "| faces × landmarks | load | landmark CPU | lost | p99 ms | head-pose CPU | lost | "
        "p99 ms |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in part["rows"]:
        cells = []
        for name in ("landmark", "head_pose"):
            s = r[name]
            per_msg = s.get("cpu_us_per_msg")
            if per_msg is None:
                per_msg = s["cpu_fraction_of_one_core"] * r["duration_s"] / max(s["sent"], 1) * 1e6
            cells.append(
                f"{100 * s['cpu_fraction_of_one_core']:.1f} % ({per_msg:,.0f} µs) | "
                f"{s['lost']}/{s['sent']} | {_num(s['p99_ms'], 2)}"
            )
        lines.append(
            f"| {r['faces']} × {r['n_landmarks']} | {r['load_avg_1']} | {cells[0]} | {cells[1]} |"
        )
    target = part.get("target")
    if target:
        lines += ["", f"Target: {target['what']} — {verdict(target['met'])}."]
    return lines


def executor_table(part: dict) -> list[str]:
    """The executor A/B of node_latency: added p99 per repeat, events minus single-threaded."""
    table = part.get("executor_comparison")
    if not table:
        return []
    lines = [
        "",
        "Executors side by side (`_ev` = `FACE_FILTER_EXECUTOR=events`): added p99 over the relay "
        "of the same executor, and the target's p99 under events minus under single-threaded, "
        "90 % intervals:",
        "",
        "| target | added p99 ms [90 %] | events − single-threaded p99 ms [90 %] |",
        "|---|---|---|",
    ]
    for name, row in table.items():
        added = "; ".join(
            f"{a:+.2f} [{c[0]:+.2f}, {c[1]:+.2f}]"
            for a, c in zip(row["added_p99_ms"], row["ci90"])
            if a is not None
        )
        diff = "; ".join(
            f"{a:+.2f} [{c[0]:+.2f}, {c[1]:+.2f}]"
            for a, c in zip(
                row.get("events_minus_single_p99_ms", []), row.get("events_minus_single_ci90", [])
            )
            if a is not None
        )
        lines.append(f"| {name} | {added or '—'} | {diff or '—'} |")
    return lines


def batch_table(part: dict) -> list[str]:
    """``face-filter annotate`` over many items per engine and worker count
    (bench/tools/batch_throughput.py's own table)."""
    from bench.tools.batch_throughput import table

    return [
        "Items are synthetic UPNA-layout datasets (1 user, 1 video); serial runs in the bench's "
        "process with the modules imported. Overhead per item = the engine's wall time minus "
        "serial's, per item (start included); marginal = from the line through the 1-worker "
        "batches of two sizes.",
        "",
        *table(part).split("\n"),
    ]


RENDERERS = {
    "filter_step": ("Filter step (µs, median)", filter_step_table),
    "pose_step": ("Rigid-head pose step against the per-frame baselines", pose_step_table),
    "many_faces": ("Many faces, dense meshes", many_faces_table),
    "reproduction": ("Offline reproduction of the paper", reproduction_table),
    "node_latency": ("Node latency: probe → filter node → probe, against a relay", latency_table),
    "node_throughput": (
        "Maximum lossless rate through a filter node, against a relay",
        throughput_table,
    ),
    "node_rss": ("Node memory (RSS) at 30 Hz", rss_table),
    "batch_throughput": ("Batch annotation: serial, process pool and Dask", batch_table),
}
