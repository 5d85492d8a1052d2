"""The topic table's sample signals are the model sample's, in the sample's order."""

from injector_sim.interface import SIGNAL_NAMES
from injector_sim.model.automaton.stepper import Sample


def test_signal_names_are_the_sample_fields_in_order():
    assert ('t_s', 'mode', *SIGNAL_NAMES) == (*Sample._fields, 'net_force_n')
    assert all(hasattr(Sample, name) for name in SIGNAL_NAMES)
