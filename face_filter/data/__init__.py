"""Datasets: the UPNA Head Pose Database loader, the synthetic UPNA-like generator, noise models."""
