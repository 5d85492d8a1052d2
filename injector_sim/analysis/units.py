"""Quantities with units for user data (datasheets, trace columns): parsing to SI and sanity.

The SI unit of a quantity is the one the model uses (``InjectorParams`` field metadata, pulse
report suffixes). A user value is a number with a unit (``'2.17 ms'``, ``'3 bar'``,
``'14.2 g/min'``); :func:`to_si` converts it after checking the unit measures the right thing.
:func:`check_plausible` refuses values no injector has (a coil of 3000 ohm, a current of 3500 A),
which is how a wrong unit usually shows.
"""

from __future__ import annotations

import math
import re
from typing import Any

from injector_sim.errors import InputError

# SI unit -> {accepted spelling: factor to SI}. Spellings are matched case-sensitively first
# (mA vs MA), then case-insensitively when unambiguous.
UNITS: dict[str, dict[str, float]] = {
    's': {'s': 1.0, 'ms': 1e-3, 'us': 1e-6, 'µs': 1e-6, 'ns': 1e-9},
    'kg': {'kg': 1.0, 'g': 1e-3, 'mg': 1e-6, 'ug': 1e-9, 'µg': 1e-9},
    'm': {'m': 1.0, 'cm': 1e-2, 'mm': 1e-3, 'um': 1e-6, 'µm': 1e-6},
    'ohm': {'ohm': 1.0, 'Ω': 1.0, 'mohm': 1e-3, 'mΩ': 1e-3, 'kohm': 1e3, 'kΩ': 1e3},
    'H': {'H': 1.0, 'mH': 1e-3, 'uH': 1e-6, 'µH': 1e-6},
    'Pa': {'Pa': 1.0, 'hPa': 1e2, 'kPa': 1e3, 'MPa': 1e6, 'bar': 1e5, 'mbar': 1e2,
           'psi': 6894.757293168},
    'V': {'V': 1.0, 'mV': 1e-3, 'kV': 1e3},
    'A': {'A': 1.0, 'mA': 1e-3, 'uA': 1e-6, 'µA': 1e-6},
    'kg/s': {'kg/s': 1.0, 'g/s': 1e-3, 'mg/s': 1e-6, 'mg/ms': 1e-3, 'g/min': 1e-3 / 60.0,
             'kg/h': 1.0 / 3600.0, 'g/h': 1e-3 / 3600.0},
    'N/m': {'N/m': 1.0, 'N/mm': 1e3},
    'm^2': {'m^2': 1.0, 'm2': 1.0, 'cm^2': 1e-4, 'cm2': 1e-4, 'mm^2': 1e-6, 'mm2': 1e-6},
    'H/m': {'H/m': 1.0, 'mH/mm': 1.0},
    'K': {'K': 1.0},
    'Hz': {'Hz': 1.0, 'kHz': 1e3, 'MHz': 1e6},
    'N s/m': {'N s/m': 1.0, 'Ns/m': 1.0},
    'kg/m^3': {'kg/m^3': 1.0, 'kg/m3': 1.0},
    'm/s^2': {'m/s^2': 1.0, 'm/s2': 1.0},
    'N': {'N': 1.0, 'mN': 1e-3},
}

DIMENSION_NAMES = {'s': 'a time', 'kg': 'a mass', 'm': 'a length', 'ohm': 'a resistance',
                   'H': 'an inductance', 'Pa': 'a pressure', 'V': 'a voltage', 'A': 'a current',
                   'kg/s': 'a mass flow', 'N/m': 'a stiffness', 'm^2': 'an area',
                   'K': 'a temperature', 'Hz': 'a frequency', 'N': 'a force', '': 'a number'}

# SI unit -> (low, high, what it would mean): values an injector or its bench can have.
PLAUSIBLE: dict[str, tuple[float, float]] = {
    's': (1e-6, 0.2),
    'kg': (1e-9, 1.0),
    'm': (1e-6, 0.05),
    'ohm': (0.1, 100.0),
    'H': (1e-5, 1.0),
    'Pa': (1e4, 2e6),
    'V': (0.5, 100.0),
    'A': (1e-4, 50.0),
    'kg/s': (1e-6, 0.1),
    'N/m': (1.0, 1e6),
    'm^2': (1e-9, 1e-3),
}
"""Ranges per SI unit wide enough for any low-pressure injector, narrow enough to catch a value
given in the wrong unit (milli-/kilo- prefixes, bar vs Pa)."""

_NUMBER = re.compile(r'^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(.*?)\s*$')


class UnitError(InputError):
    """A value whose unit is missing, unknown, of the wrong kind, or implausible."""


def _lookup(unit: str, si_unit: str) -> float | None:
    table = UNITS.get(si_unit, {si_unit: 1.0} if si_unit else {})
    if unit in table:
        return table[unit]
    folded = [v for k, v in table.items() if k.lower() == unit.lower()]
    return folded[0] if len(set(folded)) == 1 else None


def dimension_of(unit: str) -> str | None:
    """The SI unit that ``unit`` measures (``'ms'`` -> ``'s'``), or None when unknown."""
    for si_unit, table in UNITS.items():
        if unit in table:
            return si_unit
    for si_unit in UNITS:
        if _lookup(unit, si_unit) is not None:
            return si_unit
    return None


def unit_factor(unit: str, si_unit: str, what: str) -> float:
    """Factor from ``unit`` to ``si_unit``; :class:`UnitError` naming ``what`` if it does not
    measure the same thing."""
    if unit in ('', '1') and si_unit == '':
        return 1.0
    factor = _lookup(unit, si_unit)
    if factor is not None:
        return factor
    measures = dimension_of(unit)
    expected = DIMENSION_NAMES.get(si_unit, si_unit or 'a number')
    accepted = ', '.join(UNITS.get(si_unit, {si_unit: 1}).keys()) or 'no unit'
    if measures is not None:
        raise UnitError(f'{what}: unit {unit!r} is {DIMENSION_NAMES.get(measures, measures)}, '
                        f'expected {expected} ({accepted})')
    raise UnitError(f'{what}: unknown unit {unit!r}, expected {expected} ({accepted})')


def split_quantity(value: Any, what: str) -> tuple[float, str]:
    """``'2.17 ms'`` -> (2.17, 'ms'); a bare number -> (number, '')."""
    if isinstance(value, bool):
        raise UnitError(f'{what}: {value!r} is not a number')
    if isinstance(value, int | float):
        number, unit = float(value), ''
    elif isinstance(value, str):
        match = _NUMBER.match(value)
        if not match:
            raise UnitError(f'{what}: cannot read {value!r} as a number with a unit '
                            "(e.g. '2.17 ms')")
        number, unit = float(match.group(1)), match.group(2)
    else:
        raise UnitError(f'{what}: {value!r} is not a number with a unit')
    if not math.isfinite(number):
        raise UnitError(f'{what}: {value!r} is not finite')
    return number, unit


def to_si(value: Any, si_unit: str, what: str, *, default_unit: str | None = None) -> float:
    """``value`` (number with a unit, or a bare number in ``default_unit``) in ``si_unit``.

    A bare number is refused for a dimensioned quantity unless ``default_unit`` says what it is
    in: a datasheet must say whether 2.17 is ms or s."""
    number, unit = split_quantity(value, what)
    if not unit:
        if default_unit is None and si_unit:
            raise UnitError(f'{what}: {value!r} has no unit; write e.g. '
                            f"'{number:g} {next(iter(UNITS.get(si_unit, {si_unit: 1})))}'")
        unit = default_unit if default_unit is not None else ''
    return number * unit_factor(unit, si_unit, what)


def format_si(value: float | None, si_unit: str, digits: int = 4) -> str:
    """``value`` in a readable prefixed unit (0.00217 s -> '2.17 ms')."""
    if value is None or not math.isfinite(value):
        return 'n/a'
    preferred = {'s': 'ms', 'kg': 'mg', 'm': 'mm', 'H': 'mH', 'Pa': 'bar', 'kg/s': 'g/s',
                 'm^2': 'mm^2', 'A': 'A', 'ohm': 'ohm', 'V': 'V', 'N/m': 'N/m'}
    unit = preferred.get(si_unit, si_unit)
    factor = UNITS.get(si_unit, {unit: 1.0}).get(unit, 1.0)
    text = f'{value / factor:.{digits}g}'
    return f'{text} {unit}' if unit else text


def check_plausible(value_si: float, si_unit: str, what: str) -> None:
    """:class:`UnitError` if no injector (or bench) has this value: usually a wrong unit."""
    if si_unit not in PLAUSIBLE or value_si == 0.0:
        return
    low, high = PLAUSIBLE[si_unit]
    magnitude = abs(value_si)
    if low <= magnitude <= high:
        return
    hint = ''
    for factor in (1e-3, 1e3, 1e-6, 1e6):
        if low <= magnitude * factor <= high:
            hint = (f'; {format_si(value_si * factor, si_unit)} would be plausible: is the unit '
                    f'off by a factor of {1 / factor:g}?')
            break
    raise UnitError(f'{what} = {format_si(value_si, si_unit)} is outside what an injector can '
                    f'have ({format_si(low, si_unit)} to {format_si(high, si_unit)}){hint}')
