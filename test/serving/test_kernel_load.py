"""The serving core's start-up order (serving/kernels.py): building a server of the paper's
preset loads no compiled kernel (so the node's first sample does not wait for numba's
contexts; the extended automaton evaluates its derivative from the start: its holds are
integrated); load_kernels loads
every kernel that a served pulse then calls (no load inside the first commanded pulse); the
pulse's report is the same whether the kernels were loaded before or by the pulse. A fresh
process per preset: numba's loaded kernels are per process."""

from __future__ import annotations

import pytest

from injector_sim.warm_up import preset_names

SCRIPT = """
import json, sys
from numba.core.dispatcher import Dispatcher
from injector_sim.model.params import load_params_file
from injector_sim.serving import InjectorServer
from injector_sim.serving.kernels import load_kernels

def loaded():
    return sorted({f'{name}.{key}' for name, module in list(sys.modules.items())
                   if name.startswith('injector_sim') for key, obj in vars(module).items()
                   if isinstance(obj, Dispatcher) and obj.signatures})

def served_pulse_report(params):
    now = [1_000_000]
    server = InjectorServer(params, clock=lambda: now[0])
    server.catch_up()
    server.command('', 0.005)
    reports = []
    for _ in range(30):
        now[0] += 1_000_000
        reports += [r for b in server.catch_up() for r in b.reports]
    return server, reports

params = load_params_file(sys.argv[1])
preload = sys.argv[2] == 'preload'
out = {}
server = InjectorServer(params, clock=lambda: 0)
out['at_construction'] = loaded()
if preload:
    load_kernels(params)
out['after_load'] = loaded()
_, reports = served_pulse_report(params)
out['after_pulse'] = loaded()
out['report'] = [repr(r.report) if hasattr(r, 'report') else repr(r) for r in reports]
print(json.dumps(out))
"""


@pytest.mark.parametrize('preset', list(preset_names()))
def test_kernels_load_after_construction_and_before_the_first_pulse(preset, requires_numba,
                                                                     fresh_process_json):
    preloaded = fresh_process_json(SCRIPT, str(preset_names()[preset]), 'preload')
    if preset == 'paper':
        assert preloaded['at_construction'] == []
    assert preloaded['after_load'], 'load_kernels loaded no kernel'
    assert preloaded['after_pulse'] == preloaded['after_load']
    assert preloaded['report']
    lazy = fresh_process_json(SCRIPT, str(preset_names()[preset]), 'lazy')
    assert lazy['after_pulse'], 'the served pulse ran no kernel'
    assert lazy['report'] == preloaded['report']


PYTHON_FIRST = """
import json, sys
from numba.core.dispatcher import Dispatcher
from injector_sim.model.automaton.compiled_stepper import COMPILED_CALLS
from injector_sim.model.params import load_params_file
from injector_sim.serving import InjectorServer
from injector_sim.serving.kernels import use_compiled_kernels

def loaded():
    return sorted({f'{name}.{key}' for name, module in list(sys.modules.items())
                   if name.startswith('injector_sim') for key, obj in vars(module).items()
                   if isinstance(obj, Dispatcher) and obj.signatures})

def served(python_first, switch_at_ms, until_ms=140):
    now = [1_000_000]
    server = InjectorServer(params, clock=lambda: now[0], python_first=python_first)
    out, loaded_at_rest = [], None
    for k in range(until_ms):
        if k == switch_at_ms:
            use_compiled_kernels(server)
        if k == 30:
            loaded_at_rest = loaded()
            server.command('', 0.005)
        if k == 33:
            server.supply_voltage(10.0)
        if k == 60:
            server.command('', 0.003)
        now[0] += 1_000_000
        for batch in server.catch_up():
            out += [list(s) for s in batch.samples] + [repr(r.report) for r in batch.reports]
    calls = getattr(server.injectors[0].stepper, 'calls', None)
    return out, loaded_at_rest, calls is COMPILED_CALLS if calls is not None else None

params = load_params_file(sys.argv[1])
python_only, at_rest, compiled = served(True, None)
result = {'python_only': python_only, 'loaded_at_rest': at_rest,
          'loaded_by_python': loaded(), 'python_only_compiled': compiled}
result['switched'], _, result['switched_compiled'] = served(True, 32)
result['loaded_after_switch'] = loaded()
result['compiled'], _, _ = served(False, None)
print(json.dumps(result))
"""


@pytest.mark.parametrize('preset', list(preset_names()))
def test_a_python_first_server_serves_the_compiled_samples_before_any_kernel_loads(
        preset, requires_numba, fresh_process_json):
    """The node's start: a server built ``python_first`` serves at rest with no compiled kernel
    loaded in the process, and the extended preset pulses and a supply change too; switched to
    the compiled kernels mid-pulse, and compiled from the start, the samples and reports are the
    same, bit for bit."""
    out = fresh_process_json(PYTHON_FIRST, str(preset_names()[preset]))
    assert out['loaded_at_rest'] == []
    if out['python_only_compiled'] is not None:  # the compiled automaton
        assert out['python_only_compiled'] is False
        if preset == 'extended':  # its pulses in Python too (the paper's MOVING calls kernels)
            assert out['loaded_by_python'] == []
        assert out['switched_compiled'] is True
        assert out['loaded_after_switch'], 'the switched server ran no compiled kernel'
    assert sum(isinstance(row, str) for row in out['compiled']) == 2  # both pulses reported
    assert len(out['compiled']) > 130
    assert out['python_only'] == out['compiled']
    assert out['switched'] == out['compiled']
