"""What a served injector's stepper goes through over a long run stays bounded."""

from __future__ import annotations

from injector_sim.model.automaton.stepper import InjectorStepper
from injector_sim.model.params import InjectorParams


def test_schedule_stays_bounded_with_gate_and_commands():
    """forget_before at every pulse end: gate toggles, overlapping and separate commands for
    10 s of model time never leave more than a couple of intervals in the schedule."""
    for driver in ('collapse', 'peak_hold'):
        stepper = InjectorStepper(InjectorParams(driver=driver), t0_s=0.0)
        longest = 0
        for k in range(2000):
            t = k * 0.005
            stepper.advance_to(t)
            if k % 4 == 0:
                stepper.set_gate(t, True)
            elif k % 4 == 1:
                stepper.command_pulse(t, 0.003)  # merges with the gate
            elif k % 4 == 2:
                stepper.set_gate(t, False)
            else:
                stepper.command_pulse(t, 0.001)
                stepper.command_pulse(t, 0.002)
            longest = max(longest, len(stepper.schedule.intervals))
            stepper.pop_reports()
        assert longest <= 2, driver
