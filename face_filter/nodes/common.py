"""Plumbing shared by the face_filter nodes: QoS, declared parameters, start-up errors, ``main``.

Parameters are declared from :class:`ParamSpec` tables. Each spec yields the
``ParameterDescriptor`` (description with units, ``FloatingPointRange``/``IntegerRange``,
``read_only``) and the one-line "allowed values" text that start-up errors print. Values are
checked once after declaring, because overrides given at start-up (``-p``, ``--params-file``)
never reach an ``on_set_parameters`` callback.
"""

from __future__ import annotations

import gc
import os
import signal
import sys
from collections.abc import Callable, Iterable, Sequence
from dataclasses import replace
from typing import Any, NoReturn

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterNotDeclaredException,
    ParameterUninitializedException,
)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription

from face_filter.pipeline.common import QOS_PARAMS
from face_filter.pipeline.parameters import Param, SettingsError, undeclared
from face_filter.pipeline.params_files import (
    file_has_entry_for,
    params_file_problem,
    params_files_in,
    rcl_error_text,
)

RELIABILITY = {
    "reliable": ReliabilityPolicy.RELIABLE,
    "best_effort": ReliabilityPolicy.BEST_EFFORT,
}
MAX_QOS_DEPTH = 100_000
STARTUP_ERROR_EXIT_CODE = 2
DRAIN_LIMIT = 64
EXECUTOR_ENV = "FACE_FILTER_EXECUTOR"
EXECUTORS = ("single_threaded", "events")
DEFAULT_EXECUTOR = "single_threaded"
FILTERED_SUBSCRIBERS_KEY = (
    "filtered_subscribers"  # filter nodes' /diagnostics: their output writer's matches
)


class StartupError(Exception):
    """A node cannot start; the message is one line naming the parameter and what it accepts."""


ParamSpec = Param  # the nodes' name for a parameter row (``pipeline.parameters.Param``)


def descriptor(spec: Param) -> ParameterDescriptor:
    """The ``ParameterDescriptor`` that ``ros2 param describe`` shows and rclpy enforces: the
    description with units, ``FloatingPointRange``/``IntegerRange``, ``read_only``."""
    result = ParameterDescriptor(
        name=spec.name,
        description=spec.description,
        read_only=spec.read_only,
        additional_constraints=spec.allowed(),
    )
    if spec.low is not None and isinstance(spec.default, float):
        result.floating_point_range = [
            FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high), step=0.0)
        ]
    elif spec.low is not None and isinstance(spec.default, int):
        result.integer_range = [
            IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=0)
        ]
    return result


def qos_specs(what: str) -> tuple[ParamSpec, ParamSpec]:
    """``qos_reliability`` and ``qos_depth`` (every node has them), for the topics in ``what``."""
    return tuple(
        replace(row, description=row.description.replace("the landmark topics", what))
        for row in QOS_PARAMS
    )


def landmark_qos(reliability: str, depth: int) -> QoSProfile:
    """KEEP_LAST ``depth``, volatile, reliable or best effort (docs/DESIGN.md › Topics)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=RELIABILITY[reliability],
        durability=DurabilityPolicy.VOLATILE,
    )


def declare_all(node: Node, specs: Iterable[ParamSpec]) -> dict[str, Any]:
    """Declare every spec on ``node`` and return ``{name: value}``; StartupError on a bad value
    (:meth:`~face_filter.pipeline.parameters.Param.check`, which names the parameter): a plain
    node's start-up (:func:`declare_params` then :func:`read_params`; the managed nodes do the
    second in *configure*, :mod:`face_filter.nodes.lifecycle`)."""
    specs = tuple(specs)
    return read_params(node, specs, declare_params(node, specs))


def declare_params(node: Node, specs: Iterable[ParamSpec]) -> dict[str, str]:
    """Declare every spec on ``node``; returns ``{name: error line}`` for the overrides rclpy
    refused (out of the descriptor's range, another type): those parameters are declared with
    their default instead, and :func:`read_params` reports the line.

    An override the node does not declare (a misspelt name, or one meant for another node) is
    ignored by rclpy; the node logs it in one warning line, as ``face-filter replay`` does."""
    specs = tuple(specs)
    refused = {}
    for spec in specs:
        try:
            node.declare_parameter(spec.name, spec.default, descriptor(spec))
        except (InvalidParameterValueException, InvalidParameterTypeException) as err:
            refused[spec.name] = f"{spec.error()} ({_one_line(err)})"
            node.declare_parameter(spec.name, spec.default, descriptor(spec), ignore_override=True)
    warn_undeclared(node, specs)
    name_undeclared_on_set(node)
    return refused


def read_params(node: Node, specs: Iterable[ParamSpec], refused: dict[str, str]) -> dict:
    """``{name: value}`` of the declared ``specs``, each checked against its row; StartupError
    with the one line of the first bad one in table order (``refused``, from
    :func:`declare_params`, where it names the row)."""
    values = {}
    for spec in specs:
        if spec.name in refused:
            raise StartupError(refused[spec.name])
        try:
            value = node.get_parameter(spec.name).value
        except ParameterUninitializedException:  # `-p name:=[]`: a value without a type
            value = node.get_parameter_or(spec.name).value
        try:
            spec.check(value)
        except SettingsError as err:
            raise StartupError(str(err)) from None
        values[spec.name] = value
    return values


class UndeclaredParameterError(ParameterNotDeclaredException):
    """A set request names parameters the node does not declare; the text names them."""

    def __init__(self, node_name: str, names: Sequence[str]) -> None:
        self.parameters = list(names)
        listed = ", ".join(repr(name) for name in names)
        Exception.__init__(
            self,
            f"{node_name} has no parameter {listed} (undeclared; list_parameters shows the "
            "ones it has)",
        )


def name_undeclared_on_set(node: Node) -> None:
    """Make ``node.set_parameters`` and ``set_parameters_atomically`` (which the SetParameters
    services call) refuse undeclared names with a reason that names them.

    rclpy's own check (``Node._check_undeclared_parameters``, Jazzy) builds its list from a
    generator that its ``any()`` test has already consumed, so the service answered "Invalid access
    to undeclared parameter(s): []". The exception is still a ParameterNotDeclaredException, which
    the services turn into an unsuccessful result with this text as its reason.
    """
    for method_name in ("set_parameters", "set_parameters_atomically"):
        method = getattr(node, method_name)

        def checked(parameter_list, _method=method):
            unknown = [
                p.name
                for p in parameter_list
                if isinstance(getattr(p, "name", None), str) and not node.has_parameter(p.name)
            ]
            if unknown:
                raise UndeclaredParameterError(node.get_name(), unknown)
            return _method(parameter_list)

        setattr(node, method_name, checked)


def warn_undeclared(node: Node, specs: Iterable[ParamSpec]) -> None:
    """One warning line naming the overrides (``-p``, ``--params-file``) ``node`` does not declare,
    and one if a parameter file given to the process (``sys.argv``) has no entry for this
    node."""
    overrides = getattr(node, "_parameter_overrides", {})
    unknown = undeclared(specs, overrides)
    if unknown:
        node.get_logger().warning(
            f"ignored parameter(s) {', '.join(unknown)}: {node.get_name()} does not declare them"
        )
    for path in params_files(sys.argv):
        if not file_has_entry_for(path, node.get_fully_qualified_name()):
            node.get_logger().warning(
                f"parameter file {path} has no entry for {node.get_fully_qualified_name()} "
                "(nor /**): a misspelt node-name key?"
            )


def params_files(args: Sequence[str]) -> list[str]:
    """The ``--params-file`` paths among the command-line arguments ``args``."""
    return [args[i + 1] for i, arg in enumerate(args[:-1]) if arg == "--params-file"]


def filtered_subscribers(diagnostics: Any) -> dict[str, int]:
    """``{node name: filtered_subscribers}`` of the filter-node statuses in one /diagnostics
    message (status name ``<node>: landmark filter``)."""
    return {
        status.name.split(":", 1)[0]: int(pair.value)
        for status in diagnostics.status
        for pair in status.values
        if pair.key == FILTERED_SUBSCRIBERS_KEY
    }


def writer_matched_all(matched: int | None, graph: Node, topic: str) -> bool:
    """Whether a writer reporting ``matched`` subscriptions has matched every subscription of
    ``topic`` that ``graph`` (a node of ours) sees, and there is one.

    A subscription's own count of publishers, or the graph, can show a match that the remote writer
    has not made yet (each side discovers the other on its own), and a volatile writer never
    resends what it published before. The writer's count is its own view; comparing it with the
    graph's count, not with 1, also holds while a SIGKILLed participant, still within its lease, is
    in both."""
    seen = graph.count_subscribers(topic)
    return matched is not None and seen >= 1 and matched >= seen


def drain_queued(
    subscription: Subscription, handle: Callable[[Any], None], limit: int = DRAIN_LIMIT
) -> int:
    """Hand up to ``limit`` messages already queued on ``subscription`` to ``handle``, oldest
    first; returns how many were taken.

    Called at the end of a subscription callback. The executor takes one message per wait-set round
    trip, which saturates a node at a rate far below its own work (bench/analysis.md); taking what
    is already queued costs a small fraction of that a message. ``limit`` bounds how long one
    callback keeps the other subscriptions and timers waiting.
    """
    for taken in range(limit):
        with subscription.handle:
            message_and_info = subscription.handle.take_message(
                subscription.msg_type, subscription.raw
            )
        if message_and_info is None:
            return taken
        handle(message_and_info[0])
    return limit


def create_draining_subscription(
    node: Node,
    msg_type: Any,
    topic: str,
    handle: Callable[[Any], None],
    qos: QoSProfile,
    raw: bool = False,
    limit: int = DRAIN_LIMIT,
) -> Subscription:
    """``node.create_subscription`` whose callback hands each message to ``handle`` and then the
    ones already queued behind it (:func:`drain_queued`).

    Under the ``events`` executor (:func:`executor_name`) a plain subscription: that executor
    already takes every message an event announces in one dispatch, so draining would only add a
    take that finds nothing."""
    if executor_name() == "events":
        return node.create_subscription(msg_type, topic, handle, qos, raw=raw)
    subscription: Subscription | None = None

    def on_message(msg: Any) -> None:
        handle(msg)
        drain_queued(subscription, handle, limit)

    subscription = node.create_subscription(msg_type, topic, on_message, qos, raw=raw)
    return subscription


def executor_name(name: str | None = None) -> str:
    """``name``, else the environment variable ``FACE_FILTER_EXECUTOR``, else
    ``DEFAULT_EXECUTOR``; StartupError naming the variable for a value not in ``EXECUTORS``."""
    name = name or os.environ.get(EXECUTOR_ENV, "") or DEFAULT_EXECUTOR
    if name not in EXECUTORS:
        raise StartupError(
            f"invalid environment variable {EXECUTOR_ENV} = {name!r}: expected one of "
            f"{', '.join(EXECUTORS)}"
        )
    return name


def make_executor(name: str | None = None, context: Any = None) -> Any:
    """The executor ``run_node`` spins (:func:`executor_name`): ``single_threaded`` is rclpy's
    ``SingleThreadedExecutor`` (a wait set rebuilt and waited on for each ready entity), ``events``
    ``rclpy.experimental.EventsExecutor`` (the middleware's new-data callbacks queue events that
    a C++ loop dispatches, taking every message an event announces)."""
    if executor_name(name) == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


EVENTS_SPIN_SLICE_S = 1.0


def spin(executor: Any, done: Any = None) -> None:
    """Spin ``executor`` until the context shuts down or the future ``done`` completes.

    The events executor of the rclpy wheels here dispatches nothing while it waits without a
    timeout (``spin()``, ``spin_once()``) and ignores SIGINT meanwhile, so it is spun in slices of
    ``EVENTS_SPIN_SLICE_S``, which dispatch as they should."""
    if isinstance(executor, SingleThreadedExecutor):
        if done is None:
            executor.spin()
        else:
            executor.spin_until_future_complete(done)
        return
    while rclpy.ok() and (done is None or not done.done()):
        executor.spin_once(timeout_sec=EVENTS_SPIN_SLICE_S)


def _one_line(err: BaseException) -> str:
    """An exception's text on one line."""
    return " ".join(str(err).split())


def run_node(node_factory: Callable[[], Node], args: Sequence[str] | None = None) -> int:
    """``main`` of every node: init, build, spin until shut down (or until ``node.done``), clean
    up.

    Returns the exit code: 0 after SIGINT/SIGTERM or when the node finishes its job (a node may
    expose ``done``, an ``rclpy.task.Future`` whose result is the exit code), and
    ``STARTUP_ERROR_EXIT_CODE`` with a one-line message on stderr when the ``--ros-args`` (``-p``
    rule, params file) cannot be parsed. SIGHUP stops the node as SIGTERM does. An invalid
    parameter prints its one line and ends the process with that code at once
    (:func:`_exit_at_once`).
    """
    signal.signal(signal.SIGHUP, _stop_as_on_sigterm)
    for path in params_files_in(sys.argv if args is None else args):
        problem = params_file_problem(path)
        if problem is not None:  # before rcl, which would log a line of its own as well
            print(
                f"{_program_name()}: error: cannot read parameter file {path} (--params-file): "
                f"{problem}",
                file=sys.stderr,
            )
            return STARTUP_ERROR_EXIT_CODE
    try:
        rclpy.init(args=args)
    except RuntimeError as err:  # rclpy's RCLError: unparsable --ros-args or params file
        print(f"{_program_name()}: error: {rcl_error_text(err)}", file=sys.stderr)
        return STARTUP_ERROR_EXIT_CODE
    node = None
    try:
        executor = make_executor()  # a bad FACE_FILTER_EXECUTOR stops it before the node
        node = node_factory()
        # Everything allocated so far (rclpy, numpy, the node) lives as long as the process: move
        # it out of the cyclic collector's reach, so a full collection scans only what callbacks
        # allocate (a full collection otherwise lands on whichever message triggers it).
        gc.freeze()
        executor.add_node(node)
        done = getattr(node, "done", None)
        spin(executor, done)
        return done.result() if done is not None and done.done() else 0
    except StartupError as err:
        print(f"{_program_name()}: error: {_one_line(err)}", file=sys.stderr)
        _exit_at_once(STARTUP_ERROR_EXIT_CODE)
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except RuntimeError:
        # rclpy's RCLError "failed to initialize wait set: the given context is not valid": SIGINT
        # or SIGTERM shut the context down between the executor's ok() check and its next wait
        # (the longer the callbacks, the likelier). A shutdown, not a failure.
        if rclpy.ok():
            raise
        return 0
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def _stop_as_on_sigterm(signum: int, frame: Any) -> None:
    """SIGHUP (the terminal closed, ``kill -HUP``) stops the node as SIGTERM does: rclpy handles
    only SIGINT and SIGTERM, and SIGHUP's default action ended the process on the spot (the
    evaluator's bag left without its summary, summary.json not written). Runs in the main thread
    at its next bytecode: at the latest when the executor's wait ends at the node's next timer."""
    os.kill(os.getpid(), signal.SIGTERM)


def _exit_at_once(code: int) -> NoReturn:
    """End the process now with ``code``, stdio flushed, skipping rclpy's and the interpreter's
    teardown. A node that failed to start has nothing to save, and tearing down its half-used DDS
    participant hung twice in about 20 full test runs (a ukf_node and an evaluator_node still alive
    60 s after their error line; not reproduced in 440 starts outside the suite). The cost: other
    participants drop it when its lease runs out rather than at once, and its shared-memory files
    wait for ``fastdds shm clean`` (docs/results/RELIABILITY.md › Shared memory after SIGKILL)."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def _program_name() -> str:
    """The executable's name, for error messages."""
    return sys.argv[0].rsplit("/", 1)[-1] if sys.argv and sys.argv[0] else "face_filter"
