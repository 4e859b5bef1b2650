"""Rigid-head pose filters: error-state EKF, manifold UKF (fast, batched) and filterpy's UKF
(reference).

Every pose filter has the landmark filters' duck-typed API, so ``tracker.LandmarkTracker``, the
experiment and the node drive them alike::

    filt = make_pose_filter("ukf", PoseFilterConfig(model="rigid_head_2d"), face_model_m, camera)
    filt.initialize(z)      # z (..., N, 3) m or (..., N, 2) px; NaN rows = occluded landmarks
    filt.predict(dt_s)
    nis = filt.update(z)    # normalised innovation squared yᵀS⁻¹y per head (NaN: no update)
    filt.positions          # reconstructed landmarks R m_i + T, (..., N, 3) m
    filt.position_variances, filt.position_m, filt.quat, filt.rotation, filt.upna_angles_deg(),
    filt.velocity_m_s, filt.angular_velocity_rad_s, filt.P (12×12 error-state covariance),
    filt.pose_covariance (6×6 on (δT, δθ)), filt.reset(), filt.set_config(config)

The leading ``...`` is a batch of independent heads (videos × realizations in the experiment).

Initialisation from one frame: the per-frame baseline (``pose.baselines``: Kabsch in 3D, PnP in 2D)
gives the pose, its covariance is the Laplace approximation (Hᵀ R⁻¹ H)⁻¹ at that pose, and the
velocities start at 0 with variances σ_v², σ_ω². A head with too few visible landmarks
(``min_landmarks``) stays uninitialised (NaN outputs) until a frame shows enough.

Occluded landmarks get weight 0 in R⁻¹ = W = diag(w), w = 1/r where visible, 0 where not. Both
updates are written so that only W appears, which is then exactly the update with those rows
removed: the EKF in information form, the UKF with the Woodbury identity.
"""

from __future__ import annotations

import numpy as np

from face_filter.core.filters.base import centered_weighted_mean, merwe_weights
from face_filter.core.geometry.rigid_head import rotation_to_upna_angles
from face_filter.core.geometry.rotations import quat_from_matrix, weighted_quat_mean_and_residuals
from face_filter.core.pose import compiled as pose_compiled
from face_filter.core.pose.baselines import kabsch_pose, pnp_gauss_newton
from face_filter.core.pose.models import (
    ERROR_STATE_DIM,
    HeadState,
    PoseFilterConfig,
    RigidHeadModel,
    make_pose_model,
)

POSE_FILTER_KINDS = ("ekf", "ukf")
POSE_IMPLEMENTATIONS = ("fast", "numpy", "compiled", "reference")
#: Placeholder pose of a head not yet initialised: 1 m in front of the camera (keeps π defined).
_PLACEHOLDER_POSITION_M = np.array([0.0, 0.0, 1.0])
_EYE6 = np.eye(6)


def symmetric(A: np.ndarray) -> np.ndarray:
    """(A + Aᵀ)/2."""
    return 0.5 * (A + np.swapaxes(A, -1, -2))


def centred_mean(X: np.ndarray, W: np.ndarray) -> np.ndarray:
    """Σ_k W_k X_k over axis −2 of X (..., K, d), summed as X_0 + Σ_{k≥1} W_k (X_k − X_0) (Σ W =
    1): ``filters.centered_weighted_mean`` as a matrix product, which numpy runs much faster than
    einsum."""
    X0 = X[..., 0, :]
    return X0 + W[1:] @ (X[..., 1:, :] - X0[..., None, :])


def weighted_outer(W: np.ndarray, A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Σ_k W_k a_k b_kᵀ for A (..., K, p), B (..., K, q) → (..., p, q)."""
    return np.swapaxes(A * W[:, None], -1, -2) @ B


def flat_measurement(model: RigidHeadModel, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """z (..., N, d) → (z with NaN rows set to 0, W = w (..., N·d) with w = 1/r visible, 0
    occluded)."""
    w = model.landmark_weights(z)
    z_flat = np.where(w[..., None] > 0, z, 0.0).reshape(z.shape[:-2] + (-1,))
    return z_flat, np.repeat(w, z.shape[-1], axis=-1)


class PoseFilter:
    """Shared state, initialisation and outputs; subclasses implement predict and the
    correction."""

    kind = ""
    #: The landmark filters' count of square-root fallbacks; the pose filters have none (API
    # parity).
    sqrt_fallbacks = 0

    def __init__(
        self,
        config: PoseFilterConfig,
        face_model_m: np.ndarray,
        camera=None,
        batch_shape: tuple[int, ...] = (),
    ) -> None:
        self.camera = camera
        self.config = config
        self.model = make_pose_model(config, camera)
        self.face_model_m = np.asarray(face_model_m, dtype=float)
        self.n_landmarks = self.face_model_m.shape[-2]
        self.batch_shape = tuple(batch_shape)
        self.reset()

    # -- configuration ------------------------------------------------------------------------
    def set_config(self, config: PoseFilterConfig) -> None:
        """Change noise or sigma-point parameters live; the model (measurement type) cannot
        change."""
        if config.model != self.config.model:
            raise ValueError(
                f"model is fixed at {self.config.model!r}; build a new filter for {config.model!r}"
            )
        self.config = config
        self.model = make_pose_model(config, self.camera)

    # -- state ------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget everything: no head is initialised."""
        identity = np.broadcast_to(np.array([1.0, 0.0, 0.0, 0.0]), self.batch_shape + (4,))
        self.state = HeadState.at_rest(
            identity, np.broadcast_to(_PLACEHOLDER_POSITION_M, self.batch_shape + (3,))
        )
        self.P = np.broadcast_to(np.eye(ERROR_STATE_DIM), self.batch_shape + (12, 12)).copy()
        self.initialized = np.zeros(self.batch_shape, dtype=bool)

    def initialize(self, z: np.ndarray) -> None:
        """Reset, then start every head whose frame z shows enough landmarks (module docstring)."""
        self.reset()
        self._start(self._checked(z), np.ones(self.batch_shape, dtype=bool))

    def update(self, z: np.ndarray) -> np.ndarray:
        """Correct initialised heads with z; start the others if z shows enough landmarks.
        Returns NIS = yᵀ S⁻¹ y per head, NaN where no update happened."""
        z = self._checked(z)
        fresh = ~self.initialized
        nis = np.full(self.batch_shape, np.nan)
        if np.any(self.initialized):
            nis = np.where(self.initialized, self._correct(z), np.nan)
        if np.any(fresh):
            self._start(z, fresh)
        return nis

    def _start(self, z: np.ndarray, candidates: np.ndarray) -> None:
        enough = candidates & (self.model.visible(z).sum(axis=-1) >= self.model.min_landmarks)
        if not np.any(enough):
            return
        # Heads that do not start see their own prediction, which keeps every solve well posed.
        z = np.where(enough[..., None, None], z, self.model.measure(self.state, self.face_model_m))
        R, T = self._per_frame_pose(z)
        start = HeadState.at_rest(quat_from_matrix(R), T)
        P0 = np.zeros(self.batch_shape + (12, 12))
        P0[..., :6, :6] = self._laplace_covariance(start, z)
        P0[..., 6:, 6:] = np.diag(self.model.velocity_prior_variances())
        self.state = start.where(enough, self.state)
        self.P = np.where(enough[..., None, None], P0, self.P)
        self.initialized = self.initialized | enough

    def _per_frame_pose(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The no-filter estimate of one frame: Kabsch (3D) or PnP (2D)."""
        if self.model.measurement_dim == 3:
            return kabsch_pose(self.face_model_m, z)
        return pnp_gauss_newton(
            self.face_model_m, z, self.camera.focal_length, self.camera.principal_point
        )

    def _laplace_covariance(self, state: HeadState, z: np.ndarray) -> np.ndarray:
        """(Jᵀ W J)⁻¹ on (δT, δθ) at ``state``: the covariance of the per-frame least-squares
        pose."""
        information = self.model.information(state, self.face_model_m, z)[0]
        return symmetric(np.linalg.inv(information))

    def _checked(self, z: np.ndarray) -> np.ndarray:
        z = np.asarray(z, dtype=float)
        expected = self.batch_shape + (self.n_landmarks, self.model.measurement_dim)
        if z.shape != expected:
            raise ValueError(
                f"measurement shape {z.shape} != {expected} for model {self.config.model!r}"
            )
        return z

    def _commit(self, state: HeadState, P: np.ndarray) -> None:
        """Keep the new state of initialised heads, the old one elsewhere."""
        if self.initialized.all():  # the common case: nothing to select
            self.state, self.P = state, P
            return
        self.state = state.where(self.initialized, self.state)
        self.P = np.where(self.initialized[..., None, None], P, self.P)

    def _correct(self, z: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def predict(self, dt_s: float) -> None:
        raise NotImplementedError

    # -- outputs ----------------------------------------------------------------------------------
    def _masked(self, value: np.ndarray) -> np.ndarray:
        mask = self.initialized.reshape(
            self.batch_shape + (1,) * (value.ndim - len(self.batch_shape))
        )
        return np.where(mask, value, np.nan)

    @property
    def position_m(self) -> np.ndarray:
        """T (..., 3) m."""
        return self._masked(self.state.position_m)

    @property
    def quat(self) -> np.ndarray:
        """q = (w, x, y, z), (..., 4); ROS order is (x, y, z, w)."""
        return self._masked(self.state.quat)

    @property
    def rotation(self) -> np.ndarray:
        """R (..., 3, 3)."""
        return self._masked(self.state.rotation)

    @property
    def velocity_m_s(self) -> np.ndarray:
        return self._masked(self.state.velocity_m_s)

    @property
    def angular_velocity_rad_s(self) -> np.ndarray:
        return self._masked(self.state.angular_velocity_rad_s)

    @property
    def pose_covariance(self) -> np.ndarray:
        """Covariance (..., 6, 6) of (δT [m], δθ [rad]), δθ about the camera axes
        (R = Exp(δθ) R̂)."""
        return self._masked(self.P[..., :6, :6])

    def upna_angles_deg(self, order: str = "zyx") -> np.ndarray:
        """[roll, yaw, pitch] (..., 3) in degrees, UPNA's convention (``geometry``)."""
        return rotation_to_upna_angles(self.rotation, order)

    @property
    def positions(self) -> np.ndarray:
        """Reconstructed landmarks R m_i + T, (..., N, 3) m; NaN while uninitialised."""
        return self._masked(self.model.measure_3d(self.state, self.face_model_m))

    @property
    def position_variances(self) -> np.ndarray:
        """diag(J_i P J_iᵀ) of each landmark, J_i = [I, −[R m_i]×] on (δT, δθ), (..., N, 3) m²."""
        J = self.model.landmark_jacobian_3d(self.state, self.face_model_m)
        return self._masked(np.einsum("...nai,...ij,...naj->...na", J, self.P[..., :6, :6], J))


class PoseEKF(PoseFilter):
    """Error-state EKF (paper, EKF steps 1–5, with ⊞ in place of +).

    predict  x⁻ = f(x),  P⁻ = F P Fᵀ + Q                       (F, Q of ``pose.models``)
    update   y = z − h(x⁻), H = [J, 0] with J = ∂h/∂(δT, δθ); the model's information terms
             Λ = Jᵀ W J, b = Jᵀ W y (``RigidHeadModel.information``) give, with U = [I₆; 0],
             P = (P⁻⁻¹ + U Λ Uᵀ)⁻¹ = P⁻ − P⁻U (I + Λ P⁻₆₆)⁻¹ Λ Uᵀ P⁻   (push-through identity),
             δx = P U b = P⁻U (I + Λ P⁻₆₆)⁻¹ b (the second form has no cancellation),
             x = x⁻ ⊞ δx,  NIS = yᵀ S⁻¹ y = yᵀ W y − bᵀ δx₆   (S⁻¹ = W − W H P Hᵀ W)
    equal to K = P⁻Hᵀ(HP⁻Hᵀ + R)⁻¹, P = (I − KH)P⁻ on the visible rows. One 6 × 6 solve per
    update, whatever the number of landmarks, and valid for a singular Λ (few landmarks).
    """

    kind = "ekf"

    def predict(self, dt_s: float) -> None:
        F = self.model.transition_jacobian(self.state, dt_s)
        P = symmetric(F @ self.P @ np.swapaxes(F, -1, -2)) + self.model.process_covariance(dt_s)
        self._commit(self.model.propagate(self.state, dt_s), P)

    def _correct(self, z: np.ndarray) -> np.ndarray:
        Lam, b, yWy = self.model.information(self.state, self.face_model_m, z)
        P, P_u = self.P, self.P[..., :, :6]
        rhs = np.concatenate([Lam @ P[..., :6, :], b[..., None]], axis=-1)
        solved = np.linalg.solve(_EYE6 + Lam @ P[..., :6, :6], rhs)
        delta = (P_u @ solved[..., 12:])[..., 0]
        self._commit(self.state.boxplus(delta), symmetric(P - P_u @ solved[..., :12]))
        return yWy - np.sum(b * delta[..., :6], axis=-1)


class PoseUKF(PoseFilter):
    """UKF with sigma points on the rotation manifold (paper, UKF steps 1–6, with ⊞ and ⊟).

    sigma points  χ_0 = x,  χ_i = x ⊞ ±(√((n+λ)P))_i,  n = 12, Merwe weights W^(m), W^(c)
    predict       χ_f = f(χ);  x⁻ = mean(χ_f): Σ W^(m) χ for T, v, ω, the weighted Karcher mean
                  (``geometry.rotations.weighted_quat_mean``) for q;  P⁻ = Σ W^(c)(χ_f ⊟ x⁻)(χ_f ⊟
                  x⁻)ᵀ + Q
    update        sigma points redrawn from (x⁻, P⁻) (as filterpy 2.0 does), deviations D_i;
                  Z = h(χ);  ẑ = Σ W^(m) Z;  S = Σ W^(c)(Z − ẑ)(Z − ẑ)ᵀ + R;  P_xz = Σ W^(c) D (Z −
                  ẑ)ᵀ; K = P_xz S⁻¹;  x = x⁻ ⊞ K(z − ẑ);  P = P⁻ − K S Kᵀ
    S (N·d square) is never formed: with A = (Z − ẑ)ᵀ and C = diag(W^(c)), S = R + A C Aᵀ and the
    Woodbury identity S⁻¹ = W − W A C (I + Aᵀ W A C)⁻¹ Aᵀ W needs one (2n+1)-square solve (and
    holds for a negative or zero W^(c)_0).
    """

    kind = "ukf"

    def _weights(self) -> tuple[np.ndarray, np.ndarray, float]:
        c = self.config
        return merwe_weights(ERROR_STATE_DIM, c.alpha, c.beta, c.kappa)

    def sigma_deviations(self, P: np.ndarray, spread: float) -> np.ndarray:
        """D (..., 2n+1, 12) = [0, +L_k, −L_k], L Lᵀ = (n+λ)P: the sigma points' error states."""
        columns = np.swapaxes(np.linalg.cholesky(spread * P), -1, -2)  # columns[k] = L[:, k]
        return np.concatenate([np.zeros_like(columns[..., :1, :]), columns, -columns], axis=-2)

    @staticmethod
    def state_mean(sigmas: HeadState, Wm: np.ndarray) -> tuple[HeadState, np.ndarray]:
        """Weighted mean x̄ of sigma states (..., 2n+1) (centred sums for T, v, ω; Karcher mean
        for q) and their deviations χ ⊟ x̄ (..., 2n+1, 12), whose rotation part the Karcher
        iteration has already computed."""
        quat, rotation_residuals = weighted_quat_mean_and_residuals(sigmas.quat, Wm)
        mean = HeadState(
            centred_mean(sigmas.position_m, Wm),
            quat,
            centred_mean(sigmas.velocity_m_s, Wm),
            centred_mean(sigmas.angular_velocity_rad_s, Wm),
        )
        deviations = np.concatenate(
            [
                sigmas.position_m - mean.position_m[..., None, :],
                rotation_residuals,
                sigmas.velocity_m_s - mean.velocity_m_s[..., None, :],
                sigmas.angular_velocity_rad_s - mean.angular_velocity_rad_s[..., None, :],
            ],
            axis=-1,
        )
        return mean, deviations

    def predict(self, dt_s: float) -> None:
        Wm, Wc, spread = self._weights()
        sigmas = self.state.expand().boxplus(self.sigma_deviations(self.P, spread))
        mean, dev = self.state_mean(self.model.propagate(sigmas, dt_s), Wm)
        P = weighted_outer(Wc, dev, dev) + self.model.process_covariance(dt_s)
        self._commit(mean, symmetric(P))

    def _correct(self, z: np.ndarray) -> np.ndarray:
        Wm, Wc, spread = self._weights()
        D = self.sigma_deviations(self.P, spread)
        Z = self.model.measure(self.state.expand().boxplus(D), self.face_model_m)
        Z = Z.reshape(Z.shape[:-2] + (-1,))  # (..., 2n+1, M)
        z_hat = centred_mean(Z, Wm)
        Zc = Z - z_hat[..., None, :]
        z_flat, w = flat_measurement(self.model, z)
        y = np.where(w > 0, z_flat - z_hat, 0.0)
        Pxz = weighted_outer(Wc, D, Zc)
        A, C = self._innovation_factors(Zc, Wc, z_flat, self.model.common_scale_variance(z))
        SiB = self._solve_innovation(
            A, w, C, np.concatenate([y[..., None], np.swapaxes(Pxz, -1, -2)], axis=-1)
        )
        Siy, G = SiB[..., 0], SiB[..., 1:]
        delta = (Pxz @ Siy[..., None])[..., 0]
        self._commit(self.state.boxplus(delta), symmetric(self.P - Pxz @ G))
        return np.sum(y * Siy, axis=-1)

    @staticmethod
    def _innovation_factors(
        Zc: np.ndarray, Wc: np.ndarray, z_flat: np.ndarray, scale_var: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(Zc, Wc) with S = R + Zcᵀ diag(Wc) Zc; under a common scale error (3D face_size,
        R = W⁻¹ + σ_ε² u uᵀ, ``pose.models``) u = z is one more row of Zc with weight σ_ε²
        (per head), so the same Woodbury solve carries the correlated R."""
        if not np.any(scale_var > 0):
            return Zc, Wc
        A = np.concatenate([Zc, z_flat[..., None, :]], axis=-2)
        C = np.concatenate(
            [np.broadcast_to(Wc, scale_var.shape + Wc.shape), scale_var[..., None]], axis=-1
        )
        return A, C

    @staticmethod
    def _solve_innovation(
        Zc: np.ndarray, w: np.ndarray, Wc: np.ndarray, B: np.ndarray
    ) -> np.ndarray:
        """S⁻¹ B by Woodbury (class docstring): W B − W A C (I + Aᵀ W A C)⁻¹ Aᵀ W B, A = Zcᵀ;
        Wc (K,) or per head (..., K)."""
        ZW = Zc * w[..., None, :]
        inner = np.eye(Wc.shape[-1]) + (ZW @ np.swapaxes(Zc, -1, -2)) * Wc[..., None, :]
        WB = w[..., None] * B
        X = np.linalg.solve(inner, Zc @ WB)
        return WB - np.swapaxes(ZW, -1, -2) @ (Wc[..., :, None] * X)


def _state_add(x: np.ndarray, dx: np.ndarray) -> np.ndarray:
    """filterpy ``state_add``: x ⊞ dx on the 12-vector [T, φ, v, ω] (``HeadState.to_vector``)."""
    return HeadState.from_vector(x).boxplus(dx).to_vector()


def _sigma_offset(x: np.ndarray, minus_offset: np.ndarray) -> np.ndarray:
    """filterpy ``MerweScaledSigmaPoints(subtract=…)``: it builds χ = subtract(x, ∓U_k), so
    subtract(x, −d) must be x ⊞ d."""
    return _state_add(x, -minus_offset)


def _residual_x(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """filterpy ``residual_x``: a ⊟ b."""
    return HeadState.from_vector(a).boxminus(HeadState.from_vector(b))


def _state_mean_fn(sigmas: np.ndarray, Wm: np.ndarray) -> np.ndarray:
    """filterpy ``x_mean_fn``: ``PoseUKF.state_mean`` of the sigma vectors (2n+1, 12)."""
    return PoseUKF.state_mean(HeadState.from_vector(sigmas), Wm)[0].to_vector()


class ReferencePoseUKF(PoseFilter):
    """The same manifold UKF on filterpy's ``UnscentedKalmanFilter`` (one head, no batch): its
    state is the 12-vector [T, φ = Log(q), v, ω] and the manifold enters only through filterpy's
    hooks ``residual_x`` (⊟), ``state_add`` (⊞), ``x_mean_fn`` (Karcher mean) and the sigma points'
    ``subtract``. Occluded landmarks leave z, h and R. Used as the oracle of ``PoseUKF``.
    """

    kind = "ukf"

    def __init__(
        self,
        config: PoseFilterConfig,
        face_model_m: np.ndarray,
        camera=None,
        batch_shape: tuple[int, ...] = (),
    ) -> None:
        if batch_shape:
            raise ValueError(
                "the reference (filterpy) pose UKF runs one head: batch_shape must be ()"
            )
        super().__init__(config, face_model_m, camera)

    def _filterpy(self):
        """A filterpy UKF loaded with the current (x, P) and sigma points drawn from them (filterpy
        is imported here: it pulls in scipy.stats, ≈ 1 s, which the fast filters and the node never
        need)."""
        from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

        c = self.config
        points = MerweScaledSigmaPoints(
            ERROR_STATE_DIM, c.alpha, c.beta, c.kappa, subtract=_sigma_offset
        )
        ukf = UnscentedKalmanFilter(
            dim_x=ERROR_STATE_DIM,
            dim_z=self.n_landmarks * self.model.measurement_dim,
            dt=1.0,
            hx=self._hx,
            fx=self._fx,
            points=points,
            x_mean_fn=_state_mean_fn,
            z_mean_fn=centered_weighted_mean,
            residual_x=_residual_x,
            state_add=_state_add,
        )
        ukf.x, ukf.P = self.state.to_vector(), self.P.copy()
        ukf.sigmas_f = points.sigma_points(ukf.x, ukf.P)
        return ukf

    def _fx(self, x: np.ndarray, dt: float) -> np.ndarray:
        return self.model.propagate(HeadState.from_vector(x), dt).to_vector()

    def _hx(self, x: np.ndarray, visible: np.ndarray) -> np.ndarray:
        return self.model.measure(HeadState.from_vector(x), self.face_model_m)[visible].ravel()

    def _load(self, ukf) -> None:
        if self.initialized:
            self.state, self.P = HeadState.from_vector(ukf.x), symmetric(ukf.P)

    def predict(self, dt_s: float) -> None:
        ukf = self._filterpy()
        ukf.Q = self.model.process_covariance(dt_s)
        ukf.predict(dt=dt_s)
        self._load(ukf)

    def _correct(self, z: np.ndarray) -> np.ndarray:
        visible = self.model.visible(z)
        if not np.any(visible):
            return np.array(np.nan)
        ukf = self._filterpy()
        m = int(visible.sum()) * self.model.measurement_dim
        u = z[visible].ravel()
        R = self.model.measurement_variances(z) * np.eye(m)
        R = R + self.model.common_scale_variance(z) * np.outer(u, u)
        ukf.update(u, R=R, visible=visible)
        self._load(ukf)
        return np.array(ukf.y @ ukf.SI @ ukf.y)


class CompiledPoseEKF(pose_compiled.EKFKernels, PoseEKF):
    """``PoseEKF`` with its predict and update compiled (``pose.compiled``, ``pose.kernel``)."""


class CompiledPoseUKF(pose_compiled.UKFKernels, PoseUKF):
    """``PoseUKF`` with its predict and update compiled (``pose.compiled``, ``pose.kernel``)."""


_FAST = {"ekf": PoseEKF, "ukf": PoseUKF}
_COMPILED = {"ekf": CompiledPoseEKF, "ukf": CompiledPoseUKF}


def make_pose_filter(
    kind: str,
    config: PoseFilterConfig,
    face_model_m: np.ndarray,
    camera=None,
    implementation: str = "fast",
    batch_shape: tuple[int, ...] = (),
) -> PoseFilter:
    """A pose filter: ``kind`` ekf|ukf, ``implementation`` fast (``compiled`` when numba imports
    and ``FACE_FILTER_POSE_KERNEL`` is not ``numpy``, else ``numpy``) | numpy (batched numpy,
    this module) | compiled (``pose.compiled``, the numba kernels) | reference (filterpy UKF;
    filterpy's EKF adds K y to the state with no ``state_add`` hook, so it has no manifold form).
    ``camera`` (focal_length, principal_point in px) is required by ``rigid_head_2d``. The
    kernels take one face model for all heads: a model per head, (..., N, 3) beyond (N, 3), runs
    the numpy filters (``compiled`` refuses it)."""
    if kind not in POSE_FILTER_KINDS:
        raise ValueError(f"filter kind must be one of {POSE_FILTER_KINDS}, got {kind!r}")
    per_head_model = np.ndim(face_model_m) > 2
    if implementation == "compiled" and per_head_model:
        raise ValueError(
            "the compiled pose filters take one face model (N, 3) for every head, "
            f"got {np.shape(face_model_m)}: use implementation 'numpy'"
        )
    if implementation == "fast" and per_head_model:
        implementation = "numpy"  # a face model per head (the pose experiment's estimated ones)
    if implementation in ("fast", "compiled"):
        choice = pose_compiled.kernel_choice()
        if implementation == "compiled" or choice in ("numba", "jit"):
            if not pose_compiled.available():
                raise ValueError(
                    "the compiled pose filters need numba (or a current ahead-of-time build, "
                    "python -m face_filter.core.pose.kernel_aot), and neither is there"
                )
            implementation = "compiled"
        elif choice == "auto" and pose_compiled.available():
            implementation = "compiled"
        if implementation == "compiled":
            return _COMPILED[kind](config, face_model_m, camera, batch_shape)
        implementation = "numpy"
    if implementation == "numpy":
        return _FAST[kind](config, face_model_m, camera, batch_shape)
    if implementation == "reference":
        if kind != "ukf":
            raise ValueError(
                "the pose EKF has no filterpy reference (filterpy's EKF has no state_add hook)"
            )
        return ReferencePoseUKF(config, face_model_m, camera, batch_shape)
    raise ValueError(
        f"implementation must be one of {POSE_IMPLEMENTATIONS}, got {implementation!r}"
    )
