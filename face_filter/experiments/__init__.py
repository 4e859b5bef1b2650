"""Offline runs: the paper's experiments, figures and reports."""
