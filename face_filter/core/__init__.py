"""Numpy-only core: motion/measurement models, EKF/UKF filters, geometry and metrics."""
