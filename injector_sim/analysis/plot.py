"""Plots in the style of the paper's Fig. 5 (U, I, x) and Fig. 6 (forces and x).

Consumes traces (column name -> array); knows nothing of the model or of bags.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from injector_sim.errors import InputError

FORCE_CURVES = (('electromagnetic_force_n', 'F_e'), ('spring_force_n', 'F_s'),
                ('pressure_force_n', 'F_p'), ('friction_force_n', 'F_f (static/kinetic)'),
                ('viscous_force_n', 'F_v'), ('drag_force_n', 'F_df'))
"""(trace column, label) of the Fig. 6 panel of an offline run."""

BAG_FORCE_CURVES = (('electromagnetic_force_n', 'F_e'), ('net_force_n', 'F_net (on the plunger)'))
"""What a bag holds: the electromagnetic force (``force``) and the net force (joint_state
effort)."""


def plot_traces(traces: Mapping[str, Mapping[str, np.ndarray]], out_path: str | Path,
                title: str = '', force_curves: Sequence[tuple[str, str]] = FORCE_CURVES) -> Path:
    """One row per injector: Fig. 5 panel (U, I, x) and Fig. 6 panel (``force_curves``, x).
    Columns missing from a trace are left out of its panels."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    if not traces:
        raise InputError('nothing to plot: no traces')
    fig, axes = plt.subplots(len(traces), 2, figsize=(13, 4.2 * len(traces)), squeeze=False)
    for row, (name, trace) in zip(axes, traces.items(), strict=True):
        t_ms = np.asarray(trace['t_s']) * 1e3
        _fig5(row[0], t_ms, trace, name)
        _fig6(row[1], t_ms, trace, name, force_curves)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_path, dpi=110)
    plt.close(fig)
    return out_path


def _lift_axis(ax, t_ms, trace, color='tab:green'):
    twin = ax.twinx()
    if 'lift_m' in trace:
        twin.plot(t_ms, np.asarray(trace['lift_m']) * 1e3, color=color, lw=2, label='x')
    twin.set_ylabel('x [mm]', color=color)
    twin.tick_params(axis='y', colors=color)
    return twin


def _fig5(ax, t_ms, trace, name):
    if 'voltage_v' in trace:
        ax.plot(t_ms, trace['voltage_v'], color='tab:blue', label='U [V]')
    if 'current_a' in trace:
        ax.plot(t_ms, np.asarray(trace['current_a']) * 3, color='tab:red', label='I [A] x3')
    ax.set_xlabel('t [ms]')
    ax.set_ylabel('U [V], I [A] x3')
    ax.set_title(f'{name}: voltage, current and lift (cf. Fig. 5)')
    ax.grid(alpha=0.3)
    twin = _lift_axis(ax, t_ms, trace)
    lines = ax.get_lines() + twin.get_lines()
    ax.legend(lines, [ln.get_label() for ln in lines], loc='upper right', fontsize=8)


def _fig6(ax, t_ms, trace, name, force_curves=FORCE_CURVES):
    for key, label in force_curves:
        if key in trace:
            ax.plot(t_ms, trace[key], label=label)
    ax.set_xlabel('t [ms]')
    ax.set_ylabel('force [N]')
    ax.set_title(f'{name}: forces and lift (cf. Fig. 6)')
    ax.grid(alpha=0.3)
    twin = _lift_axis(ax, t_ms, trace, color='black')
    lines = ax.get_lines() + twin.get_lines()
    ax.legend(lines, [ln.get_label() for ln in lines], loc='upper right', fontsize=8)
