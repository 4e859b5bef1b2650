"""Rigid-head RANSAC: find the landmarks that do not move with the head, before a filter update.

A face is close to rigid over one frame, so an outlier landmark (a detector's mislabelled point, a
spike) is one that no rigid motion of the others explains. Each hypothesis fits a rigid pose to a
minimal random subset of the visible landmarks, every landmark is scored by its residual, and the
hypothesis of least MSAC cost wins (Torr & Zisserman, CVIU 78(1), 2000):

    C = Σ_i min(r_i², τ²),   r_i = |z_i − g(R m_i + T)|,

with g the identity for 3D landmarks (τ in metres) and the pinhole projection π for pixels (τ in
px). The winner is refitted on its inliers and the landmarks are re-scored once; landmarks with
r_i ≥ τ are outliers. Minimal sets: 3 points for the 3D rigid fit (Kabsch), 4 points for 2D (PnP by
Gauss–Newton from the weak-perspective start; three points admit up to four P3P poses, four fix
one). Fewer visible landmarks than a minimal set plus one leave every landmark an inlier: there is
nothing to vote with.

Hypotheses are drawn from a generator the caller owns, so a run is reproducible from its seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from face_filter.core.pose.baselines import (
    pnp_gauss_newton,
    umeyama,
    weak_perspective_pose,
)
from face_filter.core.pose.models import camera_landmarks_m, project

MINIMAL_SET_3D = 3
MINIMAL_SET_2D = 4
DEFAULT_HYPOTHESES = 64
PNP_HYPOTHESIS_ITERATIONS = 5


@dataclass(frozen=True)
class RansacResult:
    """Outcome of one RANSAC run over N landmarks.

    Attributes
    ----------
    inliers : numpy.ndarray
        (N,) bool; False for outliers and for occluded (NaN) landmarks.
    rotation : numpy.ndarray
        (3, 3) rotation of the refitted pose (NaN if too few landmarks were visible).
    position_m : numpy.ndarray
        (3,) translation of the refitted pose, m.
    residuals : numpy.ndarray
        (N,) residual r_i of every landmark under the refitted pose (m or px); NaN if occluded,
        inf if the pose does not project it.
    """

    inliers: np.ndarray
    rotation: np.ndarray
    position_m: np.ndarray
    residuals: np.ndarray

    @property
    def outliers(self) -> np.ndarray:
        """(N,) bool: visible landmarks that the rigid motion does not explain."""
        return ~np.isnan(self.residuals) & ~self.inliers


def _minimal_sets(
    visible: np.ndarray, size: int, hypotheses: int, rng: np.random.Generator
) -> np.ndarray:
    """(hypotheses, size) indices into the landmarks, each row ``size`` distinct visible ones."""
    candidates = np.flatnonzero(visible)
    keys = rng.random((hypotheses, candidates.size))
    return candidates[np.argsort(keys, axis=1)[:, :size]]


def _msac_best(residuals: np.ndarray, threshold: float) -> int:
    """Index of the hypothesis (row) of least Σ min(r², τ²); occluded residuals (NaN) cost 0,
    unexplained ones (inf) τ²."""
    capped = np.minimum(np.nan_to_num(residuals, nan=0.0) ** 2, threshold**2)
    return int(np.argmin(capped.sum(axis=-1)))


def _result(
    residuals: np.ndarray, threshold: float, rotation: np.ndarray, position: np.ndarray
) -> RansacResult:
    inliers = np.isfinite(residuals) & (residuals < threshold)
    return RansacResult(inliers, rotation, position, residuals)


def _all_inliers(z: np.ndarray, visible: np.ndarray) -> RansacResult:
    residuals = np.where(visible, 0.0, np.nan)
    return RansacResult(visible.copy(), np.full((3, 3), np.nan), np.full(3, np.nan), residuals)


def _check(face_model_m: np.ndarray, z: np.ndarray, width: int, threshold: float) -> None:
    if face_model_m.shape[:-1] != z.shape[:-1] or z.shape[-1] != width or z.ndim != 2:
        raise ValueError(
            f"RANSAC takes one face: model (N, 3) and landmarks (N, {width}); "
            f"got {face_model_m.shape} and {z.shape}"
        )
    if not threshold > 0:
        raise ValueError(f"RANSAC threshold must be > 0, got {threshold}")


def rigid_ransac_3d(
    face_model_m: np.ndarray,
    landmarks_m: np.ndarray,
    threshold_m: float,
    rng: np.random.Generator,
    hypotheses: int = DEFAULT_HYPOTHESES,
) -> RansacResult:
    """RANSAC of a rigid pose z_i ≈ R m_i + T over 3D landmarks; r_i = |z_i − (R m_i + T)| (m).

    Parameters
    ----------
    face_model_m : numpy.ndarray
        (N, 3) the face model (or any reference shape, such as a filter's predicted landmarks), m.
    landmarks_m : numpy.ndarray
        (N, 3) the measured landmarks, m; a row with a NaN is occluded.
    threshold_m : float
        τ, the inlier bound on r_i, m (a few σ of the measurement noise).
    rng : numpy.random.Generator
        Draws the minimal sets.
    hypotheses : int
        Number of minimal sets tried.

    Returns
    -------
    RansacResult

    Examples
    --------
    >>> import numpy as np
    >>> model = np.random.default_rng(0).normal(scale=0.05, size=(20, 3))
    >>> z = model + [0.0, 0.0, 0.6]
    >>> z[3] += 0.03
    >>> result = rigid_ransac_3d(model, z, 0.005, np.random.default_rng(1))
    >>> np.flatnonzero(result.outliers).tolist()
    [3]
    """
    model, z = np.asarray(face_model_m, dtype=float), np.asarray(landmarks_m, dtype=float)
    _check(model, z, 3, threshold_m)
    visible = np.all(np.isfinite(z), axis=-1) & np.all(np.isfinite(model), axis=-1)
    if visible.sum() <= MINIMAL_SET_3D:
        return _all_inliers(z, visible)
    sets = _minimal_sets(visible, MINIMAL_SET_3D, hypotheses, rng)
    weights = np.zeros((hypotheses, z.shape[0]))
    np.put_along_axis(weights, sets, 1.0, axis=1)
    R, T, _ = umeyama(model, z, weights)
    residuals = _residuals_3d(R, T, model, z)
    best = _msac_best(residuals, threshold_m)
    seed = _result(residuals[best], threshold_m, R[best], T[best])
    R, T, _ = umeyama(model, z, seed.inliers.astype(float))
    if not np.all(np.isfinite(R)):
        return seed
    return _result(_residuals_3d(R, T, model, z), threshold_m, R, T)


def _residuals_3d(R: np.ndarray, T: np.ndarray, model: np.ndarray, z: np.ndarray) -> np.ndarray:
    return np.linalg.norm(z - camera_landmarks_m(R, T, model), axis=-1)


def rigid_ransac_2d(
    face_model_m: np.ndarray,
    pixels_px: np.ndarray,
    focal_length_px,
    principal_point_px,
    threshold_px: float,
    rng: np.random.Generator,
    hypotheses: int = DEFAULT_HYPOTHESES,
) -> RansacResult:
    """RANSAC of a rigid pose z_i ≈ π(R m_i + T) over 2D landmarks; r_i = |z_i − π(·)| (px).

    Each hypothesis is a 4-point PnP (weak-perspective start, a few Gauss–Newton steps); the
    winner is refitted on its inliers by the full per-frame PnP.

    Parameters
    ----------
    face_model_m : numpy.ndarray
        (N, 3) the face model, m.
    pixels_px : numpy.ndarray
        (N, 2) measured pixels; a row with a NaN is occluded.
    focal_length_px, principal_point_px : array_like
        (f_x, f_y) and (c_x, c_y) of the pinhole camera, px.
    threshold_px : float
        τ, the inlier bound on the reprojection residual, px.
    rng : numpy.random.Generator
        Draws the minimal sets.
    hypotheses : int
        Number of minimal sets tried.

    Returns
    -------
    RansacResult
    """
    model, z = np.asarray(face_model_m, dtype=float), np.asarray(pixels_px, dtype=float)
    _check(model, z, 2, threshold_px)
    camera = (np.asarray(focal_length_px, float), np.asarray(principal_point_px, float))
    visible = np.all(np.isfinite(z), axis=-1) & np.all(np.isfinite(model), axis=-1)
    if visible.sum() <= MINIMAL_SET_2D:
        return _all_inliers(z, visible)
    sets = _minimal_sets(visible, MINIMAL_SET_2D, hypotheses, rng)
    masked = np.full((hypotheses,) + z.shape, np.nan)
    rows = np.arange(hypotheses)[:, None]
    masked[rows, sets] = z[sets]
    with np.errstate(all="ignore"):
        start = weak_perspective_pose(model, masked, *camera)
        R, T = pnp_gauss_newton(
            model, masked, *camera, initial=start, iterations=PNP_HYPOTHESIS_ITERATIONS
        )
        residuals = _residuals_2d(R, T, model, z, camera)
    best = _msac_best(residuals, threshold_px)
    seed = _result(residuals[best], threshold_px, R[best], T[best])
    refit_pixels = np.where(seed.inliers[:, None], z, np.nan)
    with np.errstate(all="ignore"):
        R, T = pnp_gauss_newton(model, refit_pixels, *camera, initial=(R[best], T[best]))
        refined = _residuals_2d(R, T, model, z, camera)
    if not np.all(np.isfinite(refined[visible])):
        return seed
    return _result(refined, threshold_px, R, T)


def _residuals_2d(R, T, model, z, camera) -> np.ndarray:
    """|z_i − π(R m_i + T)| (px); NaN where z_i is occluded, inf where the pose projects nowhere
    (a degenerate hypothesis), so MSAC charges such a landmark the full τ²."""
    predicted = project(camera_landmarks_m(R, T, model), *camera)
    norm = np.linalg.norm(z - predicted, axis=-1)
    visible = np.all(np.isfinite(z), axis=-1)
    return np.where(visible, np.where(np.isfinite(norm), norm, np.inf), np.nan)


# The residual |z_i − (R x⁻_i + T)| of a clean landmark has σ_eff² = σ_m² + P⁻ per axis (~1.3 mm
# at 1 mm noise, more in the first frames, where P⁻ still holds P0); the χ²₃ 0.9999 bound on it is
# 4.6 σ_eff ≈ 6 mm. 8 mm leaves room for the first frames and still flags a 20 mm spike.
DEFAULT_GATE_THRESHOLD_M = 0.008
DEFAULT_REACQUIRE_FRAMES = 3


class RansacGate:
    """A ``LandmarkFilter`` whose update skips the landmarks that rigid-head RANSAC flags.

    Before each update, ``rigid_ransac_3d`` fits a rigid motion z_i ≈ R x⁻_i + T from the filter's
    predicted landmarks x⁻ (the prior, ``inner.positions`` after ``predict``) to the measured ones,
    per face of the batch; a landmark with residual ≥ τ is masked out of that update (predicted
    only), the others get the inner update unchanged. A landmark flagged ``reacquire_frames``
    times in a row restarts from its measurement (x = [z, 0], P = P0), as the χ² gate's
    landmarks do: a masked landmark is only extrapolated, so without this its residual grows and
    it would stay flagged for good. A landmark hidden in the previous frame is not masked (its
    prediction drifted through the occlusion; masking it keeps the drift for three more frames), as
    the χ² gate does. The rigid fit absorbs the head's common
    motion, so a manoeuvre the motion model lags (which a per-landmark χ² gate mistakes for
    outliers, ``core.robust.robust_filter``'s manoeuvre rule) moves every residual alike and flags
    nothing.
    Landmarks without a prior (new or never seen) are not voted on. The API is delegated as in
    ``core.robust.robust_filter.RobustFilter``; ``gated_total`` counts the masked landmark-updates.

    Parameters
    ----------
    inner : LandmarkFilter
        The filter to gate (any fast or reference EKF/UKF).
    threshold_m : float
        τ, the inlier bound on the RANSAC residual, m.
    hypotheses : int
        Minimal sets tried per face and frame.
    reacquire_frames : int
        Consecutive flags after which a landmark restarts from the measurement.
    seed : int
        Seed of the generator that draws the minimal sets (a run is reproducible from it).

    Examples
    --------
    >>> import numpy as np
    >>> from face_filter.core.filters import make_filter
    >>> from face_filter.core.filters.models import FilterConfig
    >>> rng = np.random.default_rng(0)
    >>> z = rng.normal(scale=0.05, size=(20, 3)) + [0.0, 0.0, 0.6]
    >>> gate = RansacGate(make_filter("ekf", FilterConfig(), 20))
    >>> gate.initialize(z)
    >>> gate.predict(1 / 30)
    >>> z2 = z.copy()
    >>> z2[3] += 0.02
    >>> _ = gate.update(z2)
    >>> gate.gated_total, bool(np.all(gate.last_gated[[3]]))
    (1, True)
    """

    def __init__(
        self,
        inner,
        threshold_m: float = DEFAULT_GATE_THRESHOLD_M,
        hypotheses: int = DEFAULT_HYPOTHESES,
        reacquire_frames: int = DEFAULT_REACQUIRE_FRAMES,
        seed: int = 0,
    ) -> None:
        if not threshold_m > 0:
            raise ValueError(f"RANSAC threshold must be > 0, got {threshold_m}")
        if reacquire_frames < 1:
            raise ValueError(f"reacquire_frames must be >= 1, got {reacquire_frames}")
        self.reacquire_frames = reacquire_frames
        self.inner = inner
        self.threshold_m = threshold_m
        self.hypotheses = hypotheses
        self.rng = np.random.default_rng(seed)
        self.gated_total = 0
        self.restarted_total = 0
        self.reset()

    kind = property(lambda self: self.inner.kind)
    config = property(lambda self: self.inner.config)
    n_landmarks = property(lambda self: self.inner.n_landmarks)
    batch_shape = property(lambda self: self.inner.batch_shape)
    initialized = property(lambda self: self.inner.initialized)
    positions = property(lambda self: self.inner.positions)
    position_variances = property(lambda self: self.inner.position_variances)
    x = property(lambda self: self.inner.x)
    P = property(lambda self: self.inner.P)
    sqrt_fallbacks = property(lambda self: self.inner.sqrt_fallbacks)

    def set_config(self, config) -> None:
        self.inner.set_config(config)

    def reset(self) -> None:
        """Forget the state and the runs of flags (the totals are kept)."""
        self.inner.reset()
        shape = self.inner.batch_shape + (self.inner.n_landmarks,)
        self.flagged_run = np.zeros(shape, dtype=int)
        self.last_gated = np.zeros(shape, dtype=bool)
        self.was_hidden = np.zeros(shape, dtype=bool)

    def initialize(self, z: np.ndarray, mask: np.ndarray | None = None) -> None:
        self.reset()
        self.inner.initialize(z, mask)

    def predict(self, dt_s: float) -> None:
        self.inner.predict(dt_s)

    def outliers(self, z: np.ndarray) -> np.ndarray:
        """(..., N) bool: the landmarks of z (..., N, 3) that RANSAC against the prior flags."""
        z = np.asarray(z, dtype=float)
        prior = np.where(self.inner.initialized[..., None], self.inner.positions, np.nan)
        flat_z = z.reshape(-1, self.n_landmarks, 3)
        flat_prior = prior.reshape(-1, self.n_landmarks, 3)
        flags = np.zeros(flat_z.shape[:2], dtype=bool)
        for b in range(flat_z.shape[0]):
            result = rigid_ransac_3d(
                flat_prior[b], flat_z[b], self.threshold_m, self.rng, self.hypotheses
            )
            flags[b] = result.outliers
        return flags.reshape(z.shape[:-1])

    def update(self, z: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """Mask the RANSAC outliers (class docstring), then the inner update; returns its NIS."""
        z = np.asarray(z, dtype=float)
        visible = np.all(np.isfinite(z), axis=-1)
        if mask is not None:
            visible &= np.asarray(mask, dtype=bool)
        flagged = self.outliers(z) & ~self.was_hidden
        self.was_hidden = ~visible & self.inner.initialized
        restart = flagged & (self.flagged_run >= self.reacquire_frames)
        if mask is not None:
            restart &= np.asarray(mask, dtype=bool)
        reject = flagged & ~restart
        keep = ~flagged if mask is None else ~flagged & np.asarray(mask, dtype=bool)
        self.flagged_run = np.where(reject, self.flagged_run + 1, 0)
        self.last_gated = reject
        self.gated_total += int(reject.sum())
        self.restarted_total += int(restart.sum())
        nis = self.inner.update(z, keep)
        if restart.any():
            self.inner.reinitialize_landmarks(z, restart)
        return nis


class RansacPoseGate:
    """A pose filter whose measurements first lose the landmarks rigid-head RANSAC of the face
    model flags: the rigid-head models' outlier rule (the paper's RANSAC proposal).

    Before each ``initialize`` and ``update``, ``rigid_ransac_3d`` (rigid_head_3d: z_i ≈ R m_i + T,
    τ in m) or ``rigid_ransac_2d`` (rigid_head_2d: z_i ≈ π(R m_i + T), τ in px, the filter's
    camera) runs on each face's measured landmarks against the filter's face model m; a landmark
    with r_i ≥ τ becomes NaN (occluded) for that step, the others reach the inner filter
    unchanged. Unlike the landmark filters' ``RansacGate`` no restart rule is needed: the pose
    carries every landmark, so a flagged one is predicted from the head and can be accepted again
    as soon as it agrees. Every other attribute is the inner filter's (read and written through),
    so the gate stands wherever a ``PoseFilter`` does; ``gated_total`` counts the masked
    landmark-updates, ``last_gated`` holds the last step's flags.

    Parameters
    ----------
    inner : PoseFilter
        The pose EKF or UKF to gate.
    threshold : float
        τ, m for rigid_head_3d, px for rigid_head_2d.
    hypotheses : int
        Minimal sets tried per face and frame.
    seed : int
        Seed of the generator that draws the minimal sets.
    """

    _OWN = frozenset({"inner", "threshold", "hypotheses", "rng", "gated_total", "last_gated"})

    def __init__(
        self, inner, threshold: float, hypotheses: int = DEFAULT_HYPOTHESES, seed: int = 0
    ) -> None:
        if not threshold > 0:
            raise ValueError(f"RANSAC threshold must be > 0, got {threshold}")
        if hypotheses < 1:
            raise ValueError(f"RANSAC hypotheses must be >= 1, got {hypotheses}")
        self.inner = inner
        self.threshold = float(threshold)
        self.hypotheses = int(hypotheses)
        self.rng = np.random.default_rng(seed)
        self.gated_total = 0
        self.last_gated = np.zeros(inner.batch_shape + (inner.n_landmarks,), dtype=bool)

    def __getattr__(self, name: str):
        return getattr(self.__dict__["inner"], name)

    def __setattr__(self, name: str, value) -> None:
        if name in RansacPoseGate._OWN:
            object.__setattr__(self, name, value)
        else:
            setattr(self.inner, name, value)

    def outliers(self, z: np.ndarray) -> np.ndarray:
        """(..., N) bool: the landmarks of z (..., N, d) that RANSAC of the face model flags."""
        z = np.asarray(z, dtype=float)
        flat = z.reshape((-1,) + z.shape[-2:])
        model = np.asarray(self.inner.face_model_m, dtype=float)
        models = np.broadcast_to(model, z.shape[:-2] + model.shape[-2:]).reshape(
            -1, *model.shape[-2:]
        )
        flags = np.zeros(flat.shape[:2], dtype=bool)
        for b in range(flat.shape[0]):
            flags[b] = self._ransac(models[b], flat[b]).outliers
        return flags.reshape(z.shape[:-1])

    def _ransac(self, model_m: np.ndarray, z: np.ndarray) -> RansacResult:
        if z.shape[-1] == 3:
            return rigid_ransac_3d(model_m, z, self.threshold, self.rng, self.hypotheses)
        camera = self.inner.camera
        return rigid_ransac_2d(
            model_m,
            z,
            camera.focal_length,
            camera.principal_point,
            self.threshold,
            self.rng,
            self.hypotheses,
        )

    def _gated(self, z: np.ndarray) -> np.ndarray:
        z = np.asarray(z, dtype=float)
        flags = self.outliers(z)
        self.last_gated = flags
        self.gated_total += int(flags.sum())
        return np.where(flags[..., None], np.nan, z)

    def initialize(self, z: np.ndarray) -> None:
        self.inner.initialize(self._gated(z))

    def update(self, z: np.ndarray) -> np.ndarray:
        """The inner update of z without the RANSAC outliers; its NIS."""
        return self.inner.update(self._gated(z))
