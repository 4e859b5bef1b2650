"""A vectorised One Euro filter (Casiez, Roussel & Vogel, CHI 2012) on every landmark coordinate.

Per coordinate, with Δt the time since that landmark's last update (s):

    α(f_c) = 1 / (1 + τ/Δt),  τ = 1/(2π f_c)                  (a first-order low-pass at f_c Hz)
    ẋ_k = s (z_k − x̂_{k−1}) / Δt                              (s: 1, or 1/face size, below)
    ê_k = ê_{k−1} + α(d_cutoff_hz) (ẋ_k − ê_{k−1})            (ê_0 = 0)
    f_c = min_cutoff_hz + beta · |ê_k|
    x̂_k = x̂_{k−1} + α(f_c) (z_k − x̂_{k−1})                   (x̂_0 = z_0)

as the authors' reference code (PyPI ``OneEuroFilter``, the test oracle): the derivative is taken
against the previous *filtered* value. Units: ẋ in m/s, so ``beta`` is in Hz per (m/s). With
``scale_by_face_size`` (MediaPipe's ``OneEuroFilter`` value_scale, with object_scale the mean of
the landmark cloud's x and y extents), ẋ is in face sizes per second and ``beta`` in Hz per
(face size/s), so one tuning fits near and far faces. (MediaPipe differentiates against the
previous *raw* value; this follows the paper.) A frame whose visible landmarks have no extent
(a single one visible: size 0) keeps the last valid face size; before any, s = 0 (ẋ = 0).
Dividing by that 0 made every landmark NaN for good after one such frame.

It is not a Kalman filter: ``position_variances`` is NaN and ``update`` returns NaN NIS. An
occluded landmark (NaN) keeps its value and derivative; its next Δt spans the gap.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from face_filter.core.filters.base import LandmarkFilterAPI, visible_landmarks


@dataclass(frozen=True)
class OneEuroConfig:
    """min_cutoff_hz, beta (Hz per unit of ẋ), d_cutoff_hz, scale_by_face_size (module
    docstring)."""

    min_cutoff_hz: float = 1.0
    beta: float = 0.0
    d_cutoff_hz: float = 1.0
    scale_by_face_size: bool = False

    def __post_init__(self) -> None:
        if not (self.min_cutoff_hz > 0 and self.d_cutoff_hz > 0 and self.beta >= 0):
            raise ValueError("need min_cutoff_hz > 0, d_cutoff_hz > 0, beta >= 0")

    def with_changes(self, **changes) -> "OneEuroConfig":
        return replace(self, **changes)


def smoothing_factor(cutoff_hz: np.ndarray, dt_s: np.ndarray) -> np.ndarray:
    """α = 1/(1 + τ/Δt), τ = 1/(2π f_c)."""
    return 1.0 / (1.0 + 1.0 / (2.0 * np.pi * cutoff_hz * dt_s))


def face_size_m(z: np.ndarray) -> np.ndarray:
    """MediaPipe's object scale: the mean of the visible cloud's x and y extents, (...) m."""
    xy = z[..., :2]
    finite = np.isfinite(xy)
    extent = np.where(finite, xy, -np.inf).max(axis=-2) - np.where(finite, xy, np.inf).min(axis=-2)
    return np.mean(np.where(np.isfinite(extent), extent, np.nan), axis=-1)


class OneEuroLandmarks(LandmarkFilterAPI):
    """The One Euro filter behind the ``LandmarkFilterAPI`` (module docstring)."""

    kind = "one_euro"
    sqrt_fallbacks = 0  # no matrix square roots: the filter API's counter, always 0

    def __init__(
        self, config: OneEuroConfig, n_landmarks: int, batch_shape: tuple[int, ...] = ()
    ) -> None:
        self.config = config
        self.n_landmarks = int(n_landmarks)
        self.batch_shape = tuple(batch_shape)
        self.reset()

    def set_config(self, config: OneEuroConfig) -> None:
        self.config = config

    def reset(self) -> None:
        shape = self.batch_shape + (self.n_landmarks,)
        self.initialized = np.zeros(shape, dtype=bool)
        self.value = np.zeros(shape + (3,))
        self.rate = np.zeros(shape + (3,))
        self.elapsed_s = np.zeros(shape)
        self.face_size_m = np.full(self.batch_shape, np.nan)

    def initialize(self, z: np.ndarray, mask: np.ndarray | None = None) -> None:
        self.reset()
        self.update(z, mask)

    def predict(self, dt_s: float) -> None:
        """Only time passes: Δt accumulates for every landmark."""
        self.elapsed_s += dt_s

    def update(self, z: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """One One Euro step on the visible landmarks; new ones start at x̂ = z, ê = 0."""
        z = np.asarray(z, dtype=float)
        visible = visible_landmarks(z, mask)
        step = visible & self.initialized
        new = visible & ~self.initialized
        if self.config.scale_by_face_size:
            size = face_size_m(z)
            self.face_size_m = np.where(np.isfinite(size) & (size > 0), size, self.face_size_m)
        if step.any():
            self._step(z, step)
        self.value = np.where(new[..., None], z, self.value)
        self.rate = np.where(new[..., None], 0.0, self.rate)
        self.initialized |= new
        self.elapsed_s = np.where(visible, 0.0, self.elapsed_s)
        return np.full(visible.shape, np.nan)

    def _step(self, z: np.ndarray, step: np.ndarray) -> None:
        c = self.config
        dt = np.where(step, self.elapsed_s, 1.0)[..., None]
        if c.scale_by_face_size:
            known = np.isfinite(self.face_size_m)
            scale = np.where(known, 1.0 / np.where(known, self.face_size_m, 1.0), 0.0)[
                ..., None, None
            ]
        else:
            scale = 1.0
        error = np.where(step[..., None], z - self.value, 0.0)
        rate = self.rate + smoothing_factor(c.d_cutoff_hz, dt) * (scale * error / dt - self.rate)
        alpha = smoothing_factor(c.min_cutoff_hz + c.beta * np.abs(rate), dt)
        self.rate = np.where(step[..., None], rate, self.rate)
        self.value = np.where(step[..., None], self.value + alpha * error, self.value)

    @property
    def positions(self) -> np.ndarray:
        return np.where(self.initialized[..., None], self.value, np.nan)

    @property
    def position_variances(self) -> np.ndarray:
        return np.full(self.value.shape, np.nan)

    @property
    def x(self) -> np.ndarray:
        return self.positions

    @property
    def P(self) -> np.ndarray:
        return np.full(self.value.shape + (3,), np.nan)
