"""The tables of docs/physics_extensions.md, from the extended reference solver.

``python -m injector_sim.analysis.extension_study [--plot FILE.png]`` prints them as Markdown
(about two minutes on one core). Every number is one reference run of the paper's case unless
a column says otherwise.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

from injector_sim.analysis.extended_reference import pulse_events, solve_extended
from injector_sim.analysis.magnetic_fit import inductance_match
from injector_sim.model.elements.magnetics import MagneticCircuit
from injector_sim.model.elements.seat_force import SeatForce
from injector_sim.model.extensions import EXTENSION_NAMES
from injector_sim.model.params import InjectorParams

P = InjectorParams()
WIDTH_S = 5e-3


def _ms(value: float | None) -> str:
    return '-' if value is None else f'{value * 1e3:.3f}'


def run(p: InjectorParams = P, enable=True, width_s: float = WIDTH_S, **kwargs):
    solution = solve_extended(p, [(0.0, width_s)], width_s + 0.015, enable=enable, **kwargs)
    return pulse_events(solution, 0.0, width_s), solution


def one_at_a_time() -> list[str]:
    rows = ['| extensions | t_ro | t_fo | t_fc | settled | bounces stop/seat | impact stop/seat '
            '[m/s] | mass [mg] | energy residual |', '|---' * 9 + '|']
    for label, enable in (('none (paper)', False), *((n, {n}) for n in EXTENSION_NAMES),
                          ('all', True)):
        e, s = run(enable=enable)
        rows.append(
            f'| {label} | {_ms(e["opening_delay_s"])} | {_ms(e["full_open_s"])} | '
            f'{_ms(e["full_close_s"])} | {_ms(e["settled_s"])} | {e["stop_bounces"]}/'
            f'{e["seat_bounces"]} | {e["stop_impact_m_per_s"] or 0:.3f}/'
            f'{e["seat_impact_m_per_s"] or 0:.3f} | {s.mass_kg * 1e6:.3f} | '
            f'{s.energy_residual():.1e} |')
    return rows


def seat_force_conditioning() -> list[str]:
    f0 = P.seat_pressure_force_n
    rows = ['| seat force | t_fo [ms] | t_o [ms] |', '|---|---|---|']
    for threshold in (0.0, 5e-10, 5e-7):
        override = (lambda x, t=threshold: f0 if x <= t else 0.0) if threshold else None
        e, _ = run(enable=False, seat_force=override)
        rows.append(f'| paper step at {threshold:g} m | {_ms(e["full_open_s"])} | '
                    f'{_ms(e["full_open_s"] - e["opening_delay_s"])} |')
    face = SeatForce.from_params(P, True)
    for enable, label in (({'seat_force'}, 'face pressure'), (True, 'all extensions')):
        for k in (0.1, 0.3, 1.0, 3.0, 10.0):
            e, _ = run(enable=enable, seat_force=lambda x, k=k: face.force_n(x / k))
            rows.append(f'| {label}, lift scale x {k:g} | {_ms(e["full_open_s"])} | '
                        f'{_ms(e["full_open_s"] - e["opening_delay_s"])} |')
    return rows


def closing_versus_clamp_and_supply(width_s: float = 8e-3) -> list[str]:
    """Closing time from pulses long enough to reach the stop at every supply voltage."""
    clamps = (30.0, 45.0, 60.0, 100.0)
    rows = ['| model | supply | ' + ' | '.join(f'clamp {c:g} V' for c in clamps) + ' |',
            '|---|---|' + '---|' * len(clamps)]
    for enable, label in ((False, 'paper (collapse)'), ({'switch_off'}, 'drain clamp only'),
                          (True, 'all extensions')):
        for supply in (9.0, 12.0, 14.0, 16.0):
            cells = []
            for clamp in clamps:
                p = dataclasses.replace(P, supply_voltage_v=supply, drain_clamp_voltage_v=clamp)
                e, _ = run(p, enable, width_s)
                cells.append(_ms(e['full_close_s']) if e['full_open_s'] is not None else
                             'no stop')
                if enable is False:
                    cells = cells * len(clamps)
                    break
            rows.append(f'| {label} | {supply:g} V | ' + ' | '.join(cells) + ' |')
    return rows


def restitution() -> list[str]:
    rows = ['| e | model | bounces stop/seat | t_fc (first contact) | settled | mass [mg] |',
            '|---|---|---|---|---|---|']
    for e_value in (0.0, 0.1, 0.3, 0.5):
        p = dataclasses.replace(P, seat_restitution_coefficient=e_value,
                                stop_restitution_coefficient=e_value)
        for enable, label in (({'contacts'}, 'contacts only'), (True, 'all')):
            e, s = run(p, enable)
            rows.append(f'| {e_value:g} | {label} | {e["stop_bounces"]}/{e["seat_bounces"]} | '
                        f'{_ms(e["full_close_s"])} | {_ms(e["settled_s"])} | '
                        f'{s.mass_kg * 1e6:.3f} |')
    return rows


def magnetic_identification() -> list[str]:
    c = MagneticCircuit.from_params(P)
    m = inductance_match(c, P)
    return [f'- N = {c.turns:.2f}, g_c = {c.constant_gap_m * 1e3:.4f} mm, L_sigma = '
            f'{c.leakage_inductance_h * 1e3:.4f} mH, G = {c.eddy_conductance_s:.1f} S',
            f'- max L error over the stroke {m.max_inductance_error:.3%}; dL/dx error at the '
            f'seat {m.gradient_error_at_seat:.1e}; max dL/dx error over 0-'
            f'{m.valid_lift_m * 1e3:.3f} mm {m.max_gradient_error_valid:.1%}; dL/dx at the '
            f'stop {m.gradient_at_stop_h_per_m:.3f} H/m (Eq. 9: '
            f'{m.paper_gradient_at_stop_h_per_m:.3f})']


def plot(path: str) -> None:
    """Lift and current of the paper's pulse: the paper against each extension alone and all."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(9, 7))
    for label, enable in (('paper', False), *((n, {n}) for n in EXTENSION_NAMES),
                          ('all', True)):
        _, s = run(enable=enable, sample_period_s=2e-5)
        t_ms = [t * 1e3 for t in s.times]
        lift = [state[-2] * 1e3 for state in s.states]
        from injector_sim.analysis.extended_reference import _Electrical
        from injector_sim.model.extensions import Extensions

        el = _Electrical(Extensions.from_params(P, enable), P)
        current = [el.current(state[:el.size], state[-2]) for state in s.states]
        style = {'paper': {'lw': 2.0, 'color': 'k', 'ls': '--'},
                 'all': {'lw': 2.2, 'color': 'k'}}.get(label, {'lw': 1.0})
        axes[0].plot(t_ms, lift, label=label, **style)
        axes[1].plot(t_ms, current, label=label, **style)
    axes[0].set_ylabel('lift [mm]')
    axes[1].set_ylabel('current [A]')
    axes[1].set_xlabel('time [ms]')
    axes[1].set_xlim(0.0, 12.0)
    axes[0].legend(fontsize=8, ncol=2)
    axes[0].set_title('5 ms at 12 V: the paper against each extension (reference solver)')
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def small_pulse_plot(path: str, voltages_v=(9.0, 12.0, 16.0)) -> None:
    """The characterize small-pulse panel, paper against extended: injected mass per pulse
    against width at a few supply voltages (2 bar abs), from the real-time steppers."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import numpy as np

    from injector_sim.analysis.characterize import sweep

    widths = [float(w) for w in np.round(np.arange(0.5e-3, 8.01e-3, 0.1e-3), 6)]
    extended = P.replace(model='extended')
    fig, axes = plt.subplots(1, 2, sharey=True, figsize=(11, 4.5))
    for ax, (label, base) in zip(axes, (('paper', P), ('extended', extended)), strict=True):
        rows = sweep(base, widths, voltages_v, [P.inlet_pressure_pa])
        for voltage in voltages_v:
            mine = [r for r in rows if r.supply_voltage_v == voltage]
            ax.plot([r.pulse_width_s * 1e3 for r in mine],
                    [r.injected_mass_kg * 1e6 for r in mine], '.-', ms=3, label=f'{voltage:g} V')
        ax.set_title(f'{label} model')
        ax.set_xlabel('pulse width [ms]')
        ax.grid(alpha=0.3)
    axes[0].set_ylabel('injected mass [mg]')
    axes[0].legend()
    fig.suptitle('Small-pulse region, 2 bar abs (characterize sweep, 0.1 ms steps)')
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def validation() -> list[str]:
    """Sensitivities on what was not fitted, paper against extended, from the real-time
    steppers: one 5 ms pulse per variant, and the PWM hold drop-out duty."""
    from injector_sim.model.automaton.factory import stepper_for

    extended = P.replace(model='extended')

    def pulse(p: InjectorParams):
        stepper = stepper_for(p)
        stepper.command_pulse(1e-3, WIDTH_S)
        stepper.advance_to(1e-3 + WIDTH_S + 0.03)
        (report,) = stepper.finish()
        return report

    turns = 1.21  # L and dL/dx scale with N^2; R with N (same wire)
    variants = [
        ('baseline', {}),
        ('spring stiffness +10 %', {'spring_stiffness_n_per_m': P.spring_stiffness_n_per_m * 1.1}),
        ('plunger mass +10 %', {'plunger_mass_kg': P.plunger_mass_kg * 1.1}),
        ('supply 9 V', {'supply_voltage_v': 9.0}),
        ('supply 16 V', {'supply_voltage_v': 16.0}),
        ('rail 1.5 bar abs', {'inlet_pressure_pa': 1.5e5}),
        ('rail 3 bar abs', {'inlet_pressure_pa': 3e5}),
        ('coil turns +10 % (L, dL/dx x1.21, R x1.1)', {
            'coil_turns': P.coil_turns * 1.1,
            'leakage_inductance_h': P.leakage_inductance_h * turns,
            'inductance_at_seat_h': P.inductance_at_seat_h * turns,
            'inductance_gradient_h_per_m': P.inductance_gradient_h_per_m * turns,
            'inductance_gradient_slope_h_per_m2': P.inductance_gradient_slope_h_per_m2 * turns,
            'inductance_gradient_curvature_h_per_m3':
                P.inductance_gradient_curvature_h_per_m3 * turns,
            'coil_resistance_ohm': P.coil_resistance_ohm * 1.1}),
    ]
    rows = ['| 5 ms, 12 V, 2 bar abs | paper: t_ro / t_fo / t_fc [ms], mass [mg] | '
            'extended: t_ro / t_fo / t_fc [ms], mass [mg] |', '|---|---|---|']
    for label, changes in variants:
        cells = []
        for base in (P, extended):
            r = pulse(base.replace(**changes))
            cells.append(f'{_ms(r.opening_delay_s)} / {_ms(r.full_open_s)} / '
                         f'{_ms(r.full_close_s)}, {r.injected_mass_kg * 1e6:.3f}')
        rows.append(f'| {label} | {cells[0]} | {cells[1]} |')

    def holds(base: InjectorParams, duty: float) -> bool:
        p = base.replace(driver='peak_hold', pwm_hold_duty=duty)
        stepper = stepper_for(p)
        stepper.command_pulse(1e-3, 0.02)
        lifts = [s.lift_m for s in stepper.sample([7e-3 + k * 1e-4 for k in range(140)])]
        return min(lifts) >= 0.999 * p.stroke_m

    cells = []
    for base in (P, extended):
        low, high = 0.0, 1.0
        for _ in range(14):
            mid = 0.5 * (low + high)
            low, high = (low, mid) if holds(base, mid) else (mid, high)
        cells.append(f'{high:.3f}')
    rows.append(f'| PWM hold drop-out duty (lowest duty holding the stop, 20 ms) | {cells[0]} | '
                f'{cells[1]} |')
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--plot', metavar='FILE.png', help='also plot lift and current')
    parser.add_argument('--validation', action='store_true',
                        help='only the validation table (a few seconds)')
    parser.add_argument('--small-pulse-plot', metavar='FILE.png',
                        help='only plot the small-pulse region, paper against extended')
    args = parser.parse_args(argv)
    if args.validation:
        print('\n'.join(validation()))
        return 0
    if args.small_pulse_plot:
        small_pulse_plot(args.small_pulse_plot)
        print(f'plot: {args.small_pulse_plot}', file=sys.stderr)
        return 0
    for title, section in (('Magnetic identification', magnetic_identification),
                           ('One extension at a time (5 ms, 12 V)', one_at_a_time),
                           ('Seat force conditioning', seat_force_conditioning),
                           ('Closing time [ms] vs clamp and supply (8 ms pulses)',
                            closing_versus_clamp_and_supply),
                           ('Restitution', restitution),
                           ('Validation on what was not fitted', validation)):
        print(f'\n### {title}\n', flush=True)
        print('\n'.join(section()), flush=True)
    if args.plot:
        plot(args.plot)
        print(f'plot: {args.plot}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
