"""The hybrid automaton: modes, guards, events and report tracking, as real-time steppers
and as the compiled events-only run over a whole schedule."""
