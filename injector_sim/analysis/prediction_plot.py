"""The figure of predictions with intervals: what a fitted model says where it was not measured.

One panel per predicted quantity (opening delay, full open, full close, mass per pulse) against
the supply voltage: per rail pressure (and pulse width) the prediction as a line, its 95 %
interval as a band and the user's need as dotted lines around it (a band outside them is wider
than the need); the conditions asked for (``identify --predict``) as points with error bars,
hollow where flagged.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from injector_sim.analysis.joint_predict import NEED_REL, PREDICTED, Prediction

SWEEP_VOLTAGES_V = tuple(float(v) for v in np.arange(8.0, 16.01, 1.0))
"""The supply voltages of the curves."""
PANELS = {'opening_delay_s': ('opening delay', 'ms', 1e3),
          'full_open_s': ('full open (from the pulse start)', 'ms', 1e3),
          'full_close_s': ('full close (from the pulse end)', 'ms', 1e3),
          'injected_mass_kg': ('mass per pulse', 'mg', 1e6)}
"""quantity -> (title, display unit, factor from SI)."""


def _group(conditions: Mapping[str, float], width_s: float) -> tuple[float, float]:
    return float(conditions.get('inlet_pressure_pa', 0.0)), float(width_s)


def _shown(p: Prediction) -> bool:
    return p.value is not None and p.ci95 is not None and p.flag != 'does not happen'


def voltage_sweep(conditions: Sequence[Mapping[str, float]],
                  voltages_v: Sequence[float] = SWEEP_VOLTAGES_V) -> list[dict[str, float]]:
    """:data:`SWEEP_VOLTAGES_V` at every rail pressure and pulse width among ``conditions``."""
    groups = sorted({(float(c['inlet_pressure_pa']), c.get('pulse_width_s'))
                     for c in conditions}, key=lambda g: (g[0], g[1] or 0.0))
    out = []
    for pressure, width in groups:
        for volts in voltages_v:
            point = {'supply_voltage_v': float(volts), 'inlet_pressure_pa': pressure}
            if width is not None:
                point['pulse_width_s'] = width
            out.append(point)
    return out


def plot_predictions(curves: Sequence[Prediction], path: str | Path, title: str = '',
                     points: Sequence[Prediction] = (), need_rel: float = NEED_REL) -> Path:
    """Draw ``curves`` (predictions over a voltage sweep) and ``points`` into ``path``."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(12, 8.5))
    colors = plt.rcParams['axes.prop_cycle'].by_key()['color']
    groups = sorted({_group(p.conditions, p.pulse_width_s) for p in [*curves, *points]})
    for ax, quantity in zip(axes.flat, PREDICTED, strict=True):
        name, unit, factor = PANELS[quantity]
        for k, group in enumerate(groups):
            color = colors[k % len(colors)]
            label = f'{group[0] / 1e5:.3g} bar, {group[1] * 1e3:.3g} ms'
            line = sorted((p for p in curves if p.quantity == quantity and _shown(p)
                           and _group(p.conditions, p.pulse_width_s) == group),
                          key=lambda p: p.conditions['supply_voltage_v'])
            if line:
                volts = np.array([p.conditions['supply_voltage_v'] for p in line])
                value = np.array([p.value for p in line]) * factor
                lo = np.array([p.ci95[0] for p in line]) * factor
                hi = np.array([p.ci95[1] for p in line]) * factor
                ax.fill_between(volts, lo, hi, color=color, alpha=0.22, lw=0)
                ax.plot(volts, value, color=color, lw=1.8, label=label)
                for sign in (-1.0, 1.0):
                    ax.plot(volts, value * (1.0 + sign * need_rel), ':', color=color, lw=0.9)
            for p in points:
                if (p.quantity != quantity or not _shown(p)
                        or _group(p.conditions, p.pulse_width_s) != group):
                    continue
                err = [[(p.value - p.ci95[0]) * factor], [(p.ci95[1] - p.value) * factor]]
                ax.errorbar([p.conditions['supply_voltage_v']], [p.value * factor], yerr=err,
                            fmt='o', color=color, capsize=4,
                            mfc='white' if p.flag else color, mew=1.5)
        finite = [p.value * factor for p in curves if p.quantity == quantity and p.value]
        if finite:
            ax.set_ylim(0.0, 1.6 * max(finite))
        ax.set(xlabel='supply voltage [V]', ylabel=f'{name} [{unit}]', title=name)
        ax.grid(alpha=0.3)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles += [Patch(color='grey', alpha=0.3), Line2D([], [], ls=':', color='grey'),
                Line2D([], [], marker='o', ls='', mfc='white', color='grey')]
    labels += ['95 % interval', f'the need (+-{100 * need_rel:g} %)',
               'asked for, flagged (wider than the need)']
    fig.legend(handles, labels, loc='lower center', ncol=min(len(labels), 4), fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.06, 1, 0.97))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
