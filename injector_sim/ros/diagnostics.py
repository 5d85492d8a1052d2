"""/diagnostics as the node and the ECU node publish it: QoS, stamped arrays, key/values, and the
node's pulse reports and injector statuses (values formatted by storage.report_codec)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from injector_sim.serving.injector import InjectorSummary, ServedReport
from injector_sim.stamps import set_stamp
from injector_sim.storage.report_codec import (
    PULSE_STATUS_SUFFIX,
    STATUS_SUFFIX,
    report_level_message,
    report_values,
    value_text,
)


def key_values(values: Mapping[str, object], digits: int = 9) -> list[KeyValue]:
    """``KeyValue`` s of ``values``, floats to ``digits`` significant digits, None as n/a."""
    return [KeyValue(key=k, value=value_text(v, digits)) for k, v in values.items()]


def diagnostic_array(t_ns: int, statuses: Iterable[DiagnosticStatus]) -> DiagnosticArray:
    """An array of ``statuses`` stamped ``t_ns`` (node clock)."""
    array = DiagnosticArray()
    set_stamp(array.header.stamp, t_ns)
    array.status = list(statuses)
    return array


def pulse_status(label: str, served: ServedReport) -> DiagnosticStatus:
    """A pulse report: OK, or WARN with its warnings; key/values from the report codec plus
    the injector's counters as of the report."""
    values = report_values(served.report, served.origin_ns, served.served_values)
    values.update(served.counters)
    level, message = report_level_message(served.report)
    return DiagnosticStatus(level=bytes([level]), name=label + PULSE_STATUS_SUFFIX,
                            message=message, hardware_id=label, values=key_values(values))


def injector_status(summary: InjectorSummary, lifecycle_state: str | None = None,
                    extra: Mapping[str, object] | None = None) -> DiagnosticStatus:
    """An injector's periodic status: WARN while a fault is injected (naming it) or when
    problem counters rose (naming them). ``lifecycle_state`` (a managed node's: 'inactive',
    'active') is a value too, and leads the message unless active; ``extra``: more values."""
    fault = summary.values.get('fault', 'none')
    rises = summary.rises
    parts = [f'fault {fault} injected'] if fault != 'none' else []
    if rises:
        parts.append('since the last status: ' + ', '.join(f'{k} +{n}' for k, n in rises.items()))
    if lifecycle_state not in (None, 'active'):
        parts.insert(0, lifecycle_state)
    values = {**summary.values, **(extra or {})}
    if lifecycle_state is not None:
        values['lifecycle_state'] = lifecycle_state
    return DiagnosticStatus(
        level=DiagnosticStatus.WARN if rises or fault != 'none' else DiagnosticStatus.OK,
        name=summary.label + STATUS_SUFFIX, message='; '.join(parts) or 'ok',
        hardware_id=summary.label, values=key_values(values))
