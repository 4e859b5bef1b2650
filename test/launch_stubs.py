"""Stand-ins for launch, launch_ros and ament_index_python (not installable in the venv), enough to
import a launch file of launch/ and read what it would start: every action records its arguments
(``args``, ``kwargs``), ``LaunchConfiguration(name).perform(context)`` reads ``context[name]``;
:func:`managed_nodes` checks that a launch drives every node's lifecycle."""

from __future__ import annotations

import importlib.util
import sys
import types
from pathlib import Path

LAUNCH_DIR = Path(__file__).resolve().parents[1] / "launch"


class Recorded:
    def __init__(self, *args, **kwargs) -> None:
        self.args, self.kwargs = args, kwargs


class Configuration:
    def __init__(self, name: str) -> None:
        self.name = name

    def perform(self, context: dict) -> str:
        return context[self.name]


def _recorded(name: str) -> type:
    return type(name, (Recorded,), {})


def load_launch_file(monkeypatch, file_name: str) -> types.ModuleType:
    """``launch/<file_name>`` imported over the stand-ins (monkeypatch restores sys.modules)."""
    names = (
        "launch",
        "launch.actions",
        "launch.events",
        "launch.substitutions",
        "launch_ros",
        "launch_ros.actions",
        "launch_ros.event_handlers",
        "launch_ros.events",
        "launch_ros.events.lifecycle",
        "ament_index_python",
        "ament_index_python.packages",
    )
    stubs = {name: types.ModuleType(name) for name in names}
    stubs["launch"].LaunchDescription = Recorded
    for action in ("DeclareLaunchArgument", "OpaqueFunction", "EmitEvent", "RegisterEventHandler"):
        setattr(stubs["launch.actions"], action, _recorded(action))
    stubs["launch.events"].matches_action = lambda action: ("matches", action)
    stubs["launch.substitutions"].LaunchConfiguration = Configuration
    stubs["launch_ros.actions"].Node = _recorded("Node")
    stubs["launch_ros.actions"].LifecycleNode = _recorded("LifecycleNode")
    stubs["launch_ros.event_handlers"].OnStateTransition = Recorded
    stubs["launch_ros.events.lifecycle"].ChangeState = Recorded
    stubs["ament_index_python.packages"].get_package_share_directory = lambda p: f"/share/{p}"
    for name, module in stubs.items():
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location(
        file_name.replace(".", "_"), LAUNCH_DIR / file_name
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def managed_nodes(actions: list) -> list:
    """The ``LifecycleNode`` actions of a launch, after asserting that each one starts with
    ``autostart`` false, is configured by one event at launch and activated by a handler once
    that configure has left it inactive (docs/DESIGN.md › Lifecycle)."""
    from lifecycle_msgs.msg import Transition

    nodes = [a for a in actions if type(a).__name__ == "LifecycleNode"]
    assert [type(a).__name__ for a in actions if a not in nodes] == [
        "RegisterEventHandler",
        "EmitEvent",
    ] * len(nodes)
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
    return nodes


def _targets(action, node) -> bool:
    """Whether a configure event or an activate handler of the launch is ``node``'s."""
    if type(action).__name__ == "EmitEvent":
        return action.kwargs["event"].kwargs["lifecycle_node_matcher"] == ("matches", node)
    if type(action).__name__ == "RegisterEventHandler":
        return action.args[0].kwargs["target_lifecycle_node"] is node
    return False
