"""A still/moving interacting-multiple-model (IMM) filter of a face's image coordinates.

A face in front of a camera is mostly still (or drifting steadily) or mostly turning and
nodding, and all of its landmarks are so together. One constant-velocity model has to choose: a
small white acceleration σ² smooths a still face but lags a manoeuvring one, a large one follows
the manoeuvre but passes the detector's jitter. (Both modes are constant velocity: "still" is the
mode without acceleration, which a steady drift shares; "moving" is the accelerating one.)
This filter runs both on every channel (the 2N image coordinates of one face), with ONE mode
probability μ = (μ_still, μ_moving) for the whole face, as the IMM of Blom & Bar-Shalom (1988):

1. mixing, with the Markov matrix Π (stay probability π = exp(−Δt/τ), τ the mean dwell time):
   c_j = Σ_i Π_ij μ_i,  μ_i|j = Π_ij μ_i / c_j,
   x⁰_j = Σ_i μ_i|j x_i,  P⁰_j = Σ_i μ_i|j (P_i + (x_i − x⁰_j)(x_i − x⁰_j)ᵀ)  (per channel);
2. each model predicts from its mixed state with its own σ_j² (``ConstantVelocityChannels``);
3. each updates with the same measurement; its likelihood is pooled over the face's channels,
   ln Λ_j = −½ Σ_c (y_jc² / S_jc + ln S_jc), divided by ``pooling`` (the channels' noise is
   correlated across landmarks, so C channels carry fewer than C independent looks; 1 = none);
4. μ_j ∝ c_j Λ_j; the published state is the moment-matched mixture
   x = Σ_j μ_j x_j,  P = Σ_j μ_j (P_j + (x_j − x)(x_j − x)ᵀ).

It has :class:`~face_filter.core.filters.image_depth.ConstantVelocityChannels`'s interface
(``p``, ``v``, ``P00``, ``P01``, ``P11``: the mixture; ``start``, ``predict``, ``update``), so the
image-depth filter and its fixed-lag window use it unchanged (the window smooths the mixture's
moments, an approximation of the IMM smoother).
"""

from __future__ import annotations

import numpy as np

from face_filter.core.filters.constant_velocity import ConstantVelocityChannels

MIN_PROBABILITY = 1.0e-6  # a mode never dies: it must be able to come back


class StillMovingChannels:
    """The IMM of the module docstring over ``channels`` constant-velocity channels of one face:
    ``still_q``, ``moving_q`` the two white-acceleration spectral densities σ² (units² / s³),
    ``dwell_s`` τ, ``pooling`` the likelihood's divisor."""

    def __init__(
        self, channels: int, still_q: float, moving_q: float, dwell_s: float, pooling: float
    ) -> None:
        if not 0 < still_q < moving_q:
            raise ValueError(f"need 0 < still_q < moving_q, got {still_q}, {moving_q}")
        if not dwell_s > 0 or not pooling >= 1:
            raise ValueError(f"need dwell_s > 0 and pooling >= 1, got {dwell_s}, {pooling}")
        self.q = (float(still_q), float(moving_q))
        self.dwell_s = float(dwell_s)
        self.pooling = float(pooling)
        self.models = (ConstantVelocityChannels(channels), ConstantVelocityChannels(channels))
        self.mu = np.array([0.5, 0.5])
        self._mixed_prior = np.array([0.5, 0.5])  # c_j of the last mixing
        self._publish()

    @property
    def started(self) -> np.ndarray:
        """The channels started (both models start together)."""
        return self.models[0].started

    @property
    def moving_probability(self) -> float:
        return float(self.mu[1])

    def start(self, which: np.ndarray, m: np.ndarray, r: float, velocity_var: float) -> None:
        for model in self.models:
            model.start(which, m, r, velocity_var)
        self._publish()

    def predict(self, dt: float, q: float | None = None) -> None:
        """Mix (step 1) and predict each model with its own σ² (step 2); ``q`` is ignored (the
        two models carry theirs), kept for ``ConstantVelocityChannels``'s signature."""
        stay = np.exp(-dt / self.dwell_s)
        transition = np.array([[stay, 1 - stay], [1 - stay, stay]])
        c = self.mu @ transition
        weights = transition * self.mu[:, None] / c[None, :]  # μ_i|j, rows i, columns j
        states = [_moments(model) for model in self.models]
        mixed = [_mixture(states, weights[:, j]) for j in range(2)]
        for model, state, q_j in zip(self.models, mixed, self.q):
            model.p, model.v, model.P00, model.P01, model.P11 = state
            model.predict(dt, q_j)
        self._mixed_prior = c
        self._publish()

    def update(self, m: np.ndarray, r: float, which: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Update both models (step 3) and the mode probabilities (step 4); returns the
        mixture's prior innovation and its variance, as ``ConstantVelocityChannels.update``."""
        which = which & self.started
        y_mix = np.where(which, np.where(which, m, 0.0) - self.p, np.nan)
        s_mix = self.P00 + r
        log_likelihood = np.zeros(2)
        for j, model in enumerate(self.models):
            y, s = model.update(m, r, which)
            used = which & np.isfinite(y)
            log_likelihood[j] = -0.5 * np.sum(y[used] ** 2 / s[used] + np.log(s[used]))
        log_post = np.log(self._mixed_prior) + log_likelihood / self.pooling
        if which.any() and np.isfinite(log_post).all():
            post = np.exp(log_post - log_post.max())
            self.mu = np.clip(post / post.sum(), MIN_PROBABILITY, 1 - MIN_PROBABILITY)
        # else (no channel, or a measurement so far out that neither model's likelihood is a
        # number, e.g. a point at z ≈ 0 in image coordinates): the modes keep their mixed prior
        else:
            self.mu = np.clip(self._mixed_prior, MIN_PROBABILITY, 1 - MIN_PROBABILITY)
        self._publish()
        return y_mix, s_mix

    def _publish(self) -> None:
        """p, v, P00, P01, P11 = the moment-matched mixture (step 4)."""
        states = [_moments(model) for model in self.models]
        self.p, self.v, self.P00, self.P01, self.P11 = _mixture(states, self.mu)


def _moments(model: ConstantVelocityChannels) -> tuple[np.ndarray, ...]:
    return model.p, model.v, model.P00, model.P01, model.P11


def _mixture(states, weights) -> tuple[np.ndarray, ...]:
    """Σ_i w_i x_i and Σ_i w_i (P_i + d_i d_iᵀ), d_i = x_i − x̄, per channel in closed form."""
    p = sum(w * s[0] for w, s in zip(weights, states))
    v = sum(w * s[1] for w, s in zip(weights, states))
    P00 = sum(w * (s[2] + (s[0] - p) ** 2) for w, s in zip(weights, states))
    P01 = sum(w * (s[3] + (s[0] - p) * (s[1] - v)) for w, s in zip(weights, states))
    P11 = sum(w * (s[4] + (s[1] - v) ** 2) for w, s in zip(weights, states))
    return p, v, P00, P01, P11
