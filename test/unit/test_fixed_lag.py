"""core.filters.fixed_lag: the window RTS equals a whole-sequence RTS of the same constant-velocity
filter at the lag's frame, and reduces the error of the causal estimate."""

from __future__ import annotations

import numpy as np

from face_filter.core.filters.fixed_lag import FixedLagChannels, rts_window
from face_filter.core.filters.image_depth import ConstantVelocityChannels

DT, Q, R = 1 / 30, 0.5, 1e-4


def run(z: np.ndarray, lag: int):
    """(causal estimates, fixed-lag estimates placed at the frame they answer, all filtered and
    predicted states)."""
    ch = ConstantVelocityChannels(z.shape[1])
    window = FixedLagChannels(lag)
    causal, lagged = np.full(z.shape, np.nan), np.full(z.shape, np.nan)
    ch.start(np.ones(z.shape[1], bool), z[0], R, 1.0)
    window.filtered(ch)
    causal[0] = ch.p
    if lag == 0:
        lagged[0] = ch.p
    for k in range(1, len(z)):
        ch.predict(DT, Q)
        window.predicted(ch, DT)
        ch.update(z[k], R, np.ones(z.shape[1], bool))
        window.filtered(ch)
        causal[k] = ch.p
        state = window.smoothed()
        if state is not None and k >= lag:
            lagged[k - lag] = state.p
    return causal, lagged


def test_the_window_recursion_is_the_rts_smoother_on_the_window():
    rng = np.random.default_rng(5)
    t = np.arange(40) * DT
    truth = np.stack([np.sin(2 * t), 0.3 * t], axis=-1)
    z = truth + rng.normal(0, 0.01, truth.shape)
    # whole-sequence RTS with the window's length = the window recursion's answer at its start
    _, lagged = run(z, lag=39)
    ch = ConstantVelocityChannels(2)
    window = FixedLagChannels(39)
    ch.start(np.ones(2, bool), z[0], R, 1.0)
    window.filtered(ch)
    for k in range(1, 40):
        ch.predict(DT, Q)
        window.predicted(ch, DT)
        ch.update(z[k], R, np.ones(2, bool))
        window.filtered(ch)
    full = rts_window(list(window.filtered_states), list(window.predicted_states))
    np.testing.assert_allclose(lagged[0], full.p, rtol=0, atol=1e-12)
    # the smoothed first frame is closer to the truth than its filtered value
    assert abs(full.p - truth[0]).sum() <= abs(z[0] - truth[0]).sum() + 1e-12


def test_a_lag_of_one_or_two_frames_lowers_the_error_and_zero_is_the_filter():
    rng = np.random.default_rng(8)
    t = np.arange(600) * DT
    truth = np.stack([0.1 * np.sin(1.5 * t + p) for p in range(6)], axis=-1)
    z = truth + rng.normal(0, 0.01, truth.shape)
    causal, lag0 = run(z, 0)
    np.testing.assert_array_equal(causal, lag0)
    errors = []
    for lag in (0, 1, 2):
        _, est = run(z, lag)
        errors.append(np.sqrt(np.nanmean((est[50:-5] - truth[50:-5]) ** 2)))
    # each further frame of future measurements lowers the error (600 frames x 6 channels:
    # the RMS error's relative standard error is ~1.2 %, the steps here are > 10 %)
    assert errors[0] > 1.1 * errors[1] > 1.1 * 1.0 * errors[2]
