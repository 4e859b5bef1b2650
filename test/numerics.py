"""Tolerances from error analysis, for tests that compare two computations of the same number.

Two mathematically equal computations in IEEE double differ by rounding, and what decides whether a
CPU's BLAS kernel (OpenBLAS picks one per CPU: Prescott, Sandybridge, Haswell, SkylakeX, Zen, …;
they sum in different orders) turns a green test red is how large that difference can be, not what
it was on the machine where the test was written. Rules used by the tests:

- **Direct computation of a well-scaled value** (a few products and sums of numbers of size
  ``scale``): ``|Δ| ≤ n_ops · eps · scale`` (Higham, Accuracy and Stability of Numerical
  Algorithms, §3.1: γ_n = n·u/(1 − n·u)). :func:`rounding_tolerance`.
- **A linear solve or an inverse** with condition number κ: relative error ≤ c · κ · eps (Higham
  §7.1); c = the dimension.
- **Two implementations of one Kalman filter** (a fast filter against filterpy's): the states
  differ by the rounding of every step *and* by the stopping tolerance of any iteration (the
  Karcher mean of the rotations stops when a step is below ``tol_rad``), both carried into every
  state through the gain. Measured in units of the filter's own standard deviation (whitened,
  ``|Δx_i| / √P_ii``), a perturbation δ of the rotation mean moves state i by at most
  κ(C) · δ / σ_rot, where C is P's correlation matrix (κ(C) bounds how far a unit change in
  one whitened coordinate can reach the others) and σ_rot the smallest rotation standard deviation;
  rounding adds eps of each state's own size: :func:`filter_agreement_bound`. The filter forgets
  old errors (its closed loop is contracting), so the bound does not grow with the steps.
- **A scaled UKF against an EKF** (equal on a linear model): :func:`ukf_relative_rounding`.
"""

from __future__ import annotations

import numpy as np

EPS = float(np.finfo(float).eps)


def rounding_tolerance(scale: float, n_ops: int = 16) -> float:
    """``n_ops · eps · scale``: the rounding bound of a direct computation of ``n_ops`` operations
    on numbers of size ``scale``."""
    return n_ops * EPS * float(scale)


def whitened(difference: np.ndarray, P: np.ndarray) -> np.ndarray:
    """``|Δ_i| / √P_ii``: a state difference in units of the filter's standard deviations."""
    return np.abs(difference) / np.sqrt(np.diagonal(P, axis1=-2, axis2=-1))


def correlation_condition(P: np.ndarray) -> float:
    """κ₂ of P's correlation matrix C = D^-1/2 P D^-1/2 (D = diag P): the conditioning that is left
    once every state is measured in its own standard deviation."""
    sd = np.sqrt(np.diagonal(P))
    return float(np.linalg.cond(P / np.outer(sd, sd)))


def filter_agreement_bound(
    P: np.ndarray, state_scale: np.ndarray, iteration_tol: float = 0.0, smallest_sd: float = 1.0
) -> float:
    """The whitened disagreement two implementations of one filter may show (module docstring):
    ``10 κ(C) · (iteration_tol / smallest_sd + n · eps · max_i |x_i| / σ_i)``: each state is
    rounded to eps of its own size |x_i| (``state_scale``: a position of 0.6 m known to 0.1 mm is
    6000 of its σ, so its last bit is 6000 eps whitened), n = the state dimension; the factor 10
    covers the second-order terms the first-order analysis leaves out (the gain itself moves with
    the perturbed mean)."""
    sd = np.sqrt(np.diagonal(P))
    n = P.shape[-1]
    scale = float(np.max(np.abs(state_scale) / sd))
    return 10.0 * correlation_condition(P) * (iteration_tol / smallest_sd + n * EPS * scale)


def ukf_relative_rounding(alpha: float, n_ops: int = 16) -> float:
    """The relative rounding of a scaled UKF's covariance, gain and update: its sigma weights have
    magnitude |W₀| ≈ 1/α² and opposite signs, so their sums cancel about 1/α² of the digits
    (Julier's scaled unscented transform): ``n_ops · eps / α²``. At α = 1e-3 that is 3.6e-9, the
    reason a UKF agrees with an EKF on a linear model only to ~1e-10 relative and why the
    comparisons are bounded by this figure, not by eps."""
    return n_ops * EPS / alpha**2
