"""The robust filter features: gating, Huber, adaptive R/Q, the hybrid, One Euro, RTS."""

import numerics
import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from OneEuroFilter import OneEuroFilter
from scipy.stats import chi2

from face_filter.core.filters import CorrectableFilter, LandmarkFilterAPI, make_filter
from face_filter.core.filters.hybrid import EKF_MODE, UKF_MODE, HybridFilter
from face_filter.core.filters.models import FilterConfig
from face_filter.core.filters.one_euro import OneEuroConfig, OneEuroLandmarks
from face_filter.core.filters.smoother import rts_smooth
from face_filter.core.robust.robust_filter import (
    RobustFilter,
    RobustOptions,
    chi2_3_ppf,
    sigmas_to_probability,
)

DT_S = 1.0 / 30.0


def noisy_walk(seed, n_frames=60, n_landmarks=6, batch=(), std_m=1e-3):
    rng = np.random.default_rng(seed)
    shape = batch + (n_frames, n_landmarks, 3)
    truth = 0.6 + np.cumsum(rng.normal(scale=3e-4, size=shape), axis=-3)
    return truth, truth + rng.normal(scale=std_m, size=shape)


def run(filt, z):
    filt.initialize(z[..., 0, :, :])
    out = [filt.positions]
    for k in range(1, z.shape[-3]):
        filt.predict(DT_S)
        filt.update(z[..., k, :, :])
        out.append(filt.positions)
    return np.stack(out, axis=-3)


def test_chi2_threshold_and_sigma_conversion():
    for p in (0.5, 0.95, 0.997, 0.9999):
        assert chi2_3_ppf(p) == pytest.approx(chi2.ppf(p, 3), rel=1e-9)
    assert sigmas_to_probability(3.0) == pytest.approx(
        chi2.cdf(9.0, 3), rel=1e-12
    )  # 0.971, not 0.997


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_all_options_off_is_the_inner_filter_exactly(kind):
    _, z = noisy_walk(0)
    plain = run(make_filter(kind, FilterConfig(), 6), z)
    wrapped = run(RobustFilter(make_filter(kind, FilterConfig(), 6), RobustOptions()), z)
    np.testing.assert_array_equal(plain, wrapped)


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_r_scale_fast_equals_reference(kind):
    _, z = noisy_walk(1, n_frames=15, n_landmarks=4)
    scale = np.linspace(0.5, 4.0, 4)
    out = []
    for impl in ("fast", "reference"):
        f = make_filter(kind, FilterConfig(model="constant_velocity"), 4, impl)
        f.initialize(z[0])
        for zk in z[1:]:
            f.predict(DT_S)
            f.update(zk, r_scale=scale)
        out.append(f.positions)
    np.testing.assert_allclose(out[0], out[1], rtol=1e-9)


def primed_gate(p=0.997, reacquire=3):
    f = RobustFilter(
        make_filter("ekf", FilterConfig(), 2),
        RobustOptions(gate_probability=p, reacquire_frames=reacquire),
    )
    f.initialize(np.full((2, 3), 0.6))
    f.predict(DT_S)
    return f


@pytest.mark.parametrize(
    "n_landmarks, spiked, gated",
    [
        (10, 2, True),  # 2 of 10 fail: at most gate_max_fraction 0.2, outliers: rejected
        (10, 3, False),  # 3 of 10: a manoeuvre the model cannot follow: the frame is not gated
        (2, 1, True),  # one landmark is never a manoeuvre, whatever the fraction
        (2, 2, False),
    ],
)
def test_gate_leaves_a_frame_ungated_when_more_than_max_fraction_fail(n_landmarks, spiked, gated):
    f = RobustFilter(
        make_filter("ekf", FilterConfig(), n_landmarks), RobustOptions(gate_probability=0.9999)
    )
    assert f.options.gate_max_fraction == 0.2
    f.initialize(np.full((n_landmarks, 3), 0.6))
    f.predict(DT_S)
    z = np.full((n_landmarks, 3), 0.6)
    z[:spiked] += 0.02  # 20 mm per axis: far outside the gate
    f.update(z)
    assert list(f.last_gated) == [gated] * spiked + [False] * (n_landmarks - spiked)
    moved = f.positions[:spiked, 0] > 0.6 + 1e-3
    assert list(moved) == [not gated] * spiked


def test_gate_rejects_beyond_the_chi2_threshold_only():
    f = primed_gate()
    S = f.position_variances[0, 0] + 1e-6
    d = np.sqrt(chi2_3_ppf(0.997) * S / 3.0)  # per axis, just inside / outside
    z = np.array([[0.6 + 0.999 * d] * 3, [0.6 + 1.001 * d] * 3])
    before = f.positions.copy()
    f.update(z)
    assert list(f.last_gated) == [False, True]
    assert f.positions[0, 0] > before[0, 0]
    np.testing.assert_array_equal(f.positions[1], before[1])  # rejected: the prediction


def test_gate_reacquires_after_consecutive_rejections():
    f = primed_gate(reacquire=3)
    jumped = np.array([[0.6] * 3, [0.65] * 3])  # landmark 1 really moved 5 cm
    gated = []
    for _ in range(5):
        f.update(jumped)
        gated.append(bool(f.last_gated[1]))
        f.predict(DT_S)
    assert gated[:4] == [True, True, True, False]  # the 4th is accepted again


def test_huber_downweights_a_spike_less_than_a_gate():
    z = np.array([[0.6] * 3, [0.62] * 3])  # landmark 1: a 20 mm spike per axis
    moves = {}
    for name, options in {
        "plain": RobustOptions(),
        "huber": RobustOptions(huber_k=1.5),
        "gate": RobustOptions(gate_probability=0.997),
    }.items():
        f = RobustFilter(make_filter("ekf", FilterConfig(), 2), options)
        f.initialize(np.full((2, 3), 0.6))
        f.predict(DT_S)
        f.update(z)
        moves[name] = f.positions[1, 0] - 0.6
    assert moves["plain"] > moves["huber"] > moves["gate"] == 0.0
    f = RobustFilter(make_filter("ekf", FilterConfig(), 2), RobustOptions(huber_k=1.5))
    f.initialize(np.full((2, 3), 0.6))
    f.predict(DT_S)
    g = make_filter("ekf", FilterConfig(), 2)
    g.initialize(np.full((2, 3), 0.6))
    g.predict(DT_S)
    small = np.full((2, 3), 0.6005)  # 0.5 σ: weight 1, the plain update
    f.update(small)
    g.update(small)
    np.testing.assert_array_equal(f.positions, g.positions)


def test_adaptive_r_learns_the_true_noise():
    rng = np.random.default_rng(4)
    z = 0.6 + 3e-3 * rng.standard_normal((400, 8, 3))  # static scene, σ = 3 mm; filter says 1 mm
    f = RobustFilter(
        make_filter("ekf", FilterConfig(model="static", process_noise_std=1e-5), 8),
        RobustOptions(adaptive_forgetting=0.02),
    )
    run(f, z)
    r_hat = f._adaptive_r_scale(None, 1e-6) * 1e-6
    assert np.sqrt(np.median(r_hat)) == pytest.approx(3e-3, rel=0.15)


def test_adaptive_r_ignores_a_landmark_returning_from_occlusion():
    """A 1 m outlier on the first frame after an occlusion (the gate lets that update through)
    leaves R-hat alone (it jumped to 2.0e4 r before the fix) and the landmark follows the data
    again."""
    truth, z = noisy_walk(6, n_frames=80, n_landmarks=4)
    z[40, 1] = np.nan
    z[41, 1] += 1.0
    f = RobustFilter(
        make_filter("ekf", FilterConfig(model="static", process_noise_std=1e-4), 4),
        RobustOptions(gate_probability=0.9999, adaptive_forgetting=0.02),
    )
    f.initialize(z[0])
    for k in range(1, 80):
        f.predict(DT_S)
        f.update(z[k])
        if k == 41:
            scale = f._adaptive_r_scale(None, 1e-6)
            assert scale[1] < 10.0 and scale[1] == pytest.approx(scale[0], rel=1.0)
    assert np.abs(f.positions - truth[-1]).max() < 3e-3


def test_hybrid_switches_with_hysteresis():
    h = HybridFilter(FilterConfig(), 4, switch_to_ekf_nis=2.0, switch_to_ukf_nis=1.3)
    h.initialize(np.full((4, 3), 0.6))
    modes = []
    for nu in (1.0, 3.0, 1.6, 1.6, 1.0, 1.6, 3.0):  # target ν̄ of each frame's prior
        h.predict(DT_S)
        S = h.position_variances + 1e-6
        z = h.positions + np.sqrt(nu * S)  # y² / S = ν per axis
        h.update(z)
        modes.append(int(h.mode))
    assert modes == [UKF_MODE, EKF_MODE, EKF_MODE, EKF_MODE, UKF_MODE, UKF_MODE, EKF_MODE]
    assert h.switches == 3


def test_hybrid_equals_the_ekf_on_linear_models():
    _, z = noisy_walk(5, batch=(3,))
    np.testing.assert_allclose(
        run(HybridFilter(FilterConfig(), 6, (3,)), z),
        run(make_filter("ekf", FilterConfig(), 6, "fast", (3,)), z),
        rtol=1e-9,
    )


@pytest.mark.parametrize(
    "options",
    [
        RobustOptions(gate_probability=0.9999),
        RobustOptions(huber_k=1.5),
        RobustOptions(adaptive_forgetting=0.02),
    ],
    ids=["gate", "huber", "adaptive"],
)
def test_robust_hybrid_equals_the_robust_ekf(options):
    """RobustFilter around the hybrid (the node's filter_type hybrid with gating.* / robust.* /
    adaptive.*): its r_scale, restart and covariance-scaling hooks act like the EKF's."""
    truth, z = noisy_walk(3, n_frames=80, batch=(2,))
    z[..., 20, 2, :] += 0.02  # a 20 mm spike per face
    z[..., 30:34, 4, :] += 0.05  # a jump the gate restarts from
    config = FilterConfig(model="constant_velocity", acceleration_noise_std=0.25)
    hybrid = RobustFilter(HybridFilter(config, 6, (2,)), options)
    ekf = RobustFilter(make_filter("ekf", config, 6, "fast", (2,)), options)
    out_hybrid, out_ekf = run(hybrid, z), run(ekf, z)
    # the UKF step = the EKF step to its cancellation (numerics.ukf_relative_rounding) of the
    # update, which is at most the 50 mm jump: an absolute bound, not one relative to 0.6 m
    update_m = 0.05
    atol = numerics.ukf_relative_rounding(config.alpha) * update_m
    np.testing.assert_allclose(out_hybrid, out_ekf, rtol=0, atol=atol)
    assert hybrid.gated_total == ekf.gated_total and hybrid.restarted_total == ekf.restarted_total
    plain = run(make_filter("ekf", config, 6, "fast", (2,)), z)
    assert not np.allclose(out_ekf, plain, rtol=0, atol=1e-6)  # the option did something
    if options.gate_probability:
        # per face: the spike (1), the jump's first 3 frames then a restart, its end likewise (3 +
        # 3)
        assert (ekf.gated_total, ekf.restarted_total) == (2 * 7, 2 * 2)
        assert np.abs(out_hybrid[..., 20, 2, :] - truth[..., 20, 2, :]).max() < 3e-3


def test_hybrid_counters_survive_reset():
    h = HybridFilter(FilterConfig(), 4, (3,))
    _, z = noisy_walk(4, n_frames=6, n_landmarks=4, batch=(3,))
    run(h, z)
    assert (h.steps, h.ukf_steps) == (15, 15)  # 5 updates x 3 faces, consistent: UKF
    h.initialize(z[:, 0])
    assert (h.steps, h.ukf_steps, h.switches) == (15, 15, 0)
    with pytest.raises(ValueError, match="hysteresis"):
        h.set_thresholds(1.0, 1.3)


def test_one_euro_matches_the_reference_package():
    rng = np.random.default_rng(6)
    _, z = noisy_walk(6, n_frames=80, n_landmarks=3, std_m=2e-3)
    z[30:40, 1] = np.nan  # an occlusion: Δt spans the gap
    stamps = 1.0 + np.cumsum(np.r_[0.0, DT_S * rng.uniform(0.7, 1.3, 79)])
    config = OneEuroConfig(min_cutoff_hz=0.8, beta=40.0, d_cutoff_hz=1.5)
    ours = OneEuroLandmarks(config, 3)
    ours.initialize(z[0])
    got = [ours.positions]
    for k in range(1, 80):
        ours.predict(stamps[k] - stamps[k - 1])
        ours.update(z[k])
        got.append(ours.positions)
    got = np.stack(got)
    for j in range(3):
        for a in range(3):
            oracle = OneEuroFilter(30.0, mincutoff=0.8, beta=40.0, dcutoff=1.5)
            last = np.nan
            for k in range(80):
                if np.isfinite(z[k, j, a]):
                    last = oracle(z[k, j, a], stamps[k])
                assert got[k, j, a] == pytest.approx(last, rel=1e-12, abs=1e-15)


def test_one_euro_keeps_the_last_face_size_when_one_landmark_is_visible():
    """A rigid square of side 0.05 m (face size 0.05): scaled with beta equals unscaled with
    beta / 0.05, also through frames where only landmark 0 is visible (face size 0 there, which
    used to turn every landmark NaN for good)."""
    square = np.array([[0.0, 0.0, 0.5], [0.05, 0.0, 0.5], [0.0, 0.05, 0.5], [0.05, 0.05, 0.5]])
    scaled = OneEuroLandmarks(OneEuroConfig(0.5, 60.0, 1.0, scale_by_face_size=True), 4)
    plain = OneEuroLandmarks(OneEuroConfig(0.5, 60.0 / 0.05, 1.0), 4)
    rng = np.random.default_rng(5)
    for k in range(30):
        z = square + [0.002 * k, 0.001 * k, 0.0] + rng.normal(scale=1e-3, size=(4, 3)) * [0, 0, 1]
        z[1:] = z[1:] if k % 7 else np.nan
        for f in (scaled, plain):
            if k == 0:
                f.initialize(square)
            else:
                f.predict(DT_S)
                f.update(z)
    assert np.isfinite(scaled.positions).all()
    np.testing.assert_allclose(scaled.positions, plain.positions, rtol=1e-12)


def test_one_euro_face_size_scaling_is_scale_free():
    _, z = noisy_walk(7, n_landmarks=5)
    config = OneEuroConfig(beta=0.5, scale_by_face_size=True)
    small, large = run(OneEuroLandmarks(config, 5), z), run(OneEuroLandmarks(config, 5), 2.0 * z)
    np.testing.assert_allclose(2.0 * small, large, rtol=1e-12)


@pytest.mark.parametrize("model", ["random_walk", "constant_velocity"])
def test_rts_equals_filterpy(model):
    config = FilterConfig(model=model)
    _, z = noisy_walk(8, n_frames=40, n_landmarks=3)
    dt = np.full(39, DT_S)
    smoothed, var = rts_smooth(make_filter("ekf", config, 3), z, dt)
    m = make_filter("ekf", config, 3).model
    kf = KalmanFilter(dim_x=3 * m.state_dim, dim_z=9)
    blocks = lambda A: np.kron(np.eye(3), A)  # noqa: E731
    kf.x = np.concatenate([m.initial_state(zj) for zj in z[0]])
    kf.P = blocks(m.initial_covariance())
    kf.H = blocks(np.eye(m.state_dim)[:3])
    kf.R = 1e-6 * np.eye(9)
    Fs, Qs = [blocks(m.transition_matrix(DT_S))] * 39, [blocks(m.process_covariance(DT_S))] * 39
    xs, Ps = [kf.x.copy()], [kf.P.copy()]
    for k in range(1, 40):
        kf.predict(F=Fs[k - 1], Q=Qs[k - 1])
        kf.update(z[k].ravel())
        xs.append(kf.x.copy())
        Ps.append(kf.P.copy())
    xs_s, Ps_s, _, _ = kf.rts_smoother(
        np.array(xs), np.array(Ps), Fs=[Fs[0]] + Fs, Qs=[Qs[0]] + Qs
    )
    d = m.state_dim
    ref = xs_s.reshape(40, 3, d)[..., :3]
    np.testing.assert_allclose(smoothed, ref, rtol=1e-10)
    ref_var = np.array([[np.diag(P)[j * d : j * d + 3] for j in range(3)] for P in Ps_s])
    np.testing.assert_allclose(var, ref_var, rtol=1e-8)


def test_gate_lets_a_landmark_returning_from_occlusion_through():
    f = primed_gate()
    f.update(np.array([[0.6] * 3, [np.nan] * 3]))  # landmark 1 hidden
    f.predict(DT_S)
    prior = f.positions[1, 0]
    f.update(np.array([[0.6] * 3, [0.63] * 3]))  # back, 3 cm from its prediction
    assert not f.last_gated[1] and f.positions[1, 0] > prior
    f.predict(DT_S)
    f.update(np.array([[0.6] * 3, [0.70] * 3]))  # a spike the next frame is gated
    assert f.last_gated[1]


def _protocol_members(protocol) -> set[str]:
    return {
        name
        for cls in protocol.__mro__
        if cls.__module__ == protocol.__module__
        for name in (*vars(cls).get("__annotations__", {}), *vars(cls))
        if not name.startswith("_")
    }


@pytest.mark.parametrize("model", ["random_walk", "constant_velocity"])
def test_every_filter_implements_the_protocols_itself(model):
    """Each member of ``LandmarkFilterAPI`` (``CorrectableFilter`` for the fast filters and the
    hybrid) is defined by the class or its instance, not inherited from the protocol (whose
    bodies are empty: an inherited one would silently return None)."""
    config = FilterConfig(model=model)
    fast = make_filter("ukf", config, 4)
    hybrid = HybridFilter(config, 4)
    robust = RobustFilter(make_filter("ekf", config, 4), RobustOptions(gate_probability=0.99))
    one_euro = OneEuroLandmarks(OneEuroConfig(), 4)
    for filt, protocol in (
        (fast, CorrectableFilter),
        (hybrid, CorrectableFilter),
        (robust, LandmarkFilterAPI),
        (robust.inner, CorrectableFilter),
        (one_euro, LandmarkFilterAPI),
    ):
        assert isinstance(filt, protocol)
        for name in _protocol_members(protocol):
            owner = next(
                (c for c in type(filt).__mro__ if name in vars(c)),
                None if name not in vars(filt) else type(filt),
            )
            assert owner is not None and owner not in protocol.__mro__, (filt, name)
    assert not isinstance(make_filter("ekf", config, 4, "reference"), CorrectableFilter)
