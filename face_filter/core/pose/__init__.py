"""Rigid-head pose: models (``models``), the error-state EKF and manifold UKF (``filters``), their
compiled steps (``kernel``, ``kernel_ukf``, ``compiled``, ``kernel_aot``), per-frame fits
(``baselines``), the RTS smoother on SO(3) (``smoother``) and a tracker with an estimated face
model (``tracking``)."""
