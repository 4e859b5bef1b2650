"""What the launch files of launch/ share: a managed node driven through its lifecycle.

:func:`managed` gives a launch_ros ``LifecycleNode`` started with ``autostart`` false, the event
that configures it at launch and the handler that activates it once that configure has left it
inactive (docs/DESIGN.md › Lifecycle): a node whose parameters are refused stays unconfigured,
says why in one line, and can be configured again with ``ros2 lifecycle set``. launch and
launch_ros are imported when it is called (a native install has them; the venv does not, and
its tests stand them in, test/launch_stubs.py).
"""

from __future__ import annotations


def managed(**node) -> list:
    """The actions of one managed node (module docstring); ``node`` are ``LifecycleNode``'s
    arguments (``parameters`` required; ``namespace`` ``""``)."""
    from launch.actions import EmitEvent, RegisterEventHandler
    from launch.events import matches_action
    from launch_ros.actions import LifecycleNode
    from launch_ros.event_handlers import OnStateTransition
    from launch_ros.events.lifecycle import ChangeState
    from lifecycle_msgs.msg import Transition

    parameters = [*node.pop("parameters"), {"autostart": False}]
    action = LifecycleNode(namespace="", parameters=parameters, **node)

    def change(transition: int) -> EmitEvent:
        return EmitEvent(
            event=ChangeState(
                lifecycle_node_matcher=matches_action(action), transition_id=transition
            )
        )

    activate = RegisterEventHandler(
        OnStateTransition(
            target_lifecycle_node=action,
            start_state="configuring",
            goal_state="inactive",
            entities=[change(Transition.TRANSITION_ACTIVATE)],
        )
    )
    return [action, activate, change(Transition.TRANSITION_CONFIGURE)]
