"""The pose EKF and UKF with their predict and update compiled (``pose.kernel``, numba): the same
filters as ``pose.filters.PoseEKF`` / ``PoseUKF`` (same API, batch shapes, initialisation and
outputs, results equal to rounding), 10-100x cheaper per step.

The state lives in two arrays the kernels change in place: x (B, 13) = [T, q, v, ω] and P (B, 12,
12), B the flattened batch. ``state`` is a ``HeadState`` built from x when read (and cached until
the next step), and setting it writes x, so the shared code of ``PoseFilter`` (reset,
initialisation, outputs) runs unchanged.

``available()`` says whether numba imports; ``make_pose_filter`` falls back to the numpy filters
when it does not, or when the environment variable ``FACE_FILTER_POSE_KERNEL`` is ``numpy``.
"""

from __future__ import annotations

import os
from types import SimpleNamespace

import numpy as np

from face_filter.core.filters.base import merwe_weights
from face_filter.core.pose import kernel_aot as pose_kernel_aot
from face_filter.core.pose.models import ERROR_STATE_DIM, HeadState

KERNEL_ENV = "FACE_FILTER_POSE_KERNEL"
KERNEL_CHOICES = ("auto", "numba", "jit", "numpy")
STATE_WIDTH = 13
#: ``pose.kernel``'s failure codes (that module imports numba, which this one must not need).
_CHOLESKY_FAILED, _SINGULAR = 1_000_000, 2_000_000
_KERNELS: list = []


def kernel_choice() -> str:
    """``FACE_FILTER_POSE_KERNEL``: auto (empty; compiled when it can run) | numba (compiled:
    the ahead-of-time build when current, else numba's JIT) | jit (numba's JIT even beside a
    build) | numpy; ValueError naming the variable for another value."""
    value = os.environ.get(KERNEL_ENV, "") or "auto"
    if value not in KERNEL_CHOICES:
        raise ValueError(
            f"invalid environment variable {KERNEL_ENV} = {value!r}: expected one of "
            f"{', '.join(KERNEL_CHOICES)}"
        )
    return value


def available() -> bool:
    """True when the compiled kernels can run: a current ahead-of-time build
    (``pose.kernel_aot``) or numba to JIT-compile them."""
    if kernel_choice() != "jit" and pose_kernel_aot.load() is not None:
        return True
    return numba_imports()


def numba_imports() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def _kernels():
    """The kernel module, chosen once per process: the ahead-of-time build when it is current
    (and ``FACE_FILTER_POSE_KERNEL`` is not jit), else ``pose.kernel`` (numba JIT, cached)."""
    if not _KERNELS:
        built = pose_kernel_aot.load() if kernel_choice() != "jit" else None
        _KERNELS.append(built if built is not None else _jit_kernels())
    return _KERNELS[0]


def _jit_kernels() -> SimpleNamespace:
    """``pose.kernel``'s and ``pose.kernel_ukf``'s kernels (numba JIT, cached) in one namespace,
    as the ahead-of-time module has them."""
    from face_filter.core.pose import kernel as pose_kernel
    from face_filter.core.pose import kernel_ukf as pose_kernel_ukf

    return SimpleNamespace(
        **{name: getattr(pose_kernel, name) for name in pose_kernel_aot.KERNELS["kernel"]},
        **{name: getattr(pose_kernel_ukf, name) for name in pose_kernel_aot.KERNELS["kernel_ukf"]},
    )


def kernel_kind() -> str:
    """'aot' or 'jit': which kernels this process runs."""
    return "jit" if isinstance(_kernels(), SimpleNamespace) else "aot"


def _raise_for(status: int) -> None:
    """The numpy path's LinAlgError for a kernel's failure code (``pose.kernel``)."""
    if status >= _SINGULAR:
        raise np.linalg.LinAlgError("Singular matrix")
    raise np.linalg.LinAlgError("Matrix is not positive definite")


class _Compiled:
    """State as kernel arrays (module docstring), mixed in before ``pose.filters.PoseFilter``'s
    subclasses (``pose.filters.CompiledPoseEKF``, ``CompiledPoseUKF``; this module does not import
    that one, which builds the filters from both)."""

    _x: np.ndarray
    _state_cache: HeadState | None = None
    _estimates_cache: tuple | None = None

    def __init__(self, config, face_model_m, camera=None, batch_shape=()) -> None:
        super().__init__(config, face_model_m, camera, batch_shape)
        self._face_c = np.ascontiguousarray(self.face_model_m, dtype=float)

    @property
    def state(self) -> HeadState:
        cached = self._state_cache
        if cached is None:
            x = self._x.reshape(self.batch_shape + (STATE_WIDTH,))
            cached = self._state_cache = HeadState(
                x[..., 0:3].copy(), x[..., 3:7].copy(), x[..., 7:10].copy(), x[..., 10:13].copy()
            )
        return cached

    @state.setter
    def state(self, value: HeadState) -> None:
        x = np.empty(self.batch_shape + (STATE_WIDTH,))
        x[..., 0:3] = value.position_m
        x[..., 3:7] = value.quat
        x[..., 7:10] = value.velocity_m_s
        x[..., 10:13] = value.angular_velocity_rad_s
        self._x = x.reshape(-1, STATE_WIDTH)
        self._state_cache = value

    def _arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(x, P) flattened over the batch for a kernel to change in place: P is a new copy (as
        the numpy path builds a new P each step, an array read from ``P`` before stays as it
        was; ``state`` always returns copies)."""
        P = self.P = np.array(self.P, dtype=float)
        self._state_cache = self._estimates_cache = None
        return self._x, P.reshape(-1, ERROR_STATE_DIM, ERROR_STATE_DIM)

    def _active(self) -> np.ndarray:
        return self.initialized.reshape(-1)

    def _noise(self) -> tuple[float, float]:
        c = self.config
        return c.acceleration_noise_std**2, c.angular_acceleration_noise_std**2

    @property
    def positions(self) -> np.ndarray:
        return self._estimates()[0]

    @property
    def position_variances(self) -> np.ndarray:
        return self._estimates()[1]

    def _estimates(self) -> tuple[np.ndarray, np.ndarray]:
        """(positions, position_variances) of ``PoseFilter`` from one kernel call, kept until
        the state changes; NaN for uninitialised heads."""
        cached = self._estimates_cache
        if cached is not None and cached[0] is self._x and cached[1] is self.P:
            return cached[2]
        shape = (self._x.shape[0], self.n_landmarks, 3)
        positions, variances = np.empty(shape), np.empty(shape)
        P = np.ascontiguousarray(self.P, dtype=float).reshape(-1, 12, 12)
        _kernels().landmark_estimates(self._x, P, self._face_c, positions, variances)
        positions = positions.reshape(self.batch_shape + shape[1:])
        variances = variances.reshape(self.batch_shape + shape[1:])
        if self.initialized.all():  # the common case: nothing to mask
            out = positions, variances
        else:
            out = self._masked(positions), self._masked(variances)
        self._estimates_cache = (self._x, self.P, out)
        return out

    def _predict_kernel(self, x, P, dt_s: float, active) -> None:
        raise NotImplementedError

    def predict(self, dt_s: float) -> None:
        x, P = self._arrays()
        self._predict_kernel(x, P, float(dt_s), self._active())

    def update(self, z: np.ndarray) -> np.ndarray:
        """``PoseFilter.update``; when every head is initialised, straight to the kernel."""
        if self.initialized.all():
            return self._correct(self._checked(z))
        return super().update(z)

    def _correct(self, z: np.ndarray) -> np.ndarray:
        x, P = self._arrays()
        nis = np.full(x.shape[0], np.nan)
        zb = np.ascontiguousarray(z).reshape((x.shape[0],) + z.shape[-2:])
        status = self._update_kernel(x, P, zb, self._active(), nis)
        if status:
            _raise_for(status)
        return nis.reshape(self.batch_shape)

    def _update_kernel(self, x, P, z, active, nis) -> int:
        """One update over the flattened heads; 1/r and (3D) σ_ε² per head from z itself
        (``kernel.noise_terms``: ``pose.models.RigidHeadModel.measurement_variances`` and
        ``common_scale_variance`` compiled)."""
        k, m = _kernels(), self.model
        r_inv, scale_var = self._noise_terms(k, z)
        face = self._face_model()
        if m.measurement_dim == 3:
            return self._kernel_3d(k, x, P, z, face, r_inv, scale_var, active, nis)
        return self._kernel_2d(
            k, x, P, z, face, m.focal_length_px, m.principal_point_px, r_inv, active, nis
        )

    def _noise_terms(self, k, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(1/r, σ_ε²) per head (B,): ``kernel.noise_terms`` under ``noise_scale`` face_size;
        under fixed the constant arrays, kept per (B, r) (read-only to the kernels)."""
        c, heads, r0 = self.config, z.shape[0], float(self.model.measurement_variance())
        if c.noise_scale == "face_size":
            r_inv, scale_var = np.empty(heads), np.empty(heads)
            k2, kz2 = c.relative_noise_std**2, c.depth_noise_per_m**2
            k.noise_terms(z, r0, k2, kz2, r_inv, scale_var)
            return r_inv, scale_var
        cached = getattr(self, "_fixed_noise", None)
        if cached is None or cached[0] != (heads, r0):
            cached = self._fixed_noise = ((heads, r0), np.full(heads, 1.0 / r0), np.zeros(heads))
        return cached[1], cached[2]

    def _face_model(self) -> np.ndarray:
        return self._face_c


class EKFKernels(_Compiled):
    """``PoseEKF``'s predict and update on ``pose_kernel.ekf_*``."""

    def _predict_kernel(self, x, P, dt_s: float, active) -> None:
        var_a, var_alpha = self._noise()
        _kernels().ekf_predict(x, P, dt_s, var_a, var_alpha, active)

    @staticmethod
    def _kernel_3d(k, x, P, z, face, r_inv, scale_var, active, nis) -> int:
        return k.ekf_update_3d(x, P, z, face, r_inv, scale_var, active, nis)

    @staticmethod
    def _kernel_2d(k, x, P, z, face, focal, principal, r_inv, active, nis) -> int:
        return k.ekf_update_2d(x, P, z, face, focal, principal, r_inv, active, nis)


class UKFKernels(_Compiled):
    """``PoseUKF``'s predict and update on ``pose_kernel.ukf_*``."""

    def _weights(self) -> tuple[np.ndarray, np.ndarray, float]:
        c = self.config
        key = (c.alpha, c.beta, c.kappa)
        cached = getattr(self, "_weights_cache", None)
        if cached is None or cached[0] != key:
            cached = self._weights_cache = (key, merwe_weights(ERROR_STATE_DIM, *key))
        return cached[1]

    def _predict_kernel(self, x, P, dt_s: float, active) -> None:
        var_a, var_alpha = self._noise()
        Wm, Wc, spread = self._weights()
        status = _kernels().ukf_predict(
            x, P, dt_s, var_a, var_alpha, Wm, Wc, float(spread), active
        )
        if status:
            _raise_for(status)

    def _kernel_3d(self, k, x, P, z, face, r_inv, scale_var, active, nis) -> int:
        Wm, Wc, spread = self._weights()
        return k.ukf_update_3d(x, P, z, face, r_inv, scale_var, Wm, Wc, float(spread), active, nis)

    def _kernel_2d(self, k, x, P, z, face, focal, principal, r_inv, active, nis) -> int:
        Wm, Wc, spread = self._weights()
        return k.ukf_update_2d(
            x, P, z, face, focal, principal, r_inv, Wm, Wc, float(spread), active, nis
        )


def batch_key(pose_filter) -> tuple | None:
    """What filters must share to step together in :func:`step_filters` (class, config, face
    model, camera), None for a filter that cannot (not compiled, batched itself, or with a head
    not initialised)."""
    if not isinstance(pose_filter, _Compiled) or pose_filter.batch_shape:
        return None
    if not pose_filter.initialized:
        return None
    camera = pose_filter.camera
    return type(pose_filter), pose_filter.config, id(pose_filter.face_model_m), id(camera)


def step_filters(filters: list, dt_s: float, zs: list) -> list[np.ndarray]:
    """``predict(dt_s)`` then ``update(z)`` of each one-head filter (all of one
    :func:`batch_key`), as one kernel call each over their stacked states: bit for bit each
    filter's own step (the kernels loop over heads). Returns each NIS (0-d). On LinAlgError no
    filter has changed."""
    first = filters[0]
    x = np.concatenate([f._x for f in filters])
    P = np.stack([f.P for f in filters])
    z = np.stack([first._checked(zk) for zk in zs])
    active = np.ones(len(filters), dtype=bool)
    nis = np.full(len(filters), np.nan)
    first._predict_kernel(x, P, float(dt_s), active)
    status = first._update_kernel(x, P, z, active, nis)
    if status:
        _raise_for(status)
    for i, f in enumerate(filters):
        f._x, f.P, f._state_cache = x[i : i + 1], P[i], None
    return [nis[i : i + 1].reshape(()) for i in range(len(filters))]
