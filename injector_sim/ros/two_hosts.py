"""Two hosts on one machine: the injector bench split over two network namespaces joined by a
veth pair, with random packet loss on the link.

Host A runs the node serving the injectors, host B the ECU demo and the recorder (the
processes and parameters of :mod:`injector_sim.ros.bringup`). Each namespace has its loopback
and one end of the veth, addressed in 192.0.2.0/24 (TEST-NET-1, RFC 5737) and nothing else: no
other interface, no other route, no IPv6. So DDS runs over UDP on the veth (the two sides have
different addresses: Fast DDS sees two hosts, no shared memory between them) and nothing
reaches any other address. Inside them, and only there, discovery is SUBNET (the project's
switch, :data:`injector_sim.ros.network.DISCOVERY_SWITCH`). Loss: an nftables rule in each
namespace drops that share of the datagrams leaving through the veth (``numgen random``), so
both directions lose it, and counts what it dropped.

What a run tells comes from the far side of the link, read after it: the recorder's bag (the
ECU's final status per cylinder, the node's status after it) and the recorder's own table. No
ROS import here but for :func:`drain_main`, the helper run inside host B that quiets the ECU
and waits for the answers. Used by test/integration/test_two_hosts.py and
``python -m injector_sim two-hosts``; needs root and ``ip`` (iproute2), and ``nft``
(nftables) for loss.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from injector_sim import stamps
from injector_sim.processes import STOP_TIMEOUT_S, interrupt
from injector_sim.ros.bringup import BenchProcess, bench_processes, ros_arguments
from injector_sim.ros.network import (
    DDS_PROFILE_VARIABLE,
    DISCOVERY_SWITCH,
    SUBNET,
    apply_dds_profile,
    apply_rule,
)
from injector_sim.ros.recorder import parse_summary
from injector_sim.storage.bag import read_messages
from injector_sim.storage.report_codec import STATUS_SUFFIX

ADDRESSES = ('192.0.2.101', '192.0.2.102')
"""Host A's and host B's address on the veth (TEST-NET-1)."""
PREFIX_LENGTH = 24
NODE_HOST, ECU_HOST = 0, 1
ECU_NAME = 'ecu_demo'
STARTED_LINE = 'all injectors connected: starting injection'
"""What the ECU logs once every injector listens (ros/ecu_node.py)."""
START_TIMEOUT_S = 90.0
"""How long the ECU may take to find the injectors across the link (discovery under loss)."""
DRAIN_TIMEOUT_S = 12.0
"""How long the quiet ECU waits for the reports of what it sent (retransmissions under loss)."""
DRAIN_STALL_S = 2.0
"""The wait ends earlier once the ECU's counts stood still this long (20 of the profile's
heartbeat periods, which pace the repair of the last lost messages)."""
STATUS_WAIT_S = 10.0
"""After the ECU stopped: how long the helper waits for the node's next statuses (period 1 s)."""
RECORDER_MARGIN_S = 0.5
"""Between the helper seeing the node's statuses and the recorder's stop."""
LOSS_RESOLUTION = 10_000
"""``numgen random mod`` this: loss in steps of 0.01 %."""
ECU_COUNTERS = ('commands', 'reports', 'in_time', 'late', 'missing_reports',
                'unmatched_reports', 'merged_reports', 'delayed_commands')
"""The ECU's per-cylinder counters a run keeps (its status values)."""
NODE_COUNTERS = ('scheduled_commands', 'late_commands', 'merged_commands', 'rejected_commands',
                 'beyond_horizon_commands', 'schedule_overflows', 'dropped_scheduled',
                 'pending_scheduled', 'pulses', 'skipped_pulses', 'skipped_samples', 'overruns')
"""The node's per-injector counters a run keeps (its status values)."""


class HostsError(RuntimeError):
    """The namespaces, the link or the loss rule could not be made; says which command."""


def _run(argv: Sequence[str], timeout_s: float = 30.0) -> str:
    proc = subprocess.run(list(argv), capture_output=True, text=True, timeout=timeout_s,
                          check=False)
    if proc.returncode != 0:
        raise HostsError(f'{" ".join(argv)}: exit {proc.returncode}: '
                         f'{(proc.stderr or proc.stdout).strip()}')
    return proc.stdout


def unavailable_reason() -> str | None:
    """Why this machine cannot make the two hosts (not root, no ``ip``, no namespaces or veth
    pairs), or None when it can (tried: a namespace with a veth pair made and removed)."""
    if os.geteuid() != 0:
        return 'network namespaces need root (ip netns add)'
    if shutil.which('ip') is None:
        return "no 'ip' command (iproute2: scripts/bootstrap.sh installs it when run as root)"
    probe = f'injsim{os.getpid()}probe'
    try:
        _run(['ip', 'netns', 'add', probe])
    except (HostsError, OSError) as error:
        return f'cannot make a network namespace: {error}'
    try:
        _run(['ip', '-n', probe, 'link', 'add', 'probe0', 'type', 'veth', 'peer', 'name',
              'probe1'])
    except (HostsError, OSError) as error:
        return f'cannot make a veth pair: {error}'
    finally:
        _run(['ip', 'netns', 'del', probe])
    return None


def loss_unavailable_reason() -> str | None:
    """Why no loss can be put on the link (no ``nft``), or None."""
    if shutil.which('nft') is None:
        return "no 'nft' command (nftables: scripts/bootstrap.sh installs it when run as root)"
    return None


class Hosts:
    """Two namespaces joined by a veth pair; a context manager that removes them (and kills
    what still runs in them: only what it started can) on exit."""

    def __init__(self, tag: str | None = None) -> None:
        tag = tag or str(os.getpid())
        self.names = (f'injsim{tag}a', f'injsim{tag}b')
        self.links = (f'isv{tag}a', f'isv{tag}b')
        self._made: list[str] = []

    def __enter__(self) -> Hosts:
        try:
            for name in self.names:
                _run(['ip', 'netns', 'add', name])
                self._made.append(name)
                for key in ('all', 'default'):  # no IPv6 link-local addresses either
                    _run(['ip', 'netns', 'exec', name, 'sysctl', '-q', '-w',
                          f'net.ipv6.conf.{key}.disable_ipv6=1'])
            _run(['ip', 'link', 'add', self.links[0], 'netns', self.names[0], 'type', 'veth',
                  'peer', 'name', self.links[1], 'netns', self.names[1]])
            for name, link, address in zip(self.names, self.links, ADDRESSES, strict=True):
                _run(['ip', '-n', name, 'addr', 'add', f'{address}/{PREFIX_LENGTH}', 'dev', link])
                _run(['ip', '-n', name, 'link', 'set', 'lo', 'up'])
                _run(['ip', '-n', name, 'link', 'set', link, 'up'])
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        for name in reversed(self._made):
            pids = subprocess.run(['ip', 'netns', 'pids', name], capture_output=True, text=True,
                                  check=False).stdout.split()
            for pid in pids:
                try:
                    os.kill(int(pid), signal.SIGKILL)
                except (ProcessLookupError, ValueError):
                    pass
            subprocess.run(['ip', 'netns', 'del', name], capture_output=True, check=False)
        self._made.clear()

    def exec_argv(self, host: int, argv: Sequence[str]) -> list[str]:
        """``argv`` run inside ``host`` (``ip netns exec`` execs it: same pid, signals reach
        it)."""
        return ['ip', 'netns', 'exec', self.names[host], *argv]

    def routes(self, host: int) -> list[str]:
        return _run(['ip', '-n', self.names[host], 'route', 'show', 'table', 'all']).splitlines()

    def set_loss(self, percent: float) -> None:
        """Drop ``percent`` % of the datagrams leaving each host through the veth, at random."""
        if not 0.0 <= percent <= 100.0:
            raise ValueError(f'loss {percent!r} %: expected 0..100')
        threshold = round(percent / 100.0 * LOSS_RESOLUTION)
        for name, link in zip(self.names, self.links, strict=True):
            script = (f'table inet injsim {{\n chain out {{\n'
                      f'  type filter hook output priority 0; policy accept;\n'
                      f'  oifname "{link}" counter\n'
                      f'  oifname "{link}" numgen random mod {LOSS_RESOLUTION} < {threshold} '
                      f'counter drop\n }}\n}}\n')
            proc = subprocess.run(['ip', 'netns', 'exec', name, 'nft', '-f', '-'], input=script,
                                  capture_output=True, text=True, timeout=30.0, check=False)
            if proc.returncode != 0:
                raise HostsError(f'nft in {name}: exit {proc.returncode}: {proc.stderr.strip()}')

    def link_counters(self) -> list[dict[str, int]]:
        """Per host: datagrams that left through the veth (``sent``) and those the loss rule
        dropped (``dropped``); zeros without a rule."""
        rows = []
        for name in self.names:
            proc = subprocess.run(['ip', 'netns', 'exec', name, 'nft', '-j', 'list', 'table',
                                   'inet', 'injsim'], capture_output=True, text=True,
                                  check=False) if shutil.which('nft') else None
            counters = []
            if proc is not None and proc.returncode == 0:
                for item in json.loads(proc.stdout).get('nftables', []):
                    for expr in item.get('rule', {}).get('expr', []):
                        if 'counter' in expr:
                            counters.append(int(expr['counter']['packets']))
            sent, dropped = (counters + [0, 0])[:2]
            rows.append({'sent': sent, 'dropped': dropped})
        return rows

    def udp_counters(self, host: int) -> dict[str, int]:
        """The kernel's UDP counters inside ``host`` (``/proc/net/snmp``: InDatagrams,
        RcvbufErrors, ...)."""
        text = _run(self.exec_argv(host, ['cat', '/proc/net/snmp']))
        rows = [line.split()[1:] for line in text.splitlines() if line.startswith('Udp:')]
        return {k: int(v) for k, v in zip(rows[0], rows[1], strict=True)} if len(rows) >= 2 else {}


@dataclass
class Started:
    """A process started inside a host, its output in ``log``."""

    name: str
    popen: subprocess.Popen
    log: Path
    handle: object = None

    def output(self) -> str:
        return self.log.read_text(errors='replace') if self.log.exists() else ''

    def stop(self, timeout_s: float = STOP_TIMEOUT_S) -> int:
        """SIGINT, wait, SIGKILL if it ignored it; the exit code."""
        interrupt(self.popen, timeout_s)
        if self.handle is not None:
            self.handle.close()
            self.handle = None
        return self.popen.returncode


def host_env(base: Mapping[str, str], domain: int) -> dict[str, str]:
    """The environment of a process inside the hosts: ``base`` (the install on the paths) with
    SUBNET discovery through the project's switch, on ``domain``."""
    env = apply_dds_profile(apply_rule(dict(base), SUBNET))
    env[DISCOVERY_SWITCH] = SUBNET
    env['ROS_DOMAIN_ID'] = str(domain)
    env['PYTHONUNBUFFERED'] = '1'
    return env


def start(hosts: Hosts, host: int, name: str, argv: Sequence[str], env: Mapping[str, str],
          log_dir: Path, stdin: int = subprocess.DEVNULL) -> Started:
    log = log_dir / f'{name}.log'
    handle = open(log, 'wb')
    popen = subprocess.Popen(hosts.exec_argv(host, argv), env=dict(env), stdin=stdin,
                             stdout=handle, stderr=subprocess.STDOUT, start_new_session=True)
    return Started(name, popen, log, handle)


def _wait_for_line(process: Started, text: str, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if text in process.output():
            return True
        if process.popen.poll() is not None:
            return False
        time.sleep(0.1)
    return False


@dataclass
class TwoHostRun:
    """What one run measured; per cylinder the ECU's final counters and the node's counters
    after the ECU went quiet, as read from the bag."""

    loss_percent: float
    seconds: float
    rpm: float
    started: bool
    cylinders: list[dict] = field(default_factory=list)
    recorder: dict = field(default_factory=dict)
    link: list[dict] = field(default_factory=list)
    udp: list[dict] = field(default_factory=list)
    exit_codes: dict[str, int | None] = field(default_factory=dict)
    drain: dict = field(default_factory=dict)
    routes: list[list[str]] = field(default_factory=list)
    logs: str = ''

    def totals(self) -> dict[str, int]:
        """The cylinders' counters summed (ECU and node)."""
        return {k: sum(int(c.get(k) or 0) for c in self.cylinders)
                for k in (*ECU_COUNTERS, *NODE_COUNTERS)}

    def node_counts_final(self) -> bool:
        """Whether every injector's node status in the bag is from after the ECU's final one
        (else the recorder missed the node's last word and its counts are old)."""
        return bool(self.cylinders) and all(
            c['node_status_ns'] is not None and c['ecu_status_ns'] is not None
            and c['node_status_ns'] > c['ecu_status_ns'] for c in self.cylinders)

    def accounting(self) -> dict[str, int]:
        """The totals as the fate of each injection the ECU sent (:func:`injection_fates`)."""
        return injection_fates(self.totals())

    def as_dict(self) -> dict:
        return {**asdict(self), 'totals': self.totals(), 'accounting': self.accounting(),
                'node_counts_final': self.node_counts_final()}


def injection_fates(counts: Mapping[str, int]) -> dict[str, int]:
    """What became of the injections the ECU sent, from its counters and the node's (a
    cylinder's or the totals): ``received`` by the node, ``never_reached`` it, ``executed``
    (pulses), ``merged`` into another pulse, ``rejected`` (width, horizon, overflow),
    ``dropped`` (waiting at a reset), ``skipped`` (inside a fast-forward of a node fallen
    more than ``max_catch_up_s`` behind: no report), ``late`` (started on receipt),
    ``node_unaccounted``
    (received but neither executed nor counted), and the ECU's side: ``matched`` (in time or
    late, by intended start), ``missing`` (no report matched: a later one was) and
    ``pending`` (no report yet)."""
    rejected = (counts['rejected_commands'] + counts['beyond_horizon_commands']
                + counts['schedule_overflows'])
    received = counts['scheduled_commands'] + rejected
    executed = counts['pulses']
    counted = (executed + counts['merged_commands'] + rejected + counts['dropped_scheduled']
               + counts['skipped_pulses'])
    return {'sent': counts['commands'], 'received': received,
            'never_reached': counts['commands'] - received, 'executed': executed,
            'merged': counts['merged_commands'], 'rejected': rejected,
            'dropped': counts['dropped_scheduled'], 'skipped': counts['skipped_pulses'],
            'late': counts['late_commands'],
            'node_unaccounted': received - counted,
            'matched': counts['in_time'] + counts['late'], 'missing': counts['missing_reports'],
            'pending': (counts['commands'] - counts['in_time'] - counts['late']
                        - counts['missing_reports'])}


def _status_values(status) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def _number(text: str | None) -> int | None:
    try:
        return int(float(text))
    except (TypeError, ValueError):
        return None


def read_bag_diagnostics(bag: Path, topics: Sequence[str]) -> list[dict]:
    """Per injector topic prefix (cylinder order): the ECU's last status of its cylinder and the
    node's last status of the injector, from ``bag``'s /diagnostics, with their stamps (both
    hosts' clocks are this machine's)."""
    ecu: dict[str, tuple[int, dict]] = {}
    node: dict[str, tuple[int, dict]] = {}
    for _topic, _type, _t_ns, message in read_messages(bag, ['/diagnostics']):
        stamp_ns = stamps.stamp_ns(message.header.stamp)
        for status in message.status:
            if status.name.startswith(f'{ECU_NAME}: cylinder'):
                ecu[status.hardware_id] = (stamp_ns, _status_values(status))
            elif status.name.endswith(STATUS_SUFFIX) and status.hardware_id in topics:
                node[status.hardware_id] = (stamp_ns, _status_values(status))
    rows = []
    for number, topic in enumerate(topics, start=1):
        ecu_ns, ecu_values = ecu.get(topic, (None, {}))
        node_ns, node_values = node.get(topic, (None, {}))
        row: dict = {'cylinder': number, 'injector': topic, 'ecu_status_ns': ecu_ns,
                     'node_status_ns': node_ns}
        row.update({k: _number(ecu_values.get(k)) for k in ECU_COUNTERS})
        row.update({k: _number(node_values.get(k)) for k in NODE_COUNTERS})
        row['max_lateness_s'] = _float(node_values.get('max_lateness_s'))
        rows.append(row)
    return rows


def _float(text: str | None) -> float | None:
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


def recorder_totals(output: str) -> dict:
    """The recorder's table (its output) summed over the injector sample topics: recorded,
    sent and missing (None when a topic's sent is unknown)."""
    table = parse_summary(output)
    samples = {t: r for t, r in table.items() if t != '/diagnostics'}
    recorded = sum(r['recorded'] for r in samples.values())
    known = all(r['sent'] is not None for r in samples.values()) and bool(samples)
    sent = sum(r['sent'] for r in samples.values()) if known else None
    return {'topics': len(samples), 'recorded': recorded, 'sent': sent,
            'missing': None if sent is None else sent - recorded}


def run_two_hosts(install: Path, out_dir: Path, base_env: Mapping[str, str], domain: int, *,
                  loss_percent: float = 0.0, seconds: float = 10.0, rpm: float = 2000.0,
                  cylinders: int = 4, publish_rate_hz: float | None = None,
                  dds_profile: Path | None = None, python: str = sys.executable) -> TwoHostRun:
    """One run: the hosts made, ``loss_percent`` on the link, the node on A (its outputs at
    ``publish_rate_hz``, default its own) and the ECU and the recorder on B for ``seconds`` of
    injection at ``rpm``; then the ECU quieted (``enabled`` false) until it heard of what it
    sent, stopped, and everything read back. ``dds_profile``: a Fast DDS profile instead of the
    project's (:data:`~injector_sim.ros.network.DDS_PROFILE_NAME`)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    bag = out_dir / 'bag'
    env = host_env(base_env, domain)
    if dds_profile is not None:
        env[DDS_PROFILE_VARIABLE] = str(dds_profile)
    processes = {p.executable: p for p in bench_processes(cylinders, str(bag))}
    if publish_rate_hz is not None:
        node = processes['node']
        processes['node'] = replace(node, parameters={**node.parameters,
                                                      'publish_rate_hz': float(publish_rate_hz)})
    ecu = processes['ecu_demo']
    ecu = replace(ecu, parameters={**ecu.parameters, 'rpm': float(rpm)})
    # the bench's names are relative; in the root namespace, as here, under /
    topics = ['/' + t.lstrip('/') for t in ecu.parameters['injector_topics']]
    run = TwoHostRun(loss_percent, seconds, rpm, started=False, logs=str(out_dir))
    with Hosts() as hosts:
        run.routes = [hosts.routes(h) for h in (NODE_HOST, ECU_HOST)]
        if loss_percent > 0.0:
            hosts.set_loss(loss_percent)
        started: dict[str, Started] = {}

        def launch(host: int, process: BenchProcess) -> Started:
            argv = [str(install / 'lib' / 'injector_sim' / process.executable),
                    *ros_arguments(process)]
            started[process.name] = start(hosts, host, process.name, argv, env, out_dir)
            return started[process.name]

        try:
            launch(NODE_HOST, processes['node'])
            recorder = launch(ECU_HOST, processes['record'])
            ecu_process = launch(ECU_HOST, ecu)
            run.started = _wait_for_line(ecu_process, STARTED_LINE, START_TIMEOUT_S)
            if run.started:
                time.sleep(seconds)
                run.drain = _drain(hosts, env, out_dir, python, cylinders, topics, ecu_process)
            run.exit_codes[ECU_NAME] = ecu_process.stop()
            time.sleep(RECORDER_MARGIN_S)
            run.exit_codes[recorder.name] = recorder.stop()
            run.recorder = recorder_totals(recorder.output())
        finally:
            for name, process in reversed(started.items()):
                code = process.stop()
                run.exit_codes.setdefault(name, code)
        run.link = hosts.link_counters()
        run.udp = [hosts.udp_counters(h) for h in (NODE_HOST, ECU_HOST)]
    if run.started and bag.exists():
        run.cylinders = read_bag_diagnostics(bag, topics)
    return run


def _drain(hosts: Hosts, env: Mapping[str, str], out_dir: Path, python: str, cylinders: int,
           topics: Sequence[str], ecu_process: Started) -> dict:
    """The helper on host B quiets the ECU and waits for its answers; once it says so the ECU
    is stopped (its final status published) and the helper waits for the node's next status
    of every injector, so the recorder beside it has the node's word after the ECU's."""
    helper = start(hosts, ECU_HOST, 'drain',
                   [python, '-m', 'injector_sim.ros.two_hosts', 'drain', '--ecu', f'/{ECU_NAME}',
                    '--cylinders', str(cylinders), '--timeout', str(DRAIN_TIMEOUT_S),
                    '--injectors', *topics], env, out_dir, stdin=subprocess.PIPE)
    result: dict = {}
    try:
        deadline = time.monotonic() + DRAIN_TIMEOUT_S + 30.0
        while not result and helper.popen.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
            result = _last_json(helper.output())
        ecu_process.stop()
        if helper.popen.poll() is None:
            helper.popen.stdin.write(b'ecu stopped\n')
            helper.popen.stdin.flush()
            helper.popen.wait(timeout=STATUS_WAIT_S + 30.0)
    except (OSError, subprocess.TimeoutExpired):
        pass
    finally:
        helper.stop()
    return {**result, **_last_json(helper.output())}


def _last_json(text: str) -> dict:
    for line in reversed(text.splitlines()):
        if line.startswith('{'):
            try:
                return json.loads(line)
            except json.JSONDecodeError:
                continue
    return {}


# --- the helper inside host B ------------------------------------------------------------------
def _pending(values: Mapping[str, str]) -> int | None:
    """Commands of a cylinder status not yet matched to a report nor counted missing."""
    numbers = [_number(values.get(k)) for k in ('commands', 'in_time', 'late',
                                                 'missing_reports')]
    if None in numbers:
        return None
    commands, in_time, late, missing = numbers
    return commands - in_time - late - missing


def drain_main(argv: list[str] | None = None) -> int:
    """``drain``: set the ECU's ``enabled`` false, then wait (up to ``--timeout``) until its
    status shows every command it sent answered, or until its counts stood still for
    ``--stall`` s; print what it saw as one JSON line."""
    parser = argparse.ArgumentParser(prog='two_hosts drain')
    parser.add_argument('--ecu', default=f'/{ECU_NAME}')
    parser.add_argument('--cylinders', type=int, required=True)
    parser.add_argument('--timeout', type=float, default=DRAIN_TIMEOUT_S)
    parser.add_argument('--stall', type=float, default=DRAIN_STALL_S)
    parser.add_argument('--injectors', nargs='*', default=[],
                        help="topic prefixes whose node status to wait for after 'ecu stopped' "
                             'on stdin')
    args = parser.parse_args(argv)

    from injector_sim.ros.main import apply_network_switch

    if not apply_network_switch('two_hosts drain'):
        return 1
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    from injector_sim.ros.qos import DIAGNOSTICS_QOS

    rclpy.init()
    node = rclpy.create_node('two_hosts_drain')
    statuses: dict[str, dict[str, str]] = {}
    after_disable: set[str] = set()
    disabled = [False]
    ecu_stamp_ns = [0]
    node_stamps_ns: dict[str, int] = {}

    def on_diagnostics(message) -> None:
        stamp_ns = stamps.stamp_ns(message.header.stamp)
        for status in message.status:
            if status.name.startswith(f'{ECU_NAME}: cylinder'):
                statuses[status.name] = _status_values(status)
                ecu_stamp_ns[0] = max(ecu_stamp_ns[0], stamp_ns)
                if disabled[0]:
                    after_disable.add(status.name)
            elif status.name.endswith(STATUS_SUFFIX):
                node_stamps_ns[status.hardware_id] = stamp_ns

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, DIAGNOSTICS_QOS)
    client = AsyncParameterClient(node, args.ecu)
    began = time.monotonic()
    result = {'disabled': False, 'drained': False}
    try:
        if client.wait_for_services(timeout_sec=10.0):
            future = client.set_parameters([Parameter('enabled', value=False)])
            rclpy.spin_until_future_complete(node, future, timeout_sec=10.0)
            result['disabled'] = future.done() and all(
                r.successful for r in future.result().results)
            disabled[0] = result['disabled']
        deadline = time.monotonic() + args.timeout
        last, changed = None, time.monotonic()
        while result['disabled'] and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
            pending = [_pending(statuses[n]) for n in sorted(after_disable)]
            if len(after_disable) == args.cylinders and all(p == 0 for p in pending):
                result['drained'] = True
                break
            if pending != last:
                last, changed = pending, time.monotonic()
            elif time.monotonic() - changed > args.stall:
                break  # nothing more arrives: what is still pending was lost
        result['pending'] = {n: _pending(v) for n, v in sorted(statuses.items())}
        result['seconds'] = round(time.monotonic() - began, 3)
        print(json.dumps(result), flush=True)
        if args.injectors and sys.stdin.readline():  # the ECU stopped: its final status is out
            for _ in range(5):
                rclpy.spin_once(node, timeout_sec=0.05)
            final_ns, began = ecu_stamp_ns[0], time.monotonic()
            while time.monotonic() - began < STATUS_WAIT_S and not all(
                    node_stamps_ns.get(t, 0) > final_ns for t in args.injectors):
                rclpy.spin_once(node, timeout_sec=0.1)
            print(json.dumps({'node_status_after_ecu': all(
                node_stamps_ns.get(t, 0) > final_ns for t in args.injectors),
                'node_status_wait_s': round(time.monotonic() - began, 3)}), flush=True)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ['drain']:
        return drain_main(argv[1:])
    print('usage: python -m injector_sim.ros.two_hosts drain --cylinders N [--ecu NODE] '
          '[--timeout S]  (the runs: python -m injector_sim two-hosts)', file=sys.stderr)
    return 2


if __name__ == '__main__':
    sys.exit(main())
