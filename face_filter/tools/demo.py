"""``face-filter demo``: the ROS pipeline as separate OS processes, scored and recorded.

evaluator_node, ekf_node and ukf_node (outputs remapped to ``landmarks/filtered_ekf`` and
``landmarks/filtered_ukf``) start first, in an isolated DDS environment (LOCALHOST discovery,
ROS_LOG_DIR under OUT) on one ROS_DOMAIN_ID: ``--domain-id``, else the user's ROS_DOMAIN_ID, else
a free one reserved in 1..100 (:func:`face_filter.tools.processes.reserved_domain_id`); the first
output line names it. Once this process sees every subscription in the ROS graph, and each filter
node's ``/diagnostics`` says its writer has matched the evaluator (``filtered_subscribers``: the
graph alone can show a subscription its writer has not matched yet), it starts publisher_node,
which itself waits until its topics have matched their subscribers (1 on ground truth, 3 on
measured), so no frame is lost to discovery. When the publisher has played the sequence and
exited, and the evaluator has scored every frame (or gone quiet), the other nodes get SIGINT.
Outputs under OUT: ``bag/``, ``mse.csv``, ``summary.json`` (the evaluator's),
``figures/demo_mse.png``, ``logs/*.log``.

The nodes run in process groups of their own, so the terminal's Ctrl-C reaches only the demo.
SIGINT, SIGTERM or SIGHUP to the demo stop every node the same way (SIGINT, then SIGTERM, then
SIGKILL after a grace period; the evaluator closes its bag) and :func:`run_demo` raises
:class:`~face_filter.tools.processes.Stopped` (``face-filter demo`` exits with 128 + signal).
"""

from __future__ import annotations

import csv
import json
import math
import os
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Iterator, Mapping
from contextlib import ExitStack, contextmanager
from pathlib import Path
from shutil import rmtree
from typing import Any

from face_filter.cli_args import add_selection_arguments, int_in, non_negative
from face_filter.tools.processes import (
    MAX_DOMAIN_ID,
    NodeProcess,
    ProcessGroup,
    Stopped,
    deferred_signals,
    isolated_environment,
    raise_on_signals,
    reserved_domain_id,
    ros_arguments,
)

FILTER_TOPICS = {"EKF": "landmarks/filtered_ekf", "UKF": "landmarks/filtered_ukf"}
MEASURED_TOPIC = "landmarks/measured"
TRUTH_TOPIC = "landmarks/ground_truth"
TABLE_ROWS = {
    "EKF": "/landmarks/filtered_ekf",
    "UKF": "/landmarks/filtered_ukf",
    "raw measured": "/landmarks/measured",
}
LINE_STYLES = {
    "EKF": dict(lw=1.8, color="tab:blue"),
    "UKF": dict(lw=1.0, ls="--", color="tab:orange"),
    "raw measured": dict(lw=0.8, color="0.55"),
}
GRAPH_TIMEOUT_S = 30.0
QUIET_AFTER_PUBLISHER_S = 3.0
STOP_GRACE_S = 10.0
POLL_S = 0.05


class DemoError(RuntimeError):
    """The pipeline did not come up or did not finish; the message says which process and why."""


def add_parser(subparsers) -> None:
    """Add the ``demo`` subcommand (``func=run``) to ``face-filter``'s subparsers."""
    p = subparsers.add_parser(
        "demo", help="the ROS pipeline on the embedded dataset, as separate processes"
    )
    p.set_defaults(func=run)
    p.add_argument("--out", required=True, type=Path, help="folder for the bag, logs and figures")
    add_selection_arguments(
        p,
        user=(int_in(1, 99), 1, "1-based user to play (default 1)"),
        video=(int_in(1, 99), 1, "1-based video to play (default 1)"),
        rate_scale=(
            non_negative,
            1.0,
            "playback speed, x real time; 0 = as fast as delivery allows (default 1)",
        ),
        seed="measurement noise",
    )
    p.add_argument(
        "--domain-id",
        type=int,
        default=None,
        help="ROS_DOMAIN_ID of the nodes; default: $ROS_DOMAIN_ID, else a free one in 1..100",
    )


def run(args) -> int:
    """Run the demo; a pipeline failure is one line and exit 1, a signal stops every node and
    exits 128 + signal."""
    try:
        run_demo(
            args.out,
            user=args.user,
            video=args.video,
            rate_scale=args.rate_scale,
            seed=args.seed,
            domain_id=args.domain_id,
        )
    except DemoError as exc:
        print(f"face-filter demo: error: {exc}", file=sys.stderr)
        return 1
    except Stopped as stop:
        print(f"face-filter demo: {stop}; every node stopped", file=sys.stderr)
        return stop.exit_code
    return 0


def check_arguments(
    *,
    user: int = 1,
    video: int = 1,
    rate_scale: float = 1.0,
    seed: int = 0,
    fps: float = 30.0,
    domain_id: int | None = None,
    timeout_s: float | None = None,
) -> None:
    """Raise ValueError, naming the ``face-filter demo`` option, for a value the nodes would
    reject after starting: ``--user``/``--video`` ≥ 1, ``--rate-scale`` finite and in [0, 1000],
    ``--seed`` in 0..2**31 - 1 (publisher_node's bounds), fps finite and > 0, ``--domain-id``
    in 0..MAX_DOMAIN_ID, timeout > 0.

    Examples
    --------
    >>> check_arguments(rate_scale=float("nan"))
    Traceback (most recent call last):
    ...
    ValueError: --rate-scale must be a finite number >= 0 (0 = as fast as possible), got nan
    """
    for option, value in (("--user", user), ("--video", video)):
        if value < 1:
            raise ValueError(f"{option} must be >= 1, got {value}")
    if not (math.isfinite(rate_scale) and rate_scale >= 0):
        raise ValueError(
            f"--rate-scale must be a finite number >= 0 (0 = as fast as possible), "
            f"got {rate_scale:g}"
        )
    if seed < 0:
        raise ValueError(f"--seed must be >= 0, got {seed}")
    # The publisher's own bounds: a value beyond them failed only once the nodes were up.
    bounds = _publisher_bounds()
    if rate_scale > bounds["rate_scale"]:
        raise ValueError(f"--rate-scale must be <= {bounds['rate_scale']:g}, got {rate_scale:g}")
    if seed > bounds["seed"]:
        raise ValueError(f"--seed must be <= {bounds['seed']}, got {seed}")
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a finite number > 0, got {fps:g}")
    if domain_id is not None and not 0 <= domain_id <= MAX_DOMAIN_ID:
        raise ValueError(f"--domain-id must be in 0..{MAX_DOMAIN_ID}, got {domain_id}")
    if timeout_s is not None and not timeout_s > 0:
        raise ValueError(f"timeout must be > 0 s, got {timeout_s:g}")


def _publisher_bounds() -> dict[str, float]:
    """The upper bounds of publisher_node's ``rate_scale`` and ``seed`` (its parameter table)."""
    from face_filter.nodes.publisher import PUBLISHER_SPECS

    return {
        spec.name: spec.high for spec in PUBLISHER_SPECS if spec.name in ("rate_scale", "seed")
    }


def environment_domain_id(env: Mapping[str, str] = os.environ) -> int | None:
    """The user's ROS_DOMAIN_ID (None if unset or empty); ValueError if it is not a domain id."""
    text = env.get("ROS_DOMAIN_ID", "").strip()
    if not text:
        return None
    if not text.isdigit() or int(text) > MAX_DOMAIN_ID:
        raise ValueError(
            f"ROS_DOMAIN_ID={text!r} in the environment is not a domain id 0..{MAX_DOMAIN_ID}; "
            "unset it or pass --domain-id"
        )
    return int(text)


def run_demo(
    out_dir: str | os.PathLike[str],
    user: int = 1,
    video: int = 1,
    *,
    dataset: str = "",
    rate_scale: float = 1.0,
    seed: int = 0,
    measurement_noise_std: float = 0.001,
    fps: float = 30.0,
    domain_id: int | None = None,
    timeout_s: float | None = None,
    echo: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Run the pipeline on one sequence and return the summary (see the module docstring).

    ``rate_scale`` 1 plays in real time, 0 as fast as acknowledged delivery allows. ``domain_id``
    None takes ROS_DOMAIN_ID from the environment, else reserves a free one in 1..100.
    ``timeout_s`` None allows the playback time plus 60 s. Every argument is checked
    (:func:`check_arguments`) and OUT must be writable before any node starts.

    Raises
    ------
    ValueError, DatasetError
        A bad argument, sequence or output folder; nothing was started or written.
    DemoError
        A node failed; every node is stopped.
    Stopped
        SIGINT, SIGTERM or SIGHUP arrived; every node is stopped and the evaluator's bag closed.
    """
    from face_filter.data.sequence import ground_truth_m, open_database

    start_s = time.monotonic()
    check_arguments(
        user=user,
        video=video,
        rate_scale=rate_scale,
        seed=seed,
        fps=fps,
        domain_id=domain_id,
        timeout_s=timeout_s,
    )
    with ExitStack() as stack:
        stack.enter_context(raise_on_signals())
        if domain_id is not None:
            domain_source = "--domain-id"
        elif (domain_id := environment_domain_id()) is not None:
            domain_source = "ROS_DOMAIN_ID"
        else:
            domain_id = stack.enter_context(reserved_domain_id())
            domain_source = "free id reserved"
        out = Path(out_dir).resolve()
        n_frames = ground_truth_m(open_database(dataset), user, video).shape[0]
        if timeout_s is None:
            timeout_s = 60.0 + (n_frames / fps / rate_scale if rate_scale > 0 else 0.05 * n_frames)
        _prepare_output(out)
        publisher_params = {
            "dataset": dataset,
            "user": user,
            "video": video,
            "fps": float(fps),
            "rate_scale": float(rate_scale),
            "seed": seed,
            "noise_std": float(measurement_noise_std),
            "wait_for_subscribers": 1,
            "wait_for_measured_subscribers": 3,
        }
        echo(
            f"demo: user {user} video {video}, {n_frames} frames at {fps:g} fps, "
            f"rate_scale {rate_scale:g}, ROS_DOMAIN_ID {domain_id} ({domain_source}), "
            f"output {out}"
        )
        env = stack.enter_context(_ros_environment(domain_id, out / "ros_log"))
        procs = stack.enter_context(
            ProcessGroup(env, out / "logs", STOP_GRACE_S, merge_output=True, own_group=True)
        )
        _start_receivers(procs, out, measurement_noise_std)
        with _Monitor(domain_id) as monitor:
            monitor.wait_for_graph(procs, GRAPH_TIMEOUT_S)
            up_s = time.monotonic() - start_s
            echo(
                f"demo: evaluator, ekf_node, ukf_node up after {up_s:.1f} s; "
                "starting publisher_node"
            )
            publisher = _start_node(procs, "publisher_node", publisher_params)
            monitor.wait_for_exit(procs, publisher, start_s + timeout_s)
            if publisher.returncode != 0:
                raise DemoError(
                    f"publisher_node exited with {publisher.returncode}: {publisher.tail()}"
                )
            monitor.wait_until_scored(procs, n_frames, QUIET_AFTER_PUBLISHER_S)
        echo(
            f"demo: sequence played and scored after {time.monotonic() - start_s:.1f} s; "
            "stopping the nodes"
        )
        procs.stop_all()
        evaluator = procs["evaluator_node"]
        if evaluator.returncode != 0:
            raise DemoError(
                f"evaluator_node exited with {evaluator.returncode}: {evaluator.tail()}"
            )
    summary = json.loads((out / "summary.json").read_text())
    figure = _plot_mse(out / "mse.csv", out / "figures" / "demo_mse.png")
    table = format_table(summary)
    echo(table)
    return {
        "out_dir": str(out),
        "user": user,
        "video": video,
        "frames": n_frames,
        "rate_scale": rate_scale,
        "seed": seed,
        "domain_id": domain_id,
        "topics": summary["topics"],
        "ground_truth": summary["ground_truth"],
        "table": table,
        "bag": str(out / "bag"),
        "mse_csv": str(out / "mse.csv"),
        "summary_json": str(out / "summary.json"),
        "figure": str(figure),
        "wall_s": time.monotonic() - start_s,
    }


def format_table(summary: dict[str, Any]) -> str:
    """The MSE table (mm²) of EKF, UKF and the raw measurement from an evaluator summary."""
    header = f"{'':<14}{'frames':>8}{'mean':>12}{'median':>12}{'p95':>12}{'max':>12}   MSE, mm²"
    lines = [header]
    for label, topic in TABLE_ROWS.items():
        stats = summary["topics"].get(topic)
        if stats is None:
            continue
        cells = [
            stats[key] for key in ("mean_mse_mm2", "median_mse_mm2", "p95_mse_mm2", "max_mse_mm2")
        ]
        lines.append(f"{label:<14}{stats['frames']:>8}" + "".join(_cell(v) for v in cells))
    return "\n".join(lines)


def _cell(value: float | None) -> str:
    """One numeric table cell."""
    return f"{'-':>12}" if value is None else f"{value:>12.5f}"


def _prepare_output(out: Path) -> None:
    """Create OUT and check that it is writable (ValueError naming ``--out`` otherwise, before
    anything is changed); then remove the previous demo's bag, so a re-run works (the evaluator
    never overwrites)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as exc:
        raise ValueError(f"--out {out}: cannot write there ({exc.strerror})") from None
    if (out / "bag").is_dir():
        rmtree(out / "bag")


def _start_node(
    procs: ProcessGroup,
    name: str,
    params: dict[str, Any],
    remaps: dict[str, str] | None = None,
) -> NodeProcess:
    """Start node ``name`` with ``-p`` parameters (empty strings left out) and ``-r`` remaps."""
    given = {key: value for key, value in params.items() if value != ""}
    return procs.start(name, ros_arguments(given, remaps))


def _start_receivers(procs: ProcessGroup, out: Path, measurement_noise_std: float) -> None:
    """evaluator_node, ekf_node, ukf_node (everything but the publisher)."""
    estimate_topics = "[" + ", ".join(FILTER_TOPICS.values()) + "]"
    _start_node(
        procs, "evaluator_node", {"output_dir": str(out), "estimate_topics": estimate_topics}
    )
    for label, topic in FILTER_TOPICS.items():
        _start_node(
            procs,
            f"{label.lower()}_node",
            {"measurement_noise_std": float(measurement_noise_std)},
            remaps={"landmarks/filtered": topic},
        )


@contextmanager
def _ros_environment(domain_id: int, log_dir: Path) -> Iterator[dict[str, str]]:
    """Apply the isolated ROS environment to this process (its monitor node) and yield it for the
    children; the previous environment is restored afterwards."""
    saved = dict(os.environ)
    env = isolated_environment(domain_id, log_dir)
    try:
        os.environ.clear()
        os.environ.update(env)
        yield env
    finally:
        os.environ.clear()
        os.environ.update(saved)


def check_running(procs: ProcessGroup) -> None:
    """DemoError if a node other than the publisher has exited."""
    for process in procs.exited(ignore=["publisher_node"]):
        raise DemoError(f"{process.name} exited early with {process.returncode}: {process.tail()}")


class _Monitor:
    """This process's own node: watches the ROS graph and counts ``evaluation/mse`` messages."""

    def __init__(self, domain_id: int) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node("face_filter_demo", context=self.context)
        self.scored: Counter[str] = Counter()
        self.last_scored_s = time.monotonic()
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.subscription = self.node.create_subscription(
            DiagnosticArray, "evaluation/mse", self._on_mse, qos
        )
        self.filtered_subscribers: dict[str, int] = {}
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def __enter__(self) -> _Monitor:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()

    def _on_mse(self, msg: Any) -> None:
        for status in msg.status:
            self.scored[status.name] += 1
        self.last_scored_s = time.monotonic()

    def _on_diagnostics(self, msg: Any) -> None:
        """Keep each filter node's last ``filtered_subscribers``."""
        from face_filter.nodes.common import filtered_subscribers

        self.filtered_subscribers.update(filtered_subscribers(msg))

    def _spin_while(
        self, procs: ProcessGroup, condition: Callable[[], bool], deadline_s: float, what: str
    ) -> None:
        """Spin while ``condition()`` holds; DemoError on a dead node or at ``deadline_s``.

        A stop signal during ``spin_once`` is held until it returns (``deferred_signals``): raised
        inside rclpy's executor, :class:`Stopped` left a callback's coroutine unawaited, and
        Python printed a RuntimeWarning about it on the user's terminal after the one line."""
        while condition():
            check_running(procs)
            if time.monotonic() > deadline_s:
                raise DemoError(f"timed out waiting for {what}; logs in {procs.log_dir}")
            with deferred_signals():
                self.executor.spin_once(timeout_sec=POLL_S)

    def wait_for_graph(self, procs: ProcessGroup, timeout_s: float) -> None:
        """Until every subscription of the pipeline is in the graph, evaluation/mse is matched and
        each filter node reports that its writer matched every subscription of its output that
        the graph shows (the evaluator's, and any stale one a killed process left in both)."""
        from face_filter.nodes.common import writer_matched_all

        node = self.node

        def incomplete() -> bool:
            return (
                node.count_subscribers("/" + MEASURED_TOPIC) < 3
                or node.count_subscribers("/" + TRUTH_TOPIC) < 1
                or self.subscription.get_publisher_count() < 1
                or not all(
                    writer_matched_all(
                        self.filtered_subscribers.get(f"/{label.lower()}_node"), node, "/" + topic
                    )
                    for label, topic in FILTER_TOPICS.items()
                )
            )

        self._spin_while(
            procs, incomplete, time.monotonic() + timeout_s, "the nodes to discover each other"
        )

    def wait_for_exit(self, procs: ProcessGroup, proc: NodeProcess, deadline_s: float) -> None:
        """Until ``proc`` exits (counting scored frames meanwhile)."""
        self._spin_while(procs, proc.alive, deadline_s, "the publisher to finish")

    def wait_until_scored(self, procs: ProcessGroup, n_frames: int, quiet_s: float) -> None:
        """Until each of the three topics has n_frames scores, or none came for ``quiet_s``."""
        self.last_scored_s = time.monotonic()

        def pending() -> bool:
            complete = all(self.scored[topic] >= n_frames for topic in TABLE_ROWS.values())
            return not complete and time.monotonic() - self.last_scored_s < quiet_s

        self._spin_while(procs, pending, time.monotonic() + 10 * quiet_s, "the last scores")


def _plot_mse(csv_path: Path, png_path: Path) -> Path:
    """figures/demo_mse.png: per-frame MSE (mm²) of every scored topic."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series: dict[str, tuple[list[int], list[float]]] = {}
    with csv_path.open() as stream:
        for row in csv.DictReader(stream):
            frames, values = series.setdefault(row["topic"], ([], []))
            frames.append(int(row["frame"]))
            values.append(float(row["mse_mm2"]))
    labels = {topic: label for label, topic in TABLE_ROWS.items()}
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for topic, (frames, values) in series.items():
        label = labels.get(topic, topic)
        ax.plot(frames, values, label=label, **LINE_STYLES.get(label, {}))
    ax.set_xlabel("frame")
    ax.set_ylabel("MSE (mm²)")
    ax.set_title("face_filter demo: per-frame MSE against ground truth")
    ax.legend()
    ax.grid(alpha=0.3)
    png_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png_path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return png_path
