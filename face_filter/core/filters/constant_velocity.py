"""Independent constant-velocity Kalman filters of scalar channels, in closed form.

Each channel c holds [p, v] with F = [[1, Δt], [0, 1]], white acceleration of spectral density
σ² (Q = σ² [[Δt³/3, Δt²/2], [Δt²/2, Δt]]) and H = [1, 0]; the 2 × 2 algebra is written out, so C
channels cost a few array operations. The image-depth filter's groups (image coordinates, depth,
relief), the still/moving IMM and the fixed-lag window are built on it.
"""

from __future__ import annotations

import numpy as np


class ConstantVelocityChannels:
    """C independent constant-velocity Kalman filters of scalars, [p, v] each, in closed form:
    F = [[1, Δt], [0, 1]], Q = σ² [[Δt³/3, Δt²/2], [Δt²/2, Δt]] (white acceleration of spectral
    density σ²), H = [1, 0]. Arrays: p, v, P00, P01, P11 of shape (C,)."""

    def __init__(self, channels: int) -> None:
        self.p = np.zeros(channels)
        self.v = np.zeros(channels)
        self.P00 = np.zeros(channels)
        self.P01 = np.zeros(channels)
        self.P11 = np.zeros(channels)
        self.started = np.zeros(channels, dtype=bool)

    def start(self, which: np.ndarray, m: np.ndarray, r: float, velocity_var: float) -> None:
        """p = m, v = 0, P = diag(r, velocity_var) for the channels ``which``."""
        self.p = np.where(which, m, self.p)
        self.v = np.where(which, 0.0, self.v)
        self.P00 = np.where(which, r, self.P00)
        self.P01 = np.where(which, 0.0, self.P01)
        self.P11 = np.where(which, velocity_var, self.P11)
        self.started |= which

    def predict(self, dt: float, q: float) -> None:
        self.p = self.p + dt * self.v
        P00 = self.P00 + 2 * dt * self.P01 + dt * dt * self.P11 + q * dt**3 / 3
        P01 = self.P01 + dt * self.P11 + q * dt * dt / 2
        self.P00, self.P01, self.P11 = P00, P01, self.P11 + q * dt

    def update(self, m: np.ndarray, r: float, which: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Correct the channels ``which`` with m (variance r); (innovation, its variance S)."""
        which = which & self.started
        S = self.P00 + r
        y = np.where(which, np.where(which, m, 0.0) - self.p, 0.0)
        k0 = np.where(which, self.P00 / S, 0.0)
        k1 = np.where(which, self.P01 / S, 0.0)
        self.p = self.p + k0 * y
        self.v = self.v + k1 * y
        P00, P01, P11 = self.P00, self.P01, self.P11
        self.P00 = P00 - k0 * P00
        self.P01 = P01 - k0 * P01
        self.P11 = P11 - k1 * P01
        return np.where(which, y, np.nan), S
