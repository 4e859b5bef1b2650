"""core.filters.still_moving: the still/moving IMM of a face's image coordinates follows the mode
the face is in, smooths like the still model while still and follows like the moving one while
moving."""

from __future__ import annotations

import numpy as np
import pytest

from face_filter.core.filters.constant_velocity import ConstantVelocityChannels
from face_filter.core.filters.still_moving import StillMovingChannels, _mixture

pytestmark = pytest.mark.unit

C, DT, R = 108, 1 / 30, 1.0e-6  # channels (54 points x 2), frame period, noise variance (1e-3)²
STILL_Q, MOVING_Q = 0.1**2, 2.0**2


def still_then_moving(seed: int = 5):
    """3 s still, then 3 s of a sideways sweep of the whole face (0.3 /s peak, 1 Hz): the truth
    (T, C) and its measurement with white noise of variance R."""
    rng = np.random.default_rng(seed)
    t = np.arange(180) * DT
    offsets = rng.normal(0.0, 0.05, C)
    sweep = np.where(t >= 3.0, 0.3 / (2 * np.pi) * (1 - np.cos(2 * np.pi * (t - 3.0))), 0.0)
    truth = offsets[None, :] + sweep[:, None]
    return truth, truth + rng.normal(0.0, np.sqrt(R), truth.shape)


def run(channels, measured):
    estimates, moving = np.empty_like(measured), np.full(len(measured), np.nan)
    channels.start(np.ones(C, dtype=bool), measured[0], R, 4 * R / DT**2)
    estimates[0] = channels.p
    for k in range(1, len(measured)):
        channels.predict(DT, STILL_Q)
        channels.update(measured[k], R, np.ones(C, dtype=bool))
        estimates[k] = channels.p
        moving[k] = getattr(channels, "moving_probability", np.nan)
    return estimates, moving


def rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(a**2)))


def test_the_mode_follows_the_face_and_each_part_is_as_good_as_its_own_model():
    truth, measured = still_then_moving()
    imm, moving = run(StillMovingChannels(C, STILL_Q, MOVING_Q, 1.0, 20.0), measured)
    still_only, _ = run(ConstantVelocityChannels(C), measured)

    class Moving(ConstantVelocityChannels):
        def predict(self, dt, q):
            super().predict(dt, MOVING_Q)

    moving_only, _ = run(Moving(C), measured)
    still, sweep = slice(30, 90), slice(105, 180)  # settled, and past the first swing's onset
    assert np.median(moving[still]) < 0.1
    assert np.max(moving[sweep]) > 0.9  # the moving mode is the accelerating one
    # still: jitter (second differences) near the still model's, far below the moving model's
    d2 = {
        name: rms(np.diff(est[still], 2, axis=0))
        for name, est in (("imm", imm), ("still", still_only), ("moving", moving_only))
    }
    assert d2["imm"] < 1.5 * d2["still"] < d2["moving"]
    # moving: error near the moving model's, far below the lagging still model's
    err = {
        name: rms(est[sweep] - truth[sweep])
        for name, est in (("imm", imm), ("still", still_only), ("moving", moving_only))
    }
    assert err["imm"] < 1.5 * err["moving"] < err["still"]


def test_a_mixture_of_one_state_is_that_state_and_the_spread_adds_to_the_variance():
    rng = np.random.default_rng(1)
    state = tuple(rng.normal(size=4)) + (abs(rng.normal(size=4)),)
    state = (state[0], state[1], abs(state[2]) + 1, state[3] * 0.1, state[4])
    same = _mixture([state, state], np.array([0.3, 0.7]))
    for got, want in zip(same, state):
        np.testing.assert_allclose(got, want, rtol=4 * np.finfo(float).eps)
    # two states 2d apart with weights ½: the mean between them, the variance + d²
    other = (state[0] + 2.0, *state[1:])
    mixed = _mixture([state, other], np.array([0.5, 0.5]))
    np.testing.assert_allclose(mixed[0], state[0] + 1.0, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(mixed[2], state[2] + 1.0, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(
    "args",
    [
        (C, 0.0, 1.0, 1.0, 1.0),
        (C, 1.0, 1.0, 1.0, 1.0),
        (C, 0.1, 1.0, 0.0, 1.0),
        (C, 0.1, 1.0, 1.0, 0.5),
    ],
)
def test_bad_settings_are_refused(args):
    with pytest.raises(ValueError):
        StillMovingChannels(*args)


def test_the_face_depth_takes_the_process_noise_of_the_image_s_mode():
    from face_filter.core.filters.image_depth import ImageDepthConfig, ImageDepthFilter

    config = ImageDepthConfig(
        image_acceleration_std=0.1,
        moving_acceleration_std=1.0,
        depth_acceleration_std=0.2,
        moving_depth_acceleration_std=0.7,
    )
    face = ImageDepthFilter(config, 54)
    for mu_moving, want in (
        (0.0, 0.2**2),
        (1.0, 0.7**2),
        (0.25, 0.2**2 + 0.25 * (0.7**2 - 0.2**2)),
    ):
        face.image.mu = np.array([1.0 - mu_moving, mu_moving])
        assert face._depth_q() == pytest.approx(want, rel=4 * np.finfo(float).eps)
    # without the IMM (one image model) the depth keeps σ_Z whatever the moving value
    single = ImageDepthFilter(ImageDepthConfig(moving_depth_acceleration_std=0.7), 54)
    assert single._depth_q() == 0.2**2


def test_a_live_change_reaches_the_imm_and_a_one_model_filter_ignores_the_moving_depth():
    from face_filter.core.filters.image_depth import ImageDepthConfig, ImageDepthFilter

    config = ImageDepthConfig(image_acceleration_std=0.1, moving_acceleration_std=1.0)
    face = ImageDepthFilter(config, 54)
    face.set_config(config.with_changes(image_acceleration_std=0.2, mode_dwell_s=0.5))
    assert face.image.q == (0.2**2, 1.0**2) and face.image.dwell_s == 0.5
    # one constant-velocity model: a live moving depth value changes nothing
    single = ImageDepthFilter(ImageDepthConfig(), 54)
    single.set_config(ImageDepthConfig(moving_depth_acceleration_std=0.7))
    assert single._depth_q() == ImageDepthConfig().depth_acceleration_std ** 2


def test_a_point_at_zero_depth_does_not_poison_the_modes():
    from face_filter.core.filters.image_depth import ImageDepthConfig, ImageDepthFilter

    rng = np.random.default_rng(1)
    n = 54
    base = np.c_[rng.uniform(-0.08, 0.08, (n, 2)), 0.6 + rng.uniform(-0.03, 0.03, n)]
    face = ImageDepthFilter(ImageDepthConfig(moving_acceleration_std=3.0), n)
    for k in range(90):
        z = base + rng.normal(0.0, 1e-3, (n, 3))
        if k == 30:
            z[0] = [0.01, 0.01, 1e-12]  # x/z, y/z of 1e10: no model's likelihood is a number
        if k:
            face.predict(1 / 30)
        face.update(z)
    assert np.isfinite(face.image.mu).all()
    assert np.isfinite(face.positions).all()


@pytest.mark.parametrize(
    "values, named",
    [
        (
            {
                "image_depth.image_model": "rigid_offsets",
                "image_depth.moving_acceleration_std": 2.0,
            },
            "'image_depth.moving_acceleration_std' = 2.0",
        ),
        ({"image_depth.moving_acceleration_std": 0.3}, "'image_depth.moving_acceleration_std'"),
        ({"image_depth.moving_depth_acceleration_std": 0.7}, "moving_depth_acceleration_std"),
        ({"image_depth.lead_s": 0.02, "fixed_lag_frames": 1}, "'image_depth.lead_s' = 0.02"),
    ],
)
def test_combinations_that_cannot_run_are_one_line_naming_the_parameter(values, named):
    from face_filter.pipeline.landmarks import landmark_settings
    from face_filter.pipeline.parameters import SettingsError

    base = {"coordinates": "image_depth", "image_depth.image_acceleration_std": 0.5}
    with pytest.raises(SettingsError, match=named.replace(".", r"\.")):
        landmark_settings({**base, **values}, "ukf")


def test_a_live_change_that_breaks_the_imm_is_refused_not_raised():
    from face_filter.pipeline.landmarks import landmark_settings
    from face_filter.pipeline.parameters import SettingsError

    values = {"coordinates": "image_depth", "image_depth.moving_acceleration_std": 2.0}
    settings = landmark_settings({**values, "image_depth.image_acceleration_std": 0.1}, "ukf")
    with pytest.raises(SettingsError):
        settings.changed({"image_depth.image_acceleration_std": 3.0})
