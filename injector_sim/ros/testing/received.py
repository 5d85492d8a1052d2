"""What the probe of :class:`~injector_sim.ros.testing.handle.VirtualInjectors` receives, as
records: a DiagnosticStatus, a pulse report in its wire form, the samples of one output topic.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from injector_sim.interface import INPUT_TOPICS, OUTPUTS_BY_NAME
from injector_sim.stamps import stamp_ns
from injector_sim.storage.report_codec import (
    REPORT_COUNTERS,
    REPORT_NUMBER_FIELDS,
    decode_report_values,
)

RECORDABLE_TOPICS = (*OUTPUTS_BY_NAME, *INPUT_TOPICS)
"""What :meth:`VirtualInjectors.record` can record of an injector (interface.py's table)."""


@dataclass
class Diagnostic:
    """One DiagnosticStatus as received: ``values`` as strings, ``t`` the receipt time
    (time.monotonic())."""

    name: str
    level: int
    message: str
    hardware_id: str
    values: dict[str, str]
    t: float


@dataclass
class ReceivedReport:
    """A pulse report of one injector as received (the model's own report is
    :class:`injector_sim.model.automaton.reports.PulseReport`; this is its wire form with the
    node's additions). Every report field
    (``storage.report_codec.REPORT_NUMBER_FIELDS``: ``start_s``, ``width_s``,
    ``opening_delay_s``, ..., ``injected_mass_kg``) reads as an attribute, ``None`` where the
    node says n/a; ``t`` is the receipt time in the test process (time.monotonic(): what
    ``since=`` compares with); ``start_stamp_ns`` the pulse's start on the node's clock (ROS
    time, nanoseconds: what ``since_stamp_ns=`` compares with)."""

    injector: str
    start_stamp_ns: int | None
    numbers: dict[str, float | None]
    warnings: str
    level: int
    counters: dict[str, int] = field(default_factory=dict)
    t: float = 0.0
    lateness_s: float | None = None
    """For an injection sent on ``~/schedule``: how late it started after its intended
    instant (0.0 on time); None for a ``~/command``."""
    supply_voltage_v: float | None = None
    """The supply voltage the pulse ran with [V]."""
    params_id: str | None = None
    """Identifier of the parameter set in force during the pulse (a short hash: equal for
    equal parameters)."""

    def __getattr__(self, name: str):
        if name in REPORT_NUMBER_FIELDS:
            return self.numbers[name]
        raise AttributeError(f'{type(self).__name__!r} object has no attribute {name!r}')

    @property
    def opened(self) -> bool:
        """The plunger lifted at all (``max_lift_m`` > 0), fully or not: see fully_opened."""
        return (self.max_lift_m or 0.0) > 0.0

    @property
    def fully_opened(self) -> bool:
        """The plunger reached the stop (the node reports ``full_open_s``)."""
        return self.full_open_s is not None

    def as_dict(self) -> dict:
        """The key/values as ``injector_sim.ecu.controller`` expects them (FaultDetector, ...)."""
        return {**self.numbers, 'warnings': self.warnings}


def parse_report(injector: str, status: Diagnostic) -> ReceivedReport:
    v = decode_report_values(status.values)
    counters = {k: v[k] for k in REPORT_COUNTERS if k in v}
    return ReceivedReport(injector=injector, start_stamp_ns=v['start_stamp_ns'],
                       warnings=v['warnings'], level=status.level, counters=counters,
                       t=status.t, numbers={k: v[k] for k in REPORT_NUMBER_FIELDS},
                       lateness_s=v['lateness_s'], supply_voltage_v=v['supply_voltage_v'],
                       params_id=v['params_id'])


class Recording:
    """Values of one output topic of one injector, as received: ``values`` the topic's value
    (joint_states: the lift; signals: its first signal, the voltage), ``signals`` every signal
    of ``~/signals`` by name (:data:`~injector_sim.interface.SIGNAL_NAMES`; empty for the other
    topics)."""

    def __init__(self) -> None:
        self.values: list[float] = []
        self.signals: dict[str, list[float]] = {}
        self.times: list[float] = []  # time.monotonic() at receipt
        self.stamps_ns: list[int] = []
        """The sample instants on the node's clock (stamped topics: joint_states, signals;
        empty for the others): the receipt time lags them by however far the test process
        is behind."""
        self.subscription = None

    def publishers(self) -> int:
        """Publishers matched with this recording's subscription."""
        return self.subscription.get_publisher_count()

    def mark(self) -> int:
        """An index to take ``since()`` from."""
        return len(self.values)

    def since(self, mark: int) -> list[float]:
        return self.values[mark:]

    def _add_signals(self, msg) -> None:
        for name, value in zip(msg.name, msg.position, strict=True):
            self.signals.setdefault(name, []).append(value)
        self._add(msg.position[0], msg.header.stamp)

    def _add(self, value: float, stamp=None) -> None:
        self.values.append(value)
        self.times.append(time.monotonic())
        if stamp is not None:
            self.stamps_ns.append(stamp_ns(stamp))
