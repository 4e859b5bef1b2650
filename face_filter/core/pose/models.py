"""Rigid-head pose models: state, error state, f, F, Q, h, H (SI units: m, s, rad; pixels for 2D).

State (nominal) of one head, ``HeadState``: position T (m) of the face model's origin in the camera
optical frame, orientation q (unit quaternion, w first; ``geometry.rotations``), linear velocity v
(m/s) and
angular velocity ω (rad/s, camera frame). Landmark i of the face model m_i (m, head frame) sits at

    p_i = R(q) m_i + T                                            (UPNA: R =
    Rz(roll)·Ry(yaw)·Rx(pitch))

Error state δx = [δT, δθ, δv, δω] ∈ R¹² with the *left* rotation error R = Exp(δθ) R̂, so x ⊞ δx =
(T + δT, Exp(δθ) ⊗ q, v + δv, ω + δω) and x_a ⊟ x_b = (T_a − T_b, Log(q_a ⊗ q_b⁻¹), …). Euler
angles never enter the filters; they are only an output (``geometry.rotation_to_upna_angles``).

Motion (constant velocity, white accelerations held over a step):
    T' = T + v Δt,  q' = Exp(ω Δt) ⊗ q,  v' = v,  ω' = ω
    F = ∂δx'/∂δx = [[I, 0, IΔt, 0], [0, Exp(ωΔt), 0, J_l(ωΔt)Δt], [0, 0, I, 0], [0, 0, 0, I]]
    Q = σ_a² G Gᵀ on (δT, δv) and σ_α² G Gᵀ on (δθ, δω), G = [Δt²/2 · I; Δt · I]
(the exact noise input of δθ is J_l(ωΔt)Δt²/2; J_l = I + O(ωΔt) is dropped there, as in
``models.ConstantVelocityModel``).

Measurements, per visible landmark (NaN rows are occluded and carry no information):
``rigid_head_3d``  z_i = p_i (m), R = σ_m² I;      H_i = [I, −[R m_i]×, 0, 0]
``rigid_head_2d``  z_i = π(p_i) = (f_x p_x/p_z + c_x, f_y p_y/p_z + c_y) (px), R = σ_px² I;
                   H_i = J_π(p_i) [I, −[R m_i]×, 0, 0],  J_π = [[f_x/p_z, 0, −f_x p_x/p_z²],
                                                             [0, f_y/p_z, −f_y p_y/p_z²]]

Measurement noise relative to the face's size (``noise_scale`` ``face_size``; ``fixed``, the
paper's, keeps the constant R above). R is computed per head and frame from the measurement z
itself (its visible rows), so a node and an offline run give the same R:

- 2D: the rigid model's misfit (shape, expression) and the detector's error scale with the face's
  image size, s = √(mean_i |z_i − z̄|²) (px, the RMS radius of the visible landmarks):
  R = (σ_px² + (k s)²) I, with σ_px now the size-independent floor and k =
  ``relative_noise_std`` (px of misfit per px of face radius). In angle the information is then
  the same for a 20 px and a 200 px face (∂z/∂θ ∝ s), as the misfit is.
- 3D: the per-point misfit is metric (σ_m), but a monocular detector's depth comes from the face's
  image size (Z = f·size/s), so its error is common to all points of a frame: a relative scale
  error ε of every point, z_i = (1 + ε) p_i + e_i, σ_ε = k_z Z̄ (Z̄ the mean depth of the visible
  points, m; k_z = ``depth_noise_per_m`` [1/m] = σ_s/(f·size), σ_z = k_z Z̄² as for stereo):
  R = σ_m² I + σ_ε² u uᵀ, u = (z_1, …, z_N) stacked. The rank-one term enters the information as
  W' = W − γ W u uᵀ W, γ = σ_ε² / (1 + σ_ε² uᵀWu) (Sherman–Morrison), so a frame's depth jitter
  moves the head along its ray instead of turning it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from face_filter.core.config_checks import require_choice, require_finite, require_sigma_alpha
from face_filter.core.geometry.rotations import (
    cross,
    exp_and_left_jacobian,
    exp_quat,
    hat,
    log_quat,
    matrix_from_quat,
    quat_conjugate,
    quat_multiply,
    quat_normalize,
)

POSE_MODEL_NAMES = ("rigid_head_3d", "rigid_head_2d")
NOISE_SCALES = ("fixed", "face_size")
ERROR_STATE_DIM = 12
POSITION, ROTATION, VELOCITY, ANGULAR_VELOCITY = (slice(3 * i, 3 * i + 3) for i in range(4))
_EYE3, _EYE12 = np.eye(3), np.eye(ERROR_STATE_DIM)


@dataclass(frozen=True)
class PoseFilterConfig:
    """Settings of a pose filter, SI units.

    ``measurement_noise_std`` σ_m [m] (3D landmarks), ``pixel_noise_std`` σ_px [px] (2D landmarks),
    ``acceleration_noise_std`` σ_a [m/s²] and ``angular_acceleration_noise_std`` σ_α [rad/s²] (the
    white accelerations of the motion model), ``velocity_noise_std`` σ_v [m/s] and
    ``angular_velocity_noise_std`` σ_ω [rad/s] (prior spread of the unknown initial velocities),
    ``alpha``, ``beta``, ``kappa`` (Merwe sigma points of the UKF, n = 12). α = 1 by default, not
    the landmark filters' 1e-3: at n = 12 it places the sigma points at ±√12 σ, where they sample
    the nonlinearity; as α → 0 the UKF tends to a central-difference EKF (docs/results/POSE.md).
    σ_a = 0.3 m/s² and σ_α = 1 rad/s² were chosen on held-out synthetic users 9–10 (30 fps, σ_m = 1
    mm, EKF; ``bench/reproduction/pose_study.py``), the best of σ_a ∈ {0.1, 0.3, 1}, σ_α ∈ {0.25,
    0.5, 1, 2, 4}.

    ``noise_scale`` fixed (the paper's constant R) | face_size (R from the face's measured size
    per frame, module docstring) with ``relative_noise_std`` k (2D, px per px of face radius) and
    ``depth_noise_per_m`` k_z (3D, the relative depth error per metre of depth, 1/m).
    """

    model: str = "rigid_head_3d"
    measurement_noise_std: float = 0.001
    pixel_noise_std: float = 1.0
    noise_scale: str = "fixed"
    relative_noise_std: float = 0.08
    depth_noise_per_m: float = 0.04
    acceleration_noise_std: float = 0.3
    angular_acceleration_noise_std: float = 1.0
    velocity_noise_std: float = 0.1
    angular_velocity_noise_std: float = 0.5
    alpha: float = 1.0
    beta: float = 2.0
    kappa: float = 0.0

    def __post_init__(self) -> None:
        require_choice("model", self.model, POSE_MODEL_NAMES)
        require_choice("noise_scale", self.noise_scale, NOISE_SCALES)
        require_finite(self, ("relative_noise_std", "depth_noise_per_m"))
        require_finite(
            self,
            (
                "measurement_noise_std",
                "pixel_noise_std",
                "acceleration_noise_std",
                "angular_acceleration_noise_std",
                "velocity_noise_std",
                "angular_velocity_noise_std",
            ),
            positive=True,
        )
        require_sigma_alpha(self.alpha)
        if not (
            np.isfinite(self.beta) and np.isfinite(self.kappa) and ERROR_STATE_DIM + self.kappa > 0
        ):
            raise ValueError(
                "beta and kappa must be finite with 12 + kappa > 0, "
                f"got {self.beta!r}, {self.kappa!r}"
            )

    def with_changes(self, **changes) -> "PoseFilterConfig":
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)


@dataclass(frozen=True)
class HeadState:
    """Nominal head state, each field with leading batch axes: position_m (..., 3), quat (..., 4),
    velocity_m_s (..., 3), angular_velocity_rad_s (..., 3)."""

    position_m: np.ndarray
    quat: np.ndarray
    velocity_m_s: np.ndarray
    angular_velocity_rad_s: np.ndarray

    @classmethod
    def at_rest(cls, rotation_quat: np.ndarray, position_m: np.ndarray) -> "HeadState":
        """A head at a pose with zero velocities."""
        position_m = np.asarray(position_m, dtype=float)
        zeros = np.zeros_like(position_m)
        return cls(position_m, quat_normalize(rotation_quat), zeros, zeros.copy())

    @cached_property
    def rotation(self) -> np.ndarray:
        """R(q), (..., 3, 3), computed once per state (a state is never changed in place: every
        operation returns a new one)."""
        return matrix_from_quat(self.quat)

    def boxplus(self, delta: np.ndarray) -> "HeadState":
        """x ⊞ δx = (T + δT, Exp(δθ) ⊗ q, v + δv, ω + δω) for δx (..., 12)."""
        return HeadState(
            self.position_m + delta[..., POSITION],
            quat_normalize(quat_multiply(exp_quat(delta[..., ROTATION]), self.quat)),
            self.velocity_m_s + delta[..., VELOCITY],
            self.angular_velocity_rad_s + delta[..., ANGULAR_VELOCITY],
        )

    def boxminus(self, other: "HeadState") -> np.ndarray:
        """x ⊟ y = (T_x − T_y, Log(q_x ⊗ q_y⁻¹), v_x − v_y, ω_x − ω_y), (..., 12)."""
        return np.concatenate(
            [
                self.position_m - other.position_m,
                log_quat(quat_multiply(self.quat, quat_conjugate(other.quat))),
                self.velocity_m_s - other.velocity_m_s,
                self.angular_velocity_rad_s - other.angular_velocity_rad_s,
            ],
            axis=-1,
        )

    def expand(self, axis: int = -2) -> "HeadState":
        """A new axis before each field's last one (e.g. to broadcast against sigma points)."""
        if axis == -2:
            return HeadState(*(f[..., None, :] for f in self.fields()))
        return HeadState(*(np.expand_dims(f, axis) for f in self.fields()))

    def fields(self) -> tuple[np.ndarray, ...]:
        return self.position_m, self.quat, self.velocity_m_s, self.angular_velocity_rad_s

    def where(self, mask: np.ndarray, other: "HeadState") -> "HeadState":
        """Fields of self where ``mask`` (batch shape) is true, else other's."""
        return HeadState(
            *(np.where(mask[..., None], a, b) for a, b in zip(self.fields(), other.fields()))
        )

    def to_vector(self) -> np.ndarray:
        """[T, φ, v, ω] with φ = Log(q): the 12-vector filterpy's UKF carries
        (``pose.filters``)."""
        return np.concatenate(
            [self.position_m, log_quat(self.quat), self.velocity_m_s, self.angular_velocity_rad_s],
            axis=-1,
        )

    @classmethod
    def from_vector(cls, x: np.ndarray) -> "HeadState":
        """Inverse of ``to_vector``: q = Exp(φ)."""
        x = np.asarray(x, dtype=float)
        return cls(
            x[..., POSITION],
            exp_quat(x[..., ROTATION]),
            x[..., VELOCITY],
            x[..., ANGULAR_VELOCITY],
        )


def camera_landmarks_m(
    rotation: np.ndarray, position_m: np.ndarray, face_model_m: np.ndarray
) -> np.ndarray:
    """p_i = R m_i + T for R (..., 3, 3), T (..., 3) and a face model (..., N, 3) → (..., N, 3).

    One face model (N, 3) for many rotations (a UKF's sigma points) goes through one matrix
    product (``tensordot``): the broadcast ``m @ Rᵀ`` runs a 3 × 3 product per rotation outside
    BLAS, 1.2 ms for 25 rotations of 478 points here."""
    if face_model_m.ndim == 2 and rotation.ndim > 2:
        rotated = np.swapaxes(np.tensordot(rotation, face_model_m, axes=([-1], [-1])), -1, -2)
        return rotated + position_m[..., None, :]
    return face_model_m @ np.swapaxes(rotation, -1, -2) + position_m[..., None, :]


def face_radius(z: np.ndarray, visible: np.ndarray) -> np.ndarray:
    """s = √(mean_i |z_i − z̄|²) over the visible rows of z (..., N, d), (...,); 0 with none."""
    count = np.maximum(visible.sum(axis=-1), 1)
    mean = np.where(visible[..., None], z, 0.0).sum(axis=-2) / count[..., None]
    centred = np.where(visible[..., None], z - mean[..., None, :], 0.0)
    return np.sqrt(np.sum(centred**2, axis=(-2, -1)) / count)


def pose_jacobian_3d(rotation: np.ndarray, face_model_m: np.ndarray) -> np.ndarray:
    """∂p_i/∂(δT, δθ) = [I, −[R m_i]×] under R = Exp(δθ) R̂, (..., N, 3, 6)."""
    rotated = face_model_m @ np.swapaxes(rotation, -1, -2)
    eye = np.broadcast_to(np.eye(3), rotated.shape + (3,))
    return np.concatenate([eye, -hat(rotated)], axis=-1)


def project(
    points_m: np.ndarray, focal_length_px: np.ndarray, principal_point_px: np.ndarray
) -> np.ndarray:
    """π(p) = (f_x p_x/p_z + c_x, f_y p_y/p_z + c_y), (..., 3) → (..., 2) px."""
    return points_m[..., :2] / points_m[..., 2:3] * focal_length_px + principal_point_px


def projection_jacobian(points_m: np.ndarray, focal_length_px: np.ndarray) -> np.ndarray:
    """J_π(p) = [[f_x/p_z, 0, −f_x p_x/p_z²], [0, f_y/p_z, −f_y p_y/p_z²]],
    (..., 3) → (..., 2, 3)."""
    inv_z = 1.0 / points_m[..., 2]
    J = np.zeros(points_m.shape[:-1] + (2, 3))
    for a in range(2):
        J[..., a, a] = focal_length_px[a] * inv_z
        J[..., a, 2] = -focal_length_px[a] * points_m[..., a] * inv_z**2
    return J


def projected_pose_jacobian(
    rotation: np.ndarray,
    position_m: np.ndarray,
    face_model_m: np.ndarray,
    focal_length_px: np.ndarray,
) -> np.ndarray:
    """∂π(p_i)/∂(δT, δθ) = J_π [I, −[R m_i]×] (..., N, 2, 6), row by row: a row a of J_π gives
    [a, a(−[R m_i]×)] = [a, (R m_i) × a], which avoids a 2×3·3×6 product per landmark."""
    rotated = face_model_m @ np.swapaxes(rotation, -1, -2)
    points = rotated + position_m[..., None, :]
    J_pi = projection_jacobian(points, focal_length_px)
    return np.concatenate([J_pi, cross(rotated[..., None, :], J_pi)], axis=-1)


class RigidHeadModel:
    """The constant-velocity rigid head (module docstring); subclasses define the measurement."""

    name = ""
    measurement_dim = 3
    #: Fewest visible landmarks from which one frame determines the pose.
    min_landmarks = 3

    def __init__(self, config: PoseFilterConfig, camera=None) -> None:
        self.config = config
        self.camera = camera

    # -- motion -------------------------------------------------------------------------------
    @staticmethod
    def propagate(state: HeadState, dt_s: float) -> HeadState:
        """f: T' = T + vΔt, q' = Exp(ωΔt) ⊗ q, v' = v, ω' = ω."""
        return HeadState(
            state.position_m + state.velocity_m_s * dt_s,
            quat_normalize(
                quat_multiply(exp_quat(state.angular_velocity_rad_s * dt_s), state.quat)
            ),
            state.velocity_m_s,
            state.angular_velocity_rad_s,
        )

    @staticmethod
    def transition_jacobian(state: HeadState, dt_s: float) -> np.ndarray:
        """F (..., 12, 12) of the error state (module docstring)."""
        phi = state.angular_velocity_rad_s * dt_s
        F = np.empty(phi.shape[:-1] + (12, 12))
        F[...] = _EYE12
        F[..., POSITION, VELOCITY] = dt_s * _EYE3
        rotation, jacobian = exp_and_left_jacobian(phi)
        F[..., ROTATION, ROTATION] = rotation
        F[..., ROTATION, ANGULAR_VELOCITY] = dt_s * jacobian
        return F

    def process_covariance(self, dt_s: float) -> np.ndarray:
        """Q (12, 12): white linear and angular accelerations (module docstring); read-only, kept
        for the last Δt (a stream's steps mostly repeat it)."""
        cached = getattr(self, "_process_covariance", None)
        if cached is not None and cached[0] == dt_s:
            return cached[1]
        Q = self._build_process_covariance(dt_s)
        Q.flags.writeable = False
        self._process_covariance = (dt_s, Q)
        return Q

    def _build_process_covariance(self, dt_s: float) -> np.ndarray:
        """Q = σ² G Gᵀ per block (module docstring) as (Δt⁴/4) A + (Δt³/2) B + Δt² C, with the
        constant A, B, C (the σ² on the (δT, δv) and (δθ, δω) pairs) built once: stamps in
        nanoseconds make Δt differ by a nanosecond from message to message, so the cache above
        misses often and this runs at the message rate."""
        bases = getattr(self, "_process_bases", None)
        if bases is None:
            c = self.config
            sigma2 = np.diag([c.acceleration_noise_std**2, c.angular_acceleration_noise_std**2])
            blocks = []
            for i, j in ((0, 0), (0, 1), (1, 1)):  # G Gᵀ entries: Δt⁴/4, Δt³/2, Δt²
                E = np.zeros((2, 2))
                E[i, j] = E[j, i] = 1.0
                blocks.append(np.kron(np.kron(E, sigma2), np.eye(3)))  # order (δT, δθ, δv, δω)
            bases = self._process_bases = tuple(blocks)
        A, B, C = bases
        return (dt_s**4 / 4.0) * A + (dt_s**3 / 2.0) * B + dt_s**2 * C

    def velocity_prior_variances(self) -> np.ndarray:
        """Diagonal prior (6,) of (δv, δω) at initialisation: σ_v², σ_ω²."""
        c = self.config
        return np.repeat([c.velocity_noise_std**2, c.angular_velocity_noise_std**2], 3)

    # -- measurement ----------------------------------------------------------------------------
    def measure(self, state: HeadState, face_model_m: np.ndarray) -> np.ndarray:
        """h(x), (..., N, measurement_dim)."""
        raise NotImplementedError

    @staticmethod
    def measure_3d(state: HeadState, face_model_m: np.ndarray) -> np.ndarray:
        """The landmarks p_i = R m_i + T (..., N, 3) m, whatever the measurement."""
        return camera_landmarks_m(state.rotation, state.position_m, face_model_m)

    @staticmethod
    def landmark_jacobian_3d(state: HeadState, face_model_m: np.ndarray) -> np.ndarray:
        """∂p_i/∂(δT, δθ) (..., N, 3, 6)."""
        return pose_jacobian_3d(state.rotation, face_model_m)

    def pose_jacobian(self, state: HeadState, face_model_m: np.ndarray) -> np.ndarray:
        """∂h_i/∂(δT, δθ), (..., N, measurement_dim, 6)."""
        raise NotImplementedError

    def measurement_jacobian(self, state: HeadState, face_model_m: np.ndarray) -> np.ndarray:
        """H = [∂h/∂(δT, δθ), 0] stacked over landmarks, (..., N·measurement_dim, 12)."""
        J = self.pose_jacobian(state, face_model_m)
        H = np.concatenate([J, np.zeros(J.shape[:-1] + (6,))], axis=-1)
        return H.reshape(H.shape[:-3] + (-1, ERROR_STATE_DIM))

    def measurement_variance(self) -> float:
        """r, the variance of one measured coordinate (m² or px²) under ``noise_scale`` fixed
        (the size-independent part under face_size)."""
        raise NotImplementedError

    def measurement_variances(self, z: np.ndarray) -> np.ndarray:
        """r (...,) per head for the frame z (..., N, d): ``measurement_variance`` (fixed), or
        with the face-size term (module docstring)."""
        r = self.measurement_variance()
        return np.full(z.shape[:-2], r) + self._size_variance(z)

    def _size_variance(self, z: np.ndarray) -> np.ndarray | float:
        """The face-size part of r (...,); 0 unless a model defines one."""
        return 0.0

    def common_scale_variance(self, z: np.ndarray) -> np.ndarray:
        """σ_ε² (...,) of the frame's common relative scale error (module docstring); 0 unless
        ``rigid_head_3d`` under face_size."""
        return np.zeros(z.shape[:-2])

    def landmark_weights(self, z: np.ndarray) -> np.ndarray:
        """w (..., N): 1/r for a visible landmark, 0 for an occluded one (W = w I per landmark),
        r of ``measurement_variances``."""
        visible = self.visible(z)
        return np.where(visible, 1.0 / self.measurement_variances(z)[..., None], 0.0)

    def information(
        self, state: HeadState, face_model_m: np.ndarray, z: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What a measurement z (..., N, d) tells about (δT, δθ) at ``state``, with y = z − h(x)
        (0 on occluded rows), J = ∂h/∂(δT, δθ) and W of ``landmark_weights``:
        Λ = Jᵀ W J (..., 6, 6),  b = Jᵀ W y (..., 6),  yᵀ W y (...,).
        This form: from the stacked J; ``RigidHead3DModel`` has a closed form."""
        w = self.landmark_weights(z)
        y = np.where(w[..., None] > 0, z - self.measure(state, face_model_m), 0.0)
        J = self.pose_jacobian(state, face_model_m)  # (..., N, d, 6)
        J = J.reshape(J.shape[:-3] + (-1, 6))
        wJt = np.swapaxes(J, -1, -2) * np.repeat(w, self.measurement_dim, axis=-1)[..., None, :]
        yWy = np.sum(w * np.sum(y * y, axis=-1), axis=-1)
        y = y.reshape(y.shape[:-2] + (-1,))
        return wJt @ J, (wJt @ y[..., None])[..., 0], yWy

    def visible(self, z: np.ndarray) -> np.ndarray:
        """Landmarks whose coordinates are all finite, (..., N)."""
        return np.all(np.isfinite(z), axis=-1)


class RigidHead3DModel(RigidHeadModel):
    """z_i = R m_i + T (m), R = σ_m² I."""

    name = "rigid_head_3d"
    measurement_dim = 3
    min_landmarks = 3

    def measure(self, state: HeadState, face_model_m: np.ndarray) -> np.ndarray:
        return camera_landmarks_m(state.rotation, state.position_m, face_model_m)

    def pose_jacobian(self, state: HeadState, face_model_m: np.ndarray) -> np.ndarray:
        return pose_jacobian_3d(state.rotation, face_model_m)

    def measurement_variance(self) -> float:
        return self.config.measurement_noise_std**2

    def common_scale_variance(self, z: np.ndarray) -> np.ndarray:
        """σ_ε² = (k_z Z̄)², Z̄ the mean depth of the visible points (module docstring)."""
        if self.config.noise_scale != "face_size":
            return np.zeros(z.shape[:-2])
        visible = self.visible(z)
        depth = np.where(visible, z[..., 2], 0.0).sum(axis=-1) / np.maximum(visible.sum(-1), 1)
        return (self.config.depth_noise_per_m * depth) ** 2

    def information(
        self, state: HeadState, face_model_m: np.ndarray, z: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``RigidHeadModel.information`` in closed form from weighted moments of a_i = R m_i
        (J_i = [I, −[a_i]×], so no (N·3) × 6 Jacobian is formed):
        Λ = [[s I, −[c]×], [[c]×, tr(M) I − M]],  b = (Σ w_i y_i, Σ w_i a_i × y_i),
        with s = Σ w_i, c = Σ w_i a_i, M = Σ w_i a_i a_iᵀ ([a]×ᵀ[a]× = |a|² I − a aᵀ).
        Under face_size the common scale term (module docstring) subtracts γ g gᵀ from Λ,
        γ g (uᵀWy) from b and γ (uᵀWy)² from yᵀWy, g = JᵀWu = (Σ w_i z_i, Σ w_i a_i × z_i)."""
        Lam, b, yWy = self._information(state, face_model_m, z)
        var = self.common_scale_variance(z)
        if not np.any(var > 0):
            return Lam, b, yWy
        w = self.landmark_weights(z)
        u = np.where(w[..., None] > 0, z, 0.0)
        a = face_model_m @ np.swapaxes(state.rotation, -1, -2)
        y = np.where(w[..., None] > 0, z - (a + state.position_m[..., None, :]), 0.0)
        wu = w[..., None] * u
        g = np.concatenate([wu.sum(axis=-2), cross(a, wu).sum(axis=-2)], axis=-1)
        uWu, uWy = np.sum(wu * u, axis=(-2, -1)), np.sum(wu * y, axis=(-2, -1))
        gamma = var / (1.0 + var * uWu)
        Lam = Lam - gamma[..., None, None] * g[..., :, None] * g[..., None, :]
        b = b - (gamma * uWy)[..., None] * g
        return Lam, b, yWy - gamma * uWy**2

    def _information(
        self, state: HeadState, face_model_m: np.ndarray, z: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Λ, b, yᵀWy of the diagonal W (``information``'s moments)."""
        w = self.landmark_weights(z)
        a = face_model_m @ np.swapaxes(state.rotation, -1, -2)
        y = np.where(w[..., None] > 0, z - (a + state.position_m[..., None, :]), 0.0)
        wa_t = np.swapaxes(a * w[..., None], -1, -2)  # (..., 3, N)
        M, C = wa_t @ a, wa_t @ y  # Σ w a aᵀ, Σ w a yᵀ
        c = np.sum(wa_t, axis=-1)
        Lam = np.zeros(w.shape[:-1] + (6, 6))
        Lam[..., :3, :3] = np.sum(w, axis=-1)[..., None, None] * _EYE3
        Lam[..., 3:, :3] = hat(c)
        Lam[..., :3, 3:] = -Lam[..., 3:, :3]
        Lam[..., 3:, 3:] = np.trace(M, axis1=-2, axis2=-1)[..., None, None] * _EYE3 - M
        b = np.empty(w.shape[:-1] + (6,))
        b[..., :3] = (w[..., None, :] @ y)[..., 0, :]
        b[..., 3] = C[..., 1, 2] - C[..., 2, 1]
        b[..., 4] = C[..., 2, 0] - C[..., 0, 2]
        b[..., 5] = C[..., 0, 1] - C[..., 1, 0]
        return Lam, b, np.sum(w * np.sum(y * y, axis=-1), axis=-1)


class RigidHead2DModel(RigidHeadModel):
    """z_i = π(R m_i + T) (px), R = σ_px² I; ``camera`` has ``focal_length`` and
    ``principal_point`` (px, shape (2,)), e.g. ``data.upna.CameraParameters``."""

    name = "rigid_head_2d"
    measurement_dim = 2
    min_landmarks = 4

    def __init__(self, config: PoseFilterConfig, camera=None) -> None:
        if camera is None:
            raise ValueError(
                "rigid_head_2d needs the camera intrinsics (focal_length, principal_point)"
            )
        super().__init__(config, camera)
        self.focal_length_px = np.asarray(camera.focal_length, dtype=float)
        self.principal_point_px = np.asarray(camera.principal_point, dtype=float)

    def measure(self, state: HeadState, face_model_m: np.ndarray) -> np.ndarray:
        points = camera_landmarks_m(state.rotation, state.position_m, face_model_m)
        return project(points, self.focal_length_px, self.principal_point_px)

    def pose_jacobian(self, state: HeadState, face_model_m: np.ndarray) -> np.ndarray:
        return projected_pose_jacobian(
            state.rotation, state.position_m, face_model_m, self.focal_length_px
        )

    def measurement_variance(self) -> float:
        return self.config.pixel_noise_std**2

    def _size_variance(self, z: np.ndarray) -> np.ndarray | float:
        """(k s)², s the RMS radius (px) of the visible landmarks about their centroid."""
        if self.config.noise_scale != "face_size":
            return 0.0
        return (self.config.relative_noise_std * face_radius(z, self.visible(z))) ** 2


_POSE_MODELS = {cls.name: cls for cls in (RigidHead3DModel, RigidHead2DModel)}


def make_pose_model(config: PoseFilterConfig, camera=None) -> RigidHeadModel:
    """The rigid-head model named by ``config.model``."""
    return _POSE_MODELS[config.model](config, camera)
