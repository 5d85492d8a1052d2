"""Pulse reports on the wire: the key/value strings of a ``DiagnosticStatus``, and back.

One home for the node (encodes), bags written offline (encode), the pytest plugin and the ECU
(decode) and the JSON of ``simulate``: the field list is :class:`PulseReport`'s own.
"""

from __future__ import annotations

from collections.abc import Mapping

from injector_sim.model.automaton.reports import REPORT_FIELDS, REPORT_NUMBER_FIELDS, PulseReport
from injector_sim.stamps import NS_PER_S, sec_nanosec, seconds_to_ns

NOT_AVAILABLE = 'n/a'
WARNING_SEPARATOR = '; '
PULSE_STATUS_SUFFIX = ': pulse'
STATUS_SUFFIX = ': status'
OK, WARN = 0, 1
"""``DiagnosticStatus`` levels used."""

SERVED_NUMBER_FIELDS = ('lateness_s', 'supply_voltage_v')
"""Numbers the node adds to a report (not the model's): how late a scheduled injection started,
the supply voltage the pulse ran with. Missing (older bags, ``simulate``) decode as None."""
SERVED_TEXT_FIELDS = ('params_id',)
"""Text the node adds: the identifier of the parameter set in force. Missing: None."""
REPORT_COUNTERS = ('commands', 'merged_commands', 'rejected_commands', 'overruns',
                   'skipped_samples', 'fast_forwards', 'clock_resets')
"""The injector's counters a pulse report carries, as of when it was issued (integers; those
missing, in older bags, are left out when decoded)."""


def value_text(value: object, digits: int = 9) -> str:
    """A value as a ``KeyValue`` string: floats to ``digits`` significant digits (9: the
    node's reports, as exact as a float32 and short), None as n/a."""
    if value is None:
        return NOT_AVAILABLE
    if isinstance(value, float):
        return f'{value:.{digits}g}'
    return str(value)


def stamp_text(t_ns: int) -> str:
    """``sec.nanosec`` of a clock instant, exact."""
    sec, nanosec = sec_nanosec(t_ns)
    return f'{sec}.{nanosec:09d}'


def parse_stamp(text: str | None) -> int | None:
    if not text or text == NOT_AVAILABLE:
        return None
    sec, _, nsec = text.partition('.')
    return int(sec) * NS_PER_S + int(nsec.ljust(9, '0')[:9] if nsec else 0)


def report_dict(report: PulseReport) -> dict:
    """The report as JSON-ready values (``simulate --json``): ``dataclasses.asdict``'s dict
    (the warnings list copied), ~10x cheaper for a train's thousand reports."""
    values = {name: getattr(report, name) for name in REPORT_FIELDS}
    values['warnings'] = list(report.warnings)
    return values


def report_values(report: PulseReport, origin_ns: int = 0,
                  served: Mapping[str, object] | None = None) -> dict[str, object]:
    """The report's key/values: ``start_stamp`` (its start on the clock whose model time 0 is
    ``origin_ns``), every report field, warnings joined, then the ``served`` fields
    (:data:`SERVED_NUMBER_FIELDS`, :data:`SERVED_TEXT_FIELDS`) that are not None."""
    values: dict[str, object] = {
        'start_stamp': stamp_text(origin_ns + seconds_to_ns(report.start_s))}
    values.update({name: getattr(report, name) for name in REPORT_NUMBER_FIELDS})
    values['warnings'] = WARNING_SEPARATOR.join(report.warnings)
    for name, value in (served or {}).items():
        if name not in SERVED_NUMBER_FIELDS and name not in SERVED_TEXT_FIELDS:
            raise ValueError(f'{name!r} is not a served report field')
        if value is not None:
            values[name] = value
    return values


def report_level_message(report: PulseReport) -> tuple[int, str]:
    """Level and message of the report's status: WARN with its warnings, else OK."""
    if report.warnings:
        return WARN, WARNING_SEPARATOR.join(report.warnings)
    return OK, 'pulse opened and closed'


def decode_report_values(values: Mapping[str, str]) -> dict[str, object]:
    """Key/value strings of a pulse status as Python values: report numbers as float (None
    for n/a or missing), ``start_stamp_ns`` as int, warnings as the joined string; other keys
    as they are, but :data:`REPORT_COUNTERS` as int; the served fields as numbers or text (None if
    missing)."""
    decoded: dict[str, object] = dict(values)
    for name in REPORT_NUMBER_FIELDS:
        text = values.get(name, NOT_AVAILABLE)
        decoded[name] = None if text == NOT_AVAILABLE else float(text)
    for name in SERVED_NUMBER_FIELDS:
        text = values.get(name, NOT_AVAILABLE)
        decoded[name] = None if text == NOT_AVAILABLE else float(text)
    for name in SERVED_TEXT_FIELDS:
        decoded[name] = values.get(name)
    for name in REPORT_COUNTERS:
        if name in values:
            decoded[name] = int(values[name])
    decoded['warnings'] = values.get('warnings', '')
    decoded['start_stamp_ns'] = parse_stamp(values.get('start_stamp'))
    return decoded
