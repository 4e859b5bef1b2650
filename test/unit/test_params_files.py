"""Parameter files that rcl cannot use give one line naming the file and what is wrong, the same
for the nodes (checked before ``rclpy.init``) and for ``face-filter replay`` (read_params_files).
rcl said "Error parsing a event near line 0" for a folder, with a second log line of its own."""

from __future__ import annotations

from pathlib import Path

import pytest

from face_filter.pipeline.params_files import (
    params_file_problem,
    params_files_in,
    rcl_error_text,
    read_params_files,
)

# (case, how to make it under tmp_path, start of the problem text)
BAD_FILES = [
    ("a folder", lambda p: p.mkdir(), "it is a folder, not a YAML file"),
    ("missing", lambda p: None, "No such file or directory"),
    ("not UTF-8", lambda p: p.write_bytes(b"\xff\xfe\x00"), "not UTF-8 text (byte 0)"),
    (
        "broken YAML",
        lambda p: p.write_text("ukf_node:\n  ros__parameters:\n    a: [1, 2\n"),
        "not valid YAML at line 4, column 1: expected ',' or ']'",
    ),
    ("a list", lambda p: p.write_text("[1, 2]\n"), "expected a mapping of node names"),
    (
        "a value outside ros__parameters",
        lambda p: p.write_text("ukf_node: 3\n"),
        "ukf_node holds a value outside any ros__parameters",
    ),
    (
        "ros__parameters not a mapping",
        lambda p: p.write_text("ukf_node:\n  ros__parameters: 5\n"),
        "ukf_node/ros__parameters must be a mapping",
    ),
]
GOOD_FILES = [
    ("empty", ""),
    ("one node", "ukf_node:\n  ros__parameters:\n    ukf.alpha: 0.5\n"),
    ("namespaced wildcard", "/**:\n  ros__parameters:\n    qos_depth: 10\n"),
]
REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(
    "make, problem", [r[1:] for r in BAD_FILES], ids=[r[0] for r in BAD_FILES]
)
def test_a_bad_parameter_file_is_one_line_for_the_check_and_for_replay(tmp_path, make, problem):
    path = tmp_path / "params.yaml"
    make(path)
    assert params_file_problem(path).startswith(problem)
    with pytest.raises(ValueError) as error:
        read_params_files([path], "ukf_node")
    assert str(error.value) == (
        f"cannot read parameter file {path} (--params-file): {params_file_problem(path)}"
    )


@pytest.mark.parametrize("text", [r[1] for r in GOOD_FILES], ids=[r[0] for r in GOOD_FILES])
def test_files_rcl_reads_pass_the_check(tmp_path, text):
    path = tmp_path / "params.yaml"
    path.write_text(text)
    assert params_file_problem(path) is None
    read_params_files([path], "ukf_node")  # and rcl agrees


@pytest.mark.parametrize("path", sorted((REPO / "config").glob("*.yaml")), ids=lambda p: p.name)
def test_the_shipped_parameter_files_pass_the_check(path):
    assert params_file_problem(path) is None


def test_params_files_are_found_only_inside_ros_args():
    argv = ["node", "--params-file", "x", "--ros-args", "--params-file", "a.yaml", "-p", "b:=1"]
    argv += ["--", "--params-file", "y", "--ros-args", "--params-file", "c.yaml"]
    assert params_files_in(argv) == ["a.yaml", "c.yaml"]


def test_rcl_errors_lose_their_c_source_locations():
    text = (
        "failed to initialize rcl: Couldn't parse params file: '--params-file f.yaml'. Error: "
        "Sequences cannot be key at line 1, at /project/src/parse.c:835, at "
        "/project/src/rcl/arguments.c:415"
    )
    assert rcl_error_text(RuntimeError(text)) == (
        "failed to initialize rcl: Couldn't parse params file: '--params-file f.yaml'. Error: "
        "Sequences cannot be key at line 1"
    )
