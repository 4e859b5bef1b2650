"""A filter node that cannot start: one line on stderr and a non-zero exit, as a process."""

from __future__ import annotations

import pytest
from ros_env import ros_args


def test_startup_error_exits_nonzero_with_one_line(launch):
    proc = launch("ekf_node", *ros_args(measurement_noise_std=-1.0))
    assert proc.wait(timeout_s=20) != 0
    lines = proc.stderr().strip().splitlines()
    assert len(lines) == 1 and "measurement_noise_std" in lines[0] and "[0.0, 1.0]" in lines[0]


def test_unreadable_params_file_exits_nonzero(launch, tmp_path):
    proc = launch("ukf_node", "--ros-args", "--params-file", str(tmp_path / "missing.yaml"))
    assert proc.wait(timeout_s=20) != 0
    assert "ukf_node: error:" in proc.stderr() and "missing.yaml" in proc.stderr()


def test_invalid_combination_exits_2_with_one_line(launch):
    proc = launch("filter_node", *ros_args(filter_type="one_euro", gating__probability=0.99))
    assert proc.wait(timeout_s=20) == 2
    lines = proc.stderr().strip().splitlines()
    assert (
        len(lines) == 1 and lines[0].startswith("filter_node: error: ") and "one_euro" in lines[0]
    )


# (case, how to make the file under tmp_path, words of the one stderr line)
BAD_PARAMS_FILES = [
    ("a folder", lambda p: p.mkdir(), "it is a folder, not a YAML file"),
    ("broken YAML", lambda p: p.write_text("ukf_node:\n  a: [1\n"), "not valid YAML at line 3"),
    ("a value outside ros__parameters", lambda p: p.write_text("ukf_node: 3\n"), "ukf_node holds"),
]


@pytest.mark.parametrize(
    "make, words", [r[1:] for r in BAD_PARAMS_FILES], ids=[r[0] for r in BAD_PARAMS_FILES]
)
def test_a_bad_params_file_is_one_line_naming_it(launch, tmp_path, make, words):
    """rcl said "Error parsing a event near line 0" for a folder, and logged a second line."""
    path = tmp_path / "params.yaml"
    make(path)
    proc = launch("ukf_node", "--ros-args", "--params-file", str(path))
    assert proc.wait(timeout_s=20) == 2
    lines = proc.stderr().strip().splitlines()
    assert lines == [
        f"ukf_node: error: cannot read parameter file {path} (--params-file): "
        + lines[0].split("(--params-file): ", 1)[-1]
    ]
    assert words in lines[0]
