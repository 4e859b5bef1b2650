"""Every input a user can get wrong gives one clear line and loses nothing.

Each row runs ``face-filter`` as a subprocess on a tiny synthetic database (1–2 users, 2 videos of
30 frames) and checks: the exit code (2 bad input, 1 an output folder that cannot be written), the
one line on stderr (``face-filter COMMAND: error: ...`` naming the option or file as typed), no
traceback, and the workspace — the output folder, an older run's results in it, the dataset —
left exactly as it was (every path's type, size and mtime, before and after).

Unwritable output as root: the tests run as root, for whom ``chmod 0o555`` does not stop writes,
so the unwritable folder is a path whose parent is a regular file (mkdir fails with ENOTDIR for
every user); the chmod row runs only when not root.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from face_filter.data.synthetic import generate_database
from face_filter.data.upna import CAMERA_FILE, sequence_path

CLI = Path(sys.executable).with_name("face-filter")
USERS = 2
VIDEOS = 2
FRAMES = 30
PROGRESS_LINE = re.compile(r"face-filter [a-z0-9 ]+: \d+/\d+ videos \(\d+ %\), \d+ s")
TINY = ["--users", "1", "--videos", "1", "--realizations", "1", "--workers", "1"]


@pytest.fixture(scope="module")
def databases(tmp_path_factory) -> dict[str, Path]:
    """A good tiny database and damaged copies: camera file garbled, user 2's ground truth cut
    inside its last number, user 2's ground truth with a blank line between rows."""
    base = tmp_path_factory.mktemp("databases")
    good = generate_database(base / "good", users=USERS, videos=VIDEOS, frames=FRAMES, seed=3)
    out = {"good": good}
    for name in ("garbled_camera", "cut", "blank"):
        out[name] = base / name
        shutil.copytree(good, out[name])
    camera = out["garbled_camera"] / CAMERA_FILE
    camera.write_bytes(camera.read_bytes()[:128] + bytes(range(256)) * 4)
    cut = sequence_path(out["cut"], 2, 1, "groundtruth3D")
    cut.write_text(cut.read_text()[:-3])  # inside the last number
    blank = sequence_path(out["blank"], 2, 1, "groundtruth3D")
    lines = blank.read_text().splitlines(keepends=True)
    blank.write_text("".join(lines[:10] + ["\n"] + lines[10:]))
    return out


def snapshot(root: Path, out: Path | None = None) -> dict[str, tuple]:
    """Every path under ``root``: (is folder, size, mtime in ns); the output's parent folder by
    its listing only (a run that fails on its input after starting to write may have created
    and removed its staging folder there: the parent's mtime moves, nothing in it changes)."""
    snap = {}
    for path in sorted(root.rglob("*")):
        info = path.lstat()
        mtime = None if out is not None and path == out.parent else info.st_mtime_ns
        snap[str(path.relative_to(root))] = (path.is_dir(), info.st_size, mtime)
    return snap


def run_cli(argv: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(CLI), *argv], cwd=cwd, capture_output=True, text=True, timeout=120, check=False
    )


def old_results(work: Path, out: Path) -> None:
    """An earlier run's outputs, which a failed run must leave as they are."""
    (out / "figures").mkdir(parents=True)
    (out / "mse.csv").write_text("case,filter,user,video,frame,mse_mm2\nstochastic,ekf,1,1,0,1\n")
    (out / "summary.json").write_text('{"case": "stochastic"}\n')
    (out / "figures" / "mse_users_1-1.png").write_bytes(b"old figure")


def file_in_the_way(work: Path, out: Path) -> Path:
    """An output path whose parent is a regular file: unwritable even for root."""
    (work / "a_file").write_text("not a folder\n")
    return work / "a_file" / "out"


def existing_file(work: Path, out: Path) -> Path:
    (work / "existing.txt").write_text("keep me\n")
    return work / "existing.txt"


# (id, argv with {db} {out} {dataset:NAME} placeholders, prepare(work, out) -> another out or
#  None, exit code, expected start of the stderr line)
ROWS = [
    # 1. realizations out of range
    (
        "realizations-0-stochastic",
        ["experiment", "--case", "stochastic", "--realizations", "0"],
        None,
        2,
        "face-filter experiment: error: argument --realizations: expected an integer >= 1, "
        "got '0'",
    ),
    (
        "realizations-negative-deterministic",
        ["experiment", "--case", "deterministic", "--realizations", "-1"],
        None,
        2,
        "face-filter experiment: error: argument --realizations: expected an integer >= 1",
    ),
    (
        "realizations-0-robustness",
        ["experiment", "--case", "robustness", "--realizations", "0"],
        None,
        2,
        "face-filter experiment: error: argument --realizations: expected an integer >= 1",
    ),
    # 2. snapshot frame past the end
    (
        "snapshot-frame-1000",
        ["experiment", "--case", "stochastic", "--frames", "snapshot", "--snapshot-frame", "1000"],
        old_results,
        2,
        "face-filter experiment: error: --snapshot-frame 1000 is outside the videos: the "
        "shortest selected one (user 1, video 1) has 30 frames, so use -30..29",
    ),
    # 3. output folder that cannot be written
    (
        "unwritable-out-experiment",
        ["experiment", "--case", "stochastic"],
        file_in_the_way,
        1,
        "face-filter experiment: error: cannot write {out}: {work}/a_file is not a folder",
    ),
    (
        "unwritable-out-annotate",
        ["annotate", "--users", "1", "--videos", "1"],
        file_in_the_way,
        1,
        "face-filter annotate: error: cannot write {out}: {work}/a_file is not a folder",
    ),
    (
        "unwritable-out-dataset-generate",
        ["dataset", "generate", "--users", "1", "--videos", "1", "--frames", "2"],
        file_in_the_way,
        1,
        "face-filter dataset: error: cannot write {out}: {work}/a_file is not a folder",
    ),
    # 4. dataset generate onto an existing file
    (
        "dataset-generate-out-is-a-file",
        ["dataset", "generate", "--users", "1", "--videos", "1", "--frames", "2"],
        existing_file,
        2,
        "face-filter dataset: error: {out} exists and is not a folder",
    ),
    # 5. garbled Camera_parameters.mat
    (
        "garbled-camera-pose2d",
        ["experiment", "--case", "pose2d", "--dataset", "{dataset:garbled_camera}"],
        old_results,
        2,
        "face-filter experiment: error: cannot read {dataset:garbled_camera}/"
        "Camera_parameters.mat as a MATLAB file",
    ),
    (
        "garbled-camera-annotate",
        ["annotate", "--dataset", "{dataset:garbled_camera}", "--users", "1", "--videos", "1"],
        old_results,
        2,
        "face-filter annotate: error: cannot read {dataset:garbled_camera}/"
        "Camera_parameters.mat as a MATLAB file",
    ),
    # 11 and 19. a run that fails on its second user leaves the earlier results whole
    (
        "ground-truth-cut-mid-line",
        ["experiment", "--case", "stochastic", "--dataset", "{dataset:cut}", "--users", "1-2"],
        old_results,
        2,
        "face-filter experiment: error: {dataset:cut}/User_02/user_02_video_01_groundtruth3D.txt, "
        "line 30: the last row is cut short",
    ),
    (
        "ground-truth-blank-line",
        [
            "experiment",
            "--case",
            "robustness",
            "--methods",
            "raw,ekf",
            "--dataset",
            "{dataset:blank}",
            "--users",
            "1-2",
        ],
        old_results,
        2,
        "face-filter experiment: error: {dataset:blank}/User_02/"
        "user_02_video_01_groundtruth3D.txt, line 11: blank line between rows",
    ),
    (
        "ground-truth-cut-annotate",
        ["annotate", "--dataset", "{dataset:cut}"],
        old_results,
        2,
        "face-filter annotate: error: {dataset:cut}/User_02/user_02_video_01_groundtruth3D.txt, "
        "line 30: the last row is cut short",
    ),
    # 19. values out of their range
    (
        "data-noise-std-negative",
        ["experiment", "--case", "stochastic", "--data-noise-std", "-1"],
        None,
        2,
        "face-filter experiment: error: argument --data-noise-std: expected a number in "
        "[0, inf), got '-1'",
    ),
    (
        "gate-probability-2-unused",
        ["experiment", "--case", "stochastic", "--gate-probability", "2"],
        None,
        2,
        "face-filter experiment: error: argument --gate-probability: expected a number in "
        "(0, 1), got '2'",
    ),
    # 24. errors name the option as typed
    (
        "users-not-a-range",
        ["experiment", "--case", "stochastic", "--users", "a-b"],
        None,
        2,
        "face-filter experiment: error: argument --users: expected 1-based numbers like 1-8 or "
        "1,3,5, got 'a-b'",
    ),
    (
        "sweep-noise-std-negative",
        ["experiment", "--case", "pose3d", "--sweep-noise-std", "-1"],
        None,
        2,
        "face-filter experiment: error: argument --sweep-noise-std: expected positive numbers",
    ),
    (
        "sweep-fps-not-dividing",
        ["experiment", "--case", "pose3d", "--sweep-fps", "7"],
        None,
        2,
        "face-filter experiment: error: --sweep-fps 7 does not divide --fps 30",
    ),
    (
        "both-noises-zero",
        ["experiment", "--case", "deterministic", "--process-noise-std", "0"],
        None,
        2,
        "face-filter experiment: error: --measurement-noise-std and --process-noise-std cannot "
        "both be 0",
    ),
    (
        "alpha-2",
        ["experiment", "--case", "stochastic", "--alpha", "2"],
        None,
        2,
        "face-filter experiment: error: argument --alpha: expected a number in (0, 1], got '2'",
    ),
    (
        "unknown-method",
        ["experiment", "--case", "robustness", "--methods", "ekf,kalman"],
        None,
        2,
        "face-filter experiment: error: argument --methods: unknown method(s) kalman; choose from",
    ),
    (
        "max-pending-0",
        ["analyze", "{db}", "--max-pending", "0"],
        None,
        2,
        "face-filter analyze: error: argument --max-pending: expected an integer >= 1, got '0'",
    ),
    (
        "bag-without-subcommand",
        ["bag"],
        None,
        2,
        "face-filter bag: error: the following arguments are required: a subcommand "
        "(info, recover)",
    ),
    (
        "no-command",
        [],
        None,
        2,
        "face-filter: error: the following arguments are required: a subcommand (dataset,",
    ),
    # an absurd range was built whole (a MemoryError); a negative seed gave numpy's text
    (
        "users-1-1000000000",
        ["experiment", "--case", "deterministic", "--users", "1-1000000000"],
        None,
        2,
        "face-filter experiment: error: argument --users: expected numbers up to 100000, "
        "got '1-1000000000'",
    ),
    (
        "seed-negative-experiment",
        ["experiment", "--case", "stochastic", "--seed", "-5"],
        None,
        2,
        "face-filter experiment: error: argument --seed: expected an integer >= 0, got '-5'",
    ),
    (
        "seed-negative-dataset",
        ["dataset", "generate", "--seed", "-5"],
        None,
        2,
        "face-filter dataset generate: error: argument --seed: expected an integer >= 0, got '-5'",
    ),
    (
        "dataset-generate-users-0",
        ["dataset", "generate", "--users", "0"],
        None,
        2,
        "face-filter dataset generate: error: argument --users: expected an integer in 1..99, "
        "got '0'",
    ),
]


def _fill(text: str, db: Path, out: Path, databases: dict[str, Path]) -> str:
    for name, path in databases.items():
        text = text.replace(f"{{dataset:{name}}}", str(path))
    text = text.replace("{work}", str(out.parent.parent))
    return text.replace("{db}", str(db)).replace("{out}", str(out))


@pytest.mark.parametrize(
    "argv, prepare, code, expected", [r[1:] for r in ROWS], ids=[r[0] for r in ROWS]
)
def test_user_error(tmp_path, databases, argv, prepare, code, expected):
    work = tmp_path / "work"
    work.mkdir()
    out = work / "out"
    if prepare is not None:
        out = prepare(work, out) or out
    argv = [_fill(a, databases["good"], out, databases) for a in argv]
    if argv and argv[0] in ("experiment", "annotate") and "--dataset" not in argv:
        argv += ["--dataset", str(databases["good"])]
    if argv and argv[0] == "experiment":
        argv = _with_defaults(argv)
    if argv and (argv[0] in ("experiment", "annotate") or argv[:2] == ["dataset", "generate"]):
        argv += ["--out", str(out)]
    before = snapshot(tmp_path, out)
    before_databases = {name: snapshot(path) for name, path in databases.items()}
    done = run_cli(argv, work)
    assert "Traceback" not in done.stderr, done.stderr
    assert done.returncode == code, (done.returncode, done.stderr)
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    errors = [line for line in lines if ": error: " in line]
    assert len(errors) == 1 and errors[0] == lines[-1], done.stderr
    assert all(PROGRESS_LINE.fullmatch(line) for line in lines[:-1]), done.stderr
    assert errors[0].startswith(_fill(expected, databases["good"], out, databases)), errors[0]
    assert snapshot(tmp_path, out) == before
    assert {name: snapshot(path) for name, path in databases.items()} == before_databases


def _with_defaults(argv: list[str]) -> list[str]:
    """The tiny run's --users/--videos/--realizations/--workers unless the row sets them."""
    out = list(argv)
    given = {a for a in argv if a.startswith("--")}
    for option, value in zip(TINY[::2], TINY[1::2]):
        if option not in given:
            out += [option, value]
    return out


# Options whose help must state the default (and the unit where there is one); the other
# subcommands' options belong to their own tools.
HELP_CHECKED = {
    ("experiment",): None,
    ("dataset", "generate"): None,
    ("annotate",): None,
    ("demo",): ("--user", "--video"),
}


def _subparser(parser, path):
    import argparse

    for name in path:
        action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        parser = action.choices[name]
    return parser


@pytest.mark.parametrize("path", list(HELP_CHECKED), ids=" ".join)
def test_every_option_has_help_with_its_default(path):
    from face_filter.cli import build_parser

    parser = _subparser(build_parser(), path)
    checked = HELP_CHECKED[path]
    missing = []
    for action in parser._actions:
        option = max(action.option_strings, key=len, default=None)
        if option in (None, "--help") or (checked and option not in checked):
            continue
        if not action.help or not (action.required or "default" in action.help):
            missing.append(option)
    assert missing == []


def test_dimensionless_settings_are_not_called_si_units():
    from face_filter.cli import build_parser

    parser = _subparser(build_parser(), ("experiment",))
    helps = {max(a.option_strings, key=len): a.help for a in parser._actions if a.option_strings}
    for option in ("--alpha", "--beta", "--kappa"):
        assert "dimensionless" in helps[option] and "SI" not in helps[option]
    assert "m/s²" in helps["--acceleration-noise-std"]
    assert "data, m," in helps["--data-noise-std"]


def test_top_level_help_and_version(tmp_path):
    from face_filter import __version__

    shown = run_cli(["--help"], tmp_path)
    assert shown.returncode == 0
    assert "Argument parsing only" not in shown.stdout and "experiments/" not in shown.stdout
    version = run_cli(["--version"], tmp_path)
    assert (version.returncode, version.stdout) == (0, f"face-filter {__version__}\n")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a 0o555 folder regardless")
def test_read_only_output_folder_when_not_root(tmp_path, databases):
    out = tmp_path / "out"
    old_results(tmp_path, out)
    out.chmod(0o555)
    before = snapshot(tmp_path)
    done = run_cli(
        ["experiment", "--case", "stochastic", "--dataset", str(databases["good"]), *TINY]
        + ["--out", str(out)],
        tmp_path,
    )
    out.chmod(0o755)
    assert done.returncode == 1 and "Traceback" not in done.stderr
    assert done.stderr.startswith(f"face-filter experiment: error: cannot write {out}: ")
    assert snapshot(tmp_path) == before


def test_a_good_run_over_old_results_replaces_them_and_logs_whole_lines(tmp_path, databases):
    """The success path of the same command: exit 0, stderr only progress lines (no carriage
    returns: stderr is a pipe), strict JSON, the older run's figure gone with its folder."""
    out = tmp_path / "out"
    old_results(tmp_path, out)
    argv = ["experiment", "--case", "stochastic", "--dataset", str(databases["good"])]
    done = run_cli(
        argv
        + ["--users", "1-2", "--videos", "1", "--realizations", "1"]
        + ["--workers", "1", "--out", str(out)],
        tmp_path,
    )
    assert done.returncode == 0, done.stderr
    assert "\r" not in done.stderr
    lines = done.stderr.splitlines()
    assert [line.split(" (")[0] for line in lines] == [
        "face-filter experiment stochastic: 1/2 videos",
        "face-filter experiment stochastic: 2/2 videos",
    ]
    assert all(PROGRESS_LINE.fullmatch(line) for line in lines)
    summary = json.loads((out / "summary.json").read_text(), parse_constant=pytest.fail)
    assert summary["filters"]["ekf"]["ci95_half_width_mm2"] is None
    assert sorted(p.name for p in (out / "figures").iterdir()) == [
        "landmarks_user_1.png",
        "landmarks_user_2.png",
        "mse_users_1-2.png",
    ]
    assert (out / "mse.csv").read_text().count("\n") == 1 + 3 * 2 * FRAMES


def test_other_commands_failing_on_their_out_get_the_same_line(tmp_path):
    """The top-level fallback for commands that write --out without the staging helper."""
    from types import SimpleNamespace

    from face_filter.cli_args import output_failure

    (tmp_path / "file").write_text("")
    out = tmp_path / "file" / "bag"
    args = SimpleNamespace(out=out)
    error = NotADirectoryError(20, "Not a directory", str(out / "metadata.yaml"))
    assert (
        output_failure(args, error) == f"cannot write {out}: {tmp_path / 'file'} is not a folder"
    )
    unrelated = FileNotFoundError(2, "No such file or directory", str(tmp_path / "input.mcap"))
    assert output_failure(args, unrelated) is None
