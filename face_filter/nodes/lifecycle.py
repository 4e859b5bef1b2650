"""Managed nodes: every face_filter node is an ``rclpy.lifecycle.LifecycleNode`` built on
:class:`ManagedNode`, which maps the ROS 2 lifecycle onto four hooks a node supplies.

States (docs/DESIGN.md › Lifecycle) and what the base does around each hook:

- construction: the parameters are *declared* (descriptor, default, the ``-p`` /
  ``--params-file`` override), nothing is read; a node exists ``unconfigured``.
- *configure* (unconfigured → inactive): every parameter is read and checked against its row
  (:meth:`~face_filter.pipeline.parameters.Param.check`), then :meth:`ManagedNode._configure`
  builds what the values describe (settings, steps, files). A bad value is a StartupError: its
  one line is logged and the transition returns FAILURE (the node stays unconfigured).
- *activate* (inactive → active): :meth:`ManagedNode._activate` creates the publishers,
  subscriptions, timers and services.
- *deactivate* (active → inactive): :meth:`ManagedNode._deactivate` stops what is not an rclpy
  entity (threads, child processes), then the base destroys every publisher, subscription,
  timer, service, client and guard condition created since activation (whoever created it: the
  per-face publishers of a face seen while active too).
- *cleanup* (inactive → unconfigured): :meth:`ManagedNode._cleanup` releases what configure
  built. *shutdown* (any primary state → finalized) deactivates and cleans up as needed and
  resolves ``done`` with 0, so ``run_node``'s process ends.

``autostart`` (bool, default true, read-only): the constructor configures and activates, so
``ros2 run`` and the venv's executables behave as plain nodes; a configure that fails raises its
StartupError from the constructor (``run_node`` prints the one line and exits with code 2).
With ``autostart:=false`` the node waits for ``~/change_state`` (``ros2 lifecycle set``, a
launch_ros ``LifecycleNode``). An exception other than StartupError in a hook is logged with its
traceback and the transition returns ERROR (rclpy then calls ``on_error``: everything is
released and the node goes back to unconfigured).

``destroy_node`` runs the deactivate and cleanup hooks that are due (SIGINT, SIGTERM: the context
is already shut down, so the state machine is left alone), then destroys the node.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from traceback import format_exception
from typing import Any

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.task import Future

from face_filter.nodes.common import StartupError, _one_line, declare_params, read_params
from face_filter.pipeline.parameters import Param

AUTOSTART = Param(
    "autostart",
    True,
    "Configure and activate at start-up; false: wait in unconfigured for ~/change_state",
    read_only=True,
)
SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE
ERROR = TransitionCallbackReturn.ERROR
# (iterate the node's entities, destroy one): what deactivate destroys, newest first
_ENTITY_KINDS = (
    ("timers", "destroy_timer"),
    ("subscriptions", "destroy_subscription"),
    ("services", "destroy_service"),
    ("clients", "destroy_client"),
    ("guards", "destroy_guard_condition"),
    ("publishers", "destroy_publisher"),
)


class ManagedNode(LifecycleNode):
    """A lifecycle node whose subclass supplies :meth:`_configure`, :meth:`_activate`,
    :meth:`_deactivate` and :meth:`_cleanup` (module docstring). ``params`` holds the values of
    ``specs`` (the node's own table) read at the last configure; ``autostart`` is the base's,
    read at construction (a bad value is a StartupError there). ``done`` (an
    ``rclpy.task.Future``) resolves to the process's exit code: 0 at shutdown, or whatever the
    node sets when its job is over."""

    def __init__(self, node_name: str, specs: Iterable[Param], **node_kwargs) -> None:
        super().__init__(node_name, **node_kwargs)
        self.specs = tuple(self._table(tuple(specs)))
        self.params: dict[str, Any] = {}
        self.done = Future()
        self.configured = False
        self.active = False
        self.transition_error: BaseException | None = None
        self._starting = False
        self._before_activation: set[int] = set()
        self._refused = declare_params(self, (*self.specs, AUTOSTART))
        self.add_post_set_parameters_callback(self._forget_refused)
        if read_params(self, (AUTOSTART,), self._refused)[AUTOSTART.name]:
            self.start()

    # -- the hooks (subclasses) ---------------------------------------------------------------
    def _table(self, specs: tuple[Param, ...]) -> tuple[Param, ...]:
        """The rows to declare (the node exists, nothing is declared yet): ``specs``."""
        return specs

    def _configure(self) -> None:
        """Build what ``self.params`` describes; StartupError (one line) for a bad value."""

    def _activate(self) -> None:
        """Create the publishers, subscriptions, timers and services."""

    def _deactivate(self) -> None:
        """Stop what is not an rclpy entity (threads, children); the base destroys the
        entities."""

    def _cleanup(self) -> None:
        """Release what :meth:`_configure` built."""

    def _read_params(self) -> dict[str, Any]:
        """The parameters' values, checked (:func:`~face_filter.nodes.common.read_params`)."""
        return read_params(self, self.specs, self._refused)

    # -- autostart ----------------------------------------------------------------------------
    def start(self) -> None:
        """configure + activate now; the configure's StartupError (or the hook's exception) is
        raised, not logged."""
        self._starting = True
        try:
            for trigger in (self.trigger_configure, self.trigger_activate):
                if trigger() != SUCCESS:
                    raise self.transition_error or StartupError(
                        f"{self.get_name()}: {trigger.__name__} failed"
                    )
        finally:
            self._starting = False

    # -- rclpy's transition callbacks ------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        def configure() -> None:
            self.params = self._read_params()
            self._configure()
            self.configured = True

        return self._transition(configure, undo=self._release_all)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        def activate() -> None:
            self._before_activation = self._entity_ids()
            self.active = True
            self._activate()

        return self._transition(activate, undo=self._deactivate_all)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition(self._deactivate_all)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition(self._release_all)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        result = self._transition(self._release_all)
        if not self.done.done():
            self.done.set_result(0)
        return result

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release_all()
        return SUCCESS

    def destroy_node(self) -> None:
        """Deactivate and clean up as due (not through the state machine: at SIGINT the context
        is already shut down), then destroy the node."""
        try:
            self._release_all()
        finally:
            super().destroy_node()

    # -- the base's work ------------------------------------------------------------------------
    def _transition(
        self, work: Callable[[], None], undo: Callable[[], None] | None = None
    ) -> TransitionCallbackReturn:
        """Run ``work``: SUCCESS; FAILURE for a StartupError, ERROR for any other exception
        (logged unless :meth:`start` will raise it), after ``undo``."""
        self.transition_error = None
        try:
            work()
            return SUCCESS
        except StartupError as err:
            self.transition_error = StartupError(_one_line(err))
            result = FAILURE
        except Exception as err:  # noqa: BLE001 — rclpy would swallow it without a word
            self.transition_error = err
            result = ERROR
        if not self._starting:
            error = self.transition_error
            text = _one_line(error) if result == FAILURE else "".join(format_exception(error))
            self.get_logger().error(text)
        if undo is not None:
            undo()
        return result

    def _deactivate_all(self) -> None:
        """Deactivate: the hook, then destroy the entities created since activation."""
        if not self.active:
            return
        self.active = False
        try:
            self._deactivate()
        finally:
            for kind, destroy in _ENTITY_KINDS:
                for entity in reversed(list(getattr(self, kind))):
                    if id(entity) not in self._before_activation:
                        getattr(self, destroy)(entity)

    def _release_all(self) -> None:
        """Deactivate if active, clean up if configured."""
        self._deactivate_all()
        if self.configured:
            self.configured = False
            self._cleanup()

    def _entity_ids(self) -> set[int]:
        return {id(entity) for kind, _ in _ENTITY_KINDS for entity in getattr(self, kind)}

    def _forget_refused(self, parameters: list) -> None:
        """A value set after start-up replaces an override rclpy refused at declaration."""
        for parameter in parameters:
            self._refused.pop(parameter.name, None)
