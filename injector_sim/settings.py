"""A declared setting: a node parameter that is not a model parameter, with its one validator.

Each setting is declared once (default, description, range, whether the minimum is exclusive);
:meth:`Setting.check` is the only validator of its values, at startup and for runtime changes,
and the ROS descriptor is derived from the same fields (:mod:`injector_sim.ros.parameters`), so
the range rclpy enforces and the one checked here agree. ROS-free.
"""

from __future__ import annotations

import array
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from injector_sim.model.params import ParameterError


def range_text(minimum: float | None, maximum: float | None, exclusive_minimum: bool) -> str:
    """The bounds as constraints, e.g. ``> 0 and <= 3600`` ('' without bounds)."""
    parts = []
    if minimum is not None:
        parts.append(('> ' if exclusive_minimum else '>= ') + f'{minimum:g}')
    if maximum is not None:
        parts.append(f'<= {maximum:g}')
    return ' and '.join(parts)


@dataclass(frozen=True)
class Setting:
    """A setting's declaration. The type is the default's (bool, int, float, str, or a list of
    str or of int); ``minimum``/``maximum`` bound numbers, ``check_value`` checks further a
    value of the right type (names, faults) by raising :class:`ParameterError`."""

    default: object
    description: str
    read_only: bool = False
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: bool = False
    check_value: Callable[[str, Any], None] | None = None

    @property
    def kind(self) -> type:
        """bool, int, float, str or list."""
        for kind in (bool, int, float, str):
            if isinstance(self.default, kind):
                return kind
        return list

    @property
    def item_kind(self) -> type:
        """Type of a list setting's entries (from the default's first entry; str if empty)."""
        return int if self.default and isinstance(self.default[0], int) else str

    def allowed(self) -> str:
        """What a valid value is, in words (for messages and descriptors)."""
        if self.kind is bool:
            return 'true or false'
        if self.kind is str:
            return 'a string'
        if self.kind is list:
            return f'a list of {"integers" if self.item_kind is int else "strings"}'
        bounds = range_text(self.minimum, self.maximum, self.exclusive_minimum)
        what = 'an integer' if self.kind is int else 'a finite number'
        return f'{what} {bounds}' if bounds else what

    def check(self, name: str, value: Any) -> None:
        """Raise :class:`ParameterError` naming ``name`` unless ``value`` is allowed."""
        kind = self.kind
        if kind is bool or kind is str:
            ok = isinstance(value, kind)
        elif kind is list:
            ok = isinstance(value, list | tuple | array.array) and all(
                isinstance(v, self.item_kind) and not isinstance(v, bool) for v in value)
        else:
            number = int if kind is int else int | float
            ok = (isinstance(value, number) and not isinstance(value, bool)
                  and math.isfinite(value) and self._in_range(value))
        if not ok:
            raise ParameterError(f'{name}={value!r} is not allowed: expected {self.allowed()}')
        if self.check_value is not None:
            self.check_value(name, value)

    def _in_range(self, value: float) -> bool:
        low, high = self.minimum, self.maximum
        if low is not None and (value <= low if self.exclusive_minimum else value < low):
            return False
        return high is None or value <= high
