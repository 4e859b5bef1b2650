"""One table row per ROS parameter: name, settings field, type (the default's), unit, range.

A :class:`Param` is everything the application knows about one parameter: the name the user
types (``ukf.alpha``), the field of the typed settings it fills (``config.alpha``: attribute
``alpha`` of the settings' ``config`` group), the default (its Python type is the ROS parameter
type: ``float`` is DOUBLE, ``int`` INTEGER, ``bool`` BOOL, ``str`` STRING, ``list`` STRING_ARRAY),
the description with its unit, an inclusive range [low, high] or string choices, and whether it is
read-only (fixed at start-up) or live (``ros2 param set``).

:func:`resolve` checks every value against its row and returns ``{name: value}``; an invalid value
raises :class:`SettingsError` whose one line names the parameter as the user typed it and what it
accepts (``invalid parameter 'ukf.alpha' = 2.0: must be a float in [1e-06, 1.0]``). Nodes turn
the rows into ``ParameterDescriptor`` objects (``nodes.common``); replay resolves the same rows,
so both accept and refuse the same values.

Examples
--------
>>> row = Param("dt", 0.0, "Fixed time step, s", low=0.0, high=10.0, field="timing.dt_s")
>>> resolve((row,), {"dt": 0.5})
{'dt': 0.5}
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any


class SettingsError(ValueError):
    """Parameters that build no valid settings; the text is one line naming the parameter(s)."""


@dataclass(frozen=True)
class Param:
    """One ROS parameter (module docstring). ``field`` is ``group.attribute`` of the settings
    object it fills, or ``""`` for a parameter the node reads itself (QoS, diagnostics period)."""

    name: str
    default: Any
    description: str
    low: float | int | None = None
    high: float | int | None = None
    choices: tuple[str, ...] = ()
    read_only: bool = False
    constraints: str = ""
    field: str = ""

    def allowed(self) -> str:
        """Human text of the accepted values, e.g. ``a float in [0.0, 1.0]``."""
        if self.choices:
            text = "one of " + ", ".join(repr(c) for c in self.choices)
        elif isinstance(self.default, bool):
            text = "true or false"
        elif isinstance(self.default, float):
            text = f"a float in [{self.low}, {self.high}]" if self.low is not None else "a float"
        elif isinstance(self.default, int):
            text = (
                f"an integer in [{self.low}, {self.high}]"
                if self.low is not None
                else "an integer"
            )
        elif isinstance(self.default, list):
            text = "a list of strings"
        else:
            text = "a string"
        return f"{text}; {self.constraints}" if self.constraints else text

    def error(self, value: Any = None) -> str:
        """The one-line error for a bad value of this parameter."""
        shown = "" if value is None else f" = {value!r}"
        return f"invalid parameter '{self.name}'{shown}: must be {self.allowed()}"

    def check(self, value: Any) -> Any:
        """``value`` if it fits this row: the ROS type of the default (no conversion: an integer
        is not a float, a bool not an integer), inside [low, high], one of the choices; else
        SettingsError (:meth:`error`). The range is strict: rclpy's own check lets a value a
        relative 1e-6 beyond an end through, which this one refuses."""
        if not _same_type(self.default, value):
            raise SettingsError(f"{self.error(value)} (got {type(value).__name__})")
        if self.low is not None and not (self.low <= value <= self.high and not _is_nan(value)):
            raise SettingsError(self.error(value))
        if self.choices and value not in self.choices:
            raise SettingsError(self.error(value))
        return value


def _same_type(default: Any, value: Any) -> bool:
    if isinstance(default, list):
        return isinstance(value, list) and all(isinstance(v, str) for v in value)
    return type(value) is type(default)


def _is_nan(value: Any) -> bool:
    return isinstance(value, float) and math.isnan(value)


def defaults(table: Iterable[Param]) -> dict[str, Any]:
    """``{name: default}`` of every row."""
    return {row.name: row.default for row in table}


def resolve(table: Iterable[Param], values: Mapping[str, Any]) -> dict[str, Any]:
    """Every row's value: ``values[name]`` (checked, :meth:`Param.check`) or the default. Names of
    ``values`` that no row has are ignored here (:func:`undeclared` lists them)."""
    resolved = {}
    for row in table:
        resolved[row.name] = row.check(values[row.name]) if row.name in values else row.default
    return resolved


def undeclared(table: Iterable[Param], names: Iterable[str]) -> list[str]:
    """The ``names`` no row of ``table`` declares (``use_sim_time``, which rclpy declares on every
    node, excepted), sorted."""
    known = {row.name for row in table} | {"use_sim_time"}
    return sorted(set(names) - known)


def grouped(table: Iterable[Param], values: Mapping[str, Any], group: str) -> dict[str, Any]:
    """``{attribute: value}`` of the rows whose field is ``group.attribute``."""
    prefix = f"{group}."
    return {
        row.field[len(prefix) :]: values[row.name]
        for row in table
        if row.field.startswith(prefix) and row.name in values
    }
