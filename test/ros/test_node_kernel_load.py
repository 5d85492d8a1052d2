"""The node's start-up order: it serves before any compiled kernel is loaded, then loads them
beside the sampler and serves with them, the samples the same as a compiled stepper's, bit for
bit. A fresh interpreter per preset (numba's loaded kernels are per process); the kernels' load
is held until the node has served a while, so that the order does not depend on machine load.
Real node and sampler thread; nothing needs to be received (the served samples are taken where
the node queues them for publishing)."""

from __future__ import annotations

import pytest

from injector_sim.warm_up import preset_names

pytest.importorskip('rclpy')

SCRIPT = """
import json, sys, threading, time
import rclpy
from numba.core.dispatcher import Dispatcher
import injector_sim.ros.node as node_module
from injector_sim.model.automaton.compiled_stepper import COMPILED_CALLS, PYTHON_CALLS
from injector_sim.model.automaton.factory import stepper_for
from injector_sim.model.params import load_params_file
from injector_sim.ros.waiting import wait_for

def loaded():
    return sorted({f'{name}.{key}' for name, module in list(sys.modules.items())
                   if name.startswith('injector_sim') for key, obj in vars(module).items()
                   if isinstance(obj, Dispatcher) and obj.signatures})

release = threading.Event()
real_load = node_module.load_kernels

def held_load(params):
    release.wait(120)
    real_load(params)

node_module.load_kernels = held_load
rclpy.init()
node = node_module.InjectorNode(start_serving=False,
                                cli_args=['--ros-args', '--params-file', sys.argv[1]])
served, queue = [], node._publish
node._publish = lambda batches: (served.extend(batches), queue(batches))
node.create_interface()
node.start_serving()
counters = node.server.injector('').counters
out = {'served_before_load': wait_for(lambda: counters['samples'] >= 50, 60.0)}
calls = lambda: getattr(node.server.injector('').stepper, 'calls', None)
out['python_calls_before_load'] = calls() is PYTHON_CALLS
out['loaded_before_load'] = loaded()
release.set()
out['load_finished'] = node._kernels_loaded.wait(300)
out['compiled_after_load'] = calls() is COMPILED_CALLS
with node.lock:
    node._publish(node.server.command('', 0.004).batches)
reports = lambda: [r for b in served for r in b.reports]
out['reported'] = wait_for(lambda: bool(reports()), 60.0)
with node.lock:
    node.serve()
node.destroy_node()
rclpy.shutdown()
samples = [s for b in served for s in b.samples]
reference = stepper_for(load_params_file(sys.argv[1]))
start_s = reports()[0].report.start_s
times = [s.t_s for s in samples]
before = [t for t in times if t < start_s]
expected = reference.sample(before)
reference.command_pulse(start_s, 0.004)
expected += reference.sample(times[len(before):])
out['samples'] = len(samples)
out['same_as_compiled'] = [list(s) for s in samples] == [list(s) for s in expected]
out['report_same'] = repr(reports()[0].report) == repr(reference.finish()[0])
out['loaded_after'] = loaded()
print(json.dumps(out))
"""


@pytest.mark.parametrize('preset', list(preset_names()))
def test_the_node_serves_before_its_kernels_load_and_the_same_samples_after(
        preset, requires_numba, fresh_process_json):
    out = fresh_process_json(SCRIPT, str(preset_names()[preset]))
    assert out['served_before_load']
    assert out['loaded_before_load'] == []
    assert out['load_finished'] and out['reported']
    assert out['loaded_after'], 'no compiled kernel ran after the load'
    if preset == 'extended':  # the compiled automaton: on its Python calls, then compiled
        assert out['python_calls_before_load'] and out['compiled_after_load']
    assert out['samples'] > 50
    assert out['same_as_compiled']
    assert out['report_same']
