"""A managed node as a process (``autostart:=false``), driven from this process through its
lifecycle services: a refused parameter fails configure with its one line on stderr, a value set
right lets configure pass, and the shutdown transition ends the process with code 0
(docs/DESIGN.md › Lifecycle)."""

from __future__ import annotations

import pytest
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from ros_env import ros_args, spin_until

from face_filter.nodes.common import EXECUTOR_ENV, EXECUTORS


@pytest.mark.parametrize("executor_name", EXECUTORS)
def test_ukf_node_configured_activated_and_shut_down_over_its_services(
    ros_env, ros_context, launch, executor_name
):
    """Under either executor (``FACE_FILTER_EXECUTOR``): the hooks create and destroy entities
    from inside the ChangeState service's callback."""
    ros_env[EXECUTOR_ENV] = executor_name
    proc = launch("ukf_node", *ros_args(autostart=False, measurement_noise_std=-1.0))
    client = Node("lifecycle_driver", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(client)
    change = client.create_client(ChangeState, "/ukf_node/change_state")
    get = client.create_client(GetState, "/ukf_node/get_state")
    spin_until(
        executor,
        lambda: change.service_is_ready() and get.service_is_ready(),
        30.0,
        what="ukf_node's lifecycle services",
    )

    def call(service, request):
        future = service.call_async(request)
        spin_until(executor, future.done, 10.0, what=f"{service.srv_name} to answer")
        return future.result()

    def transition(transition_id: int) -> bool:
        return call(change, ChangeState.Request(transition=Transition(id=transition_id))).success

    def state() -> str:
        return call(get, GetState.Request()).current_state.label

    assert state() == "unconfigured"
    assert client.count_publishers("/landmarks/filtered") == 0
    assert not transition(Transition.TRANSITION_CONFIGURE)
    assert state() == "unconfigured"

    parameters = AsyncParameterClient(client, "ukf_node")
    future = parameters.set_parameters([Parameter("measurement_noise_std", value=0.002)])
    spin_until(executor, future.done, 10.0, what="the parameter change")
    assert future.result().results[0].successful
    assert transition(Transition.TRANSITION_CONFIGURE)
    assert transition(Transition.TRANSITION_ACTIVATE)
    assert state() == "active"
    spin_until(
        executor,
        lambda: client.count_publishers("/landmarks/filtered") == 1,
        10.0,
        what="the activated ukf_node's output on the graph",
    )
    assert transition(Transition.TRANSITION_DEACTIVATE)
    spin_until(
        executor,
        lambda: client.count_publishers("/landmarks/filtered") == 0,
        10.0,
        what="the deactivated ukf_node's output to leave the graph",
    )
    assert transition(Transition.TRANSITION_ACTIVATE)
    assert transition(Transition.TRANSITION_ACTIVE_SHUTDOWN)
    assert proc.wait(timeout_s=20) == 0
    errors = [line for line in proc.stderr().splitlines() if "ERROR" in line]
    assert len(errors) == 1, errors
    assert (
        "]: invalid parameter 'measurement_noise_std': must be a float in [0.0, 1.0]"
        in (errors[0])
    ), errors
