"""Validation shared by the filter configurations (``models.FilterConfig``,
``pose.models.PoseFilterConfig``): one wording for every error, naming the field."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np


class ConfigFieldError(ValueError):
    """A field whose value cannot run with the others: ``field``, ``value`` and why
    (``reason``), so that a caller can name the field as its user types it."""

    def __init__(self, field: str, value: object, reason: str) -> None:
        super().__init__(f"{field} = {value!r}: {reason}")
        self.field, self.value, self.reason = field, value, reason


def require_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    """``value`` must be one of ``choices``."""
    if value not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {value!r}")


def require_finite(config: object, names: Iterable[str], *, positive: bool = False) -> None:
    """Each named field is finite and ≥ 0 (> 0 with ``positive``)."""
    for name in names:
        value = getattr(config, name)
        if not (np.isfinite(value) and (value > 0.0 if positive else value >= 0.0)):
            raise ValueError(
                f"{name} must be finite and {'>' if positive else '>='} 0, got {value!r}"
            )


def require_sigma_alpha(alpha: float) -> None:
    """The Merwe spread α lies in (0, 1]."""
    if not (np.isfinite(alpha) and 0.0 < alpha <= 1.0):
        raise ValueError(f"alpha must be in (0, 1], got {alpha!r}")
