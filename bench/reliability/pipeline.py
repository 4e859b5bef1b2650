"""The ROS pipeline publisher_node → ukf_node → evaluator_node as processes, for the load run and
the separate-hosts run of ``make reliability`` (``python -m bench.reliability``).

:func:`run_pipeline` starts evaluator_node and ukf_node, waits (``graph_wait``, a small node run
where the evaluator runs) until the graph holds every endpoint, starts publisher_node, which waits
for its own subscribers and exits after the last frame is acknowledged, waits until the
evaluator's ``mse.csv`` stops growing, then stops the nodes with SIGINT. Each node can run under
a command prefix and an environment of its own (``ip netns exec NS``, discovery variables), so
the same function runs one host and three. RSS of every node is sampled once a second.

:class:`NetnsHosts` builds three network namespaces ("hosts") joined by veth pairs to a bridge in
a fourth (the "switch"), with IPv4 addresses, loopback and a multicast route, and removes all of
them on exit (also on SIGINT/SIGTERM). It needs root and ``ip`` (iproute2).
"""

from __future__ import annotations

import csv
import json
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from bench.common import process_cpu_s

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.prefix) / "bin"
NODES = ("evaluator_node", "ukf_node", "publisher_node")
GRAPH_WAIT = Path(__file__).with_name("graph_wait.py")


@dataclass
class NodeSetup:
    """How to start one node: a command prefix (``ip netns exec ns``) and extra environment."""

    prefix: list[str] = field(default_factory=list)
    env: dict[str, str] = field(default_factory=dict)


@dataclass
class PipelineResult:
    out: Path
    wall_s: float
    play_s: float
    exit_codes: dict[str, int]
    publisher_frames: int | None
    summary: dict
    mse_rows: list[tuple[str, int, int, float]]
    rss_mib: dict[str, list[tuple[float, float]]]  # node -> [(t since publisher start, RSS MiB)]
    latency_ms: dict[str, list[float]]  # topic -> evaluator receive time − header stamp, ms
    cpu_s: dict[str, float]  # node -> user + system CPU seconds while the publisher played


def _cpu_s(pid: int) -> float | None:
    """``bench.common.process_cpu_s``, or None once the process is gone."""
    try:
        return process_cpu_s(pid)
    except OSError:
        return None


def _rss_mib(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def _start(
    name: str, args: list[str], env: dict[str, str], setup: NodeSetup, log_dir: Path
) -> subprocess.Popen:
    log = (log_dir / f"{name}.log").open("wb")
    return subprocess.Popen(
        [*setup.prefix, str(BIN / name), "--ros-args", *args],
        env={**env, **setup.env},
        stdout=log,
        stderr=subprocess.STDOUT,
    )


def _params(**values: object) -> list[str]:
    out = []
    for key, value in values.items():
        if value == "":
            continue  # rcl cannot parse an empty -p value; the default is used
        text = str(value).lower() if isinstance(value, bool) else str(value)
        out += ["-p", f"{key.replace('__', '.')}:={text}"]
    return out


def _stop(proc: subprocess.Popen, timeout_s: float = 20.0) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            return proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            return proc.wait()
    return proc.returncode


def _stamp_ns(cdr: bytes) -> int:
    """header.stamp of a CDR-serialised message whose first field is a std_msgs/Header."""
    sec, nanosec = struct.unpack_from("<iI", cdr, 4)
    return sec * 1_000_000_000 + nanosec


def read_latencies(bag: Path, topics: tuple[str, ...]) -> dict[str, list[float]]:
    """Per topic: evaluator log time − header stamp of every message, ms."""
    from face_filter.io.bag import iter_bag_messages

    latency: dict[str, list[float]] = {topic: [] for topic in topics}
    for message in iter_bag_messages(bag, topics):
        latency[message.topic].append((message.log_time_ns - _stamp_ns(message.data)) / 1e6)
    return latency


def read_mse(out: Path) -> list[tuple[str, int, int, float]]:
    with (out / "mse.csv").open() as stream:
        return [
            (r["topic"], int(r["stamp_ns"]), int(r["frame"]), float(r["mse_mm2"]))
            for r in csv.DictReader(stream)
        ]


def run_pipeline(
    out: Path,
    env: dict[str, str],
    *,
    setups: dict[str, NodeSetup] | None = None,
    dataset: str = "",
    fps: float = 30.0,
    rate_scale: float = 0.0,
    qos_depth: int = 100,
    filter_params: dict[str, object] | None = None,
    timeout_s: float = 600.0,
    latency_topics: tuple[str, ...] = (),
    echo: Callable[[str], None] = print,
) -> PipelineResult:
    """Run the pipeline once (module docstring); ``out`` must not exist."""
    setups = {name: (setups or {}).get(name, NodeSetup()) for name in (*NODES, "graph_wait")}
    out.mkdir(parents=True)
    logs = out / "logs"
    logs.mkdir()
    start_s = time.monotonic()
    qos = dict(qos_depth=qos_depth)
    procs = {
        "evaluator_node": _start(
            "evaluator_node",
            _params(output_dir=str(out / "eval"), **qos),
            env,
            setups["evaluator_node"],
            logs,
        ),
        "ukf_node": _start(
            "ukf_node", _params(**qos, **(filter_params or {})), env, setups["ukf_node"], logs
        ),
    }
    rss: dict[str, list[tuple[float, float]]] = {name: [] for name in NODES}
    cpu_at_play: dict[str, float] = {}
    cpu_at_end: dict[str, float] = {}
    stop_sampling = threading.Event()
    play_start = [time.monotonic()]

    def sample() -> None:
        while not stop_sampling.wait(1.0):
            for name, proc in list(procs.items()):
                value = _rss_mib(proc.pid) if proc.poll() is None else None
                if value is not None:
                    rss[name].append((time.monotonic() - play_start[0], value))

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    codes: dict[str, int] = {}
    try:
        graph = subprocess.run(
            [
                *setups["graph_wait"].prefix,
                sys.executable,
                str(GRAPH_WAIT),
                "--timeout",
                "60",
                "--subscribers",
                "/landmarks/measured=2",
                "/landmarks/ground_truth=1",
                "/landmarks/filtered=1",
                "--publishers",
                "/landmarks/filtered=1",
            ],
            env={**env, **setups["graph_wait"].env},
            capture_output=True,
            text=True,
        )
        if graph.returncode != 0:
            raise RuntimeError(
                f"the pipeline did not come up: {graph.stdout} {graph.stderr} "
                f"{[(logs / f'{n}.log').read_text()[-500:] for n in procs]}"
            )
        echo(f"pipeline: evaluator and ukf_node up after {time.monotonic() - start_s:.1f} s")
        play_start[0] = time.monotonic()
        cpu_at_play.update({name: _cpu_s(proc.pid) or 0.0 for name, proc in procs.items()})
        procs["publisher_node"] = _start(
            "publisher_node",
            _params(
                dataset=dataset,
                fps=float(fps),
                rate_scale=float(rate_scale),
                wait_for_subscribers=1,
                wait_for_measured_subscribers=2,
                **qos,
            ),
            env,
            setups["publisher_node"],
            logs,
        )
        publisher = procs["publisher_node"]
        cpu_at_end.update(
            {
                name: _cpu_s(proc.pid) or 0.0
                for name, proc in procs.items()
                if name != "publisher_node"
            }
        )
        codes["publisher_node"] = _wait_recording_cpu(publisher, timeout_s, cpu_at_end)
        cpu_at_end.update(
            {
                name: _cpu_s(proc.pid) or 0.0
                for name, proc in procs.items()
                if name != "publisher_node"
            }
        )
        play_s = time.monotonic() - play_start[0]
        echo(f"pipeline: publisher done after {play_s:.1f} s (exit {codes['publisher_node']})")
        csv_path = out / "eval" / "mse.csv"
        size, since = -1, time.monotonic()
        while time.monotonic() - since < 2.0:  # until mse.csv (flushed every 0.5 s) is quiet
            now = csv_path.stat().st_size if csv_path.exists() else 0
            if now != size:
                size, since = now, time.monotonic()
            time.sleep(0.1)
    finally:
        stop_sampling.set()
        for name in ("ukf_node", "evaluator_node", "publisher_node"):
            if name in procs:
                codes[name] = _stop(procs[name])
    log = (logs / "publisher_node.log").read_text(errors="replace")
    frames = next(
        (
            int(line.split("published ")[1].split()[0])
            for line in log.splitlines()
            if "published " in line and "frames; done" in line
        ),
        None,
    )
    summary = json.loads((out / "eval" / "summary.json").read_text())
    latency = read_latencies(out / "eval" / "bag", latency_topics) if latency_topics else {}
    cpu = {name: cpu_at_end.get(name, 0.0) - cpu_at_play.get(name, 0.0) for name in cpu_at_end}
    return PipelineResult(
        out,
        time.monotonic() - start_s,
        play_s,
        codes,
        frames,
        summary,
        read_mse(out / "eval"),
        rss,
        latency,
        cpu,
    )


def _wait_recording_cpu(proc: subprocess.Popen, timeout_s: float, cpu_s: dict[str, float]) -> int:
    """Wait for ``proc`` to exit, keeping its last CPU time in ``cpu_s["publisher_node"]`` (a
    reaped process has no /proc entry)."""
    deadline = time.monotonic() + timeout_s
    while proc.poll() is None:
        if time.monotonic() > deadline:
            raise subprocess.TimeoutExpired(proc.args, timeout_s)
        cpu_s["publisher_node"] = _cpu_s(proc.pid) or cpu_s.get("publisher_node", 0.0)
        time.sleep(0.2)
    return proc.returncode


# --- network namespaces
# ---------------------------------------------------------------------------


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True)


class NetnsHosts:
    """Three namespaces (hosts) on one bridge (module docstring). Use as a context manager."""

    def __init__(
        self, hosts: tuple[str, ...] = ("pub", "filt", "eval"), subnet: str = "10.231.7"
    ) -> None:
        tag = f"ff{os.getpid() % 100000}"
        self.switch = f"{tag}-sw"
        self.names = {host: f"{tag}-{host}" for host in hosts}
        self.addresses = {host: f"{subnet}.{i + 1}" for i, host in enumerate(hosts)}
        self.veths = {host: (f"{tag}{i}h", f"{tag}{i}s") for i, host in enumerate(hosts)}
        self._created: list[str] = []
        self._previous_handlers: dict[int, object] = {}

    def __enter__(self) -> NetnsHosts:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous_handlers[sig] = signal.signal(sig, self._on_signal)
        try:
            self._create()
        except BaseException:
            self.teardown()
            raise
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.teardown()
        for sig, handler in self._previous_handlers.items():
            signal.signal(sig, handler)

    def _on_signal(self, signum: int, frame: object) -> None:
        self.teardown()
        raise KeyboardInterrupt

    def _create(self) -> None:
        for ns in (self.switch, *self.names.values()):
            _ip("netns", "add", ns)
            self._created.append(ns)
            _ip("-n", ns, "link", "set", "lo", "up")
        _ip("-n", self.switch, "link", "add", "br0", "type", "bridge")
        _ip("-n", self.switch, "link", "set", "br0", "up")
        for host, ns in self.names.items():
            inner, outer = self.veths[host]
            _ip(
                "link",
                "add",
                inner,
                "netns",
                ns,
                "type",
                "veth",
                "peer",
                "name",
                outer,
                "netns",
                self.switch,
            )
            _ip("-n", self.switch, "link", "set", outer, "master", "br0", "up")
            _ip("-n", ns, "addr", "add", f"{self.addresses[host]}/24", "dev", inner)
            _ip("-n", ns, "link", "set", inner, "up")
            _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", inner)  # DDS discovery multicast

    def teardown(self) -> None:
        """Delete every namespace created (their veths and the bridge go with them)."""
        while self._created:
            subprocess.run(["ip", "netns", "del", self._created.pop()], capture_output=True)

    def prefix(self, host: str) -> list[str]:
        return ["ip", "netns", "exec", self.names[host]]

    def interface_bytes(self) -> dict[str, tuple[int, int]]:
        """(rx, tx) bytes of each host's veth, from inside its namespace."""
        counts = {}
        for host, ns in self.names.items():
            inner = self.veths[host][0]
            stats = Path(f"/sys/class/net/{inner}/statistics")
            text = subprocess.run(
                [
                    "ip",
                    "netns",
                    "exec",
                    ns,
                    "cat",
                    str(stats / "rx_bytes"),
                    str(stats / "tx_bytes"),
                ],
                check=True,
                capture_output=True,
                text=True,
            ).stdout.split()
            counts[host] = (int(text[0]), int(text[1]))
        return counts


def list_leftover_namespaces(tag_prefix: str = "ff") -> list[str]:
    text = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    return [line.split()[0] for line in text.splitlines() if line.startswith(tag_prefix)]
