"""face_filter.tools.processes with plain Python children: the stop escalation, process groups,
log capture, and signals turned into Stopped."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from face_filter.tools import processes
from face_filter.tools.processes import ProcessGroup, Stopped, deferred_signals, raise_on_signals

GRACE_S = 0.5
# Each child says "ready" once its signal dispositions are set, then sleeps.
IGNORING = {
    "plain": "",
    "ignores SIGINT": "signal.signal(signal.SIGINT, signal.SIG_IGN)",
    "ignores SIGINT and SIGTERM": (
        "[signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM)]"
    ),
}


def child_code(setup: str) -> str:
    return f"import signal, sys, time\n{setup}\nprint('ready', flush=True)\ntime.sleep(60)\n"


def wait_ready(process) -> None:
    deadline = time.monotonic() + 20.0
    while "ready" not in process.stdout():
        assert process.alive() and time.monotonic() < deadline, process.stderr()
        time.sleep(0.01)


def test_stop_escalates_sigint_sigterm_sigkill_and_captures_output(tmp_path, monkeypatch):
    cleaned = []
    monkeypatch.setattr(processes, "clean_shared_memory", lambda: cleaned.append(True))
    with ProcessGroup(dict(os.environ), tmp_path, grace_s=GRACE_S) as group:
        started = [
            group.start(name, ["-c", child_code(setup)], command=[sys.executable])
            for name, setup in IGNORING.items()
        ]
        for process in started:
            wait_ready(process)
        codes = group.stop_all()
    assert codes == {
        "plain": -signal.SIGINT,
        "ignores SIGINT": -signal.SIGTERM,
        "ignores SIGINT and SIGTERM": -signal.SIGKILL,
    }
    assert cleaned == [True]  # once, after the SIGKILL step
    assert started[0].stdout() == "ready\n"
    assert started[0].stderr().splitlines()[-1] == "KeyboardInterrupt"
    assert started[0].tail(1) == "KeyboardInterrupt"


def test_own_group_signals_the_childs_descendants_too(tmp_path):
    grandchild = "import subprocess, sys, time; " + (
        "p = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)']); "
        "print(p.pid, flush=True); print('ready', flush=True); time.sleep(60)"
    )
    with ProcessGroup(dict(os.environ), tmp_path, grace_s=5.0, own_group=True) as group:
        parent = group.start("parent", ["-c", grandchild], command=[sys.executable])
        wait_ready(parent)
        grandchild_pid = int(parent.stdout().split()[0])
        assert os.getpgid(parent.pid) == parent.pid != os.getpgid(0)
    assert parent.returncode == -signal.SIGINT
    deadline = time.monotonic() + 5.0
    while running(grandchild_pid) and time.monotonic() < deadline:
        time.sleep(0.01)  # it got the SIGINT too (the group's), then init reaps it
    assert not running(grandchild_pid)


def running(pid: int) -> bool:
    """Whether ``pid`` exists and is not a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_signal_raises_stopped_with_the_conventional_exit_code(sig):
    before = signal.getsignal(sig)
    with pytest.raises(Stopped) as stopped, raise_on_signals():
        os.kill(os.getpid(), sig)
        time.sleep(1.0)  # the handler runs at the next bytecode
    assert (stopped.value.signum, stopped.value.exit_code) == (sig, 128 + sig)
    assert str(stopped.value) == f"stopped by {sig.name}"
    assert signal.getsignal(sig) is before


def test_deferred_signal_is_raised_after_the_clean_up():
    finished = []
    with pytest.raises(Stopped) as stopped, raise_on_signals():
        with deferred_signals():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)
            finished.append(True)
    assert finished == [True] and stopped.value.signum == signal.SIGTERM


def test_the_demo_monitor_holds_a_stop_signal_until_spin_once_returns(monkeypatch):
    """Ctrl-C raised inside rclpy's spin_once left a callback coroutine unawaited (a
    RuntimeWarning on the user's terminal after the demo's one line): the signal now waits for
    spin_once to return, then stops the demo as before."""
    from types import SimpleNamespace

    from face_filter.tools import demo
    from face_filter.tools.processes import Stopped, raise_on_signals

    finished = []

    def spin_once(timeout_sec):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)  # the handler runs here, mid-"callback"
        finished.append(timeout_sec)

    monitor = demo._Monitor.__new__(demo._Monitor)
    monitor.executor = SimpleNamespace(spin_once=spin_once)
    monkeypatch.setattr(demo, "check_running", lambda procs: None)
    with pytest.raises(Stopped) as stopped, raise_on_signals():
        monitor._spin_while(None, lambda: True, time.monotonic() + 10, "nothing")
    assert stopped.value.exit_code == 130
    assert finished == [demo.POLL_S]  # spin_once ran to its end, and only once


SUPERVISOR = """
import os, sys, threading, time
from face_filter.tools.processes import ProcessGroup
group = ProcessGroup(dict(os.environ), sys.argv[1], own_group={own_group})
child = "{child}"
if {from_thread}:
    # a short-lived thread starts the child, then ends: the child must outlive the thread
    started = []
    worker = threading.Thread(
        target=lambda: started.append(group.start("c", ["-c", child], command=[sys.executable]))
    )
    worker.start()
    worker.join()
else:
    group.start("c", ["-c", child], command=[sys.executable])
time.sleep(1.0)  # well after the thread has gone
print(group["c"].pid, "alive" if group["c"].alive() else "dead", flush=True)
time.sleep(60)
"""


def wait_until(condition, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)
    return True


# (case, child ignores nothing / the code it runs, forked from a thread, own session)
ORPHAN_CASES = [
    ("plain child", "import time; time.sleep(60)", False, False),
    ("child in its own session", "import time; time.sleep(60)", False, True),
    ("started from a short-lived thread", "import time; time.sleep(60)", True, True),
]


@pytest.mark.parametrize(
    "child, from_thread, own_group",
    [row[1:] for row in ORPHAN_CASES],
    ids=[row[0] for row in ORPHAN_CASES],
)
def test_a_child_ends_when_its_supervisor_is_sigkilled(tmp_path, child, from_thread, own_group):
    """SIGKILL of the supervisor runs no clean-up, yet its child ends (PR_SET_PDEATHSIG), and a
    child started by a thread that has since ended is still alive until then."""
    if not sys.platform.startswith("linux"):
        pytest.skip("PR_SET_PDEATHSIG is Linux's")
    code = SUPERVISOR.format(child=child, from_thread=from_thread, own_group=own_group)
    supervisor = subprocess.Popen(
        [sys.executable, "-c", code, str(tmp_path)], stdout=subprocess.PIPE, text=True
    )
    try:
        pid_text, state = supervisor.stdout.readline().split()
        assert state == "alive"  # the death signal did not fire when the thread ended
        pid = int(pid_text)
        assert running(pid)
        supervisor.kill()
        supervisor.wait(10)
        assert wait_until(lambda: not running(pid), 10.0), f"child {pid} outlived its parent"
    finally:
        if supervisor.poll() is None:
            supervisor.kill()
