"""The landmark filter node: ``landmarks/measured`` → ``LandmarkTracker`` → ``landmarks/filtered``.

Each message goes through :func:`face_filter.io.filter_messages.filter_measurement_cdr`, which
``face-filter replay`` also calls, so a replayed bag gives the bytes this node publishes. The node
subscribes and publishes serialized bytes (no rclpy message conversion, ≈ 20–40 µs a message
each way) and takes the messages already queued behind each callback
(:func:`~face_filter.nodes.common.drain_queued`).

``filter_node`` takes ``filter_type`` (default ``ekf``); ``ekf_node`` and ``ukf_node`` are the same
node with it preset. All filter semantics (first message, occlusion, stale and jumping stamps) live
in :mod:`face_filter.core.tracker`; this node decodes, calls ``tracker.process`` and encodes.

- Output: PointCloud2 with x, y, z and the position variances ``var_x``, ``var_y``, ``var_z``
  (m², FLOAT32), header copied from the measurement it answers. Nothing is published for a
  dropped (stale) message.
- A malformed message (see :func:`face_filter.io.pointcloud.cloud_to_points`, or a point count
  other than ``n_landmarks``) is rejected with a throttled warning, counted, and leaves the state
  unchanged.
- ``~/reset`` (std_srvs/Trigger) forgets the state; the next message initialises.
- ``/diagnostics`` every ``diagnostics_period_s``: input rate, processing latency, counts, mean
  NIS, square-root fallbacks; level WARN when a message was rejected in the window.
- Noise, UKF, ``dt``, ``reset_jump_s`` and ``max_gap_s`` parameters change live; the rest are
  read-only.
"""
from __future__ import annotations

import re
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import PointCloud2
from std_srvs.srv import Trigger

from face_filter.core.filters import FILTER_KINDS, IMPLEMENTATIONS
from face_filter.core.models import MODEL_NAMES, FilterConfig
from face_filter.core.tracker import TrackOutcome
from face_filter.io.filter_messages import (CONFIG_FIELDS, TRACKER_FIELDS, config_from_parameters,
                                           filter_measurement_cdr, make_tracker)
from face_filter.io.pointcloud import MalformedCloudError
from face_filter.nodes.common import (ParamSpec, StartupError, declare_all, drain_queued, landmark_qos, qos_specs,
                                     run_node)

DEFAULTS = FilterConfig()
N_LANDMARKS = 54
WARNING_THROTTLE_S = 5.0


def filter_param_specs(preset_type: str | None) -> tuple[ParamSpec, ...]:
    """Every parameter of the filter node (DESIGN › Filter node parameters, plus extensions)."""
    return (
        ParamSpec("filter_type", preset_type or "ekf",
                  "Filter: 'ekf' or 'ukf' (preset by ekf_node / ukf_node)",
                  choices=FILTER_KINDS, read_only=True),
        ParamSpec("model", DEFAULTS.model, "Per-landmark motion model", choices=MODEL_NAMES, read_only=True),
        ParamSpec("implementation", "fast",
                  "'fast' (batched per-landmark filters) or 'reference' (filterpy full state, slow)",
                  choices=IMPLEMENTATIONS, read_only=True),
        ParamSpec("n_landmarks", N_LANDMARKS, "Landmarks per message (points per cloud)",
                  low=1, high=100_000, read_only=True),
        ParamSpec("measurement_noise_std", DEFAULTS.measurement_noise_std,
                  "sigma_m, measurement noise std, m (R = sigma_m^2 I)", low=0.0, high=1.0,
                  constraints="not 0 together with process_noise_std"),
        ParamSpec("process_noise_std", DEFAULTS.process_noise_std,
                  "sigma_w, process noise std, m", low=0.0, high=1.0,
                  constraints="not 0 together with measurement_noise_std"),
        ParamSpec("velocity_noise_std", DEFAULTS.velocity_noise_std,
                  "sigma_v, velocity noise std, m/s (random_walk: Q = (sigma_v^2 dt^2 + sigma_w^2) I; "
                  "constant_velocity: initial velocity std)", low=0.0, high=100.0),
        ParamSpec("acceleration_noise_std", DEFAULTS.acceleration_noise_std,
                  "sigma_a, white acceleration std, m/s^2 (constant_velocity only)", low=0.0, high=1000.0),
        ParamSpec("initial_covariance", DEFAULTS.initial_covariance,
                  "p0, initial position covariance P0 = p0 I, m^2 (used at the next (re)initialisation)",
                  low=0.0, high=1.0),
        ParamSpec("dt", 0.0, "Fixed time step, s; 0 = from header stamps", low=0.0, high=10.0),
        ParamSpec("reset_jump_s", 1.0,
                  "A stamp older than the last one by more than this resets the filter, s",
                  low=1.0e-3, high=1.0e6),
        ParamSpec("max_gap_s", 0.0,
                  "A stamp newer than the last one by more than this re-initialises the filter instead "
                  "of extrapolating across the gap, s; 0 = never", low=0.0, high=1.0e6),
        ParamSpec("ukf.alpha", DEFAULTS.alpha, "Merwe sigma-point spread alpha (UKF only)",
                  low=1.0e-6, high=1.0),
        ParamSpec("ukf.beta", DEFAULTS.beta, "Merwe prior-knowledge parameter beta (UKF only; 2 = Gaussian)",
                  low=0.0, high=10.0),
        ParamSpec("ukf.kappa", DEFAULTS.kappa, "Merwe secondary scaling kappa (UKF only)",
                  low=-2.0, high=100.0),
        ParamSpec("ukf.sqrt_floor", DEFAULTS.sqrt_floor,
                  "UKF takes sqrt((n+lambda)(P + floor I)); keeps it defined when P -> 0, m^2",
                  low=0.0, high=1.0e-3),
        ParamSpec("diagnostics_period_s", 1.0, "Period of /diagnostics, s", low=0.05, high=60.0,
                  read_only=True),
        *qos_specs("landmarks/measured and landmarks/filtered"),
    )


@dataclass
class DiagnosticWindow:
    """What happened since the last /diagnostics message."""

    started_s: float = field(default_factory=time.monotonic)
    received: int = 0
    rejected: int = 0
    latency_sum_s: float = 0.0
    latency_max_s: float = 0.0
    processed: int = 0
    nis_sum: float = 0.0
    nis_count: int = 0

    def add_processed(self, latency_s: float, outcome: TrackOutcome) -> None:
        """Record one processed message: its latency and its NIS values (NaN = no update)."""
        self.processed += 1
        self.latency_sum_s += latency_s
        self.latency_max_s = max(self.latency_max_s, latency_s)
        if outcome.nis is not None:
            finite = outcome.nis[np.isfinite(outcome.nis)]
            self.nis_sum += float(finite.sum())
            self.nis_count += finite.size

    def values(self) -> dict[str, str]:
        """The window's key/values for the DiagnosticStatus."""
        elapsed_s = max(time.monotonic() - self.started_s, 1e-9)
        return {
            "window_s": f"{elapsed_s:.3f}",
            "input_rate_hz": f"{self.received / elapsed_s:.3f}",
            "latency_mean_ms": _ms(self.latency_sum_s / self.processed) if self.processed else "nan",
            "latency_max_ms": _ms(self.latency_max_s) if self.processed else "nan",
            "rejected_in_window": str(self.rejected),
            "mean_nis": repr(self.nis_sum / self.nis_count) if self.nis_count else "nan",
        }


def _as_parameter_names(text: str) -> str:
    """A FilterConfig error with its field names written as the node's parameter names
    (``alpha`` → ``ukf.alpha``), so the message names the parameter to fix."""
    for name, config_field in CONFIG_FIELDS.items():
        if name != config_field:
            text = re.sub(rf"(?<![\w.]){re.escape(config_field)}\b", name, text)
    return text


def _ms(seconds: float) -> str:
    """Seconds as a millisecond string."""
    return f"{1000.0 * seconds:.4f}"


class FilterNode(Node):
    """EKF/UKF landmark filter node (module docstring)."""

    def __init__(self, preset_type: str | None = None, node_name: str = "filter_node", **node_kwargs) -> None:
        super().__init__(node_name, **node_kwargs)
        self.params = declare_all(self, filter_param_specs(preset_type))
        if preset_type and self.params["filter_type"] != preset_type:
            raise StartupError(f"invalid parameter 'filter_type' = {self.params['filter_type']!r}: "
                               f"{node_name} runs {preset_type!r}; use filter_node to choose")
        self.config = self._config_with(self.params, DEFAULTS)
        self.tracker = make_tracker(self.params["filter_type"], self.config, self.params)
        self.received = 0
        self.rejected = 0
        self.last_rejection = ""
        self.window = DiagnosticWindow()
        qos = landmark_qos(self.params["qos_reliability"], self.params["qos_depth"])
        self.estimate_pub = self.create_publisher(PointCloud2, "landmarks/filtered", qos)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.measurement_sub = self.create_subscription(PointCloud2, "landmarks/measured", self._on_measurement,
                                                        qos, raw=True)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_timer(self.params["diagnostics_period_s"], self._publish_diagnostics)
        self.add_on_set_parameters_callback(self._validate_changes)
        self.add_post_set_parameters_callback(self._apply_changes)
        self.get_logger().info(
            f"{self.params['filter_type']} / {self.config.model} / {self.params['implementation']} "
            f"filter on {self.params['n_landmarks']} landmarks")

    # -- parameters -------------------------------------------------------------------------------
    @staticmethod
    def _config_with(values: dict, base: FilterConfig) -> FilterConfig:
        """``base`` with the filter fields among ``values`` changed; StartupError if invalid."""
        try:
            return config_from_parameters(values, base)
        except ValueError as err:
            raise StartupError(f"invalid filter parameters: {_as_parameter_names(str(err))}") from None

    def _validate_changes(self, params: list[Parameter]) -> SetParametersResult:
        """on_set callback: accept a change only if the resulting FilterConfig is valid."""
        try:
            self._config_with({p.name: p.value for p in params}, self.config)
        except StartupError as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _apply_changes(self, params: list[Parameter]) -> None:
        """post_set callback: push accepted changes into the filter and the tracker."""
        values = {p.name: p.value for p in params}
        self.config = self._config_with(values, self.config)
        self.tracker.filter.set_config(self.config)
        for name, attribute in TRACKER_FIELDS.items():
            if name in values:
                setattr(self.tracker, attribute, float(values[name]))

    # -- messages ---------------------------------------------------------------------------------
    def _on_measurement(self, cdr: bytes) -> None:
        """Handle this message, then those already queued behind it."""
        self._handle_measurement(cdr)
        drain_queued(self.measurement_sub, self._handle_measurement)

    def _handle_measurement(self, cdr: bytes) -> None:
        """Decode, track, publish the estimate (header copied from the measurement's)."""
        start_s = time.perf_counter()
        self.received += 1
        self.window.received += 1
        try:
            outcome, estimate = filter_measurement_cdr(self.tracker, cdr, self.params["n_landmarks"])
        except MalformedCloudError as err:
            self._reject(str(err))
            return
        if estimate is not None:
            self.estimate_pub.publish(estimate)
        self.window.add_processed(time.perf_counter() - start_s, outcome)

    def _reject(self, reason: str) -> None:
        """Count a malformed message and warn (throttled)."""
        self.rejected += 1
        self.window.rejected += 1
        self.last_rejection = reason
        self.get_logger().warning(f"rejected malformed message ({self.rejected} so far): {reason}",
                                  throttle_duration_sec=WARNING_THROTTLE_S)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """``~/reset``: forget the state; the next message initialises."""
        self.tracker.reset()
        self.get_logger().info("filter reset by ~/reset")
        response.success = True
        response.message = "filter state cleared; the next message initialises it"
        return response

    # -- diagnostics ------------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        """One DiagnosticStatus for this filter; starts a new window."""
        window, self.window = self.window, DiagnosticWindow()
        status = DiagnosticStatus(name=f"{self.get_fully_qualified_name()}: landmark filter",
                                  hardware_id="face_filter")
        if window.rejected:
            status.level = DiagnosticStatus.WARN
            status.message = f"{window.rejected} malformed message(s) rejected: {self.last_rejection}"
        else:
            status.level = DiagnosticStatus.OK
            status.message = "ok"
        values = {**window.values(), **self._totals()}
        status.values = [KeyValue(key=key, value=value) for key, value in values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(array)

    def _totals(self) -> dict[str, str]:
        """Counts since start and the filter's identity."""
        counts = self.tracker.counts
        return {
            "received": str(self.received),
            "updated": str(counts.updated),
            "initialized": str(counts.initialized),
            "reset": str(counts.reset),
            "gap_reset": str(counts.gap_reset),
            "dropped_stale": str(counts.dropped_stale),
            "rejected": str(self.rejected),
            "sqrt_fallbacks": str(self.tracker.filter.sqrt_fallbacks),
            "filter_type": self.params["filter_type"],
            "model": self.config.model,
            "implementation": self.params["implementation"],
        }


def main(args: Sequence[str] | None = None) -> None:
    """``filter_node``: the filter named by parameter ``filter_type``."""
    sys.exit(run_node(lambda: FilterNode(None, "filter_node"), args))


def main_ekf(args: Sequence[str] | None = None) -> None:
    """``ekf_node``: the filter node preset to the EKF."""
    sys.exit(run_node(lambda: FilterNode("ekf", "ekf_node"), args))


def main_ukf(args: Sequence[str] | None = None) -> None:
    """``ukf_node``: the filter node preset to the UKF."""
    sys.exit(run_node(lambda: FilterNode("ukf", "ukf_node"), args))
