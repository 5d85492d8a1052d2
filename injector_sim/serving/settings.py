"""The serving settings: one declaration each, and the one validator of a set of values.

:func:`resolve_settings` checks startup values and runtime changes alike; the node declares
its ROS parameters from :data:`SERVING_SETTINGS` (:mod:`injector_sim.ros.parameters`).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from typing import Any

from injector_sim.interface import SAMPLE_RATE_HZ
from injector_sim.model.elements.faults import FAULTS, check_fault
from injector_sim.model.params import ParameterError
from injector_sim.settings import Setting

_NAME_RE = re.compile(r'^[A-Za-z][A-Za-z0-9_]*$')


def injector_names(entries: Sequence[str]) -> list[str]:
    """The named injectors of an ``injector_names`` value ('' entries dropped; [] means one
    unnamed injector)."""
    return [n for n in entries if n != '']


def _check_injector_names(name: str, entries: Sequence[str]) -> None:
    names = injector_names(entries)
    for n in names:
        if not _NAME_RE.match(n):
            raise ParameterError(f'{name}: {n!r} is not a valid name (letters, digits, _, '
                                 'starting with a letter)')
    if len(set(names)) != len(names):
        raise ParameterError(f'{name}={list(entries)!r}: names must be unique')


def parse_faults(entries: Sequence[str], names: Sequence[str] | None) -> dict[str, str]:
    """Fault per injector name ('' for the unnamed one) from ``faults`` entries: ``FAULT``
    (every injector) or ``NAME=FAULT``; with ``names`` None only the fault names are checked."""
    check_names = names is not None
    names = list(names or []) or ['']
    faults = dict.fromkeys(names, 'none')
    for entry in entries:
        if entry == '':
            continue
        name, _, fault = entry.rpartition('=')
        check_fault(fault, f'faults: {entry!r}')
        if '=' in entry and name not in faults:
            if not check_names:
                continue
            raise ParameterError(f'faults: {entry!r} names no injector of this node '
                                 f'(injector_names: {[n for n in names if n]})')
        for target in ([name] if '=' in entry else names):
            faults[target] = fault
    return faults


def _check_fault_names(name: str, entries: Sequence[str]) -> None:
    parse_faults(entries, None)  # the injector names are checked with injector_names


SERVING_SETTINGS: dict[str, Setting] = {
    'publish_rate_hz': Setting(
        SAMPLE_RATE_HZ,
        'sample rate of the outputs [Hz]; the period is rounded to whole nanoseconds',
        read_only=True, minimum=1.0, maximum=100000.0),
    'batch_rate_hz': Setting(
        200.0, 'rate at which the sampler thread publishes the due samples in a batch [Hz]',
        read_only=True, minimum=1.0, maximum=10000.0),
    'max_pulse_width_s': Setting(
        0.1, 'longest accepted ~/command pulse width [s]; longer commands are rejected',
        minimum=0.0, exclusive_minimum=True, maximum=3600.0),
    'max_schedule_horizon_s': Setting(
        1.0, 'how far ahead of now a ~/schedule injection may start; later ones are rejected '
        'and counted as beyond_horizon_commands [s]',
        minimum=0.0, exclusive_minimum=True, maximum=3600.0),
    'max_scheduled': Setting(
        1000, 'most ~/schedule injections waiting for their start, per injector; more are '
        'rejected and counted as schedule_overflows, so a flood cannot grow the memory '
        '[injections]', minimum=1, maximum=1000000),
    'supply_voltage_deadband_v': Setting(
        0.05, 'a ~/supply_voltage message that differs from the supply voltage in force by less '
        'than this is ignored (counted as unchanged): a noisy battery reading does not swap the '
        'model at every message [V]', minimum=0.0, maximum=100.0),
    'max_backlog_s': Setting(
        0.25, 'when more than this much of due samples is pending, the oldest are skipped '
        '(the model still advances exactly) and counted as an overrun [s]',
        minimum=0.0, exclusive_minimum=True, maximum=60.0),
    'max_catch_up_s': Setting(
        1.0, 'longest stretch of skipped model time that is integrated exactly; over a longer '
        'forward jump of the clock the model is fast-forwarded: restarted this long before the '
        'end of the jump with the same inputs, so the work stays bounded [s]',
        minimum=0.0, exclusive_minimum=True, maximum=3600.0),
    'publish_command_sample': Setting(
        True, 'publish the state at the instant an input (command, gate edge) takes effect '
        'right away, an extra sample off the grid, for low command-to-sample latency'),
    'qos_depth': Setting(
        1000, 'history depth of the reliable output topics [samples]: 1 s of slack at 1 kHz for '
        'a reader (recorder) that is briefly starved of CPU', read_only=True,
        minimum=1, maximum=100000),
    'diagnostics_period_s': Setting(
        1.0, 'period of the status summary on /diagnostics [s] (node clock)', read_only=True,
        minimum=0.01, maximum=3600.0),
    'injector_names': Setting(
        [''], 'names of the injectors this node serves; [] or [""] means one, with topics '
        'directly under the node (~/command); with names each injector has ~/<name>/command, '
        '~/<name>/current, ...', read_only=True, check_value=_check_injector_names),
    'faults': Setting(
        [], 'injected faults, applied at once: entries FAULT (every injector) or NAME=FAULT '
        '(one of injector_names); faults: ' + ', '.join(FAULTS),
        check_value=_check_fault_names),
}
"""Every serving setting, by ROS parameter name."""

DEFAULT_SETTINGS: dict[str, Any] = {name: s.default for name, s in SERVING_SETTINGS.items()}


def resolve_settings(values: Mapping[str, Any],
                     base: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """``base`` (default: the declared defaults) updated with ``values``: each value checked
    by its declaration, the faults against the injector names. Raises :class:`ParameterError`
    on the first problem. The one validator of startup values and of runtime changes: there
    ``base`` is the current settings, and read-only ones must keep their value."""
    merged = dict(DEFAULT_SETTINGS if base is None else base)
    for name, value in values.items():
        setting = SERVING_SETTINGS.get(name)
        if setting is None:
            raise ParameterError(f'unknown setting {name!r}; known: '
                                 + ', '.join(SERVING_SETTINGS))
        setting.check(name, value)
        if base is not None and setting.read_only and value != base[name]:
            raise ParameterError(f'{name} is read-only: it is set at startup')
        merged[name] = value
    parse_faults(merged['faults'], injector_names(merged['injector_names']))
    return merged
