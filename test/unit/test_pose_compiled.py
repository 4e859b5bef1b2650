"""The compiled pose filters (``core.pose.compiled``, numba kernels) against the numpy ones
(``core.pose.filters``): the same states, covariances and NIS on fixed sequences, one head and
batched, with occlusions, late starts and failures; the numpy path stays selectable.

Tolerances: both paths compute the same equations and differ by rounding only (summation order,
Gaussian elimination against LAPACK, per-head Karcher stopping; ``pose.kernel``). A step's
relative error is ≲ κ · eps with κ the condition of its solves (I + Λ P⁻ for the EKF, I + G C for
the UKF, both ≲ 1e4 here as P⁻ Λ ≈ σ_prior²/σ_m² ≈ 1e4 at start), and the filter contracts errors
between steps, so after 40 steps the paths agree to ≈ 1e-12 relative; 1e-9 relative to each
quantity's scale (position 0.6 m, |q| = 1, max |P|, NIS ~ the measurement dimension × N) leaves
three decades for other BLAS kernels (OPENBLAS_CORETYPE) and machines.
"""

import numpy as np
import pytest

from face_filter.core.geometry.rotations import exp_quat
from face_filter.core.pose import compiled as pose_compiled
from face_filter.core.pose import kernel_aot as pose_kernel_aot
from face_filter.core.pose.filters import CompiledPoseEKF, PoseEKF, PoseUKF, make_pose_filter
from face_filter.core.pose.models import HeadState, PoseFilterConfig, make_pose_model
from face_filter.data.synthetic import CAMERA, synthetic_user_model

pytestmark = pytest.mark.skipif(not pose_compiled.available(), reason="numba does not import")

MODEL_M = synthetic_user_model(1) / 1000.0
CONFIG = {name: PoseFilterConfig(model=name) for name in ("rigid_head_3d", "rigid_head_2d")}
REL = 1e-9


def sequence(model: str, frames: int = 41, heads: int = 0, seed: int = 8) -> np.ndarray:
    """z (frames, [heads,] N, d) of a head moving and turning, one landmark hidden every 7th
    frame (each head shifted and with its own noise)."""
    rng = np.random.default_rng(seed)
    m = make_pose_model(CONFIG[model], CAMERA)
    noise = 1e-3 if model == "rigid_head_3d" else 1.0
    out = []
    for k in range(frames):
        per_head = []
        for h in range(max(heads, 1)):
            state = HeadState(
                np.array([0.02 + 0.05 * h, -0.03, 0.6]) + 0.002 * k,
                exp_quat(np.array([0.01, 0.02 + 0.01 * h, -0.01]) * k),
                np.zeros(3),
                np.zeros(3),
            )
            z = m.measure(state, MODEL_M)
            per_head.append(z + rng.normal(scale=noise, size=z.shape))
        out.append(per_head if heads else per_head[0])
    z = np.array(out)
    z[::7, ..., 3, :] = np.nan
    return z


def run(kind: str, model: str, implementation: str, z: np.ndarray, batch_shape=()):
    filt = make_pose_filter(kind, CONFIG[model], MODEL_M, CAMERA, implementation, batch_shape)
    filt.initialize(z[0])
    nis = []
    for zk in z[1:]:
        filt.predict(1 / 30)
        nis.append(filt.update(zk))
    return filt, np.array(nis)


def assert_same(a, b, nis_a, nis_b) -> None:
    for name in ("position_m", "quat", "velocity_m_s", "angular_velocity_rad_s"):
        x, y = getattr(a, name), getattr(b, name)
        np.testing.assert_array_equal(np.isnan(x), np.isnan(y))
        scale = max(np.nanmax(np.abs(y)), 1.0) if name != "quat" else 1.0
        assert np.nanmax(np.abs(x - y)) <= REL * scale, name
    assert np.max(np.abs(a.P - b.P)) <= REL * np.max(np.abs(b.P))
    np.testing.assert_array_equal(np.isnan(nis_a), np.isnan(nis_b))
    assert np.nanmax(np.abs(nis_a - nis_b)) <= REL * np.nanmax(np.abs(nis_b))
    np.testing.assert_array_equal(a.initialized, b.initialized)


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
@pytest.mark.parametrize("model", ["rigid_head_3d", "rigid_head_2d"])
def test_compiled_filter_equals_the_numpy_filter(kind, model):
    z = sequence(model)
    z[20] = np.nan  # a frame with every landmark hidden: predict only, NIS 0
    compiled, nis_c = run(kind, model, "compiled", z)
    numpy_, nis_n = run(kind, model, "numpy", z)
    assert type(compiled).__name__.startswith("Compiled")
    assert type(numpy_) in (PoseEKF, PoseUKF)
    assert_same(compiled, numpy_, nis_c, nis_n)
    # the filter moved away from its start: the comparison is not between two unchanged states
    assert np.max(np.abs(compiled.velocity_m_s)) > 0.01


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
@pytest.mark.parametrize("model", ["rigid_head_3d", "rigid_head_2d"])
def test_compiled_batch_with_a_late_head_equals_the_numpy_batch(kind, model):
    z = sequence(model, frames=20, heads=3)
    z[:5, 1] = np.nan  # head 1 starts at frame 5
    compiled, nis_c = run(kind, model, "compiled", z, (3,))
    numpy_, nis_n = run(kind, model, "numpy", z, (3,))
    assert np.isnan(nis_c[:4, 1]).all() and np.isfinite(nis_c[5:, 1]).all()
    assert_same(compiled, numpy_, nis_c, nis_n)
    # a head of the batch equals the same head filtered alone (the kernel loops over heads)
    alone, nis_1 = run(kind, model, "compiled", z[:, 2])
    np.testing.assert_array_equal(compiled.P[2], alone.P)
    np.testing.assert_array_equal(nis_c[:, 2], nis_1)


SIZE_CONFIG = {
    "rigid_head_3d": PoseFilterConfig(
        model="rigid_head_3d", noise_scale="face_size", depth_noise_per_m=0.02
    ),
    "rigid_head_2d": PoseFilterConfig(
        model="rigid_head_2d", noise_scale="face_size", relative_noise_std=0.08
    ),
}


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
@pytest.mark.parametrize("model", ["rigid_head_3d", "rigid_head_2d"])
def test_compiled_face_size_noise_equals_the_numpy_filter(kind, model):
    """noise_scale face_size: R per head and frame (2D radius, 3D common scale term), heads at
    0.6, 1.2 and 2.4 m batched, one starting late, with occlusions: the kernels take the per-head
    1/r and σ_ε² and equal the numpy filters to the same rounding bound."""
    z = sequence(model, frames=20, heads=3)
    m = make_pose_model(CONFIG[model], CAMERA)
    rng = np.random.default_rng(3)
    for h, scale in ((1, 2.0), (2, 4.0)):  # move heads 1 and 2 back along their rays
        for k in range(z.shape[0]):
            state = HeadState(
                np.array([0.02 + 0.05 * h, -0.03, 0.6]) * scale + 0.002 * k,
                exp_quat(np.array([0.01, 0.02 + 0.01 * h, -0.01]) * k),
                np.zeros(3),
                np.zeros(3),
            )
            noise = 1e-3 * scale if model == "rigid_head_3d" else 1.0
            zk = m.measure(state, MODEL_M)
            z[k, h] = zk + rng.normal(scale=noise, size=zk.shape)
    z[::7, :, 3, :] = np.nan
    z[:5, 1] = np.nan
    config = SIZE_CONFIG[model]
    runs = []
    for implementation in ("compiled", "numpy"):
        filt = make_pose_filter(kind, config, MODEL_M, CAMERA, implementation, (3,))
        filt.initialize(z[0])
        nis = [filt.update(zk) if filt.predict(1 / 30) is None else None for zk in z[1:]]
        runs.append((filt, np.array(nis)))
    (compiled, nis_c), (numpy_, nis_n) = runs
    assert_same(compiled, numpy_, nis_c, nis_n)
    r = numpy_.model.measurement_variances(z[-1])
    if model == "rigid_head_2d":  # the far heads' R is smaller: it follows their image radius
        assert r[0] > r[1] > r[2]
    else:
        var = numpy_.model.common_scale_variance(z[-1])
        assert var[0] < var[1] < var[2]


def test_reading_p_before_a_step_keeps_that_value():
    z = sequence("rigid_head_3d", frames=3)
    filt = make_pose_filter("ekf", CONFIG["rigid_head_3d"], MODEL_M, None, "compiled")
    filt.initialize(z[0])
    before, state = filt.P.copy(), filt.state
    P = filt.P
    filt.predict(1 / 30)
    filt.update(z[1])
    np.testing.assert_array_equal(P, before)
    assert not np.array_equal(filt.P, before)
    assert not np.array_equal(filt.state.position_m, state.position_m)


def test_a_covariance_that_is_not_positive_definite_raises_as_numpy_does():
    z = sequence("rigid_head_3d", frames=2)
    for implementation in ("compiled", "numpy"):
        filt = make_pose_filter("ukf", CONFIG["rigid_head_3d"], MODEL_M, None, implementation)
        filt.initialize(z[0])
        filt.P = -filt.P
        with pytest.raises(np.linalg.LinAlgError):
            filt.predict(1 / 30)


def test_the_numpy_path_is_selected_by_the_environment(monkeypatch):
    monkeypatch.setenv(pose_compiled.KERNEL_ENV, "numpy")
    assert type(make_pose_filter("ekf", CONFIG["rigid_head_3d"], MODEL_M)) is PoseEKF
    monkeypatch.setenv(pose_compiled.KERNEL_ENV, "")
    assert isinstance(make_pose_filter("ekf", CONFIG["rigid_head_3d"], MODEL_M), CompiledPoseEKF)
    monkeypatch.setattr(pose_compiled, "available", lambda: False)  # no numba, no build
    assert type(make_pose_filter("ukf", CONFIG["rigid_head_3d"], MODEL_M)) is PoseUKF
    monkeypatch.setenv(pose_compiled.KERNEL_ENV, "fortran")
    with pytest.raises(ValueError, match="FACE_FILTER_POSE_KERNEL"):
        make_pose_filter("ekf", CONFIG["rigid_head_3d"], MODEL_M)


def test_a_face_model_per_head_runs_the_numpy_filters(monkeypatch):
    """The kernels take one (N, 3) model for every head: a model per head (the pose experiment's
    estimated ones, (R, V, N, 3)) ran them with the first head's model under the ahead-of-time
    build and failed to type under the JIT; it runs the numpy filters, and 'compiled' refuses."""
    models = np.stack([MODEL_M, MODEL_M * 1.01])
    monkeypatch.setenv(pose_compiled.KERNEL_ENV, "")
    filt = make_pose_filter("ekf", CONFIG["rigid_head_3d"], models, batch_shape=(2,))
    assert type(filt) is PoseEKF
    with pytest.raises(ValueError, match="one face model"):
        make_pose_filter("ekf", CONFIG["rigid_head_3d"], models, None, "compiled", (2,))


@pytest.mark.parametrize("kind, model", [("ekf", "rigid_head_3d"), ("ukf", "rigid_head_2d")])
def test_the_ahead_of_time_build_equals_the_jit_kernels(kind, model, monkeypatch):
    """Same source, two compilations (the build for a generic CPU, the JIT for this one). Two of
    the four variants: each JIT-compiles its kernels once per clone (≈ 10 s of CPU), the rest of
    the suite runs the build."""
    built = pose_kernel_aot.load()
    if built is None or not pose_compiled.numba_imports():
        pytest.skip("no current ahead-of-time build (make venv) or no numba")
    z = sequence(model, frames=15)
    monkeypatch.setattr(pose_compiled, "_KERNELS", [built])
    aot, nis_a = run(kind, model, "compiled", z)
    monkeypatch.setattr(pose_compiled, "_KERNELS", [pose_compiled._jit_kernels()])
    jit, nis_j = run(kind, model, "compiled", z)
    assert_same(aot, jit, nis_a, nis_j)


def test_a_stale_build_is_ignored(tmp_path, monkeypatch):
    stale = tmp_path / "stale.sha256"
    stale.write_text("0" * 64 + "\n")
    monkeypatch.setattr(pose_kernel_aot, "HASH_FILE", stale)
    assert pose_kernel_aot.load() is None
    assert pose_kernel_aot.source_hash() != "0" * 64


def test_failure_codes_are_the_kernels():
    from face_filter.core.pose import kernel as pose_kernel

    assert (pose_compiled._CHOLESKY_FAILED, pose_compiled._SINGULAR) == (
        pose_kernel.CHOLESKY_FAILED,
        pose_kernel.SINGULAR,
    )
