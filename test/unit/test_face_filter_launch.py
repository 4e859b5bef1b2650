"""launch/face_filter.launch.py with stand-ins for launch and launch_ros (not installable in the
venv): every node is a launch_ros ``LifecycleNode`` started with ``autostart`` false, configured
by an event at launch and activated by a handler once that configure has left it inactive
(docs/DESIGN.md › Lifecycle)."""

from __future__ import annotations

import tempfile

import pytest
from launch_stubs import load_launch_file, managed_nodes


@pytest.fixture
def launch_module(monkeypatch):
    return load_launch_file(monkeypatch, "face_filter.launch.py")


def _context(**values) -> dict:
    return {
        "params_file": "x.yaml",
        "output_dir": "out",
        "rate_scale": "0.0",
        "model": "",
    } | values


@pytest.mark.parametrize(
    "model, filters",
    [("", ("ekf_node", "ukf_node")), ("rigid_head_3d", ("head_pose_node", "head_pose_node"))],
)
def test_every_node_is_configured_then_activated_by_the_launch(
    launch_module, model, filters, monkeypatch, tmp_path
):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # its generated parameter files
    params = tmp_path / "x.yaml"
    params.write_text("head_pose_node: {ros__parameters: {}}\n")
    actions = launch_module._nodes(_context(params_file=str(params), model=model))
    executables = [n.kwargs["executable"] for n in managed_nodes(actions)]
    assert executables == ["evaluator_node", *filters, "publisher_node"]
