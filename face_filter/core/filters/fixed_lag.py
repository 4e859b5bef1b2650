"""Fixed-lag Rauch–Tung–Striebel smoothing of constant-velocity channels (L frames behind).

A causal filter answers frame t with x_t|t. A fixed-lag smoother waits L frames and answers frame
t − L with x_{t−L}|t, the RTS recursion run back over the last L steps of the filter's own
filtered (x_k, P_k) and predicted (x⁻_{k+1}, P⁻_{k+1}) states:

    C_k = P_k Fᵀ (P⁻_{k+1})⁻¹,  x^s_k = x_k + C_k (x^s_{k+1} − x⁻_{k+1}),
    P^s_k = P_k + C_k (P^s_{k+1} − P⁻_{k+1}) C_kᵀ,   k = t−1 … t−L,  x^s_t = x_t.

The answer is published L frames after the measurement it answers (a delay of L frame periods,
which a latency budget must count); L = 0 is the filter. Here for
:class:`face_filter.core.filters.image_depth.ConstantVelocityChannels` (2 × 2 blocks in closed
form), so
that the node, the bench and ``annotate`` share one recursion: :class:`FixedLagChannels` keeps
the window and :func:`rts_window` runs it.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ChannelState:
    """(p, v, P00, P01, P11) of C channels at one step (arrays (C,)), and the Δt that led to it."""

    p: np.ndarray
    v: np.ndarray
    P00: np.ndarray
    P01: np.ndarray
    P11: np.ndarray
    dt: float = 0.0

    @classmethod
    def of(cls, channels, dt: float = 0.0) -> ChannelState:
        c = channels
        return cls(c.p.copy(), c.v.copy(), c.P00.copy(), c.P01.copy(), c.P11.copy(), dt)


def rts_window(filtered: list[ChannelState], predicted: list[ChannelState]) -> ChannelState:
    """The smoothed state of ``filtered[0]`` given the window: ``filtered[k]`` the posterior at
    step k, ``predicted[k]`` the prior of step k + 1 (its ``dt`` the step), len(predicted) =
    len(filtered) − 1 (module docstring's recursion, 2 × 2 closed form)."""
    s = filtered[-1]
    p, v, S00, S01, S11 = s.p, s.v, s.P00, s.P01, s.P11
    for f, q in zip(reversed(filtered[:-1]), reversed(predicted)):
        dt = q.dt
        # P_k Fᵀ, F = [[1, dt], [0, 1]]
        A00, A01 = f.P00 + dt * f.P01, f.P01
        A10, A11 = f.P01 + dt * f.P11, f.P11
        det = q.P00 * q.P11 - q.P01**2
        det = np.where(det > 0, det, np.inf)  # a singular prior: no correction
        i00, i01, i11 = q.P11 / det, -q.P01 / det, q.P00 / det
        C00, C01 = A00 * i00 + A01 * i01, A00 * i01 + A01 * i11
        C10, C11 = A10 * i00 + A11 * i01, A10 * i01 + A11 * i11
        dp, dv = p - q.p, v - q.v
        p, v = f.p + C00 * dp + C01 * dv, f.v + C10 * dp + C11 * dv
        D00, D01, D11 = S00 - q.P00, S01 - q.P01, S11 - q.P11
        # C D Cᵀ, D symmetric
        E00, E01 = C00 * D00 + C01 * D01, C00 * D01 + C01 * D11
        E10, E11 = C10 * D00 + C11 * D01, C10 * D01 + C11 * D11
        S00 = f.P00 + E00 * C00 + E01 * C01
        S01 = f.P01 + E00 * C10 + E01 * C11
        S11 = f.P11 + E10 * C10 + E11 * C11
    return ChannelState(p, v, S00, S01, S11)


class FixedLagChannels:
    """The window of one set of channels: :meth:`predicted` after each predict, :meth:`filtered`
    after each update; :meth:`smoothed` the state L steps back (None until L steps exist)."""

    def __init__(self, lag: int) -> None:
        if lag < 0:
            raise ValueError(f"lag must be >= 0 frames, got {lag}")
        self.lag = int(lag)
        self.filtered_states: deque[ChannelState] = deque(maxlen=self.lag + 1)
        self.predicted_states: deque[ChannelState] = deque(maxlen=max(self.lag, 1))

    def reset(self) -> None:
        self.filtered_states.clear()
        self.predicted_states.clear()

    def predicted(self, channels, dt: float) -> None:
        if self.lag:
            self.predicted_states.append(ChannelState.of(channels, dt))

    def filtered(self, channels) -> None:
        self.filtered_states.append(ChannelState.of(channels))

    def smoothed(self) -> ChannelState | None:
        if len(self.filtered_states) < self.lag + 1:
            return None
        if self.lag == 0:
            return self.filtered_states[-1]
        return rts_window(list(self.filtered_states), list(self.predicted_states))
