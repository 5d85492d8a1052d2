"""No silently lost injection, between real processes over DDS (localhost).

- Repeated copies of a schedule (a rolling horizon, and copies after the start) execute each
  injection once.
- The ECU demo against a node killed with SIGKILL: it warns, its status says so (ERROR), and
  after the node's restart it answers again, with every injection it sent accounted for.
- The ECU demo in this process with a publisher that drops a random fifth of its schedule
  messages (the boundary mock for "message lost on the link") and a fifth of the
  /diagnostics arrays it receives: every injection that got through executes once, none that
  did not is executed, and the ECU's own ledger holds every injection it planned.

Only what load cannot break is asserted; the late share and detection delays are printed.
"""

from __future__ import annotations

import random
import re
import threading
import time

import pytest

pytest.importorskip('rclpy')

from injector_sim.testing import virtual_injectors  # noqa: E402, F401  (the fixture)

pytestmark = pytest.mark.integration

MS = 1_000_000
NAMES = ['inj1', 'inj2', 'inj3', 'inj4']
ECU = 'ecu_demo'
LOG_STAMP = re.compile(r'\[(?:WARN|INFO)\] \[(\d+\.\d+)\] \[ecu_demo\]: (.*)')


def node_command(installed_ws) -> list[str]:
    return [str(installed_ws / 'lib' / 'injector_sim' / 'node')]


def ecu_statuses(rig, name: str, since: float = 0.0):
    return rig.diagnostics(lambda d: d.name == f'{ECU}: {name}' and d.t > since)


def log_lines(process, text: str) -> list[tuple[float, str]]:
    """(wall-clock stamp, message) of the process's log lines containing ``text``."""
    return [(float(m.group(1)), m.group(2)) for m in map(LOG_STAMP.match,
                                                         process.output().splitlines())
            if m and text in m.group(2)]


def test_repeated_copies_of_a_schedule_execute_each_injection_once(
        virtual_injectors, installed_ws, ros_env):  # noqa: F811
    rig = virtual_injectors(['inj1', 'inj2'], env=ros_env, command=node_command(installed_ws))
    recording = rig.record_schedule()
    reference_ns = rig.now_ns() + 400 * MS
    points = [(k * 20 * MS, [0.002, 0.0] if k % 2 == 0 else [0.0, 0.003]) for k in range(6)]
    for _ in range(5):  # a rolling horizon: every message carries every upcoming injection
        rig.schedule(reference_ns, points)
        time.sleep(0.02)
    rig.wait_reports(3, 'inj1', timeout_s=60.0)
    rig.wait_reports(3, 'inj2', timeout_s=60.0)
    rig.schedule(reference_ns, points)  # copies after the starts: remembered, not injected
    sent = time.monotonic()
    for name in ('inj1', 'inj2'):
        assert rig.wait_for(lambda n=name: rig.counters(n, fresh_after=sent)[
            'duplicate_scheduled'] > 0, 60.0)
        c = rig.counters(name)
        assert (c['commands'], c['scheduled_commands'], c['pulses']) == (3, 3, 3), c
        assert c['merged_commands'] == 0 and c['late_revisions'] == 0, c
        assert 1 <= c['duplicate_scheduled'] <= 5 * 3, c
        assert len(rig.reports(name)) == 3
        assert len(recording.of(name)) == 3, 'the recording keeps each injection once'
        assert rig.unexecuted(name, recording.injections) == []
    assert recording.copies > len(recording.injections)


def test_the_ecu_warns_of_a_killed_node_and_recovers_on_its_return(
        virtual_injectors, installed_ws, ros_env):  # noqa: F811
    rig = virtual_injectors(NAMES, env=ros_env, command=node_command(installed_ws))
    ecu = rig.start_process(
        [str(installed_ws / 'lib' / 'injector_sim' / 'ecu_demo'), '--ros-args',
         '-p', 'rpm:=2000.0', '-p', 'diagnostics_period_s:=0.2',
         '-p', 'injector_topics:=[' + ','.join(rig.topics) + ']'], name='ecu_demo')
    rig.wait_reports(40, timeout_s=60.0)
    assert rig.wait_for(lambda: all(ecu_statuses(rig, f'cylinder {n}') for n in range(1, 5)),
                        20.0)
    assert rig.node_alive()
    rig.kill_node()
    matched_at_kill = sum(int(ecu_statuses(rig, f'cylinder {n}')[-1].values['matched_reports'])
                          for n in range(1, 5))
    killed_wall_s, killed = time.time(), time.monotonic()

    def since_kill(text: str) -> list[tuple[float, str]]:  # (a starved node may have been
        return [line for line in log_lines(ecu, text) if line[0] >= killed_wall_s]  # silent)

    assert rig.wait_for(lambda: since_kill('silent for'), 60.0), ecu.tail()
    assert rig.wait_for(lambda: any(
        d.level == 2 and 'silent' in d.message for d in ecu_statuses(rig, 'engine', killed)),
        20.0), ecu_statuses(rig, 'engine')[-1:]
    assert since_kill('without a pulse report'), ecu.tail()
    assert not rig.node_alive(within_s=0.5)
    warned_after_s = since_kill('silent for')[0][0] - killed_wall_s
    time.sleep(1.0)  # an outage: injections sent to nobody
    rig.restart_node()
    restarted = time.monotonic()
    assert rig.wait_for(lambda: since_kill('answers again'), 60.0), ecu.tail()
    first_ns = min(r.start_stamp_ns for r in rig.wait_reports(40, since=restarted,
                                                              timeout_s=30.0))
    serving = re.search(r'\[INFO\] \[(\d+\.\d+)\] \[injector\]: serving',
                        rig.node_process.output())
    resumed_after_s = first_ns / 1e9 - float(serving.group(1)) if serving else float('nan')
    resumed = time.monotonic()
    assert rig.wait_for(lambda: any(
        d.values['silent_nodes'] == '0' and d.level < 2
        for d in ecu_statuses(rig, 'engine', resumed)), 60.0), (
        ecu_statuses(rig, 'engine')[-1:])

    def matched_now() -> int:
        return sum(int(ecu_statuses(rig, f'cylinder {n}')[-1].values['matched_reports'])
                   for n in range(1, 5))

    # the ECU itself is back: reports of injections it sent after the restart matched by
    # intended start (not only the node's own word), the restarted node counting its publisher
    assert rig.wait_for(lambda: matched_now() >= matched_at_kill + 20, 30.0), (
        matched_at_kill, matched_now())
    assert rig.wait_for(lambda: all(
        rig.counters(name, fresh_after=restarted).get('schedule_publishers', 0) >= 1
        for name in NAMES), 60.0)
    lost = 0
    for number in range(1, 5):
        values = {k: int(v) for k, v in ecu_statuses(rig, f'cylinder {number}')[-1]
                  .values.items() if v.isdigit()}
        assert values['commands'] == (values['matched_reports'] + values['missing_reports']
                                      + values['awaiting_reports']), values
        lost += values['missing_reports'] + values['awaiting_reports']
    assert lost > 0, 'the outage lost injections: they must show'
    ecu.stop(expected_rc=0)
    print(f'\nkilled node: ECU warned {warned_after_s * 1e3:.0f} ms after SIGKILL; '
          f'{lost} injections accounted lost (or awaiting) over a '
          f'{restarted - killed:.1f} s outage; the first pulse of the restarted node started '
          f'{resumed_after_s * 1e3:.0f} ms after it logged "serving"')


class LossyPublisher:
    """A publisher that drops a random fraction of what it is given (a lossy link at the
    application layer), remembering which injections got through at least once."""

    def __init__(self, publisher, fraction: float, rng: random.Random) -> None:
        self.publisher, self.fraction, self.rng = publisher, fraction, rng
        self.passed: set[tuple[str, int]] = set()
        self.offered: set[tuple[str, int]] = set()
        self.messages = self.dropped = 0
        self.copies_passed = 0

    def publish(self, msg) -> None:
        from injector_sim.ros.schedule import message_injections

        keys = {(i.injector, i.intended_ns) for i in message_injections(msg)}
        self.messages += 1
        self.offered |= keys
        if self.rng.random() < self.fraction:
            self.dropped += 1
            return
        self.passed |= keys
        self.copies_passed += len(keys)
        self.publisher.publish(msg)

    def get_subscription_count(self) -> int:
        return self.publisher.get_subscription_count()


def test_at_20_percent_message_loss_nothing_is_lost_silently(
        virtual_injectors, installed_ws, ros_env):  # noqa: F811
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from trajectory_msgs.msg import JointTrajectory

    from injector_sim.ros.ecu_node import EcuDemo

    rig = virtual_injectors(NAMES, env=ros_env, command=node_command(installed_ws))
    rng = random.Random(20)
    fraction = 0.2
    lossy: list[LossyPublisher] = []
    reports_dropped = [0]

    class LossyEcu(EcuDemo):
        def create_publisher(self, msg_type, topic, qos, **kwargs):
            publisher = super().create_publisher(msg_type, topic, qos, **kwargs)
            if msg_type is JointTrajectory:
                lossy.append(LossyPublisher(publisher, fraction, rng))
                return lossy[-1]
            return publisher

        def on_diagnostics(self, msg) -> None:
            if rng.random() < fraction:
                reports_dropped[0] += 1
                return
            super().on_diagnostics(msg)

    context = rclpy.Context()
    rclpy.init(context=context)
    ecu = LossyEcu(context=context, parameter_overrides=[
        Parameter('rpm', value=2000.0), Parameter('injector_topics', value=rig.topics)])
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(ecu)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        assert rig.wait_for(lambda: ecu.injections >= 400, 60.0), ecu.injections
        ecu.stop_scheduler()
        time.sleep(0.5)  # the last pulses end and report
        (publisher,) = lossy
        settled = time.monotonic()
        totals = {'commands': 0, 'late': 0, 'duplicates': 0}
        for name in NAMES:
            passed = {t for j, t in publisher.passed if j == name}
            offered = {t for j, t in publisher.offered if j == name}
            c = rig.counters(name, fresh_after=settled + 0.1)
            # the node executed no injection that never got through, each one once
            assert c['commands'] <= len(passed) <= len(offered), (c, len(passed))
            assert c['pulses'] + c['merged_commands'] == c['commands'], c
            assert c['commands'] + c['duplicate_scheduled'] <= publisher.copies_passed, c
            intended = {r.start_stamp_ns - round(r.lateness_s * 1e9) for r in rig.reports(name)}
            assert all(any(abs(t - p) <= 1_000 for p in passed) for t in intended)
            totals['commands'] += c['commands']
            totals['late'] += c['late_commands']
            totals['duplicates'] += c['duplicate_scheduled']
        with ecu.lock:
            for cylinder in ecu.cylinders:
                ledger = cylinder.ledger
                assert ledger.commands == (ledger.matched + ledger.missing_reports
                                           + len(ledger.pending)), cylinder.status_values()
            planned = sum(c.ledger.commands for c in ecu.cylinders)
            unaccounted = planned - sum(c.ledger.matched for c in ecu.cylinders)
            unsent = sum(sent == 0 for h in ecu._horizons.values() for sent in h.planned.values())
        never_arrived = len(publisher.offered) - len(publisher.passed)
        assert planned == len(publisher.offered) == ecu.injections - unsent
        # what the ECU does not hold as confirmed covers everything that never arrived
        assert unaccounted >= never_arrived
    finally:
        ecu.stop_scheduler()
        executor.shutdown()
        ecu.destroy_node()
        rclpy.shutdown(context=context)
    print(f'\n20 % loss (application layer, {publisher.dropped} of {publisher.messages} '
          f'schedule messages dropped, {reports_dropped[0]} diagnostics arrays): '
          f'{planned} planned, {never_arrived} never arrived, {totals["commands"]} executed, '
          f'{totals["late"]} late ({100 * totals["late"] / max(1, totals["commands"]):.2f} %), '
          f'{totals["duplicates"]} duplicates ignored; ECU: {unaccounted} unconfirmed '
          '(lost, or their reports)')
