"""The fast per-landmark filters equal filterpy's full-state reference filters (≤ 1e-9
relative)."""

import numpy as np
import pytest

from face_filter.core.filters import (
    BatchedEKF,
    BatchedUKF,
    VelocityAxisEKF,
    VelocityAxisUKF,
    make_filter,
)
from face_filter.core.filters.models import MODEL_NAMES, FilterConfig

N_LANDMARKS = 8  # the reference UKF costs O(n³) a step; 8 landmarks keep n = 24 or 48
N_STEPS = 40
DT_S = 1.0 / 30.0


def random_sequence(seed: int, occlusion_rate: float = 0.1) -> np.ndarray:
    """A wandering cloud of landmarks around 0.6 m, 1 mm noise, some landmarks occluded (NaN)."""
    rng = np.random.default_rng(seed)
    truth = 0.6 + np.cumsum(rng.normal(scale=5e-4, size=(N_STEPS, N_LANDMARKS, 3)), axis=0)
    z = truth + rng.normal(scale=1e-3, size=truth.shape)
    z[rng.random((N_STEPS, N_LANDMARKS)) < occlusion_rate] = np.nan
    z[0, 0] = np.nan  # one landmark unseen at start: initialised later, on first sight
    return z


def run(filt, z: np.ndarray) -> list[np.ndarray]:
    filt.initialize(z[0])
    nis = []
    for zk in z[1:]:
        filt.predict(DT_S)
        nis.append(filt.update(zk))
    return nis


def relative_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.nanmax(np.abs(a - b)) / np.nanmax(np.abs(b)))


@pytest.mark.parametrize("model", MODEL_NAMES)
@pytest.mark.parametrize("kind", ["ekf", "ukf"])
@pytest.mark.parametrize("alpha", [1e-3, 1.0])
def test_fast_equals_reference(model, kind, alpha):
    config = FilterConfig(model=model, alpha=alpha)
    z = random_sequence(seed=100 * MODEL_NAMES.index(model) + (kind == "ukf"))
    fast = make_filter(kind, config, N_LANDMARKS, "fast")
    reference = make_filter(kind, config, N_LANDMARKS, "reference")
    nis_fast, nis_ref = run(fast, z), run(reference, z)
    assert np.array_equal(fast.initialized, reference.initialized)
    assert relative_error(fast.x, reference.x) <= 1e-9
    assert relative_error(fast.P, reference.P) <= 1e-9
    assert np.array_equal(np.isnan(nis_fast[-1]), np.isnan(nis_ref[-1]))
    assert relative_error(nis_fast[-1], nis_ref[-1]) <= 1e-6


def test_reference_covariance_stays_block_diagonal():
    config = FilterConfig(model="constant_velocity")
    reference = make_filter("ukf", config, N_LANDMARKS, "reference")
    run(reference, random_sequence(seed=3))
    full = reference.full_covariance.copy()
    d = reference.state_dim
    for i in range(N_LANDMARKS):
        full[i * d : (i + 1) * d, i * d : (i + 1) * d] = 0.0
    assert np.max(np.abs(full)) <= 1e-12 * np.max(np.abs(reference.full_covariance))


@pytest.mark.parametrize("model", MODEL_NAMES)
def test_ukf_equals_ekf_for_linear_models(model):
    """With linear f and h the UKF is the linear Kalman filter and must match the EKF to rounding.

    Rounding here is ~1e-10, not 1e-16: at α = 1e-3 the sigma offsets α√(dP) ≈ 5e-7 m sit on
    0.6 m coordinates, so χ = x ± offset keeps only ~6 significant digits of each offset. The
    default floor ε = 1e-15 m² under the square root adds no more than that.
    """
    z = random_sequence(seed=7)
    for floor, tolerance in ((0.0, 5e-9), (1e-15, 1e-8)):
        config = FilterConfig(model=model, sqrt_floor=floor)
        ekf, ukf = make_filter("ekf", config, N_LANDMARKS), make_filter("ukf", config, N_LANDMARKS)
        run(ekf, z)
        run(ukf, z)
        assert relative_error(ukf.x, ekf.x) <= tolerance
        assert relative_error(ukf.P, ekf.P) <= tolerance


def test_batched_filter_equals_one_sequence_at_a_time():
    config = FilterConfig()
    sequences = np.stack([random_sequence(seed=s) for s in range(3)], axis=1)  # (T, B, N, 3)
    batched = make_filter("ukf", config, N_LANDMARKS, batch_shape=(3,))
    run(batched, sequences)
    for b in range(3):
        single = make_filter("ukf", config, N_LANDMARKS)
        run(single, sequences[:, b])
        np.testing.assert_allclose(batched.x[b], single.x, rtol=0, atol=1e-15)


def occluded_after(z: np.ndarray, step: int) -> np.ndarray:
    """``z`` with every landmark visible until ``step`` and one landmark occluded there."""
    z = np.where(np.isnan(z), 0.6, z)
    z[step, ..., 3, :] = np.nan
    return z


@pytest.mark.parametrize("model", MODEL_NAMES)
@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_shared_covariance_gives_the_same_numbers(model, kind):
    """One Pa for every landmark while they all update (the offline experiment's fast path), and
    its own Pa for each once one is occluded, equal the per-landmark filter bit for bit (every
    operation is element by element)."""
    config = FilterConfig(model=model)
    same = np.testing.assert_array_equal
    z = occluded_after(
        np.stack([random_sequence(seed=s) for s in range(2)], axis=1), step=N_STEPS // 2
    )
    shared = make_filter(kind, config, N_LANDMARKS, batch_shape=(2,), shared_covariance=True)
    full = make_filter(kind, config, N_LANDMARKS, batch_shape=(2,))
    shared.initialize(z[0])
    full.initialize(z[0])
    assert shared.Pa.size == config_axis_block_size(shared) < full.Pa.size
    for k, zk in enumerate(z[1:], start=1):
        shared.predict(DT_S)
        full.predict(DT_S)
        same(shared.update(zk), full.update(zk))
        same(shared.positions, full.positions)
        same(shared.position_variances, full.position_variances)
        same(shared.P, full.P)
        assert (shared.Pa.shape == full.Pa.shape) == (
            k >= N_STEPS // 2
        )  # expanded at the occlusion


def config_axis_block_size(filt) -> int:
    """Entries of one m × m axis covariance block."""
    return filt.model.axis_dim**2


def test_shared_covariance_expands_for_a_per_landmark_r_and_counts_fallbacks_per_coordinate():
    config = FilterConfig(model="random_walk", sqrt_floor=0.0)
    shared = make_filter("ukf", config, N_LANDMARKS, shared_covariance=True)
    full = make_filter("ukf", config, N_LANDMARKS)
    z = occluded_after(random_sequence(seed=4), step=N_STEPS - 1)[:3]
    for filt in (shared, full):
        filt.initialize(z[0])
        filt.Pa[...] = -1.0  # an invalid P: every coordinate's square root falls back
        filt.predict(DT_S)
    assert shared.sqrt_fallbacks == full.sqrt_fallbacks == N_LANDMARKS * 3
    r_scale = np.linspace(1.0, 2.0, N_LANDMARKS)
    np.testing.assert_array_equal(
        shared.update(z[1], r_scale=r_scale), full.update(z[1], r_scale=r_scale)
    )
    assert shared.Pa.shape == full.Pa.shape
    np.testing.assert_array_equal(shared.Pa, full.Pa)


def drive(filt, z: np.ndarray, edits: bool, inflate: bool = True) -> list[np.ndarray]:
    """``run`` with, when ``edits``, what the wrappers do: a per-landmark R scale every update,
    a fading-memory P⁻ inflation every third step (``inflate``) and two landmarks
    restarted at step 10."""
    rng = np.random.default_rng(11)
    filt.initialize(z[0])
    nis = []
    for k, zk in enumerate(z[1:], start=1):
        filt.predict(DT_S)
        if not edits:
            nis.append(filt.update(zk))
            continue
        if inflate and k % 3 == 0:
            filt.scale_covariance(1.0 + rng.random(zk.shape[:-1]))
        nis.append(filt.update(zk, r_scale=0.5 + rng.random(zk.shape[:-1])))
        if k == 10:
            which = np.zeros(zk.shape[:-1], dtype=bool)
            which[..., [2, 5]] = True
            filt.reinitialize_landmarks(zk, which)
    return nis


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_constant_velocity_takes_the_closed_form_path_and_equals_the_reference_with_edits(kind):
    """The reference takes R scales and restarts too (not the inflation, a fast-path hook)."""
    config = FilterConfig(model="constant_velocity")
    fast = make_filter(kind, config, N_LANDMARKS)
    assert type(fast) is {"ekf": VelocityAxisEKF, "ukf": VelocityAxisUKF}[kind]
    reference = make_filter(kind, config, N_LANDMARKS, "reference")
    z = random_sequence(seed=21)
    nis_fast = drive(fast, z, edits=True, inflate=False)
    nis_ref = drive(reference, z, edits=True, inflate=False)
    assert relative_error(fast.x, reference.x) <= 1e-9
    assert relative_error(fast.P, reference.P) <= 1e-9
    assert relative_error(np.array(nis_fast), np.array(nis_ref)) <= 1e-6


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
@pytest.mark.parametrize("shared", [False, True])
@pytest.mark.parametrize("floor", [0.0, 1e-15])
def test_constant_velocity_closed_form_equals_the_2x2_path(kind, shared, floor):
    """Against ``BatchedEKF``/``BatchedUKF`` on a batch, with occlusions, R scales, inflation and
    restarts. Without the floor the two are the same algebra (rounding only); with it the 2 × 2
    UKF's Joseph-form update differs from P⁻ − K S Kᵀ by O(ε/r) = 1e-9 (the closed form is the
    one equal to filterpy, ``test_fast_equals_reference``)."""
    config = FilterConfig(model="constant_velocity", sqrt_floor=floor)
    batch = (2,)
    z = np.stack([random_sequence(seed=s) for s in (31, 32)], axis=1)
    closed = make_filter(kind, config, N_LANDMARKS, batch_shape=batch, shared_covariance=shared)
    square = {"ekf": BatchedEKF, "ukf": BatchedUKF}[kind](config, N_LANDMARKS, batch, shared)
    nis_closed, nis_square = drive(closed, z, edits=True), drive(square, z, edits=True)
    tolerance = 1e-12 if (kind == "ekf" or floor == 0.0) else 1e-9
    assert np.array_equal(closed.initialized, square.initialized)
    assert relative_error(closed.x, square.x) <= tolerance
    assert relative_error(closed.P, square.P) <= tolerance
    assert relative_error(np.array(nis_closed), np.array(nis_square)) <= 1e3 * tolerance


def test_constant_velocity_covariance_views_write_through():
    """``xa``/``Pa`` (what ``hybrid`` and ``smoother`` use) are views of the slabs: a write to
    Pa[..., 0, 1] is p01, so Pa[..., 1, 0] with it; assigning Pa or xa replaces the state."""
    filt = make_filter("ukf", FilterConfig(model="constant_velocity"), 3)
    filt.initialize(np.zeros((3, 3)))
    filt.Pa[1, 2] = [[4.0, 0.5], [0.5, 2.0]]
    assert filt.P[1, 2, 5] == filt.P[1, 5, 2] == 0.5 and filt.position_variances[1, 2] == 4.0
    filt.xa[0, 1, 1] = 0.3
    assert filt.x[0, 4] == 0.3
    Pa = np.broadcast_to(np.array([[1.0, 0.25], [0.25, 3.0]]), (3, 3, 2, 2))
    filt.Pa, filt.xa = Pa.copy(), np.ones((3, 3, 2))
    np.testing.assert_array_equal(filt.Pa, Pa)
    np.testing.assert_array_equal(filt.positions, np.ones((3, 3)))
