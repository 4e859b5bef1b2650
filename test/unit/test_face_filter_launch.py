"""launch/face_filter.launch.py with stand-ins for launch and launch_ros (not installable in the
venv): every node is a launch_ros ``LifecycleNode`` started with ``autostart`` false, configured
by an event at launch and activated by a handler once that configure has left it inactive
(docs/DESIGN.md › Lifecycle)."""

from __future__ import annotations

import tempfile

import pytest
from launch_stubs import load_launch_file
from lifecycle_msgs.msg import Transition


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
    nodes = [a for a in actions if type(a).__name__ == "LifecycleNode"]
    executables = [n.kwargs["executable"] for n in nodes]
    assert executables == ["evaluator_node", *filters, "publisher_node"]
    for node in nodes:
        assert node.kwargs["namespace"] == ""
        assert node.kwargs["parameters"][-1] == {"autostart": False}
        mine = [a for a in actions if _targets(a, node)]
        configure = [a for a in mine if type(a).__name__ == "EmitEvent"]
        (handler,) = [a for a in mine if type(a).__name__ == "RegisterEventHandler"]
        assert [e.kwargs["event"].kwargs["transition_id"] for e in configure] == [
            Transition.TRANSITION_CONFIGURE
        ]
        on_inactive = handler.args[0].kwargs
        assert (on_inactive["start_state"], on_inactive["goal_state"]) == (
            "configuring",
            "inactive",
        )
        (activate,) = on_inactive["entities"]
        assert activate.kwargs["event"].kwargs["transition_id"] == Transition.TRANSITION_ACTIVATE
        assert activate.kwargs["event"].kwargs["lifecycle_node_matcher"] == ("matches", node)


def _targets(action, node) -> bool:
    """Whether a configure event or an activate handler of the launch is ``node``'s."""
    if type(action).__name__ == "EmitEvent":
        return action.kwargs["event"].kwargs["lifecycle_node_matcher"] == ("matches", node)
    if type(action).__name__ == "RegisterEventHandler":
        return action.args[0].kwargs["target_lifecycle_node"] is node
    return False
