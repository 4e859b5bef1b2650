"""The helpers every benchmark shares (one module; nothing is imported from test/).

- :func:`machine`, :func:`percentiles`, :func:`ratio_summary`, :func:`rounded`, :func:`log`,
  :func:`main_for`: what a figure came from, its summary, human text on stderr, the command line
  of a part.
- :func:`filter_measurement`, :func:`ros_args`, :class:`VenvNodeProcess`, ``DEEP_HISTORY``: one
  message through the filter step as the node computes it, and node executables of this venv as
  subprocesses (the reliability scenarios, which the CI tests run too).
- :func:`bench_session` (the node benchmarks): an isolated ROS environment (a ROS_DOMAIN_ID in
  1..100 reserved with the test suite's lock, LOCALHOST discovery, ROS_LOG_DIR in a temp dir:
  ``face_filter.tools.processes``), applied to this process for its in-process rclpy Context, and
  a :class:`Session` that starts node subprocesses in it and stops every one of them (SIGINT, then
  SIGTERM, then SIGKILL, by PID) on the way out, whatever happens (SIGTERM and SIGHUP included).
- :class:`Probe`: an in-process node that publishes pre-serialized 54-point landmark clouds
  (stamp = ``time.time_ns()`` at send, patched into the CDR bytes) to
  ``/<target>/landmarks/measured`` and takes the answers on ``/<target>/landmarks/filtered`` as raw
  bytes, reading only the stamp: latency = receive time − stamp, on one clock in one process. Every
  estimate keeps its measurement's header, so the stamp identifies the message.
- ``/proc`` readers: CPU time and RSS of a child by PID.

Everything prints human text on stderr (:func:`log`); stdout is left for the one JSON object.
"""

from __future__ import annotations

import gc
import os
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from face_filter.tools.processes import (
    NodeProcess,
    ProcessGroup,
    Stopped,
    isolated_environment,
    node_executable,
    raise_on_signals,
    reserved_domain_id,
)

BENCH_DIR = Path(__file__).resolve().parent
REPO_ROOT = BENCH_DIR.parent

N_LANDMARKS = 54
STOP_GRACE_S = 5.0
MATCH_TIMEOUT_S = 30.0
# how often wait_matched re-sends a frame to a target that has not answered
HANDSHAKE_PERIOD_S = 0.05
FILTER_KINDS = ("ukf", "ekf")
RELAY = [sys.executable, str(BENCH_DIR / "nodes" / "relay_node.py")]
# target name -> (command, extra ROS arguments); every target runs in namespace /<target>.
TARGETS: dict[str, tuple[list[str], list[str]]] = {
    "relay": (RELAY, []),
    "relay_raw": (RELAY, ["-p", "raw:=true"]),
    "relay_raw_drain": (RELAY, ["-p", "raw:=true", "-p", "drain:=true"]),
    "ukf": (["@ukf_node"], []),
    "ekf": (["@ekf_node"], []),
}
# executor -> target-name suffix; a target's node spins that executor (FACE_FILTER_EXECUTOR)
EXECUTOR_SUFFIXES = {"single_threaded": "", "events": "_ev"}
# after the 4-byte encapsulation header: Header.stamp.sec (int32), .nanosec (uint32)
_CDR_STAMP_OFFSET = 4
_NS_PER_S = 1_000_000_000
_CLK_TCK = os.sysconf("SC_CLK_TCK")


def process_cpu_s(pid: int) -> float:
    """User + system CPU time of process ``pid`` so far, s (``/proc/PID/stat`` fields 14 and 15;
    clock-tick resolution). OSError once the process is gone."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _CLK_TCK


_PAGE_KIB = os.sysconf("SC_PAGE_SIZE") // 1024


def log(text: str) -> None:
    """Human progress text, on stderr."""
    print(text, file=sys.stderr, flush=True)


def machine() -> dict[str, Any]:
    """Where a figure came from: host, CPU model and count, kernel, Python, rclpy's RMW, the UTC
    date and the load average (1, 5, 15 min) now."""
    import datetime
    import platform

    model = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "host": platform.node(),
        "cpu": model,
        "cores": os.cpu_count(),
        "kernel": platform.release(),
        "python": platform.python_version(),
        "rmw": os.environ.get("RMW_IMPLEMENTATION") or "rmw_fastrtps_cpp (default)",
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "load_avg_1_5_15": [round(x, 2) for x in os.getloadavg()],
    }


def ratio_summary(numerators: Sequence[float], denominators: Sequence[float]) -> dict[str, float]:
    """Median, min and max of the ratios of paired timings (same round of one interleaved run)."""
    ratio = np.asarray(numerators, dtype=float) / np.asarray(denominators, dtype=float)
    return {
        "median": float(np.median(ratio)),
        "min": float(ratio.min()),
        "max": float(ratio.max()),
    }


def percentiles(values: Sequence[float], qs: Sequence[float] = (0, 50, 90, 99, 99.9, 100)) -> dict:
    """``{"p<q>": q-th percentile}`` of ``values`` (linear interpolation); ``{}`` when empty."""
    if not len(values):
        return {}
    array = np.asarray(values, dtype=float)
    return {f"p{q:g}": float(np.percentile(array, q)) for q in qs}


# -- processes
# --------------------------------------------------------------------------------------


class BenchProcess(NodeProcess):
    """One child process, stdout and stderr in one log file; stopped by PID."""

    def tail(self, lines: int = 15, separator: str = "\n") -> str:
        """The log's last ``lines`` lines."""
        return super().tail(lines, separator)

    def cpu_s(self) -> float:
        """User + system CPU time so far, s."""
        return process_cpu_s(self.pid)

    def memory_kib(self) -> dict[str, int]:
        """``VmRSS`` (resident now) and ``VmHWM`` (peak resident) in KiB."""
        values = {}
        for line in Path(f"/proc/{self.pid}/status").read_text().splitlines():
            key, _, rest = line.partition(":")
            if key in ("VmRSS", "VmHWM"):
                values[key] = int(rest.split()[0])
        return values


class Session(ProcessGroup):
    """Node subprocesses in one isolated environment; :meth:`stop_all` stops them by PID."""

    def __init__(self, env: dict[str, str], work: Path) -> None:
        super().__init__(env, work / "logs", STOP_GRACE_S, merge_output=True)
        self.work = work
        self.domain_id = int(env["ROS_DOMAIN_ID"])

    def start(  # type: ignore[override]
        self,
        name: str,
        command: Sequence[str],
        ros_args: Sequence[str] = (),
        env: dict[str, str] | None = None,
    ) -> BenchProcess:
        """Start ``command`` (``@exe`` = the venv's console script ``exe``) with ``--ros-args``."""
        command = [node_executable(c[1:]) if c.startswith("@") else c for c in command]
        args = ["--ros-args", *ros_args] if ros_args else []
        process = BenchProcess(
            name,
            args,
            env or self.env,
            self.log_dir,
            command=command,
            **self.defaults,
        )
        self.processes.append(process)
        return process

    def start_target(
        self,
        target: str,
        depth: int = 100,
        reliability: str = "reliable",
        base_tree: str | None = None,
    ) -> BenchProcess:
        """A filter node or relay in namespace ``/<target>`` (see :data:`TARGETS`).

        A name ending in ``_ev`` (``relay_ev``, ``ukf_ev``) runs the same target under the events
        executor (environment ``FACE_FILTER_EXECUTOR=events``).

        ``<kind>_base`` (e.g. ``ukf_base``) runs that filter node from the ``face_filter`` package
        under ``base_tree`` instead (e.g. ``git archive HEAD face_filter | tar -x -C DIR``), for an
        A/B of a change in one run.
        """
        env = None
        executor = "single_threaded"
        if target.endswith(EXECUTOR_SUFFIXES["events"]):
            target_kind = target.removesuffix(EXECUTOR_SUFFIXES["events"])
            executor = "events"
        else:
            target_kind = target
        if target.endswith("_base"):
            kind = target.removesuffix("_base")
            if kind not in FILTER_KINDS or not base_tree:
                raise ValueError(f"{target}: needs a filter kind and base_tree")
            command = [
                sys.executable,
                "-c",
                f"from face_filter.nodes.filter_node import main_{kind}; main_{kind}()",
            ]
            extra: list[str] = []
            env = {**self.env, "PYTHONPATH": str(Path(base_tree).resolve())}
        else:
            command, extra = TARGETS[target_kind]
        env = {**(env or self.env), "FACE_FILTER_EXECUTOR": executor}
        return self.start(
            target,
            command,
            [
                "-r",
                f"__ns:=/{target}",
                "-p",
                f"qos_depth:={depth}",
                "-p",
                f"qos_reliability:={reliability}",
                *extra,
            ],
            env=env,
        )

    def check_alive(self) -> None:
        """RuntimeError naming the first child that has exited, with its log's tail."""
        for process in self.exited():
            raise RuntimeError(
                f"{process.name} (pid {process.pid}) exited with "
                f"{process.returncode}:\n{process.tail()}"
            )


@contextmanager
def bench_session(keep: bool = False) -> Iterator[Session]:
    """An isolated ROS environment (applied to this process too) and a :class:`Session` in it.

    Every child is stopped on exit, also on SIGINT, SIGTERM or SIGHUP (then this process exits
    with 128 + signal); the environment of this process is restored. ``keep`` leaves the work
    folder (logs) in place and names it on stderr.
    """
    saved_env = dict(os.environ)
    work = Path(tempfile.mkdtemp(prefix="face_filter_node_bench_"))
    try:
        with raise_on_signals(), reserved_domain_id() as domain_id:
            env = isolated_environment(domain_id, work / "ros_log")
            os.environ.clear()
            os.environ.update(env)
            session = Session(env, work)
            try:
                with session:
                    yield session
            finally:
                codes = {p.name: p.returncode for p in session.processes}
                log(f"stopped {', '.join(f'{k} ({v})' for k, v in codes.items()) or 'nothing'}")
    except Stopped as stop:
        raise SystemExit(stop.exit_code) from None
    finally:
        os.environ.clear()
        os.environ.update(saved_env)
        if keep:
            log(f"logs kept in {work}")
        else:
            import shutil

            shutil.rmtree(work, ignore_errors=True)


@contextmanager
def ros_context(session: Session, prompt_heartbeats: bool = True) -> Iterator[Any]:
    """A fresh rclpy Context in the session's domain for the probe.

    ``prompt_heartbeats`` gives the probe's writers the publisher node's Fast DDS profile (1 ms
    heartbeat while data is unacknowledged), as the probe plays the publisher's part; the nodes
    under test keep their defaults (the children's environment is fixed at session start).
    """
    import rclpy
    from rclpy.context import Context

    if prompt_heartbeats:
        from face_filter.nodes.publisher import use_prompt_fastdds_acknowledgements

        use_prompt_fastdds_acknowledgements()
    context = Context()
    rclpy.init(context=context, domain_id=session.domain_id)
    try:
        yield context
    finally:
        context.try_shutdown()


# -- the probe
# --------------------------------------------------------------------------------------


def landmark_frames(count: int = 300, seed: int = 0) -> list[bytearray]:
    """``count`` serialized 54-landmark PointCloud2 measurements (a face ~0.6 m away, moving
    slowly, 1 mm noise; float32), stamps to be patched in at send time."""
    from rclpy.serialization import serialize_message

    from face_filter.io.pointcloud import landmarks_to_cloud

    rng = np.random.default_rng(seed)
    base = rng.normal(0.0, 0.05, (N_LANDMARKS, 3)) + [0.0, 0.0, 0.6]
    frames = []
    for k in range(count):
        points = (
            base + 0.01 * np.sin(2 * np.pi * k / count) + rng.normal(0.0, 0.001, (N_LANDMARKS, 3))
        )
        data = bytearray(serialize_message(landmarks_to_cloud(points, 0, "camera_optical_frame")))
        if data[:2] != b"\x00\x01":
            raise RuntimeError(
                f"expected little-endian CDR, got encapsulation {bytes(data[:4])!r}"
            )
        frames.append(data)
    return frames


def set_stamp(data: bytearray, stamp_ns: int) -> None:
    """Write header.stamp into a little-endian CDR PointCloud2."""
    struct.pack_into("<iI", data, _CDR_STAMP_OFFSET, *divmod(stamp_ns, _NS_PER_S))


def read_stamp_ns(data: bytes) -> int:
    """header.stamp of a little-endian CDR message with a std_msgs/Header first."""
    sec, nanosec = struct.unpack_from("<iI", data, _CDR_STAMP_OFFSET)
    return sec * _NS_PER_S + nanosec


@dataclass
class TargetRecord:
    """What was sent to one target and what came back (stamps and receive times, ns)."""

    sent_ns: list[int] = field(default_factory=list)
    replies: list[tuple[int, int]] = field(default_factory=list)

    def clear(self) -> None:
        self.sent_ns.clear()
        self.replies.clear()


class Probe:
    """Publisher and receiver of landmark clouds for a set of targets (module docstring)."""

    def __init__(
        self, context: Any, targets: Sequence[str], depth: int = 100, reliability: str = "reliable"
    ) -> None:
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from sensor_msgs.msg import PointCloud2

        from face_filter.nodes.common import landmark_qos

        self.targets = list(targets)
        self.node = Node("node_bench_probe", context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        qos = landmark_qos(reliability, depth)
        self.frames = {t: landmark_frames() for t in self.targets}
        self.frame_index = dict.fromkeys(self.targets, 0)
        self.records = {t: TargetRecord() for t in self.targets}
        self.pubs = {
            t: self.node.create_publisher(PointCloud2, f"/{t}/landmarks/measured", qos)
            for t in self.targets
        }
        self.subs = {
            t: self.node.create_subscription(
                PointCloud2,
                f"/{t}/landmarks/filtered",
                partial(self._on_reply, self.records[t]),
                qos,
                raw=True,
            )
            for t in self.targets
        }

    def destroy(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()

    @staticmethod
    def _on_reply(record: TargetRecord, data: bytes) -> None:
        received_ns = time.time_ns()
        record.replies.append((read_stamp_ns(data), received_ns))

    def wait_matched(self, session: Session, timeout_s: float = MATCH_TIMEOUT_S) -> float:
        """Spin until every target has answered a frame, then forget those frames; seconds it took.

        Our subscription counting the target's publisher is not enough: the target's writer may
        match our reader later (each side discovers the other on its own), and what it publishes
        before is lost to us, which would count as lost messages. So frames go out every
        ``HANDSHAKE_PERIOD_S`` until each target has answered one."""
        start_s = time.monotonic()
        next_send_s = start_s
        while not all(self.records[t].replies for t in self.targets):
            session.check_alive()
            if time.monotonic() - start_s > timeout_s:
                raise RuntimeError(f"targets did not answer within {timeout_s} s")
            if time.monotonic() >= next_send_s and all(
                p.get_subscription_count() >= 1 for p in self.pubs.values()
            ):
                for target in self.targets:
                    if not self.records[target].replies:
                        self.send(target)
                next_send_s = time.monotonic() + HANDSHAKE_PERIOD_S
            self.executor.spin_once(timeout_sec=0.02)
        self.drain(quiet_s=0.2)
        self.clear()
        return time.monotonic() - start_s

    def send(self, target: str) -> None:
        """Publish the target's next frame, stamped now."""
        frames = self.frames[target]
        data = frames[self.frame_index[target] % len(frames)]
        self.frame_index[target] += 1
        stamp_ns = time.time_ns()
        set_stamp(data, stamp_ns)
        self.pubs[target].publish(bytes(data))
        self.records[target].sent_ns.append(stamp_ns)

    def play(self, events: Sequence[tuple[float, str]]) -> dict[str, float]:
        """Send ``(offset_s, target)`` events on schedule, handling replies in between.

        Returns the wall time, the probe's CPU fraction and how late sends were (p99, ms): the
        probe is the instrument, so a saturated probe (CPU ≈ 1, late sends) is reported.
        """
        gc.collect()
        gc.disable()  # the instrument's own pauses are not the node's latency
        try:
            cpu0, start = time.process_time(), time.perf_counter() + 0.01
            lateness = np.empty(len(events))
            i = 0
            while i < len(events):
                due = start + events[i][0]
                now = time.perf_counter()
                if now >= due:
                    self.send(events[i][1])
                    lateness[i] = now - due
                    i += 1
                else:
                    self.executor.spin_once(timeout_sec=due - now)
            wall = time.perf_counter() - start
            cpu = time.process_time() - cpu0
        finally:
            gc.enable()
        return {
            "wall_s": wall,
            "probe_cpu_fraction": cpu / wall if wall > 0 else float("nan"),
            "send_lateness_p99_ms": float(np.percentile(lateness, 99) * 1e3)
            if len(events)
            else 0.0,
        }

    def drain(self, quiet_s: float = 1.0, timeout_s: float = 10.0) -> None:
        """Spin until every sent message is answered, or nothing arrived for ``quiet_s``."""
        deadline = time.monotonic() + timeout_s
        last_count, last_change = -1, time.monotonic()
        while time.monotonic() < deadline:
            count = sum(len(r.replies) for r in self.records.values())
            if all(len(r.replies) >= len(r.sent_ns) for r in self.records.values()):
                return
            if count != last_count:
                last_count, last_change = count, time.monotonic()
            elif time.monotonic() - last_change > quiet_s:
                return
            self.executor.spin_once(timeout_sec=0.01)

    def clear(self) -> None:
        for record in self.records.values():
            record.clear()


def latency_stats(record: TargetRecord) -> dict[str, Any]:
    """Sent, received, lost (never answered), duplicates; latency median, p90, p99, max (ms)."""
    sent = set(record.sent_ns)
    latencies, seen, duplicates = [], set(), 0
    for stamp_ns, received_ns in record.replies:
        if stamp_ns in seen:
            duplicates += 1
            continue
        if stamp_ns in sent:
            seen.add(stamp_ns)
            latencies.append(received_ns - stamp_ns)
    ms = np.asarray(latencies, dtype=float) / 1e6
    stats: dict[str, Any] = {
        "sent": len(sent),
        "received": len(seen),
        "lost": len(sent - seen),
        "duplicates": duplicates,
    }
    if ms.size:
        stats.update(
            median_ms=float(np.median(ms)),
            p90_ms=float(np.percentile(ms, 90)),
            p99_ms=float(np.percentile(ms, 99)),
            max_ms=float(ms.max()),
            mean_ms=float(ms.mean()),
        )
    return stats


def rounded(value: Any, digits: int = 4) -> Any:
    """Floats rounded for the JSON output, recursively."""
    if isinstance(value, float):
        return round(value, digits)
    if isinstance(value, dict):
        return {k: rounded(v, digits) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [rounded(v, digits) for v in value]
    return value


def main_for(run: Callable[..., dict[str, Any]], build_parser: Callable[[], Any]) -> None:
    """``main`` of a benchmark script: parse, run, print one JSON object on stdout."""
    import json

    args = vars(build_parser().parse_args())
    result = run(**args)
    print(json.dumps(rounded(result), indent=2))


# -- the reliability scenarios' pieces (test/ imports them from here)
# --------------------------------------------------------------------------------------

# History depth of readers (and of nodes run in the test process): a rate_scale-0 publisher goes
# on once a frame is *stored*, so a process starved by load must not overflow it.
DEEP_HISTORY = 1000


def filter_measurement(tracker: Any, msg: Any, n_landmarks: int) -> tuple[Any, Any]:
    """``(outcome, estimate PointCloud2 or None)`` of one rclpy measurement message through a
    bare tracker, as the filter node's step computes it
    (``pipeline.landmark_step.track_cloud``)."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import PointCloud2

    from face_filter.pipeline.landmark_step import OUTPUT_TOPIC, track_cloud

    result = track_cloud(tracker, msg, n_landmarks)
    cdr = result.payload(OUTPUT_TOPIC)
    return result.outcome, None if cdr is None else deserialize_message(cdr, PointCloud2)


def ros_args(**params: object) -> list[str]:
    """``--ros-args -p name:=value ...`` for keyword parameters (dots written as ``__``)."""
    from face_filter.tools.processes import ros_arguments

    return ros_arguments({name.replace("__", "."): value for name, value in params.items()})


def venv_executable(name: str) -> str:
    """Path of a console script installed next to this interpreter (the venv's bin/): the runs
    exercise this checkout's install, never another one on PATH."""
    path = Path(sys.prefix) / "bin" / name
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: run `pip install -e .` in the venv")
    return str(path)


class VenvNodeProcess(NodeProcess):
    """A node executable of this venv as a subprocess, its stdout and stderr in files of their
    own (unique names, so a run may start the same node twice)."""

    def __init__(self, name: str, args: list[str], env: dict[str, str], log_dir: Path) -> None:
        super().__init__(
            name,
            args,
            env,
            log_dir,
            command=[venv_executable(name)],
            log_name=f"{name}.{os.getpid()}.{time.monotonic_ns()}",
        )

    def wait(self, timeout_s: float | None = None) -> int:
        """Exit code; AssertionError (with the process's stderr) if it does not exit in time."""
        try:
            return super().wait(timeout_s)
        except subprocess.TimeoutExpired as exc:
            raise AssertionError(
                f"{self.name} still running after {timeout_s} s; stderr:\n{self.stderr()}"
            ) from exc
