"""Landmark filters: one API (``LandmarkFilterAPI``), the fast per-coordinate filters and the
filterpy full-state reference, built by ``make_filter``.

Modules
-------
``base``
    The API protocols, ``LandmarkFilter`` (landmark bookkeeping shared by every filter) and the
    numerical helpers (visibility, Merwe weights, square roots, NIS).
``kalman``
    ``BatchedFilter`` and its EKF and UKF on m × m axis blocks (the general fast form).
``scalar``
    The closed-form per-coordinate paths ``make_filter`` builds: ``ScalarAxisEKF``/``UKF`` for
    one-state axes, ``VelocityAxisEKF``/``UKF`` for constant velocity.
``reference``
    filterpy's EKF and UKF over the full 3N (or 6N) state, the oracle of the fast filters
    (imported on demand: it loads scipy).
"""

from __future__ import annotations

from face_filter.core.filters.base import (
    CorrectableFilter,
    LandmarkFilter,
    LandmarkFilterAPI,
    axis_weights,
    centered_weighted_mean,
    landmark_nis,
    merwe_weights,
    psd_sqrt_lower,
    small_cholesky,
    small_matmul,
    visible_landmarks,
)
from face_filter.core.filters.kalman import BatchedEKF, BatchedFilter, BatchedUKF
from face_filter.core.filters.models import FilterConfig, make_model
from face_filter.core.filters.scalar import (
    ScalarAxisEKF,
    ScalarAxisUKF,
    VelocityAxisEKF,
    VelocityAxisUKF,
)

FILTER_KINDS = ("ekf", "ukf")
# Every filter_type of the filter node: these two, core.filters.hybrid's and
# core.filters.one_euro's.
FILTER_TYPES = FILTER_KINDS + ("hybrid", "one_euro")
IMPLEMENTATIONS = ("fast", "reference")

_FAST = {
    ("ekf", 1): ScalarAxisEKF,
    ("ukf", 1): ScalarAxisUKF,
    ("ekf", 2): VelocityAxisEKF,
    ("ukf", 2): VelocityAxisUKF,
}

__all__ = [
    "FILTER_KINDS",
    "FILTER_TYPES",
    "IMPLEMENTATIONS",
    "BatchedEKF",
    "BatchedFilter",
    "BatchedUKF",
    "CorrectableFilter",
    "LandmarkFilter",
    "LandmarkFilterAPI",
    "ScalarAxisEKF",
    "ScalarAxisUKF",
    "VelocityAxisEKF",
    "VelocityAxisUKF",
    "axis_weights",
    "centered_weighted_mean",
    "landmark_nis",
    "make_filter",
    "merwe_weights",
    "psd_sqrt_lower",
    "small_cholesky",
    "small_matmul",
    "visible_landmarks",
]


def make_filter(
    kind: str,
    config: FilterConfig,
    n_landmarks: int,
    implementation: str = "fast",
    batch_shape: tuple[int, ...] = (),
    shared_covariance: bool = False,
) -> LandmarkFilter:
    """Build the landmark filter every caller uses.

    Parameters
    ----------
    kind : {"ekf", "ukf"}
        The Kalman step (``hybrid`` and ``one_euro`` have their own classes in
        ``core.filters.hybrid``
        and ``core.filters.one_euro``).
    config : FilterConfig
        Model and noise parameters; ``config.model`` picks the per-coordinate path (one state
        per axis for static/random_walk, [p, v] for constant_velocity).
    n_landmarks : int
        N ≥ 1, the landmarks of one face.
    implementation : {"fast", "reference"}
        ``fast``: the closed-form per-coordinate filters of ``scalar`` (vectorised over
        ``batch_shape``); ``reference``: filterpy over the full 3N (or 6N) state, one sequence at
        a time, slow, the oracle the fast filters are tested against to 1e-9 relative.
    batch_shape : tuple of int
        Leading shape of independent faces or realizations (fast only); measurements are then
        (*batch_shape, N, 3).
    shared_covariance : bool
        Fast only: one covariance block for every landmark while they all update together
        (``kalman.BatchedFilter``); same numbers, less work for large batches.

    Returns
    -------
    LandmarkFilter
        An object with the ``LandmarkFilterAPI`` (and, fast path, ``CorrectableFilter``) API.

    Raises
    ------
    ValueError
        For an unknown ``kind`` or ``implementation``, or a batch with the reference.

    Examples
    --------
    >>> import numpy as np
    >>> from face_filter.core.filters import make_filter
    >>> from face_filter.core.filters.models import FilterConfig
    >>> filt = make_filter("ukf", FilterConfig(model="constant_velocity"), n_landmarks=2)
    >>> filt.initialize(np.array([[0.0, 0.0, 0.6], [0.05, 0.0, 0.6]]))
    >>> filt.predict(1 / 30)
    >>> nis = filt.update(np.array([[0.001, 0.0, 0.6], [np.nan, np.nan, np.nan]]))
    >>> nis.shape, bool(np.isnan(nis[1]))
    ((2,), True)
    >>> filt.positions.shape
    (2, 3)
    """
    if kind not in FILTER_KINDS:
        raise ValueError(f"filter kind must be one of {FILTER_KINDS}, got {kind!r}")
    if implementation == "fast":
        return _FAST[(kind, make_model(config).axis_dim)](
            config, n_landmarks, batch_shape, shared_covariance
        )
    if implementation == "reference":
        if batch_shape:
            raise ValueError(
                "the reference (filterpy) filters run one sequence at a time: "
                "batch_shape must be ()"
            )
        from face_filter.core.filters.reference import REFERENCE_FILTERS

        return REFERENCE_FILTERS[kind](config, n_landmarks)
    raise ValueError(f"implementation must be one of {IMPLEMENTATIONS}, got {implementation!r}")
