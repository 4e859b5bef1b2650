"""Node processes: start them in an isolated ROS environment, stop them for sure.

One launcher for every tool that runs face_filter's nodes as OS processes (``face-filter demo``,
the system tests, the node benchmarks):

- :func:`reserved_domain_id` picks a ROS_DOMAIN_ID in 1..100 that no other holder of the same
  lock on this machine uses (an exclusive ``flock`` on ``$TMPDIR/face_filter_test_domains/N.lock``,
  shared by the demo, the test suite and the benchmarks, so concurrent runs never share a domain).
- :func:`isolated_environment` is a copy of an environment that keeps DDS traffic on this host
  and in that domain (LOCALHOST discovery, no static peers, discovery server or Fast DDS profile
  files inherited from the user's shell), with ROS_LOG_DIR of its own.
- :class:`NodeProcess` is one child: its stdout and stderr go to files (or one merged log), and
  :meth:`NodeProcess.stop` sends a signal (SIGINT by default: rclpy's clean shutdown), then
  SIGTERM, then SIGKILL, each after a grace period; after a SIGKILL it runs
  :func:`clean_shared_memory`, since a killed participant leaves its Fast DDS shared-memory
  segments behind.
- :class:`ProcessGroup` holds the children of one run and stops all of them together (one grace
  period for all, not one each), whatever ended the run.
- :func:`raise_on_signals` turns SIGINT, SIGTERM and SIGHUP into a :class:`Stopped` exception, so
  a supervisor's ``finally`` blocks stop its children before it exits with ``128 + signal``.

A child started with ``own_group=True`` leads a new session: the terminal's Ctrl-C (SIGINT to the
foreground process group) reaches only the supervisor, which then stops the children in order, and
the child's own descendants get the signals meant for it (:func:`os.killpg`).

A child never outlives its supervisor, even one killed by SIGKILL (which no ``finally`` sees): on
Linux each child asks the kernel for SIGTERM when its parent dies (``prctl(PR_SET_PDEATHSIG)``, in
:func:`_die_with_parent`, between ``fork`` and ``exec``); the nodes stop on SIGTERM as on a normal
shutdown (the evaluator closes its bag). The kernel sends that signal when the *thread* that forked
the child exits, not the process, so :class:`NodeProcess` forks from the main thread, or from one
spawner thread that lives as long as the process (:func:`_spawn`).
"""

from __future__ import annotations

import ctypes
import fcntl
import os
import queue
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from functools import partial
from pathlib import Path
from shutil import which
from typing import Any

DOMAIN_LOCK_DIR = Path(tempfile.gettempdir()) / "face_filter_test_domains"
RESERVABLE_DOMAIN_IDS = range(1, 101)
# ROS 2's valid domain ids with the default Fast DDS port mapping on Linux.
MAX_DOMAIN_ID = 232
STOP_GRACE_S = 5.0
# Variables that would let DDS traffic leave this host or the chosen domain.
LEAKING_VARIABLES = (
    "ROS_LOCALHOST_ONLY",
    "ROS_STATIC_PEERS",
    "ROS_DISCOVERY_SERVER",
    "FASTRTPS_DEFAULT_PROFILES_FILE",
    "FASTDDS_DEFAULT_PROFILES_FILE",
)
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
# What a child receives when its parent dies: rclpy's clean shutdown, as for `kill PID`.
PARENT_DEATH_SIGNAL = signal.SIGTERM
PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


class LaunchError(RuntimeError):
    """A node executable is missing, or no domain id is free."""


def node_executable(name: str) -> str:
    """The console script ``name`` next to this interpreter (the venv's ``bin/``), else on PATH.

    Raises
    ------
    LaunchError
        If it is in neither place.
    """
    local = Path(sys.prefix) / "bin" / name
    found = str(local) if local.is_file() else which(name)
    if found is None:
        raise LaunchError(f"{name} not found in {local.parent} or on PATH; run `pip install -e .`")
    return found


def ros_arguments(
    params: Mapping[str, object] | None = None, remaps: Mapping[str, str] | None = None
) -> list[str]:
    """``--ros-args -p name:=value ... -r from:=to ...``; booleans as ``true``/``false``.

    Examples
    --------
    >>> ros_arguments({"fps": 30.0, "wait": True}, {"landmarks/filtered": "out"})
    ['--ros-args', '-p', 'fps:=30.0', '-p', 'wait:=true', '-r', 'landmarks/filtered:=out']
    """
    args = ["--ros-args"]
    for name, value in (params or {}).items():
        text = str(value).lower() if isinstance(value, bool) else str(value)
        args += ["-p", f"{name}:={text}"]
    for source, target in (remaps or {}).items():
        args += ["-r", f"{source}:={target}"]
    return args


@contextmanager
def reserved_domain_id(candidates: Iterable[int] = RESERVABLE_DOMAIN_IDS) -> Iterator[int]:
    """A domain id from ``candidates`` (tried in random order) that no other holder of this lock
    uses until the block exits.

    Raises
    ------
    LaunchError
        If every candidate is held.
    """
    DOMAIN_LOCK_DIR.mkdir(exist_ok=True)
    candidates = list(candidates)
    for domain_id in random.sample(candidates, len(candidates)):
        with open(DOMAIN_LOCK_DIR / f"{domain_id}.lock", "w") as lock:
            try:
                fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                continue
            yield domain_id
            return
    raise LaunchError(
        f"all ROS domain ids {candidates[0]}..{candidates[-1]} are in use by other runs"
    )


def isolated_environment(
    domain_id: int, log_dir: Path, base: Mapping[str, str] | None = None
) -> dict[str, str]:
    """A copy of ``base`` (default ``os.environ``) that keeps DDS traffic on this host and in
    ``domain_id``, logs under ``log_dir`` and unbuffered Python output."""
    env = dict(os.environ if base is None else base)
    for name in LEAKING_VARIABLES:
        env.pop(name, None)
    env.update(
        ROS_DOMAIN_ID=str(domain_id),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        ROS_LOG_DIR=str(log_dir),
        PYTHONUNBUFFERED="1",
    )
    return env


def clean_shared_memory() -> None:
    """``fastdds shm clean``: remove the Fast DDS shared-memory segments and ports that no live
    process holds. A SIGKILLed participant leaves them behind, and a later participant that maps
    such a port may lose samples or hang (eProsima/Fast-DDS#1144, #2051); live ones are untouched.
    """
    tool = Path(sys.prefix) / "bin" / "fastdds"
    if tool.is_file():
        subprocess.run([str(tool), "shm", "clean"], capture_output=True, timeout=60, check=False)


class NodeProcess:
    """A node executable (or any ``command``) running as a child process.

    Parameters
    ----------
    name
        Console script to run (see :func:`node_executable`); also the log files' name.
    args
        Arguments after the executable, e.g. :func:`ros_arguments`.
    env
        The child's whole environment (e.g. :func:`isolated_environment`).
    log_dir
        Folder of the output files: ``<log_name>.out`` and ``<log_name>.err``, or one
        ``<log_name>.log`` with both when ``merge_output``.
    command
        Run this instead of ``node_executable(name)`` (``args`` follow it).
    log_name
        Stem of the log files; default ``name``.
    merge_output
        stderr into the same file as stdout.
    own_group
        Start the child in a new session (its own process group), signalled with
        :func:`os.killpg`; see the module docstring.
    """

    def __init__(
        self,
        name: str,
        args: Sequence[str],
        env: Mapping[str, str],
        log_dir: Path,
        *,
        command: Sequence[str] | None = None,
        log_name: str | None = None,
        merge_output: bool = False,
        own_group: bool = False,
    ) -> None:
        self.name = name
        self.own_group = own_group
        self.command = [*(command or [node_executable(name)]), *args]
        stem = log_dir / (log_name or name)
        self.stdout_path = stem.with_name(stem.name + (".log" if merge_output else ".out"))
        self.stderr_path = self.stdout_path if merge_output else stem.with_name(stem.name + ".err")
        with self.stdout_path.open("wb") as out:
            err = out if merge_output else self.stderr_path.open("wb")
            try:
                self.proc = _spawn(
                    self.command,
                    env=dict(env),
                    stdin=subprocess.DEVNULL,
                    stdout=out,
                    stderr=err,
                    start_new_session=own_group,
                )
            finally:
                if err is not out:
                    err.close()
        self.pid = self.proc.pid

    def __repr__(self) -> str:
        return f"NodeProcess({self.name!r}, pid={self.pid}, returncode={self.proc.returncode})"

    @property
    def returncode(self) -> int | None:
        """Exit code (``-N`` for signal N), None while running."""
        return self.proc.poll()

    def alive(self) -> bool:
        """Whether the process has not exited yet."""
        return self.proc.poll() is None

    def stdout(self) -> str:
        """What the process wrote to stdout so far (both streams when merged)."""
        return self.stdout_path.read_text(errors="replace")

    def stderr(self) -> str:
        """What the process wrote to stderr so far (both streams when merged)."""
        return self.stderr_path.read_text(errors="replace")

    def tail(self, lines: int = 5, separator: str = " | ") -> str:
        """The last ``lines`` lines of stderr, joined by ``separator``, or ``(no output)``."""
        try:
            text = self.stderr().strip().splitlines()
        except OSError:
            text = []
        return separator.join(text[-lines:]) or "(no output)"

    def wait(self, timeout_s: float | None = None) -> int:
        """Wait for the exit code; :class:`subprocess.TimeoutExpired` after ``timeout_s``."""
        return self.proc.wait(timeout_s)

    def send_signal(self, sig: int) -> None:
        """Send ``sig`` to the process (to its process group when ``own_group``), if running."""
        if self.proc.poll() is not None:
            return
        try:
            if self.own_group:
                os.killpg(self.pid, sig)
            else:
                self.proc.send_signal(sig)
        except ProcessLookupError:
            pass

    def stop(self, sig: int = signal.SIGINT, grace_s: float = STOP_GRACE_S) -> int:
        """Stop the process and return its exit code (see :func:`stop_all`)."""
        return stop_all([self], sig, grace_s)[0]

    def kill(self) -> int:
        """SIGKILL, wait, and remove the shared memory it can no longer release."""
        self.send_signal(signal.SIGKILL)
        self.proc.wait()
        clean_shared_memory()
        return self.proc.returncode


def _die_with_parent(parent_pid: int, prctl: Any) -> None:
    """In the child, before ``exec``: get :data:`PARENT_DEATH_SIGNAL` when the parent dies.

    If the parent died between ``fork`` and the ``prctl`` (the child was already re-parented, so
    no signal would come), the child ends at once. Only async-signal-safe calls here.
    """
    prctl(PR_SET_PDEATHSIG, int(PARENT_DEATH_SIGNAL), 0, 0, 0)
    if os.getppid() != parent_pid:
        os._exit(128 + int(PARENT_DEATH_SIGNAL))


def _prctl() -> Any:
    """The C library's ``prctl``, its argument types set (so the child, after ``fork``, only
    calls it); None where there is none (not Linux)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong]
    prctl.restype = ctypes.c_int
    return prctl


_PRCTL = _prctl()
_spawn_requests: queue.SimpleQueue | None = None
_spawner_lock = threading.Lock()


def _spawn(command: Sequence[str], **popen: Any) -> subprocess.Popen:
    """``subprocess.Popen(command, **popen)`` whose child gets :data:`PARENT_DEATH_SIGNAL` when
    this process dies (on Linux; elsewhere a plain Popen).

    Forked from the calling thread if it is the main thread, else by :func:`_spawner`, a daemon
    thread that lives until the process exits: a child forked by a short-lived thread would get
    the signal as soon as that thread ends.
    """
    if _PRCTL is None:
        return subprocess.Popen(command, **popen)
    popen["preexec_fn"] = partial(_die_with_parent, os.getpid(), _PRCTL)
    if threading.current_thread() is threading.main_thread():
        return subprocess.Popen(command, **popen)
    reply: queue.SimpleQueue = queue.SimpleQueue()
    _spawner().put((command, popen, reply))
    ok, result = reply.get()
    if not ok:
        raise result
    return result


def _spawner() -> queue.SimpleQueue:
    """The request queue of the spawner thread, started on first use."""
    global _spawn_requests
    with _spawner_lock:
        if _spawn_requests is None:
            requests: queue.SimpleQueue = queue.SimpleQueue()
            threading.Thread(
                target=_serve_spawns, args=(requests,), name="face_filter-spawner", daemon=True
            ).start()
            _spawn_requests = requests
        return _spawn_requests


def _serve_spawns(requests: queue.SimpleQueue) -> None:
    """Run each ``(command, popen, reply)`` request's Popen; put ``(True, proc)`` or
    ``(False, exception)`` on its reply queue."""
    while True:
        command, popen, reply = requests.get()
        try:
            reply.put((True, subprocess.Popen(command, **popen)))
        except BaseException as exc:  # handed to the caller's thread, which raises it
            reply.put((False, exc))


def stop_all(
    processes: Sequence[NodeProcess], sig: int = signal.SIGINT, grace_s: float = STOP_GRACE_S
) -> list[int]:
    """Stop every running process of ``processes``; their exit codes, in order.

    Each step signals all that still run, then waits up to ``grace_s`` for all of them: ``sig``,
    then SIGTERM (skipped when ``sig`` is SIGTERM), then SIGKILL followed by
    :func:`clean_shared_memory`. A process that has already exited is left as it is.
    """
    steps = [sig] + [s for s in (signal.SIGTERM, signal.SIGKILL) if s != sig]
    for step in steps[: steps.index(signal.SIGKILL) + 1]:
        running = [p for p in processes if p.alive()]
        if not running:
            break
        for process in running:
            process.send_signal(step)
        deadline = time.monotonic() + grace_s
        for process in running:
            try:
                process.proc.wait(
                    None if step == signal.SIGKILL else max(0.0, deadline - time.monotonic())
                )
            except subprocess.TimeoutExpired:
                pass
        if step == signal.SIGKILL:
            clean_shared_memory()
    return [p.proc.wait() for p in processes]


class ProcessGroup:
    """The child processes of one run, in one environment, their logs in one folder.

    Used as a context manager, it stops every child still running on the way out (normal exit,
    exception or :class:`Stopped`), the last started first.

    Parameters
    ----------
    env, log_dir
        As for :class:`NodeProcess`; ``log_dir`` is created.
    grace_s
        Grace period of each stop step.
    **defaults
        Keyword arguments of :class:`NodeProcess` for every child (e.g. ``merge_output=True``).
    """

    def __init__(
        self,
        env: Mapping[str, str],
        log_dir: Path,
        grace_s: float = STOP_GRACE_S,
        **defaults: Any,
    ) -> None:
        self.env = dict(env)
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.grace_s = grace_s
        self.defaults = defaults
        self.processes: list[NodeProcess] = []

    def __enter__(self) -> ProcessGroup:
        return self

    def __exit__(self, *exc_info: object) -> None:
        with deferred_signals():
            self.stop_all()

    def start(self, name: str, args: Sequence[str] = (), **options: Any) -> NodeProcess:
        """Start one child (keyword ``options`` override the group's defaults)."""
        options = {"env": self.env, **self.defaults, **options}
        process = NodeProcess(name, list(args), log_dir=self.log_dir, **options)
        self.processes.append(process)
        return process

    def __getitem__(self, name: str) -> NodeProcess:
        """The last child started under ``name``."""
        for process in reversed(self.processes):
            if process.name == name:
                return process
        raise KeyError(name)

    def exited(self, ignore: Iterable[str] = ()) -> list[NodeProcess]:
        """The children that have exited, except those named in ``ignore``."""
        skip = set(ignore)
        return [p for p in self.processes if p.name not in skip and not p.alive()]

    def stop_all(self, sig: int = signal.SIGINT) -> dict[str, int]:
        """:func:`stop_all` on every child, the last started first; ``{name: exit code}``."""
        ordered = list(reversed(self.processes))
        codes = stop_all(ordered, sig, self.grace_s)
        return {p.name: code for p, code in zip(ordered, codes)}


class Stopped(BaseException):
    """A stop signal arrived (see :func:`raise_on_signals`); ``exit_code`` is ``128 + signal``.

    A BaseException, like KeyboardInterrupt, so that ``except Exception`` does not swallow it.
    """

    def __init__(self, signum: int) -> None:
        self.signum = signum
        self.exit_code = 128 + signum
        super().__init__(f"stopped by {signal.Signals(signum).name}")


def stop_behind(exc: BaseException) -> Stopped | None:
    """The :class:`Stopped` that ``exc`` was raised from, if any: a signal that arrived inside a
    C extension's callback into Python (rclpy's deserialisation calls message setters) comes out
    wrapped, as pybind11's TypeError "Unable to convert function return value"."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, Stopped):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


_deferred: list[int] | None = None


def _raise_stopped(signum: int, frame: Any) -> None:
    if _deferred is not None:
        _deferred.append(signum)
        return
    raise Stopped(signum)


@contextmanager
def raise_on_signals(signals: Sequence[int] = STOP_SIGNALS) -> Iterator[None]:
    """Within the block, each of ``signals`` raises :class:`Stopped` in the main thread; the
    previous handlers come back afterwards. Outside the main thread this does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, _raise_stopped) for s in signals}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


@contextmanager
def deferred_signals() -> Iterator[None]:
    """Within the block, a signal handled by :func:`raise_on_signals` is held back, so clean-up
    (stopping children) is not cut short; the first one held is raised as :class:`Stopped` when
    the block ends, unless another exception is already on its way."""
    global _deferred
    if _deferred is not None:  # nested: the outer block raises
        yield
        return
    _deferred = held = []
    try:
        yield
    finally:
        _deferred = None
    if held:
        raise Stopped(held[0])
