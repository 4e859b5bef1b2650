"""``face-filter demo`` as the user runs it: bad input gives one line before anything starts, and
a signal stops every node cleanly.

- Bad arguments, a bad ROS_DOMAIN_ID or an unwritable ``--out``: exit code 2, one stderr line
  naming the option, no traceback, no node started, the output folder as it was.
- SIGINT to the demo's process group (the terminal's Ctrl-C), SIGTERM or SIGHUP to the demo
  mid-run: exit code 128 + signal, one stderr line, no node process left (by pid) and the
  evaluator's bag closed and readable. The domain is the one given (``--domain-id`` or
  ROS_DOMAIN_ID), and the first output line says so.
- SIGKILL of the demo alone (no handler runs): every node still ends, by the kernel's SIGTERM on
  its parent's death, and the bag is closed and readable.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from rosbags.highlevel import AnyReader

FACE_FILTER = str(Path(sys.prefix) / "bin" / "face-filter")
NODES = ("evaluator_node", "ekf_node", "ukf_node", "publisher_node")


def snapshot(folder: Path) -> dict[str, bytes | None]:
    """Every path under ``folder`` with its bytes (None for a folder), and its mode."""
    if not folder.exists():
        return {}
    tree: dict[str, bytes | None] = {".": oct(folder.stat().st_mode).encode()}
    for path in sorted(folder.rglob("*")):
        tree[str(path.relative_to(folder))] = None if path.is_dir() else path.read_bytes()
    return tree


def previous_output(out: Path) -> None:
    """What an earlier demo run left in ``out``: a bag folder and a summary."""
    (out / "bag").mkdir(parents=True)
    (out / "bag" / "metadata.yaml").write_text("earlier run\n")
    (out / "summary.json").write_text("{}\n")


def read_only_command(out: Path, command: list[str]) -> list[str]:
    """``command`` with ``out`` read-only: a read-only bind mount in a private mount namespace
    when we are root (root ignores permission bits), else permission bits 0o555."""
    if os.geteuid() != 0:
        out.chmod(0o555)
        return command
    if shutil.which("unshare") is None:
        pytest.skip("root without unshare(1): no way to make a folder read-only for us")
    script = 'mount --bind -o ro "$0" "$0" && exec "$@"'
    return ["unshare", "-m", "sh", "-c", script, str(out), *command]


# (case, demo arguments, extra environment, exit code, start of stderr's only line)
USER_ERRORS = [
    (
        "negative rate scale",
        ["--rate-scale", "-1"],
        {},
        2,
        "face-filter demo: error: argument --rate-scale: expected a number in [0, inf), got '-1'",
    ),
    (
        "nan rate scale",
        ["--rate-scale", "nan"],
        {},
        2,
        "face-filter demo: error: argument --rate-scale: expected a number in [0, inf), got 'nan'",
    ),
    (
        "negative seed",
        ["--seed", "-1"],
        {},
        2,
        "face-filter demo: error: argument --seed: expected an integer >= 0, got '-1'",
    ),
    # beyond publisher_node's bounds: they failed only once three nodes were up
    (
        "seed beyond int32",
        ["--seed", "9" * 23],
        {},
        2,
        "face-filter demo: error: --seed must be <= 2147483647",
    ),
    (
        "rate scale 1e308",
        ["--rate-scale", "1e308"],
        {},
        2,
        "face-filter demo: error: --rate-scale must be <= 1000, got 1e+308",
    ),
    (
        "user 0",
        ["--user", "0"],
        {},
        2,
        "face-filter demo: error: argument --user: expected an integer in 1..99, got '0'",
    ),
    (
        "domain id out of range",
        ["--domain-id", "233"],
        {},
        2,
        "face-filter demo: error: --domain-id must be in 0..232",
    ),
    (
        "bad ROS_DOMAIN_ID",
        [],
        {"ROS_DOMAIN_ID": "seven"},
        2,
        "face-filter demo: error: ROS_DOMAIN_ID='seven' in the environment is not a domain id",
    ),
    ("read-only --out", ["READ_ONLY"], {}, 2, "face-filter demo: error: --out "),
    ("--out under a file", ["UNDER_FILE"], {}, 2, "face-filter demo: error: --out "),
]


@pytest.mark.parametrize(
    "args, extra_env, code, first_line",
    [row[1:] for row in USER_ERRORS],
    ids=[row[0] for row in USER_ERRORS],
)
def test_user_error_is_one_line_before_any_node_starts(
    tmp_path, args, extra_env, code, first_line
):
    out = tmp_path / "out"
    previous_output(out)
    command = [FACE_FILTER, "demo", "--out", str(out)]
    if args == ["READ_ONLY"]:
        command = read_only_command(out, command)
    elif args == ["UNDER_FILE"]:
        command[-1] = str(out / "summary.json" / "demo")
    else:
        command += args
    before = snapshot(out)
    env = {**os.environ, **extra_env}
    result = subprocess.run(command, env=env, capture_output=True, text=True, timeout=120)
    after = snapshot(out)
    out.chmod(0o755)
    lines = result.stderr.strip().splitlines()
    assert (result.returncode, len(lines)) == (code, 1), result.stderr
    assert lines[0].startswith(first_line), lines[0]
    assert "Traceback" not in result.stderr + result.stdout
    assert after == before  # nothing started, removed or written


def child_pids(pid: int) -> set[int]:
    """PIDs of the live children of ``pid`` (``/proc/*/stat`` field 4)."""
    children = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            children.add(int(stat.parent.name))
    return children


def running(pid: int) -> bool:
    """Whether ``pid`` exists and is not a zombie."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def wait_for(condition, timeout_s: float, what: str, proc: subprocess.Popen, out: Path) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if proc.poll() is not None or time.monotonic() > deadline:
            logs = {p.name: p.read_text()[-500:] for p in (out / "logs").glob("*.log")}
            pytest.fail(f"no {what} (demo exit {proc.poll()}); logs: {logs}")
        time.sleep(0.1)


@pytest.mark.parametrize(
    "sig, to_group, domain_from",
    [
        (signal.SIGINT, True, "--domain-id"),
        (signal.SIGTERM, False, "ROS_DOMAIN_ID"),
        (signal.SIGHUP, False, "--domain-id"),
    ],
    ids=["ctrl-c to the group", "sigterm", "sighup"],
)
def test_signal_mid_run_stops_every_node_and_closes_the_bag(
    ros_env, tmp_path, sig, to_group, domain_from
):
    out = tmp_path / "out"
    domain_id = ros_env["ROS_DOMAIN_ID"]
    command = [FACE_FILTER, "demo", "--out", str(out)]
    env = dict(ros_env)
    if domain_from == "--domain-id":
        command += ["--domain-id", domain_id]
        env.pop("ROS_DOMAIN_ID")
    with (tmp_path / "stdout").open("w") as stdout, (tmp_path / "stderr").open("w") as stderr:
        demo = subprocess.Popen(
            command, env=env, stdout=stdout, stderr=stderr, start_new_session=True
        )
    try:
        wait_for(
            lambda: (out / "mse.csv").is_file() and len((out / "mse.csv").read_bytes()) > 2000,
            120.0,
            "scores in mse.csv",
            demo,
            out,
        )
        nodes = child_pids(demo.pid)
        names = {
            Path(arg).name
            for pid in nodes
            for arg in Path(f"/proc/{pid}/cmdline").read_text().split("\0")
            if arg.endswith("_node")
        }
        assert names == set(NODES)
        if to_group:
            os.killpg(demo.pid, sig)
        else:
            demo.send_signal(sig)
        code = demo.wait(60)
    finally:
        if demo.poll() is None:
            os.killpg(demo.pid, signal.SIGKILL)
            demo.wait()
    stdout, stderr = (tmp_path / "stdout").read_text(), (tmp_path / "stderr").read_text()
    assert code == 128 + sig, stderr
    assert stderr.strip().splitlines() == [
        f"face-filter demo: stopped by {sig.name}; every node stopped"
    ]
    assert f"ROS_DOMAIN_ID {domain_id} ({domain_from})" in stdout.splitlines()[0]
    assert not [pid for pid in nodes if running(pid)]
    metadata = yaml.safe_load((out / "bag" / "metadata.yaml").read_text())
    recorded = metadata["rosbag2_bagfile_information"]["message_count"]
    with AnyReader([out / "bag"]) as reader:
        assert sum(1 for _ in reader.messages()) == recorded > 0
    logs = {p.stem: p.read_text() for p in (out / "logs").glob("*.log")}
    assert "Traceback" not in stderr + "".join(logs.values()), logs


def test_sigkill_of_the_demo_leaves_no_node_running(ros_env, tmp_path):
    """SIGKILL reaches no handler of the demo, so nothing stops the nodes in order; each one gets
    SIGTERM from the kernel as its parent dies (PR_SET_PDEATHSIG) and shuts down: none is left,
    and the evaluator's bag is closed and readable."""
    out = tmp_path / "out"
    with (tmp_path / "stdout").open("w") as stdout, (tmp_path / "stderr").open("w") as stderr:
        demo = subprocess.Popen(
            [FACE_FILTER, "demo", "--out", str(out)],
            env=dict(ros_env),
            stdout=stdout,
            stderr=stderr,
            start_new_session=True,
        )
    nodes: set[int] = set()
    try:
        wait_for(
            lambda: (out / "mse.csv").is_file() and len((out / "mse.csv").read_bytes()) > 2000,
            120.0,
            "scores in mse.csv",
            demo,
            out,
        )
        nodes = child_pids(demo.pid)
        assert len(nodes) == len(NODES)
        demo.kill()  # the demo process only, not its group: the nodes lead sessions of their own
        assert demo.wait(10) == -signal.SIGKILL
        deadline = time.monotonic() + 30.0
        while [pid for pid in nodes if running(pid)] and time.monotonic() < deadline:
            time.sleep(0.1)
        left = [pid for pid in nodes if running(pid)]
    finally:
        for pid in nodes:
            if running(pid):
                os.killpg(pid, signal.SIGKILL)
        if demo.poll() is None:
            demo.kill()
            demo.wait()
        subprocess.run(
            [str(Path(sys.prefix) / "bin" / "fastdds"), "shm", "clean"],
            capture_output=True,
            timeout=60,
            check=False,
        )
    assert not left, f"nodes {left} outlived the SIGKILLed demo"
    metadata = yaml.safe_load((out / "bag" / "metadata.yaml").read_text())
    recorded = metadata["rosbag2_bagfile_information"]["message_count"]
    with AnyReader([out / "bag"]) as reader:
        assert sum(1 for _ in reader.messages()) == recorded > 0
