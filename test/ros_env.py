"""Test helpers for ROS: an isolated DDS domain per test, fresh rclpy Contexts, node subprocesses.

The fixtures are a conftest plugin (``pytest_plugins``): take them as test arguments.

- ``ros_env``: a ROS_DOMAIN_ID in 1..100 reserved with an exclusive file lock (so concurrent test
  runs, benchmarks and demos on this machine never share a domain), LOCALHOST discovery,
  ROS_LOG_DIR in a temp dir (``face_filter.tools.processes``). Every rclpy node created in this
  process during the test and not destroyed by it is destroyed before the domain is released: a
  forgotten node's readers would otherwise stay matched, and acknowledge, in the next test that
  draws the same domain (a rate_scale-0 publisher "without subscribers" then plays to them).
- ``ros_context``: a fresh, initialised ``rclpy.Context`` in that domain, shut down afterwards.
- ``launch``: starts node executables as subprocesses in that environment; every one still
  running at the end is stopped (SIGINT, then SIGTERM, then SIGKILL, each after a grace period).
- ``wait_until_matched_by``: proof that a filter node in another process delivers to us.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from bench.common import (  # noqa: F401 (re-exported for the tests)
    DEEP_HISTORY,
    VenvNodeProcess,
    ros_args,
    venv_executable,
)
from face_filter.nodes.common import filtered_subscribers, writer_matched_all
from face_filter.tools import processes
from face_filter.tools.processes import (  # noqa: F401 (re-exported for tests and bench/)
    STOP_GRACE_S,
    isolated_environment,
    reserved_domain_id,
)
from face_filter.tools.processes import (  # noqa: F401 (re-exported for conftest)
    clean_shared_memory as clean_shared_memory_zombies,
)

REPO_ROOT = Path(__file__).resolve().parents[1]
executable = venv_executable


class NodeTracker:
    """Records the rclpy nodes created while installed and not destroyed since (wraps
    ``Node.__init__`` and ``Node.destroy_node`` through ``monkeypatch``)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.live: dict[int, Node] = {}
        original_init, original_destroy = Node.__init__, Node.destroy_node
        tracker = self

        def tracked_init(node: Node, *args: object, **kwargs: object) -> None:
            original_init(node, *args, **kwargs)
            tracker.live[id(node)] = node

        def tracked_destroy(node: Node) -> None:
            tracker.live.pop(id(node), None)
            original_destroy(node)

        monkeypatch.setattr(Node, "__init__", tracked_init)
        monkeypatch.setattr(Node, "destroy_node", tracked_destroy)

    def destroy_leftovers(self, context: Context | None = None) -> int:
        """Destroy every node still live (of ``context`` only, if given; the context may be shut
        down already); how many."""
        leftovers = [n for n in self.live.values() if context is None or n.context is context]
        for node in leftovers:
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001 — a half-built node; its handle goes with it
                self.live.pop(id(node), None)
        return len(leftovers)


@pytest.fixture
def ros_env(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Iterator[dict[str, str]]:
    """The isolated environment, also applied to this process (for in-process Contexts); the
    test's leftover nodes are destroyed before its domain is released (module docstring)."""
    with reserved_domain_id() as domain_id:
        env = isolated_environment(domain_id, tmp_path / "ros_log")
        for name in set(os.environ) - set(env):
            monkeypatch.delenv(name)
        for name, value in env.items():
            monkeypatch.setenv(name, value)
        global _current_tracker
        _current_tracker = NodeTracker(monkeypatch)
        try:
            yield env
        finally:
            _current_tracker.destroy_leftovers()
            _current_tracker = None


_current_tracker: NodeTracker | None = None


@pytest.fixture
def node_tracker(ros_env: dict[str, str]) -> NodeTracker:
    """The running test's :class:`NodeTracker` (installed by ``ros_env``)."""
    assert _current_tracker is not None
    return _current_tracker


@pytest.fixture
def ros_context(ros_env: dict[str, str]) -> Iterator[Context]:
    """A fresh initialised rclpy Context in the test's domain."""
    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env["ROS_DOMAIN_ID"]))
    try:
        yield context
    finally:
        if _current_tracker is not None:
            _current_tracker.destroy_leftovers()
        context.try_shutdown()


# A node executable of this venv as a subprocess; its wait fails the test (AssertionError, with the
# process's stderr) on timeout.
NodeProcess = VenvNodeProcess


@pytest.fixture
def launch(ros_env: dict[str, str], tmp_path: Path) -> Iterator[Callable[..., NodeProcess]]:
    """``launch(executable_name, *ros_args)`` → NodeProcess; all are stopped at teardown."""
    started: list[NodeProcess] = []
    log_dir = tmp_path / "node_logs"
    log_dir.mkdir(exist_ok=True)

    def start(name: str, *args: str) -> NodeProcess:
        process = NodeProcess(name, list(args), ros_env, log_dir)
        started.append(process)
        return process

    yield start
    processes.stop_all(started)


def spin_until(
    executor: SingleThreadedExecutor,
    condition: Callable[[], bool],
    timeout_s: float = 10.0,
    what: str = "condition",
) -> None:
    """Spin ``executor`` until ``condition()`` holds; fail the test after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout_s} s waiting for {what}")
        executor.spin_once(timeout_sec=0.02)


def wait_until_matched_by(
    executor: SingleThreadedExecutor,
    client: Node,
    node_name: str,
    topic: str = "/landmarks/filtered",
    timeout_s: float = 30.0,
) -> None:
    """Spin until ``/diagnostics`` from filter node ``node_name`` reaches a subscription created
    now, after every other subscription of ``client``, saying that its ``topic`` writer has matched
    every subscription of ``topic`` that ``client`` sees (``nodes.common.writer_matched_all``).

    The node's other outputs are covered by the order: the remote participant learns of our
    readers in the order we created them (DDS's reliable, ordered discovery stream), so once the
    reader created last hears from it, it has matched the earlier ones too."""
    heard: dict[str, int] = {}
    subscription = client.create_subscription(
        DiagnosticArray, "/diagnostics", lambda msg: heard.update(filtered_subscribers(msg)), 10
    )
    try:
        spin_until(
            executor,
            lambda: writer_matched_all(heard.get(f"/{node_name}"), client, topic),
            timeout_s,
            what=f"{node_name}'s {topic} writer to match our subscriptions",
        )
    finally:
        client.destroy_subscription(subscription)
