"""Synthetic measurements of a known injector: the shipped examples and the round-trip tests.

:func:`synthesize_trace` samples the model's coil voltage and current (and, if asked, lift and
rail pressure) like a bench would: a chosen sample rate, Gaussian noise and a 12-bit ADC per
channel. :func:`synthesize_datasheet` writes what a datasheet would quote (coil resistance,
static flow, dead time or opening delay over voltage x pressure, opening and closing times,
mass per pulse), each with noise of a fraction of its tolerance and rounded to datasheet
precision. Everything is seeded.

``python -m injector_sim.analysis.examples [DIR]`` regenerates the examples in
``config/examples/`` (installed to ``share/injector_sim/config/examples/``) from
:data:`EXAMPLE_CHANGES`, a parameter set different from the shipped one.
"""

from __future__ import annotations

import io
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from injector_sim.analysis.datasheet import PulseCache, parse_datasheet, predict
from injector_sim.analysis.detection import quantize
from injector_sim.model.automaton.factory import stepper_for
from injector_sim.model.params import InjectorParams, render_params_file

EXAMPLE_CHANGES: dict[str, float] = {
    'coil_resistance_ohm': 3.4,
    'inductance_at_seat_h': 12.8e-3,
    'seat_area_m2': 9.2e-6,
    'spring_stiffness_n_per_m': 735.0,
    'plunger_mass_kg': 5.6e-3,
    'discharge_coefficient': 0.72,
}
"""The example injector: a Type 30-like injector with another coil, seat and spring."""
EXAMPLE_SEED = 2020


def example_params(base: InjectorParams | None = None) -> InjectorParams:
    return (base or InjectorParams()).replace(**EXAMPLE_CHANGES)


@dataclass(frozen=True)
class BenchPulse:
    start_s: float
    width_s: float
    conditions: Mapping[str, Any]
    """InjectorParams changes during this pulse (supply_voltage_v, inlet_pressure_pa, ...)."""


@dataclass(frozen=True)
class Adc:
    full_scale: tuple[float, float]
    noise: float
    bits: int = 12


DEFAULT_ADCS = {
    'voltage_v': Adc((0.0, 20.0), 0.02),
    'current_a': Adc((0.0, 5.0), 5e-3),
    'lift_m': Adc((-0.05e-3, 0.5e-3), 1.5e-6),
    'inlet_pressure_pa': Adc((0.0, 5e5), 500.0),
}
"""Bench channels: range of a 12-bit ADC and the rms noise before it. The current sense reads
no negative current (its noise is clipped while the coil rests); the lift sensor reads a little
below the seat."""


def synthesize_trace(params: InjectorParams, pulses: Sequence[BenchPulse], *,
                     sample_rate_hz: float = 200e3, t_end_s: float | None = None,
                     channels: Sequence[str] = ('voltage_v', 'current_a'),
                     adcs: Mapping[str, Adc] | None = None, seed: int = 0,
                     t_offset_s: float = 0.0) -> dict[str, np.ndarray]:
    """Columns (t_s and ``channels``) of a bench recording of ``pulses``. Each pulse is
    simulated from rest in its own stretch (up to the next pulse), with its conditions."""
    adcs = {**DEFAULT_ADCS, **(adcs or {})}
    pulses = sorted(pulses, key=lambda p: p.start_s)
    t_end_s = t_end_s if t_end_s is not None else pulses[-1].start_s + pulses[-1].width_s + 8e-3
    t = t_offset_s + np.arange(0.0, t_end_s - t_offset_s, 1.0 / sample_rate_hz)
    values = {name: np.zeros(t.size) for name in channels}
    bounds = [p.start_s - min(0.5e-3, 0.25 * (p.start_s - q.start_s - q.width_s))
              for q, p in zip(pulses, pulses[1:], strict=False)]
    edges = [t[0], *bounds, t[-1] + 1.0]
    for pulse, low, high in zip(pulses, edges, edges[1:], strict=False):
        sel = (t >= low) & (t < high)
        p = params.replace(**dict(pulse.conditions))
        stepper = stepper_for(p, t0_s=float(t[sel][0]))
        stepper.command_pulse(pulse.start_s, pulse.width_s)
        samples = stepper.sample(t[sel])
        for name in channels:
            if name == 'inlet_pressure_pa':
                values[name][sel] = p.inlet_pressure_pa
            else:
                values[name][sel] = [getattr(s, name) for s in samples]
    rng = np.random.default_rng(seed)
    out = {'t_s': t}
    for name in channels:
        adc = adcs[name]
        noisy = values[name] + rng.normal(0.0, adc.noise, t.size)
        out[name] = quantize(noisy, adc.full_scale[1], adc.bits, adc.full_scale[0])
    return out


TRACE_FORMATS = {'t_s': ('time_s', 1.0, '%.8f'), 'voltage_v': ('voltage_v', 1.0, '%.4f'),
                 'current_a': ('current_a', 1.0, '%.5f'), 'lift_m': ('lift_mm', 1e3, '%.5f'),
                 'inlet_pressure_pa': ('inlet_pressure_bar', 1e-5, '%.5f')}


def trace_csv_text(columns: Mapping[str, np.ndarray], comments: Sequence[str] = ()) -> str:
    names = [n for n in TRACE_FORMATS if n in columns]
    buffer = io.StringIO()
    for line in comments:
        buffer.write(f'# {line}\n')
    buffer.write(','.join(TRACE_FORMATS[n][0] for n in names) + '\n')
    data = np.column_stack([columns[n] * TRACE_FORMATS[n][1] for n in names])
    np.savetxt(buffer, data, delimiter=',', fmt=[TRACE_FORMATS[n][2] for n in names])
    return buffer.getvalue()


@dataclass(frozen=True)
class DatasheetSpec:
    voltages_v: Sequence[float] = (10.0, 12.0, 14.0)
    inlet_pressures_pa: Sequence[float] = (1.5e5, 2e5, 2.5e5)
    timing_quantity: str = 'dead_time'
    """'dead_time' or 'opening_delay', over voltages x pressures."""
    mass_widths_s: Sequence[float] = (3e-3, 5e-3, 8e-3)
    """Widths of the mass-per-pulse targets: above the dead time at the nominal conditions (a
    pulse that barely opens makes a target no tolerance can hold)."""
    nominal: Mapping[str, float] | None = None
    """Conditions of the single-point targets (default: 12 V, 2 bar, 1 bar manifold)."""
    timing_tolerance_s: float = 0.03e-3
    open_close_tolerance_s: float = 0.05e-3
    resistance_tolerance_ohm: float = 0.05
    flow_tolerance: str = '2 %'
    mass_tolerance: str = '2 %'
    noise_fraction: float = 0.3
    """Noise added to each value, as a fraction of its tolerance (one standard deviation)."""


def _fmt(value_si: float, unit: str, factor: float, digits: int) -> str:
    return f'{value_si / factor:.{digits}g} {unit}'


def synthesize_datasheet(params: InjectorParams, spec: DatasheetSpec | None = None, *,
                         seed: int = 0, name: str = 'synthetic injector') -> dict[str, Any]:
    """A datasheet document (what load_datasheet reads) quoting ``params``' behaviour."""
    spec = spec or DatasheetSpec()
    nominal = dict(spec.nominal or {'supply_voltage_v': 12.0, 'inlet_pressure_pa': 2e5,
                                    'manifold_pressure_pa': 1e5})
    rng = np.random.default_rng(seed)
    conditions = {'supply_voltage': f'{nominal["supply_voltage_v"]:g} V',
                  'inlet_pressure': f'{nominal["inlet_pressure_pa"] / 1e5:g} bar',
                  'manifold_pressure': f'{nominal["manifold_pressure_pa"] / 1e5:g} bar'}
    skeleton: list[dict[str, Any]] = [
        {'quantity': 'coil_resistance', 'unit': 'ohm',
         'tolerance': f'{spec.resistance_tolerance_ohm:g} ohm'},
        {'quantity': 'static_flow', 'unit': 'g/s', 'tolerance': spec.flow_tolerance},
        {'quantity': spec.timing_quantity, 'unit': 'ms',
         'tolerance': f'{spec.timing_tolerance_s * 1e3:g} ms',
         'points': [{'at': {'supply_voltage': f'{v:g} V', 'inlet_pressure': f'{p / 1e5:g} bar'}}
                    for p in spec.inlet_pressures_pa for v in spec.voltages_v]},
        {'quantity': 'full_open', 'unit': 'ms',
         'tolerance': f'{spec.open_close_tolerance_s * 1e3:g} ms'},
        {'quantity': 'full_close', 'unit': 'ms',
         'tolerance': f'{spec.open_close_tolerance_s * 1e3:g} ms'},
    ]
    if spec.mass_widths_s:
        skeleton.append({'quantity': 'injected_mass', 'unit': 'mg',
                         'tolerance': spec.mass_tolerance,
                         'points': [{'at': {'pulse_width': f'{w * 1e3:g} ms'}}
                                    for w in spec.mass_widths_s]})
    # Parse the skeleton (values 1) to get the targets, then fill in the model's values.
    filled = []
    for entry in skeleton:
        points = entry.get('points', [{}])
        done = []
        for point in points:
            probe = {**{k: v for k, v in entry.items() if k != 'points'}, **point, 'value': 1}
            (target,) = parse_datasheet({'conditions': conditions, 'targets': [probe]},
                                        base=params).targets
            true_value, _ = predict(params, target, _CACHE)
            noisy = true_value + rng.normal(0.0, spec.noise_fraction * target.tolerance)
            factor = {'ohm': 1.0, 'g/s': 1e-3, 'ms': 1e-3, 'mg': 1e-6}[entry['unit']]
            digits = 3
            done.append({**point, 'value': _fmt(noisy, entry['unit'], factor, digits)})
        item = {k: v for k, v in entry.items() if k not in ('points', 'unit')}
        if 'points' in entry:
            item['points'] = done
        else:
            item.update(done[0])
        filled.append(item)
    return {'injector': name, 'conditions': conditions, 'targets': filled}


_CACHE = PulseCache()

FLOW_SHEET_MASS_WIDTHS_MS = (4.0, 6.0)
"""Pulse widths of the shipped example flow sheet's masses per pulse."""


def flow_sheet_items(mass_widths_ms: Sequence[float] = FLOW_SHEET_MASS_WIDTHS_MS
                     ) -> tuple[dict[str, Any], ...]:
    """A flow-bench sheet: static flow and the mass of a pulse of each of ``mass_widths_ms``,
    2 %, at :data:`FLOW_SHEET_CONDITIONS`."""
    return ({'quantity': 'static_flow', 'tolerance': '2 %', 'unit': 'g/s'},
            *({'quantity': 'injected_mass', 'tolerance': '2 %', 'unit': 'mg',
               'at': {'pulse_width': f'{width:g} ms'}} for width in mass_widths_ms))


FLOW_SHEET_CONDITIONS = {'supply_voltage': '12 V', 'inlet_pressure': '2 bar',
                         'manifold_pressure': '1 bar'}
FLOW_SHEET_NOISE_FRACTION = 0.3
"""Noise of each flow-sheet value, as a fraction of its tolerance."""


def flow_sheet_document(truth: InjectorParams, seed: int, name: str = '',
                        mass_widths_ms: Sequence[float] = FLOW_SHEET_MASS_WIDTHS_MS
                        ) -> dict[str, Any]:
    """The flow sheet of :func:`flow_sheet_items` with the values of ``truth``, noisy (seeded),
    4 digits: a datasheet document (what load_datasheet reads)."""
    rng = np.random.default_rng(seed)
    factors = {'g/s': 1e-3, 'mg': 1e-6}
    targets = []
    for item in flow_sheet_items(mass_widths_ms):
        probe = {k: v for k, v in item.items() if k != 'unit'}
        (target,) = parse_datasheet({'conditions': FLOW_SHEET_CONDITIONS, 'targets': [
            {**probe, 'value': f'1 {item["unit"]}'}]}, base=truth).targets
        value, _ = predict(truth, target, _CACHE)
        noisy = value + FLOW_SHEET_NOISE_FRACTION * target.tolerance * rng.normal()
        targets.append({**probe, 'value': f'{noisy / factors[item["unit"]]:.4g} '
                                          f'{item["unit"]}'})
    document: dict[str, Any] = {'injector': name} if name else {}
    return {**document, 'conditions': FLOW_SHEET_CONDITIONS, 'targets': targets}


def datasheet_yaml_text(document: Mapping[str, Any], comments: Sequence[str] = ()) -> str:
    import yaml

    head = ''.join(f'# {line}\n' for line in comments)
    body = yaml.safe_dump(dict(document), sort_keys=False, default_flow_style=None, width=99)
    return head + body


# --- the shipped examples ---------------------------------------------------------------------
EXAMPLE_TRACE_PULSES = (
    BenchPulse(1.0137e-3, 6e-3, {'supply_voltage_v': 12.0, 'inlet_pressure_pa': 2e5}),
    BenchPulse(16.0291e-3, 6e-3, {'supply_voltage_v': 14.0, 'inlet_pressure_pa': 3e5}),
    BenchPulse(31.0443e-3, 8e-3, {'supply_voltage_v': 10.0, 'inlet_pressure_pa': 1.5e5}),
)
"""A bench sequence: three pulses, each at its own supply voltage and rail pressure (manifold
at 1 bar), 15 ms apart so the plunger is at rest before each."""
EXAMPLE_TRACE_RATE_HZ = 200e3


def example_files(base: InjectorParams | None = None) -> dict[str, str]:
    """File name -> text of the shipped examples (deterministic)."""
    truth = example_params(base)
    changes = ', '.join(f'{k}={v!r}' for k, v in EXAMPLE_CHANGES.items())
    trace = synthesize_trace(truth, EXAMPLE_TRACE_PULSES, sample_rate_hz=EXAMPLE_TRACE_RATE_HZ,
                             channels=('voltage_v', 'current_a', 'inlet_pressure_pa'),
                             seed=EXAMPLE_SEED, t_end_s=47e-3)
    adc = DEFAULT_ADCS
    trace_comments = [
        'Synthetic bench trace of the example injector (not the shipped Valtek parameters):',
        f'InjectorParams defaults with {changes}.',
        f'{EXAMPLE_TRACE_RATE_HZ / 1e3:g} kHz, 12-bit ADCs: voltage 0-20 V (noise '
        f'{adc["voltage_v"].noise * 1e3:g} mV rms), current 0-5 A ('
        f'{adc["current_a"].noise * 1e3:g} mA rms), rail pressure 0-5 bar abs.',
        'Regenerate: python -m injector_sim.analysis.examples (seed '
        f'{EXAMPLE_SEED}).',
        'manifold_pressure: 1 bar',
    ]
    datasheet = synthesize_datasheet(truth, seed=EXAMPLE_SEED,
                                     name='example LPG injector (synthetic)')
    datasheet_comments = [
        'Synthetic datasheet of the example injector (not the shipped Valtek parameters):',
        f'InjectorParams defaults with {changes};',
        'values with noise of 0.3 tolerance (rms), rounded to 3 digits.',
        f'Regenerate: python -m injector_sim.analysis.examples (seed {EXAMPLE_SEED}).',
        'Format: docs/identification.md. Pressures are absolute.',
    ]
    flow_comments = [
        'Synthetic flow-bench sheet of the example injector (not the shipped Valtek parameters):',
        f'InjectorParams defaults with {changes};',
        'values with noise of 0.3 tolerance (rms), rounded to 4 digits.',
        f'Regenerate: python -m injector_sim.analysis.examples (seed {EXAMPLE_SEED}).',
        'Fitted with example_trace.csv: docs/identification.md, "The workflow".',
    ]
    flow = flow_sheet_document(truth, EXAMPLE_SEED, 'example LPG injector (synthetic)')
    truth_text = render_params_file(truth)
    truth_text = ('# The TRUE parameters of the synthetic example injector (what identify should '
                  'find).\n' + truth_text)
    return {
        'example_datasheet.yaml': datasheet_yaml_text(datasheet, datasheet_comments),
        'example_flow_sheet.yaml': datasheet_yaml_text(flow, flow_comments),
        'example_trace.csv': trace_csv_text(trace, trace_comments),
        'example_true_params.yaml': truth_text,
    }


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    from injector_sim.resources import source_root

    root = source_root()
    default = (root / 'config' / 'examples') if root else Path('examples')
    out = Path(argv[0]) if argv else default
    out.mkdir(parents=True, exist_ok=True)
    for name, text in example_files().items():
        (out / name).write_text(text)
        print(out / name)
    return 0


if __name__ == '__main__':
    sys.exit(main())

