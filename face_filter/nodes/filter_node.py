"""The landmark filter node: ``landmarks/measured`` → ``LandmarkTracker`` → ``landmarks/filtered``.

Each message goes through :func:`face_filter.io.filter_messages.filter_measurement_cdr`, which
``face-filter replay`` also calls, so a replayed bag gives the bytes this node publishes. The node
subscribes and publishes serialized bytes (no rclpy message conversion, ≈ 20–40 µs a message
each way) and takes the messages already queued behind each callback
(:func:`~face_filter.nodes.common.drain_queued`).

``filter_node`` takes ``filter_type`` (default ``ekf``; ``ekf``, ``ukf``, ``hybrid``, ``one_euro``);
``ekf_node`` and ``ukf_node`` are the same node with it preset. The tracker is built by
:func:`face_filter.io.filter_messages.make_tracker` (gating, Huber and adaptive parameters wrap a
Kalman filter in ``core.robust.RobustFilter``). All filter semantics (first message, occlusion,
stale and jumping stamps) live in :mod:`face_filter.core.tracker`; this node decodes, calls
``tracker.process`` and encodes.

- Output: PointCloud2 with x, y, z and the position variances ``var_x``, ``var_y``, ``var_z``
  (m², FLOAT32), header copied from the measurement it answers. Nothing is published for a
  dropped (stale) message.
- A malformed message (see :func:`face_filter.io.pointcloud.cloud_to_points`, or a point count
  other than ``n_landmarks``) is rejected with a throttled warning, counted, and leaves the state
  unchanged.
- ``~/reset`` (std_srvs/Trigger) forgets the state; the next message initialises.
- ``/diagnostics`` every ``diagnostics_period_s``: input rate, processing latency, counts, mean
  NIS, square-root fallbacks, and where the filter keeps them the gate's rejected / restarted
  landmark-updates and the hybrid's UKF steps, UKF fraction and switches; level WARN when a
  message was rejected in the window.
- Noise, UKF, ``dt``, ``reset_jump_s``, ``max_gap_s``, ``hybrid.*`` and ``one_euro.*`` parameters
  change live; the rest (``gating.*``, ``robust.*``, ``adaptive.*`` too: they decide which filter
  object is built) are read-only.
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

from face_filter.core.filters import FILTER_TYPES, IMPLEMENTATIONS
from face_filter.core.hybrid import SWITCH_TO_EKF_NIS, SWITCH_TO_UKF_NIS
from face_filter.core.models import MODEL_NAMES, FilterConfig
from face_filter.core.one_euro import OneEuroConfig
from face_filter.core.robust import RobustFilter, RobustOptions
from face_filter.core.tracker import TrackOutcome
from face_filter.io.filter_messages import (CONFIG_FIELDS, apply_live_parameters, check_parameters,
                                           config_from_parameters, filter_counters, filter_measurement_cdr,
                                           make_tracker)
from face_filter.io.pointcloud import MalformedCloudError
from face_filter.nodes.common import (ParamSpec, StartupError, declare_all, drain_queued, landmark_qos, qos_specs,
                                     run_node)

DEFAULTS = FilterConfig()
ROBUST_DEFAULTS = RobustOptions()
ONE_EURO_DEFAULTS = OneEuroConfig()
N_LANDMARKS = 54
WARNING_THROTTLE_S = 5.0


def filter_param_specs(preset_type: str | None) -> tuple[ParamSpec, ...]:
    """Every parameter of the filter node (DESIGN › Filter node parameters, plus extensions)."""
    return (
        ParamSpec("filter_type", preset_type or "ekf",
                  "Filter: 'ekf', 'ukf', 'hybrid' (EKF or UKF step per frame from the NIS) or 'one_euro' "
                  "(One Euro low-pass, no covariance); preset by ekf_node / ukf_node",
                  choices=FILTER_TYPES, read_only=True),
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
        *robust_param_specs(),
        ParamSpec("hybrid.switch_to_ekf_nis", SWITCH_TO_EKF_NIS,
                  "hybrid only: take the EKF step when the prior's mean NIS per degree of freedom exceeds "
                  "this (1 = consistent), dimensionless", low=1.0e-6, high=1.0e6,
                  constraints="> hybrid.switch_to_ukf_nis"),
        ParamSpec("hybrid.switch_to_ukf_nis", SWITCH_TO_UKF_NIS,
                  "hybrid only: back to the UKF step when the mean NIS per dof falls below this "
                  "(the band between the two is the hysteresis), dimensionless", low=1.0e-6, high=1.0e6,
                  constraints="< hybrid.switch_to_ekf_nis"),
        ParamSpec("one_euro.min_cutoff", ONE_EURO_DEFAULTS.min_cutoff_hz,
                  "one_euro only: cutoff frequency at rest, Hz (lower = smoother, more lag)",
                  low=1.0e-6, high=1.0e4),
        ParamSpec("one_euro.beta", ONE_EURO_DEFAULTS.beta,
                  "one_euro only: cutoff increase with speed, Hz per (m/s), or per (face size/s) with "
                  "one_euro.scale_by_face_size (higher = less lag when moving)", low=0.0, high=1.0e6),
        ParamSpec("one_euro.d_cutoff", ONE_EURO_DEFAULTS.d_cutoff_hz,
                  "one_euro only: cutoff of the speed estimate's low-pass, Hz", low=1.0e-6, high=1.0e4),
        ParamSpec("one_euro.scale_by_face_size", ONE_EURO_DEFAULTS.scale_by_face_size,
                  "one_euro only: MediaPipe-style speed in face sizes/s (face size = mean of the cloud's x "
                  "and y extents), so one beta fits near and far faces"),
        ParamSpec("diagnostics_period_s", 1.0, "Period of /diagnostics, s", low=0.05, high=60.0,
                  read_only=True),
        *qos_specs("landmarks/measured and landmarks/filtered"),
    )


def robust_param_specs() -> tuple[ParamSpec, ...]:
    """Gating, Huber and adaptive R/Q (``core.robust``) for ekf / ukf / hybrid; all read-only."""
    r = ROBUST_DEFAULTS
    return (
        ParamSpec("gating.probability", r.gate_probability,
                  "Per-landmark Mahalanobis gate as a chi-square PROBABILITY with 3 dof, not sigmas: a landmark "
                  "with d^2 = sum y^2/S > chi2_3^-1(p) is rejected (p = 0.997: d^2 > 13.9; 0.9999: 21.1); "
                  "0 = off. robot_localization's *_rejection_threshold is in sigmas (use gating.sigmas)",
                  low=0.0, high=0.999999, read_only=True, constraints="0 = off; not together with gating.sigmas"),
        ParamSpec("gating.sigmas", 0.0,
                  "The same gate in robot_localization's unit: reject when d^2 > n^2, n in sigmas, i.e. "
                  "p = P(chi2_3 <= n^2) (3 sigmas = p 0.971, not 0.997); 0 = off",
                  low=0.0, high=5.0, read_only=True, constraints="0 = off; not together with gating.probability"),
        ParamSpec("gating.reacquire_frames", r.reacquire_frames,
                  "A landmark rejected this many frames in a row restarts from the measurement, frames",
                  low=1, high=1000, read_only=True),
        ParamSpec("gating.max_fraction", r.gate_max_fraction,
                  "No gating in a frame where more than this fraction of the tracked landmarks fail "
                  "(a manoeuvre, not outliers), in (0, 1]", low=1.0e-3, high=1.0, read_only=True),
        ParamSpec("robust.huber_k", r.huber_k,
                  "Huber IRLS update: landmarks whose RMS per-axis residual exceeds k sigma_m get "
                  "R/w, w = k/e; k in sigmas; 0 = off (1.5 measured in docs/ROBUSTNESS.md)",
                  low=0.0, high=100.0, read_only=True),
        ParamSpec("robust.iterations", r.robust_iterations, "Huber IRLS iterations per update",
                  low=1, high=100, read_only=True),
        ParamSpec("adaptive.forgetting", r.adaptive_forgetting,
                  "Innovation-based adaptive R/Q: forgetting factor lambda per frame (memory ~ 1/lambda "
                  "frames); 0 = off; needs implementation 'fast'", low=0.0, high=1.0, read_only=True),
        ParamSpec("adaptive.r_min_scale", r.adaptive_r_min_scale,
                  "Adaptive R-hat is at least this times sigma_m^2, dimensionless", low=1.0e-6, high=1.0e6,
                  read_only=True),
        ParamSpec("adaptive.max_inflation", r.adaptive_max_inflation,
                  "Adaptive Q: the prior covariance is inflated by at most this factor, dimensionless",
                  low=1.0, high=1.0e6, read_only=True),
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
    """The landmark filter node (module docstring)."""

    def __init__(self, preset_type: str | None = None, node_name: str = "filter_node", **node_kwargs) -> None:
        super().__init__(node_name, **node_kwargs)
        self.params = declare_all(self, filter_param_specs(preset_type))
        if preset_type and self.params["filter_type"] != preset_type:
            raise StartupError(f"invalid parameter 'filter_type' = {self.params['filter_type']!r}: "
                               f"{node_name} runs {preset_type!r}; use filter_node to choose")
        self.config = self._config_with(self.params, DEFAULTS)
        self._check(self.params)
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
        kind = self.params["filter_type"]
        details = "" if kind == "one_euro" else f" / {self.config.model} / {self.params['implementation']}"
        wrapped = " + gating/Huber/adaptive" if isinstance(self.tracker.filter, RobustFilter) else ""
        self.get_logger().info(f"{kind}{details}{wrapped} filter on {self.params['n_landmarks']} landmarks")

    # -- parameters -------------------------------------------------------------------------------
    @staticmethod
    def _config_with(values: dict, base: FilterConfig) -> FilterConfig:
        """``base`` with the filter fields among ``values`` changed; StartupError if invalid."""
        try:
            return config_from_parameters(values, base)
        except ValueError as err:
            raise StartupError(f"invalid filter parameters: {_as_parameter_names(str(err))}") from None

    def _check(self, values: dict) -> None:
        """StartupError (one line naming the parameter) unless the full parameter set ``values``
        builds this node's tracker (combinations: hysteresis band, gate units, filter type)."""
        try:
            check_parameters(self.params["filter_type"], values)
        except ValueError as err:
            raise StartupError(f"invalid filter parameters: {err}") from None

    def _validate_changes(self, params: list[Parameter]) -> SetParametersResult:
        """on_set callback: accept a change only if the resulting parameters build a valid filter."""
        changes = {p.name: p.value for p in params}
        try:
            self._config_with(changes, self.config)
            self._check({**self.params, **changes})
        except StartupError as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _apply_changes(self, params: list[Parameter]) -> None:
        """post_set callback: push accepted changes into the filter and the tracker."""
        changes = {p.name: p.value for p in params}
        self.config = self._config_with(changes, self.config)
        self.params.update(changes)
        apply_live_parameters(self.tracker, self.config, self.params)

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
            **filter_counters(self.tracker.filter),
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
