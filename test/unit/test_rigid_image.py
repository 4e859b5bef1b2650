"""core.filters.rigid_image: image coordinates as a rigid head plus slow per-landmark offsets."""

from __future__ import annotations

import numpy as np
import pytest
from numerics import EPS

from face_filter.core.filters.image_depth import ImageDepthConfig, ImageDepthFilter
from face_filter.core.filters.rigid_image import RIGID_DOF, RigidOffsetChannels, rigid_basis
from face_filter.core.tracker import LandmarkTracker

N, DT = 54, 1 / 30
SIGMA_IMAGE = 1.0e-3  # white noise of x/z, y/z: ≈ 0.5 px at a focal of 500 px


def face_shape(rng) -> np.ndarray:
    """54 points of a face-sized body (m, its own frame): ±8 cm across, ±3 cm of relief."""
    return rng.uniform(-1, 1, (N, 3)) * [0.08, 0.10, 0.03]


def rotation(yaw: float, pitch: float, roll: float) -> np.ndarray:
    cy, sy, cp, sp, cr, sr = (f(x) for x in (yaw, pitch, roll) for f in (np.cos, np.sin))
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rx = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    Rz = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1]])
    return Rz @ Rx @ Ry


def image(points: np.ndarray) -> np.ndarray:
    """(…, N, 3) -> the 2N coordinates a_0…a_{N−1}, b_0…b_{N−1}."""
    return np.concatenate([points[..., 0] / points[..., 2], points[..., 1] / points[..., 2]], -1)


def test_a_small_rigid_motion_moves_the_image_inside_the_span():
    rng = np.random.default_rng(1)
    X = face_shape(rng) + [0.05, -0.03, 0.6]
    eps = 1.0e-4  # rad and m: small enough that the motion's second order is eps² of it
    R = rotation(*rng.normal(0, eps, 3))
    moved = X @ R.T + rng.normal(0, eps, 3)
    delta = image(moved) - image(X)
    q, _ = np.linalg.qr(rigid_basis(image(X)[:N], image(X)[N:], 1 / X[:, 2]))
    off_span = delta - q @ (q.T @ delta)
    # first order in the span exactly; what is left is the second order, eps relative
    assert np.linalg.norm(off_span) <= 10 * eps * np.linalg.norm(delta)
    # a deformation (independent per landmark) lies in the span only by its share 6 / 2N
    deform = rng.normal(0, 1, 2 * N)
    share = np.sum((q.T @ deform) ** 2) / np.sum(deform**2)
    # χ²_6 / χ²_108: mean 6/108, sd ≈ √(2·6)/108 (the 102 others' spread is smaller): 4 sd
    assert share == pytest.approx(RIGID_DOF / (2 * N), abs=4 * np.sqrt(2 * RIGID_DOF) / (2 * N))


def test_one_step_equals_the_kalman_filter_of_the_full_state():
    """Started at p = m0, v = 0, P = diag(r, V) per coordinate, one predict + update equals the
    4N-state Kalman filter with Q = (q_r Π + q_d (I − Π)) ⊗ the CV block, R = r I."""
    rng = np.random.default_rng(2)
    X = face_shape(rng) + [0.0, 0.0, 0.6]
    m0, m1 = image(X), image(X) + rng.normal(0, SIGMA_IMAGE, 2 * N)
    r, V, qr, qd = SIGMA_IMAGE**2, 1e-2, 0.25, 1e-3
    inv_z = 1 / X[:, 2]
    channels = RigidOffsetChannels(2 * N)
    channels.start(np.ones(2 * N, bool), m0, r, V)
    channels.predict(DT, qr, qd)
    channels.update(m1, r, np.ones(2 * N, bool), inv_z)

    q, _ = np.linalg.qr(rigid_basis(m0[:N], m0[N:], inv_z))
    Pi = q @ q.T
    eye = np.eye(2 * N)
    Qs = qr * Pi + qd * (eye - Pi)
    F = np.block([[eye, DT * eye], [0 * eye, eye]])
    Q = np.block([[Qs * DT**3 / 3, Qs * DT**2 / 2], [Qs * DT**2 / 2, Qs * DT]])
    P = F @ np.diag(np.r_[np.full(2 * N, r), np.full(2 * N, V)]) @ F.T + Q
    H = np.hstack([eye, 0 * eye])
    S = H @ P @ H.T + r * eye
    gain = np.linalg.solve(S, H @ P).T
    x = np.r_[m0, np.zeros(2 * N)] + gain @ (m1 - m0)
    # the solve's rounding: κ(S) · 2N · eps of the state's size (S's condition is that of
    # P00 + r over r, a few units here)
    tol = np.linalg.cond(S) * 2 * N * EPS
    assert channels.p == pytest.approx(x[: 2 * N], abs=tol * np.abs(m0).max())
    assert channels.v == pytest.approx(x[2 * N :], abs=tol * np.abs(x[2 * N :]).max())
    P = P - gain @ H @ P
    assert channels.P00 == pytest.approx(np.diag(P)[: 2 * N], rel=tol)


def steady_position_variance(q: float, r: float, dt: float = DT) -> float:
    """The posterior position variance of a scalar constant-velocity Kalman filter (white
    acceleration q, measurement variance r) in steady state: its Riccati recursion iterated."""
    P = np.array([[r, 0.0], [0.0, r / dt**2]])
    F = np.array([[1, dt], [0, 1]])
    Q = q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    for _ in range(5000):
        P = F @ P @ F.T + Q
        k = P[:, 0] / (P[0, 0] + r)
        P = P - np.outer(k, P[0])
    return float(P[0, 0])


def head_with_offsets(seed: int = 4, T: int = 600):
    """A head turning (yaw ±20°, pitch ±10°) and moving 0.6 m away, whose 54 points also
    carry slow offsets (3 mm, 0.1-0.3 Hz, the face's own frame: an expression); measured with
    white noise SIGMA_IMAGE on x/z, y/z and 3 mm on the depth. (true points, offsets' image,
    measurements), the offsets' image = the true image less that of the head without them."""
    rng = np.random.default_rng(seed)
    shape = face_shape(rng)
    t = np.arange(T) * DT
    amp = rng.uniform(0.5, 1.0, (N, 3)) * 0.003
    freq = rng.uniform(0.1, 0.3, (N, 3))
    phase = rng.uniform(0, 2 * np.pi, (N, 3))
    offsets = amp * np.sin(2 * np.pi * freq * t[:, None, None] + phase)
    truth, rigid = np.empty((T, N, 3)), np.empty((T, N, 3))
    for k, tk in enumerate(t):
        R = rotation(0.35 * np.sin(2 * np.pi * tk / 4), 0.17 * np.sin(2 * np.pi * tk / 5), 0.0)
        centre = np.array(
            [0.05 * np.sin(tk), 0.03 * np.sin(0.7 * tk), 0.6 + 0.05 * np.sin(0.5 * tk)]
        )
        truth[k] = (shape + offsets[k]) @ R.T + centre
        rigid[k] = shape @ R.T + centre
    ab = image(truth) + rng.normal(0, SIGMA_IMAGE, (T, 2 * N))
    z = truth[..., 2] + rng.normal(0, 0.003, (T, N))
    measured = np.stack([ab[:, :N] * z, ab[:, N:] * z, z], axis=-1)
    return truth, image(truth) - image(rigid), measured


def filtered_image(model: str, measured: np.ndarray) -> np.ndarray:
    landmark_filter = ImageDepthFilter(ImageDepthConfig(image_model=model), N)
    tracker = LandmarkTracker(landmark_filter)
    out = np.empty((len(measured), 2 * N))
    for k, z in enumerate(measured):
        tracker.process(z, int(round(k * DT * 1e9)))
        out[k] = image(landmark_filter.positions)
    return out


def test_the_rigid_model_keeps_the_offsets_and_beats_the_per_landmark_filter():
    truth, offsets, measured = head_with_offsets()
    settle = slice(90, None)  # after the stream's noise estimate has settled (3 s)
    true_image = image(truth)[settle]
    err = {
        model: filtered_image(model, measured)[settle] - true_image
        for model in ("per_landmark", "rigid_offsets")
    }
    mse = {model: float(np.mean(e**2)) for model, e in err.items()}
    c = ImageDepthConfig()
    r = SIGMA_IMAGE**2
    P_rigid = steady_position_variance(c.image_acceleration_std**2, r)
    P_deform = steady_position_variance(c.deformation_acceleration_std**2, r)
    share = RIGID_DOF / (2 * N)
    # the noise the rigid model should take on top of the per-landmark filter: the part off
    # the 6-DoF span, averaged with σ_def instead of σ_ab; at least half of it must show (the
    # other half covers the offsets' tracking error and the sampling of 510 × 108 errors)
    gain = (1 - share) * (P_rigid - P_deform)
    assert mse["rigid_offsets"] <= mse["per_landmark"] - 0.5 * gain
    # the per-landmark filter is what its steady state says (the motion adds a little): a check
    # that the reference is a fair one, to 30 % (the stream's noise estimate, the motion)
    assert mse["per_landmark"] == pytest.approx(P_rigid, rel=0.3)
    # the offsets survive: what the rigid model makes of the deformation (its estimate less the
    # head without offsets) is the true offsets up to the filter's noise-limited error,
    # √(π P_rig + (1 − π) P_def), + 30 % (the offsets' tracking, the stream's estimate of r);
    # flattening them into the rigid shape would leave an error of their own size, 3 × that
    recovered = offsets[settle] + err["rigid_offsets"]
    bound = 1.3 * np.sqrt(share * P_rigid + (1 - share) * P_deform)
    assert bound < 0.5 * np.sqrt(np.mean(offsets[settle] ** 2))
    assert np.sqrt(np.mean((recovered - offsets[settle]) ** 2)) <= bound


def test_fewer_than_four_landmarks_are_corrected_as_rigid():
    channels = RigidOffsetChannels(2 * N)
    m = np.linspace(-0.1, 0.1, 2 * N)
    channels.start(np.ones(2 * N, bool), m, 1e-6, 1e-2)
    channels.predict(DT, 0.25, 1e-4)
    which = np.zeros(2 * N, bool)
    which[[0, 1, 2, N, N + 1, N + 2]] = True  # three landmarks seen
    y, S = channels.update(m + 1e-3, 1e-6, which, np.ones(N))
    assert np.isnan(y[~which]).all() and np.allclose(y[which], 1e-3)
    moved = channels.p - m
    assert np.all(moved[~which] == 0) and np.all(moved[which] > 0)
    assert np.all(np.isfinite(S))


def test_a_bad_image_model_is_named():
    with pytest.raises(ValueError, match="image_model must be one of per_landmark, rigid_offsets"):
        ImageDepthConfig(image_model="rigid")


def test_the_real_faces_profile_runs_the_rigid_model_and_a_user_value_wins():
    from face_filter.pipeline.landmarks import (
        landmark_params,
        landmark_settings,
        make_landmark_tracker,
    )
    from face_filter.pipeline.profiles import apply_profile

    table = landmark_params()
    values = apply_profile({"filter_type": "ukf"}, "real_faces", "landmarks", table)
    tracker = make_landmark_tracker(landmark_settings(values))
    assert isinstance(tracker.filter.image, RigidOffsetChannels)
    mine = {"filter_type": "ukf", "image_depth.image_model": "per_landmark"}
    tracker = make_landmark_tracker(
        landmark_settings(apply_profile(mine, "real_faces", "landmarks", table))
    )
    assert not isinstance(tracker.filter.image, RigidOffsetChannels)


def test_the_fixed_lag_smoother_runs_over_the_rigid_model():
    """With fixed_lag_frames the RTS runs per coordinate on the mixed marginals (module
    docstring of core.filters.rigid_image): it must answer, and smooth (less second-difference
    power than the causal filter on the same noisy head)."""
    _, _, measured = head_with_offsets(T=150)
    config = ImageDepthConfig(image_model="rigid_offsets")
    filters = {
        "causal": ImageDepthFilter(config, N),
        "lagged": ImageDepthFilter(config, N, lag_frames=1),
    }
    trackers = {name: LandmarkTracker(f) for name, f in filters.items()}
    out: dict[str, list] = {"causal": [], "lagged": []}
    for k, z in enumerate(measured):
        stamp = int(round(k * DT * 1e9))
        for name, f in filters.items():
            trackers[name].process(z, stamp)
            answer = f.positions if name == "causal" else (f.lagged() or (None,))[0]
            if answer is not None:
                out[name].append(image(answer))
    d2 = {n: np.diff(np.array(v[30:]), 2, axis=0) for n, v in out.items()}
    assert len(out["lagged"]) >= len(measured) - 1  # an answer for (nearly) every frame
    assert np.mean(d2["lagged"] ** 2) < np.mean(d2["causal"] ** 2)
