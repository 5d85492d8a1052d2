"""The default preset by evidence: both presets against every published number and the
physical directions, from runs.

``python -m injector_sim.analysis.default_evidence`` prints the tables of docs/model.md
("The default by evidence"): the paper's case (5 ms, 12 V, 2 bar abs) against the paper's
computed times (Sec. 5, Table 3) and the maker's declared ones (Table 1); the directions a real
injector's times take with the supply voltage, the rail pressure and the drain clamp; and the
extended preset's maker fit along the seat area and the clamp voltage.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from injector_sim.analysis.identify import (
    MANUFACTURER_CLOSING_S,
    MANUFACTURER_OPENING_S,
    PAPER_FULL_CLOSE_S,
    PAPER_FULL_OPEN_S,
    PAPER_OPENING_DELAY_S,
    PAPER_OPENING_TIME_S,
    pulse_times,
)
from injector_sim.model.params import InjectorParams, load_params_file
from injector_sim.resources import example_path

EXTENDED_PRESET = 'valtek_type30_extended.yaml'
MAKER_TOLERANCE = 0.02
"""The issue's criterion: the default meets the maker's declared times within 2 %."""


def presets() -> dict[str, InjectorParams]:
    return {'paper': InjectorParams(), 'extended': load_params_file(example_path(EXTENDED_PRESET))}


@dataclass(frozen=True)
class PublishedRow:
    quantity: str
    field: str
    """PulseReport field."""
    published_s: float
    source: str


PUBLISHED = (
    PublishedRow('opening delay t_ro', 'opening_delay_s', PAPER_OPENING_DELAY_S,
                 'paper Sec. 5 (computed)'),
    PublishedRow('opening time t_o', 'opening_time_s', PAPER_OPENING_TIME_S,
                 'paper Sec. 5 (computed)'),
    PublishedRow('full opening t_fo', 'full_open_s', PAPER_FULL_OPEN_S,
                 'paper Table 3 (computed)'),
    PublishedRow('full closing t_fc', 'full_close_s', PAPER_FULL_CLOSE_S,
                 'paper Table 3 (computed)'),
    PublishedRow('full opening t_fo', 'full_open_s', MANUFACTURER_OPENING_S,
                 'maker, Table 1 (declared)'),
    PublishedRow('full closing t_fc', 'full_close_s', MANUFACTURER_CLOSING_S,
                 'maker, Table 1 (declared)'),
)


def _against(value_s: float, published_s: float, digits: str) -> str:
    """``value [ms] (difference %)``."""
    percent = (value_s / published_s - 1) * 100
    return f'{value_s * 1e3:.3f} ({round(percent, 2) + 0.0:+{digits}} %)'


def published_table(models: dict[str, InjectorParams]) -> list[list[str]]:
    """Per published number: its value and each preset's, with the relative difference."""
    reports = {name: pulse_times(p) for name, p in models.items()}
    rows = []
    for row in PUBLISHED:
        cells = [row.quantity, row.source, f'{row.published_s * 1e3:.2f}']
        for report in reports.values():
            cells.append(_against(getattr(report, row.field), row.published_s, '.2f'))
        rows.append(cells)
    return rows


@dataclass(frozen=True)
class Direction:
    what: str
    field: str
    needs_extended: bool
    """The change acts on an element only the extended model has."""
    low: dict
    high: dict
    physical: str
    """'rises', 'falls' or 'flat' from low to high on a real injector."""
    why: str


DIRECTIONS = (
    Direction('opening delay vs supply 9 -> 16 V', 'opening_delay_s', False,
              {'supply_voltage_v': 9.0}, {'supply_voltage_v': 16.0}, 'falls',
              'the current reaches the breakaway value sooner'),
    Direction('opening delay vs rail 1.5 -> 3 bar abs', 'opening_delay_s', False,
              {'inlet_pressure_pa': 1.5e5}, {'inlet_pressure_pa': 3e5}, 'rises',
              'more seat force to overcome'),
    Direction('full closing vs supply 9 -> 16 V', 'full_close_s', False,
              {'supply_voltage_v': 9.0}, {'supply_voltage_v': 16.0}, 'rises',
              'more current at release decays for longer (any real switch-off)'),
    Direction('full closing vs rail 1.5 -> 3 bar abs', 'full_close_s', False,
              {'inlet_pressure_pa': 1.5e5}, {'inlet_pressure_pa': 3e5}, 'falls',
              'the pressure difference helps the spring close an inward-opening seat'),
    Direction('full closing vs drain clamp 45 -> 70 V', 'full_close_s',
              True,
              {'drain_clamp_voltage_v': 45.0}, {'drain_clamp_voltage_v': 70.0}, 'falls',
              'a higher clamp takes the current to zero sooner'),
)


def _direction_of(low: float, high: float, tolerance_s: float = 1e-6) -> str:
    if abs(high - low) <= tolerance_s:
        return 'flat'
    return 'rises' if high > low else 'falls'


def directions_table(models: dict[str, InjectorParams]) -> list[list[str]]:
    """Per direction: the physical one and, per preset, low -> high [ms] and whether it holds
    ('n/a' where the preset has not the element the change acts on)."""
    rows = []
    for d in DIRECTIONS:
        cells = [d.what, f'{d.physical} ({d.why})']
        for p in models.values():
            if d.needs_extended and p.model != 'extended':
                cells.append('n/a (no such element)')
                continue
            low = getattr(pulse_times(p.replace(**d.low)), d.field)
            high = getattr(pulse_times(p.replace(**d.high)), d.field)
            seen = _direction_of(low, high)
            mark = 'holds' if seen == d.physical else f'{seen}: does not hold'
            cells.append(f'{low * 1e3:.3f} -> {high * 1e3:.3f}, {mark}')
        rows.append(cells)
    return rows


MAKER_FIT_POINTS = (
    (10.618e-6, 45.0), (12.566e-6, 45.0), (10.618e-6, 70.0), (12.566e-6, 70.0),
)
"""(seat area [m^2], drain clamp [V]) of the extended preset: the paper's identified seat and
Table 2's A2 (a 4 mm circle), each at the assumed 45 V clamp and at 70 V."""


def maker_fit_table(extended: InjectorParams,
                    points: Sequence[tuple[float, float]] = MAKER_FIT_POINTS) -> list[list[str]]:
    """The extended preset's t_fo and t_fc against the maker's at each (seat area, clamp)."""
    rows = []
    for area, clamp in points:
        report = pulse_times(extended.replace(seat_area_m2=area, drain_clamp_voltage_v=clamp))
        opening, closing = report.full_open_s, report.full_close_s
        rows.append([f'{area * 1e6:.2f}', f'{clamp:g}',
                     _against(opening, MANUFACTURER_OPENING_S, '.1f'),
                     _against(closing, MANUFACTURER_CLOSING_S, '.1f')])
    return rows


def markdown(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    lines += ['| ' + ' | '.join(row) + ' |' for row in rows]
    return '\n'.join(lines)


TABLES: dict[str, tuple[Sequence[str], Callable[[dict[str, InjectorParams]], list]]] = {
    'published': (('quantity', 'source', 'published [ms]', 'paper preset [ms]',
                   'extended preset [ms]'), published_table),
    'directions': (('direction', 'physical', 'paper preset [ms]', 'extended preset [ms]'),
                   directions_table),
    'maker_fit': (('extended: seat area [mm^2]', 'drain clamp [V]', 't_fo [ms] vs 3.4',
                   't_fc [ms] vs 2.2'), lambda models: maker_fit_table(models['extended'])),
}


def main(argv: Sequence[str] | None = None) -> int:
    names = list(argv if argv is not None else sys.argv[1:]) or list(TABLES)
    models = presets()
    for name in names:
        header, make = TABLES[name]
        print(markdown(header, make(models)))
        print()
    return 0


if __name__ == '__main__':
    sys.exit(main())
