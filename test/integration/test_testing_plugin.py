"""The pytest plugin's own behaviour (injector_sim.testing): teardown, what its failures say,
finding executables, and process logs on a failed test. The node is the installed one."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

pytest.importorskip('rclpy')

from injector_sim.interface import SIGNAL_NAMES  # noqa: E402
from injector_sim.testing import VirtualInjectors, executable, find_executable  # noqa: E402

pytestmark = pytest.mark.integration


def _rig(installed_ws, make_ros_env, tmp_path, names=('inj1',), **kwargs) -> VirtualInjectors:
    return VirtualInjectors(list(names), command=[str(installed_ws / 'lib/injector_sim/node')],
                            env=make_ros_env(installed_ws), log_dir=tmp_path, **kwargs)


def test_close_ends_the_spinner_and_never_spins_a_shut_down_executor(installed_ws,
                                                                      make_ros_env, tmp_path):
    rig = _rig(installed_ws, make_ros_env, tmp_path)
    calls = {'spins_after_shutdown': 0, 'shut_down': False}
    spin_once, shutdown = rig._executor.spin_once, rig._executor.shutdown

    def counting_spin_once(*args, **kwargs):
        if calls['shut_down']:
            calls['spins_after_shutdown'] += 1
        return spin_once(*args, **kwargs)

    def marking_shutdown(*args, **kwargs):
        calls['shut_down'] = True
        return shutdown(*args, **kwargs)

    rig._executor.spin_once, rig._executor.shutdown = counting_spin_once, marking_shutdown
    rig.close()
    assert not rig._spinner.is_alive()
    assert calls == {'spins_after_shutdown': 0, 'shut_down': True}


def test_a_callback_that_raises_is_raised_in_the_test_not_a_timeout(installed_ws,
                                                                    make_ros_env, tmp_path):
    with _rig(installed_ws, make_ros_env, tmp_path) as rig:
        def broken(msg):
            raise KeyError('a bug in a probe callback')

        rig.node.create_subscription(type(rig._float64()), rig.prefix('inj1') + '/lift', broken,
                                     rig._qos)
        with pytest.raises(RuntimeError, match='a bug in a probe callback') as failure:
            rig.wait_for(lambda: False, 30.0)
        assert isinstance(failure.value.__cause__, KeyError)
        rig.spin_error = None  # reported: close normally


def test_a_node_that_exits_early_is_reported_with_its_code_and_log(installed_ws, make_ros_env,
                                                                   tmp_path):
    with pytest.raises(AssertionError) as failure:
        _rig(installed_ws, make_ros_env, tmp_path, params={'strok_m': 0.4e-3})
    message = str(failure.value)
    assert 'exited with code 1 after' in message and 'before it came up' in message, message
    assert 'did not come up' not in message
    assert "unknown parameter 'strok_m'" in message  # the node's own words, from its log


def test_recording_a_topic_that_does_not_exist_names_the_ones_that_do(installed_ws,
                                                                      make_ros_env, tmp_path):
    with _rig(installed_ws, make_ros_env, tmp_path) as rig:
        with pytest.raises(ValueError, match=r'/injector/inj1/lfit is not a topic') as failure:
            rig.record('inj1', 'lfit')
        assert "'lift'" in str(failure.value) and '/injector/inj1/command' in str(failure.value)
        with pytest.raises(ValueError, match=r"injectors \['inj1'\]"):
            rig.record('inj9', 'lift')
        assert rig.record('inj1', 'lift').values  # a real one still works
        assert rig.wait_for(lambda: rig.statuses(), 60.0), 'None: every injector, named too'
        assert {d.hardware_id for d in rig.statuses()} == {'/injector/inj1'}
        assert 'commands' in rig.counters()
        with pytest.raises(KeyError, match=r"'' is not an injector of /injector: \['inj1'\]"):
            rig.statuses('')


def test_the_default_rig_is_the_nodes_default_and_records_every_signal(installed_ws,
                                                                        make_ros_env, tmp_path):
    with VirtualInjectors(command=[str(installed_ws / 'lib/injector_sim/node')],
                          env=make_ros_env(installed_ws), log_dir=tmp_path) as rig:
        assert rig.topics == ['/injector'], 'one unnamed injector, as the node serves'
        signals = rig.record('', 'signals')
        assert rig.wait_for(lambda: len(signals.values) >= 5, 60.0)
        n = len(signals.values)
        assert set(signals.signals) == set(SIGNAL_NAMES)
        assert all(len(values) >= n for values in signals.signals.values())
        assert signals.signals['voltage_v'][:n] == signals.values[:n]
        assert rig.wait_for(lambda: rig.statuses(), 60.0)
        assert rig.statuses() == rig.statuses('')


def test_an_ecu_that_never_connects_is_named_with_what_is_missing(installed_ws, make_ros_env,
                                                                   tmp_path):
    with _rig(installed_ws, make_ros_env, tmp_path, names=('inj1', 'inj2')) as rig:
        rig.start_process(['sh', '-c', 'echo ecu-gave-up; exit 3'], name='my_ecu')
        with pytest.raises(AssertionError) as failure:
            rig.wait_connected('my_ecu', timeout_s=30.0)  # ends when the process exits
        message = str(failure.value)
        assert message.startswith('/my_ecu not connected to every injector'), message
        assert '/injector/inj1/command (publishers: none; injector node subscribed: True)' in \
            message and '/injector/inj2/command' in message, message
        assert 'my_ecu (sh) exited with code 3' in message and 'ecu-gave-up' in message
        rig.processes.pop()  # its exit code 3 is this test's point, not a teardown failure


def test_executable_is_found_through_the_ament_index(installed_ws, make_ros_env, monkeypatch):
    env = make_ros_env(installed_ws)
    monkeypatch.setenv('AMENT_PREFIX_PATH', env['AMENT_PREFIX_PATH'])
    installed = str(installed_ws / 'lib/injector_sim/ecu_demo')
    assert find_executable('ecu_demo') == [installed]
    with pytest.raises(FileNotFoundError, match=r"no executable 'ecu'; it has \[.*'node'"):
        find_executable('ecu', 'injector_sim')
    with pytest.raises(FileNotFoundError, match=r"'my_ecu' is not on AMENT_PREFIX_PATH"):
        find_executable('ecu', 'my_ecu')
    with pytest.deprecated_call():
        assert executable('injector_sim', 'ecu_demo') == installed


FAILING_TEST = """
def test_fails(virtual_injectors):
    inj = virtual_injectors(names=['inj1'])
    ecu = inj.start_process(['sh', '-c', 'echo ecu-log-marker; sleep 60'], name='my_ecu')
    assert inj.wait_for(lambda: 'ecu-log-marker' in ecu.output(), 60.0)
    assert False, 'the test itself fails'
"""


def test_a_failed_test_shows_the_logs_of_its_processes(installed_ws, make_ros_env, tmp_path):
    (tmp_path / 'conftest.py').write_text("pytest_plugins = ['injector_sim.testing']\n")
    (tmp_path / 'test_user.py').write_text(textwrap.dedent(FAILING_TEST))
    env = make_ros_env(installed_ws)
    env.pop('INJECTOR_SIM_TEST_DOMAIN_ID', None)  # a run of its own, as a user's
    proc = subprocess.run([sys.executable, '-m', 'pytest', '-p', 'no:cacheprovider',
                           'test_user.py'], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600, check=False)
    out = proc.stdout
    assert proc.returncode == 1 and 'the test itself fails' in out, out + proc.stderr
    assert 'my_ecu log (running' in out and 'ecu-log-marker' in out, out
    assert 'injector_node log (running' in out, out


@pytest.mark.parametrize(('value', 'words'), [
    ('abc', "INJECTOR_SIM_TEST_DOMAIN_ID='abc' is not a ROS domain id"),
    ('300', 'INJECTOR_SIM_TEST_DOMAIN_ID=300 is outside 0-101'),
])
def test_a_bad_test_domain_stops_pytest_with_a_usage_error(make_ros_env, tmp_path, value,
                                                           words):
    (tmp_path / 'test_nothing.py').write_text('def test_nothing():\n    pass\n')
    env = {**make_ros_env(), 'INJECTOR_SIM_TEST_DOMAIN_ID': value, 'TMPDIR': str(tmp_path)}
    proc = subprocess.run([sys.executable, '-m', 'pytest', '-p', 'injector_sim.testing',
                           '-p', 'no:cacheprovider', 'test_nothing.py'], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == pytest.ExitCode.USAGE_ERROR, proc.stdout + proc.stderr
    assert words in proc.stderr and 'Traceback' not in proc.stderr, proc.stderr
