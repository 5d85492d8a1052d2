"""The assertions of :class:`~injector_sim.ros.testing.handle.VirtualInjectors` about what the
node did with your ECU's commands and scheduled injections, by the node's own counters and
reports. A mixin of the handle, over what its
:class:`~injector_sim.ros.testing.outputs.ReceivedOutputs` read.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

from injector_sim.ros.schedule import Injection
from injector_sim.stamps import seconds_to_ns

START_TOLERANCE_NS = 1_000
"""How close a scheduled injection's modelled start is to its intended instant (in time: the
node starts it exactly there) or to intended + lateness (late: it starts on receipt)."""


class InjectorAssertions:
    """The checking half of :class:`~injector_sim.ros.testing.handle.VirtualInjectors`."""

    def unexecuted(self, name: str, injections: Sequence[Injection]) -> list[Injection]:
        """Of ``injections`` (:meth:`record_schedule`'s: each once), those of injector
        ``name`` with no pulse report starting at their intended instant (or intended +
        lateness): lost on the way, or their reports were."""
        started = {r.start_stamp_ns - seconds_to_ns(r.lateness_s) for r in self.reports(name)
                   if r.start_stamp_ns is not None and r.lateness_s is not None}
        return [i for i in injections if i.injector == name and i.intended_ns is not None
                and not any(abs(i.intended_ns - t) <= START_TOLERANCE_NS for t in started)]


    def assert_every_command_opened(self, name: str, commands: int | None = None,
                                    timeout_s: float = 30.0, *,
                                    allow_merged: bool = False) -> dict[str, int]:
        """Injector ``name`` received exactly ``commands`` commands (None: as many as the node
        counted, at least one; all accepted, none merged) and each gave exactly one pulse that
        opened fully and closed (no warned pulse), by the node's own counters in a status
        after the commands stopped; returns them.

        ``allow_merged``: a ``~/command`` takes effect on receipt, so on a loaded machine a late
        one can land in the previous pulse and merge with it (counted, and that pulse warned);
        then every command must have opened a pulse of its own or merged."""
        counters = self.counters(name, fresh_after=time.monotonic() + 0.3, timeout_s=timeout_s)
        if commands is None:
            commands = counters['commands']
            assert commands > 0, (name, 'no command received', counters)
        assert counters['commands'] == commands, (name, commands, counters)
        merged = counters['merged_commands']
        assert counters['rejected_commands'] == 0 and (allow_merged or merged == 0), counters
        assert counters['pulses'] + merged == commands, counters
        assert counters['warned_pulses'] <= merged, counters
        return counters

    def assert_every_injection_started(self, name: str,
                                       injections: Sequence[Injection] | None = None,
                                       timeout_s: float = 30.0) -> dict[str, int]:
        """For an ECU that schedules ahead on ``~/schedule``: every pulse report of injector
        ``name`` is a scheduled injection that started exactly at its intended instant (within
        :data:`START_TOLERANCE_NS`; ``lateness_s`` 0) or, late, on receipt and said by how much
        (``lateness_s`` > 0, start = intended + lateness); late ones are what the node counts
        as ``late_commands``. By the node's counters in a status after the injections stopped:
        ``injections`` (from :meth:`record_schedule`; None: as many as the node counted, at
        least one) all received and accepted, each one pulse of its own, or merged behind a
        late one (at most one merge per late injection). Nothing here depends on how many were
        late: that is machine load. Returns the counters.

        Waits (up to ``timeout_s``) for a status in which the node has taken all of them and
        reported their pulses: a loaded node may still have some in its input queue."""
        counters = self.counters(name, fresh_after=time.monotonic() + 0.3, timeout_s=timeout_s)
        if injections is not None:
            def settled() -> bool:
                c = self.counters(name)
                return (c['commands'] >= len(injections)
                        and c['pulses'] + c['merged_commands'] >= c['commands'])

            self.wait_for(settled, timeout_s)
            counters = self.counters(name)
        commands = counters['commands'] if injections is None else len(injections)
        assert commands > 0, (name, 'no injection received', counters)
        assert counters['commands'] == commands == counters['scheduled_commands'], (
            name, commands, counters)
        for key in ('rejected_commands', 'beyond_horizon_commands', 'schedule_overflows',
                    'dropped_scheduled'):
            assert counters[key] == 0, (name, key, counters)
        merged, late = counters['merged_commands'], counters['late_commands']
        assert counters['pulses'] + merged == commands and merged <= late, counters
        reports = self.reports(name)
        intended = sorted(i.intended_ns for i in injections or () if i.intended_ns is not None)
        reported_late = 0
        for r in reports:
            assert r.lateness_s is not None and r.lateness_s >= 0.0, ('not scheduled', r)
            start_ns = r.start_stamp_ns - seconds_to_ns(r.lateness_s)
            reported_late += r.lateness_s > 0.0
            if injections is not None:
                near = min(intended, key=lambda t, s=start_ns: abs(t - s), default=None)
                assert near is not None and abs(near - start_ns) <= START_TOLERANCE_NS, (
                    'a pulse that started neither at an intended instant nor intended + '
                    'lateness', r, near)
        # the probe may lose a report (reliable, but a history of its own): then fewer; a
        # late injection that merged has no report of its own
        assert reported_late <= late, (name, reported_late, counters)
        if len(reports) == commands - merged:
            assert reported_late >= late - merged, (name, reported_late, counters)
        return counters
