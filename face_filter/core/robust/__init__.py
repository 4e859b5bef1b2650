"""Robust estimation around the filters: gating, Huber updates and adaptive R/Q
(``robust_filter``), and rigid-head RANSAC for outlier landmarks (``robust.ransac``)."""
