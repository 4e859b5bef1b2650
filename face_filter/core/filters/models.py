"""Per-landmark motion and measurement models: f, h, F, H, Q, R (SI units: m, s).

The paper's state stacks N landmarks, x = [x_1, y_1, z_1, ..., x_N, y_N, z_N]^T. Every model here
acts on each landmark independently with the same small block (F_b, Q_b, H_b, R_b), so the full
matrices are block diagonal, F = I_N ⊗ F_b and so on. The fast filters work on the blocks; the
filterpy reference filters work on the full 3N (or 6N) state built from them by `block_diag`.

Models
------
``static`` (paper, Example 1)
    x_{k+1} = x_k + w_k,  w_k ~ N(0, σ_w² I_3);  z_k = x_k + n_k,  n_k ~ N(0, σ_m² I_3).
``random_walk`` (paper, Example 2)
    x_{k+1} = x_k + v_k Δt + w_k,  v_k ~ N(0, σ_v² I_3):  Q = (σ_v² Δt² + σ_w²) I_3,  R = σ_m² I_3.
``constant_velocity``
    state [p, v] per landmark; p_{k+1} = p_k + v_k Δt, v_{k+1} = v_k, driven by white acceleration
    a ~ N(0, σ_a²) held over a step (the discrete white-noise acceleration model):
    Q = σ_a² [[Δt⁴/4, Δt³/2], [Δt³/2, Δt²]] ⊗ I_3 + diag(σ_w² I_3, 0). The initial velocity is 0
    with standard deviation σ_v.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from face_filter.core.config_checks import require_choice, require_finite, require_sigma_alpha

MODEL_NAMES = ("static", "random_walk", "constant_velocity")
MEASUREMENT_DIM = 3  # one landmark measures (x, y, z)


@dataclass(frozen=True)
class FilterConfig:
    """Everything a landmark filter needs, in SI units (metres, seconds); frozen and validated.

    The fields mirror the filter node's parameters (docs/ARCHITECTURE.md).

    Parameters
    ----------
    model : {"static", "random_walk", "constant_velocity"}
        The per-landmark motion model (module docstring).
    measurement_noise_std : float
        σ_m [m]: R = σ_m² I_3 per landmark.
    process_noise_std : float
        σ_w [m]: the position's white process noise per step.
    velocity_noise_std : float
        σ_v [m/s]: random_walk's velocity noise (Q = σ_v² Δt² + σ_w²); constant_velocity's
        initial velocity standard deviation.
    acceleration_noise_std : float
        σ_a [m/s²]: constant_velocity's white acceleration.
    initial_covariance : float
        p0 [m²]: P0 = p0 I on the position.
    alpha, beta, kappa : float
        Merwe scaled sigma-point parameters (UKF): 0 < α ≤ 1, λ = α²(n + κ) − n.
    sqrt_floor : float
        ε [m²]: the UKF takes √((n+λ)(P + εI)), which keeps the square root defined when the
        update drives P to 0 (the deterministic case, R = 0).

    Raises
    ------
    ValueError
        For an unknown model, a negative or non-finite value, α outside (0, 1], or
        σ_m = σ_w = 0 (Q = R = 0 makes S singular after the first update).

    Examples
    --------
    >>> config = FilterConfig(model="constant_velocity", measurement_noise_std=0.002)
    >>> config.acceleration_noise_std
    1.0
    >>> config.with_changes(alpha=0.5).alpha
    0.5
    >>> FilterConfig(model="spline")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: model must be one of ...
    """

    model: str = "random_walk"
    measurement_noise_std: float = 0.001
    process_noise_std: float = 0.0005
    velocity_noise_std: float = 0.05
    acceleration_noise_std: float = 1.0
    initial_covariance: float = 1.0e-6
    alpha: float = 1.0e-3
    beta: float = 2.0
    kappa: float = 0.0
    sqrt_floor: float = 1.0e-15

    def __post_init__(self) -> None:
        require_choice("model", self.model, MODEL_NAMES)
        require_finite(
            self,
            (
                "measurement_noise_std",
                "process_noise_std",
                "velocity_noise_std",
                "acceleration_noise_std",
                "initial_covariance",
                "sqrt_floor",
                "beta",
            ),
        )
        require_sigma_alpha(self.alpha)
        if not np.isfinite(self.kappa):
            raise ValueError(f"kappa must be finite, got {self.kappa!r}")
        if self.measurement_noise_std == 0.0 and self.process_noise_std == 0.0:
            raise ValueError(
                "measurement_noise_std and process_noise_std cannot both be 0: with Q = R = 0 "
                "the first update sets P = 0 and the next S = H P Hᵀ + R = 0 is singular"
            )

    def with_changes(self, **changes: float | str) -> "FilterConfig":
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)


class LandmarkModel:
    """A linear, axis-separable per-landmark model.

    Each landmark's x, y and z evolve independently under the same per-axis block: an axis state
    of dimension m (position, or position and velocity) with transition F_a(Δt), process noise
    Q_a(Δt), scalar measurement variance r = σ_m² of h_a(s) = s_0, and prior P0_a. The landmark
    block of the paper's state, ordered [x, y, z] (then [v_x, v_y, v_z]), is F_b = F_a ⊗ I_3,
    Q_b = Q_a ⊗ I_3, P0_b = P0_a ⊗ I_3, H_b = [I_3, 0], R_b = r I_3.
    """

    name: str = ""
    axis_dim: int = 1

    def __init__(self, config: FilterConfig) -> None:
        self.config = config

    @property
    def state_dim(self) -> int:
        """d = 3m, the per-landmark state dimension."""
        return MEASUREMENT_DIM * self.axis_dim

    # -- per-axis blocks (the fast filters) ---------------------------------------------------
    def axis_transition(self, dt_s: float) -> np.ndarray:
        """F_a(Δt), shape (m, m)."""
        return np.eye(self.axis_dim)

    def axis_process_covariance(self, dt_s: float) -> np.ndarray:
        """Q_a(Δt), shape (m, m)."""
        raise NotImplementedError

    def measurement_variance(self) -> float:
        """r = σ_m², m²."""
        return self.config.measurement_noise_std**2

    def axis_initial_covariance(self) -> np.ndarray:
        """P0_a, shape (m, m): p0 on the position."""
        return np.diag([self.config.initial_covariance] + [0.0] * (self.axis_dim - 1))

    # -- per-landmark blocks (the full-state reference filters) ---------------------------------
    def transition_matrix(self, dt_s: float) -> np.ndarray:
        """F_b = F_a ⊗ I_3, shape (d, d)."""
        return np.kron(self.axis_transition(dt_s), np.eye(MEASUREMENT_DIM))

    def process_covariance(self, dt_s: float) -> np.ndarray:
        """Q_b = Q_a ⊗ I_3, shape (d, d)."""
        return np.kron(self.axis_process_covariance(dt_s), np.eye(MEASUREMENT_DIM))

    def initial_covariance(self) -> np.ndarray:
        """P0_b = P0_a ⊗ I_3, shape (d, d)."""
        return np.kron(self.axis_initial_covariance(), np.eye(MEASUREMENT_DIM))

    def initial_state(self, z: np.ndarray) -> np.ndarray:
        """x0 from a measurement z (..., 3): the position, zero for any other state."""
        x0 = np.zeros(z.shape[:-1] + (self.state_dim,))
        x0[..., :MEASUREMENT_DIM] = z
        return x0

    def f(self, x: np.ndarray, dt_s: float) -> np.ndarray:
        """f(x) = F_b x for stacked landmark states x (..., d)."""
        return x @ self.transition_matrix(dt_s).T


class StaticModel(LandmarkModel):
    """Example 1: f(x) = x, h(x) = x, Q_a = σ_w²."""

    name = "static"

    def axis_process_covariance(self, dt_s: float) -> np.ndarray:
        return np.array([[self.config.process_noise_std**2]])


class RandomWalkModel(LandmarkModel):
    """Example 2: x_{k+1} = x_k + v_k Δt + w_k, Q_a = σ_v² Δt² + σ_w²."""

    name = "random_walk"

    def axis_process_covariance(self, dt_s: float) -> np.ndarray:
        c = self.config
        return np.array([[c.velocity_noise_std**2 * dt_s**2 + c.process_noise_std**2]])


class ConstantVelocityModel(LandmarkModel):
    """Axis state [p, v]; F_a = [[1, Δt], [0, 1]]; white-acceleration Q_a (module doc);
    P0_a = diag(p0, σ_v²)."""

    name = "constant_velocity"
    axis_dim = 2

    def axis_transition(self, dt_s: float) -> np.ndarray:
        return np.array([[1.0, dt_s], [0.0, 1.0]])

    def axis_process_covariance(self, dt_s: float) -> np.ndarray:
        c = self.config
        Q = c.acceleration_noise_std**2 * np.array(
            [[dt_s**4 / 4.0, dt_s**3 / 2.0], [dt_s**3 / 2.0, dt_s**2]]
        )
        Q[0, 0] += c.process_noise_std**2
        return Q

    def axis_initial_covariance(self) -> np.ndarray:
        c = self.config
        return np.diag([c.initial_covariance, c.velocity_noise_std**2])


_MODELS = {cls.name: cls for cls in (StaticModel, RandomWalkModel, ConstantVelocityModel)}


def make_model(config: FilterConfig) -> LandmarkModel:
    """The per-landmark model named by ``config.model``."""
    return _MODELS[config.model](config)
