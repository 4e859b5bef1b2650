"""Rauch–Tung–Striebel smoothing of the error-state pose filters, composing on SO(3).

The pose filters (``pose.filters.PoseEKF``/``PoseUKF``) carry a nominal state x = (T, q, v, ω)
and a covariance P of the 12-dimensional error δx = (δT, δθ, δv, δω), x_true = x ⊞ δx with
q_true = Exp(δθ) ⊗ q. :func:`pose_forward_pass` runs one over a sequence and keeps, per frame k,
the filtered (x_k, P_k), the prediction (x⁻_{k+1}, P⁻_{k+1}) and the error-state transition F_k
(``RigidHeadModel.transition_jacobian`` at x_k). The backward pass is the RTS recursion with the
vector differences replaced by ⊟ and the corrections applied by ⊞:

    C_k   = P_k F_kᵀ (P⁻_{k+1})⁻¹
    x^s_k = x_k ⊞ C_k (x^s_{k+1} ⊟ x⁻_{k+1})
    P^s_k = P_k + C_k (P^s_{k+1} − P⁻_{k+1}) C_kᵀ

to first order in the errors: the covariances are not transported between the tangent spaces at
x⁻_{k+1} and x^s_{k+1} (their difference is of the order of the correction, a few degrees at most
between a filter and its smoother). For the UKF, P⁻ is the unscented prediction and P_k F_kᵀ its
linearised cross-covariance. With ⊞ = + and ⊟ = − (a vector space) this is exactly the linear
RTS smoother, whose means equal the batch least-squares solution (``test_pose_smoother``).

:func:`manifold_rts` is the recursion on any ⊞/⊟; :func:`pose_rts_smooth` and
:func:`pose_fixed_lag_smooth` apply it to a pose filter over a whole sequence or over the L frames
after each frame. A frame before the filter first initialised is NaN.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from face_filter.core.geometry.rigid_head import rotation_to_upna_angles
from face_filter.core.geometry.rotations import exp_rotvec
from face_filter.core.pose.models import HeadState


@dataclass
class PoseForward:
    """Per frame: filtered state and P, the prediction into that frame (index 0 unused), the
    transition F_k from k to k+1, and whether the filter was initialised (T,)."""

    filtered: list
    Pf: list
    predicted: list
    Pp: list
    F: list
    initialized: np.ndarray


def pose_forward_pass(pose_filter, measurements: np.ndarray, dt_s: np.ndarray) -> PoseForward:
    """Run ``pose_filter`` (one head, batch ()) over z (T, N, d) with Δt_k (T−1,) s."""
    z = np.asarray(measurements, dtype=float)
    n_frames = z.shape[0]
    pose_filter.initialize(z[0])
    filtered, Pf = [pose_filter.state], [pose_filter.P.copy()]
    predicted, Pp, F = [None], [None], []
    initialized = np.zeros(n_frames, dtype=bool)
    initialized[0] = bool(pose_filter.initialized)
    for k in range(1, n_frames):
        dt = float(dt_s[k - 1])
        F.append(pose_filter.model.transition_jacobian(pose_filter.state, dt))
        pose_filter.predict(dt)
        predicted.append(pose_filter.state)
        Pp.append(pose_filter.P.copy())
        pose_filter.update(z[k])
        filtered.append(pose_filter.state)
        Pf.append(pose_filter.P.copy())
        initialized[k] = bool(pose_filter.initialized)
    return PoseForward(filtered, Pf, predicted, Pp, F, initialized)


def manifold_rts(
    filtered: list,
    Pf: list,
    predicted: list,
    Pp: list,
    F: list,
    boxplus: Callable,
    boxminus: Callable,
    last: int,
    first: int,
    gains: list | None = None,
) -> tuple[list, list]:
    """The backward recursion of the module docstring from x^s_last = x_last down to ``first``:
    returns the smoothed states and covariances of frames first … last (in order).
    ``boxplus(x, δ)`` and ``boxminus(a, b)`` are the manifold's ⊞ and ⊟ (δ of size n);
    ``gains[k]`` = C_kᵀ when already computed (:func:`_gain_transposed`)."""
    xs, Ps = filtered[last], Pf[last]
    states, covariances = [xs], [Ps]
    for k in range(last - 1, first - 1, -1):
        Ct = _gain_transposed(Pf, Pp, F, k) if gains is None else gains[k]
        C = Ct.T
        xs = boxplus(filtered[k], C @ boxminus(xs, predicted[k + 1]))
        Ps = Pf[k] + C @ (Ps - Pp[k + 1]) @ Ct
        Ps = 0.5 * (Ps + Ps.T)
        states.append(xs)
        covariances.append(Ps)
    return states[::-1], covariances[::-1]


def _gain_transposed(Pf: list, Pp: list, F: list, k: int) -> np.ndarray:
    """C_kᵀ = (P⁻_{k+1})⁻¹ F_k P_k (P and P⁻ symmetric): one solve, no inverse."""
    return np.linalg.solve(Pp[k + 1], F[k] @ Pf[k])


def _head_boxplus(x: HeadState, delta: np.ndarray) -> HeadState:
    return x.boxplus(delta)


def _head_boxminus(a: HeadState, b: HeadState) -> np.ndarray:
    return a.boxminus(b)


@dataclass
class PoseTrack:
    """A smoothed (or filtered) pose sequence: position (T, 3) m, quat (T, 4) (w, x, y, z),
    velocity (T, 3) m/s, angular velocity (T, 3) rad/s, P (T, 12, 12) on (δT, δθ, δv, δω);
    NaN where not initialised."""

    position_m: np.ndarray
    quat: np.ndarray
    velocity_m_s: np.ndarray
    angular_velocity_rad_s: np.ndarray
    P: np.ndarray

    @cached_property
    def rotation(self) -> np.ndarray:
        """R (T, 3, 3), computed once (a track is not changed after it is built)."""
        ok = np.isfinite(self.quat).all(axis=-1)
        quat = np.where(ok[:, None], self.quat, [1.0, 0.0, 0.0, 0.0])
        state = HeadState(self.position_m, quat, self.velocity_m_s, self.angular_velocity_rad_s)
        return np.where(ok[:, None, None], state.rotation, np.nan)


def _track(states: list, covariances: list, initialized: np.ndarray) -> PoseTrack:
    n = len(states)
    fields = [np.full((n, d), np.nan) for d in (3, 4, 3, 3)]
    P = np.full((n, 12, 12), np.nan)
    for k in np.flatnonzero(initialized):
        for target, value in zip(fields, states[k].fields()):
            target[k] = value
        P[k] = covariances[k]
    return PoseTrack(*fields, P)


def filtered_track(fw: PoseForward) -> PoseTrack:
    """The filter's own estimates as a :class:`PoseTrack` (smoother ``none``)."""
    return _track(fw.filtered, fw.Pf, fw.initialized)


def _first_initialized(fw: PoseForward) -> int | None:
    started = np.flatnonzero(fw.initialized)
    return int(started[0]) if started.size else None


def pose_rts_smooth(fw: PoseForward) -> PoseTrack:
    """Every frame smoothed with the whole sequence, x_{k|T−1}."""
    first = _first_initialized(fw)
    if first is None:
        return filtered_track(fw)
    last = len(fw.filtered) - 1
    states, covs = manifold_rts(
        fw.filtered, fw.Pf, fw.predicted, fw.Pp, fw.F, _head_boxplus, _head_boxminus, last, first
    )
    return _track([None] * first + states, [None] * first + covs, fw.initialized)


def pose_fixed_lag_smooth(fw: PoseForward, lag_frames: int) -> PoseTrack:
    """Frame k smoothed with frames k … min(k+L, T−1) only: the recursion restarted for every k
    (RTS over a sliding window of L frames; L = 0 is the filter)."""
    if lag_frames < 0:
        raise ValueError(f"the fixed lag must be >= 0 frames, got {lag_frames}")
    first = _first_initialized(fw)
    if first is None:
        return filtered_track(fw)
    n = len(fw.filtered)
    states, covs = [None] * n, [None] * n
    gains = [None] * first + [
        _gain_transposed(fw.Pf, fw.Pp, fw.F, k) for k in range(first, n - 1)
    ]  # each C_k serves up to L windows
    for k in range(first, n):
        window, window_P = manifold_rts(
            fw.filtered,
            fw.Pf,
            fw.predicted,
            fw.Pp,
            fw.F,
            _head_boxplus,
            _head_boxminus,
            min(k + lag_frames, n - 1),
            k,
            gains,
        )
        states[k], covs[k] = window[0], window_P[0]
    return _track(states, covs, fw.initialized)


def angles_with_sigma_deg(
    rotation: np.ndarray, rotation_covariance: np.ndarray, order: str = "zyx", step_rad=1e-6
) -> tuple[np.ndarray, np.ndarray]:
    """UPNA angles [roll, yaw, pitch] (…, 3) deg of R (…, 3, 3) and their 1-σ (…, 3) deg from
    Σ_θ (…, 3, 3) rad² of R = Exp(δθ) R̂: σ = √diag(J Σ_θ Jᵀ), J = ∂angles/∂δθ by central
    differences of step h (angles are smooth away from gimbal lock; truncation O(h²), rounding
    O(eps/h): h = 1e-6 rad gives about 1e-9 relative)."""
    angles = rotation_to_upna_angles(rotation, order)
    columns = []
    for axis in np.eye(3):
        plus = rotation_to_upna_angles(exp_rotvec(step_rad * axis) @ rotation, order)
        minus = rotation_to_upna_angles(exp_rotvec(-step_rad * axis) @ rotation, order)
        diff = (plus - minus + 180.0) % 360.0 - 180.0  # wrap across ±180°
        columns.append(diff / (2 * step_rad))
    J = np.stack(columns, axis=-1)  # (…, 3 angles, 3 δθ) deg/rad
    variance = np.einsum("...ai,...ij,...aj->...a", J, rotation_covariance, J)
    return angles, np.sqrt(np.maximum(variance, 0.0))
