"""The compiled MOVING hot path against the same source run as Python: bit for bit."""

from injector_sim.model.automaton import stepper
from injector_sim.model.solver import kernels

SCRIPT = r"""
import json
from injector_sim.model.solver import jit
from injector_sim.model.params import InjectorParams
from injector_sim.model.automaton.stepper import InjectorModel, InjectorStepper
out = {'jit': jit.ENABLED, 'runs': []}
for driver in ('flyback', 'peak_hold', 'collapse'):
    model = InjectorModel(InjectorParams(driver=driver), cache_size=0)
    stepper = InjectorStepper(model, record_transitions=True)
    for k in range(3):
        stepper.command_pulse(k * 0.02 + 1e-4, (1.5e-3, 5e-3, 9e-3)[k])
    samples = [tuple(s)[:6] for s in stepper.sample([i * 1e-5 for i in range(1, 6000)])]
    out['runs'].append({'samples': [[float(v).hex() for v in s] for s in samples],
                        'transitions': [[t.t_s.hex(), t.reason] for t in stepper.transitions],
                        'rhs': model.rhs_evaluations})
print(json.dumps(out))
"""


def test_compiled_and_python_kernels_agree_bit_for_bit(compiled_and_python):
    compiled, python = compiled_and_python(SCRIPT, timeout_s=300)
    assert compiled['runs'] == python['runs']
    assert all(run['samples'] and run['transitions'] for run in compiled['runs'])


def test_kernel_exit_codes_name_the_stepper_exits_in_name_order():
    names = (stepper.EXIT_CURRENT_ZERO, stepper.EXIT_REVERSE, stepper.EXIT_SEAT,
             stepper.EXIT_STOP)
    assert kernels.EXIT_KINDS == names == tuple(sorted(names))
