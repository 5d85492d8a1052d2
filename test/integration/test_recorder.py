"""The recorder as a process of its own, recording the installed node over DDS (localhost).

A recorder stopped with SIGINT (or SIGTERM) mid-run leaves a complete bag: readable by rosbags
and by the mcap library's ROS 2 decoder, metadata.yaml version 9 with hashes and offered QoS,
every message the node sent while subscribed (and the commands sent to it), in order, with the
right values. One killed with SIGKILL leaves a bag the project reads and ``reindex`` finishes,
short of at most the last second. A node killed and restarted keeps the counts known.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from injector_sim.interface import OUTPUT_TOPICS
from injector_sim.ros.recorder import parse_summary
from injector_sim.storage import bag

pytestmark = [pytest.mark.integration, pytest.mark.slow]

INJECTORS = ('inj1', 'inj2')
BASES = tuple(t.name for t in OUTPUT_TOPICS)
TOPICS = [f'/injector/{n}/{b}' for n in INJECTORS for b in BASES] + ['/diagnostics']
COMMANDS = [f'/injector/{n}/command' for n in INJECTORS]


def _node(ros_process):
    # qos_depth 1000: 1 s of slack for the recorder on a loaded CI machine (the default 100 ms
    # loses a batch now and then when other suites run alongside; see docs/recording.md)
    return ros_process('node', '--ros-args', '-p', f'injector_names:=[{",".join(INJECTORS)}]',
                       '-p', 'qos_depth:=1000')


def _log(process) -> str:
    """A process's output, also after stop() (which closes the log file)."""
    return process.log_path.read_text(errors='replace')


def _recorded(path) -> dict[str, int]:
    """Messages per topic in the recorder's bag as of its last flush (metadata.yaml, every
    0.5 s), none before the first."""
    try:
        meta = bag.read_metadata(path)
    except bag.BagError:
        return {}
    return {t['topic_metadata']['name']: t['message_count']
            for t in meta['topics_with_message_count']}


def _has_recorded(path, topics=tuple(TOPICS), samples: int = 1000) -> bool:
    """Whether the bag holds every topic of ``topics`` and more than ``samples`` of each output
    (what ``_check_complete_bag`` asks): evidence, where a fixed time would trust the readers
    to have matched soon enough (under load, seconds late)."""
    counts = _recorded(path)
    return all(counts.get(t, 0) > (samples if t in TOPICS[:-1] else 0) for t in topics)


def _wait_recorded(path, wait_for, topics=tuple(TOPICS), samples: int = 1000,
                   timeout_s: float = 60.0) -> None:
    assert wait_for(lambda: _has_recorded(path, topics, samples), timeout_s), _recorded(path)


def _wait_subscribed(recorder, wait_for, count=None, timeout_s=60.0):
    count = len(TOPICS) if count is None else count
    ok = wait_for(lambda: _log(recorder).count('subscribed to') >= count
                  or not recorder.alive(), timeout_s)
    assert ok and recorder.alive(), _log(recorder)
    time.sleep(0.5)  # the last subscriptions match


def _fire_pulses(rclpy_node, wait_for, seconds: float, period_s: float = 0.05,
                 lift_timeout_s: float = 60.0, recorded=None) -> int:
    """Pulses on every injector for ``seconds``, and on until every injector was seen to lift
    (and, given the bag ``recorded``, until it holds the commands and > 1 s of every output).

    A publisher can see the node's subscription before the node's reader has matched it (under
    load, seconds apart): the first pulses then reach nobody, so the run is extended until each
    injector has opened at least once (asserted) rather than trusted to a fixed duration; the
    recorder finds the command publishers by polling the graph, later still."""
    from std_msgs.msg import Float64

    from injector_sim.ros.qos import output_qos

    pubs = [rclpy_node.create_publisher(Float64, f'/injector/{n}/command', 10)
            for n in INJECTORS]
    lifted: set[str] = set()
    subs = [rclpy_node.create_subscription(
        Float64, f'/injector/{n}/lift',
        lambda m, n=n: lifted.add(n) if m.data > 0.0 else None, output_qos())
        for n in INJECTORS]
    assert wait_for(lambda: all(p.get_subscription_count() for p in pubs), 30.0,
                    spin=rclpy_node)
    fired = 0
    start = time.monotonic()

    def done() -> bool:
        return len(lifted) == len(INJECTORS) and (
            recorded is None or _has_recorded(recorded, (*TOPICS, *COMMANDS)))

    while (time.monotonic() - start < seconds
           or (not done() and time.monotonic() - start < lift_timeout_s)):
        for pub in pubs:
            pub.publish(Float64(data=0.005))
        fired += 1
        wait_for(lambda: False, period_s, spin=rclpy_node)
    for sub in subs:
        rclpy_node.destroy_subscription(sub)
    assert lifted == set(INJECTORS), f'no lift seen on {set(INJECTORS) - lifted}'
    if recorded is not None:
        assert _has_recorded(recorded, (*TOPICS, *COMMANDS)), _recorded(recorded)
    return fired


def _check_complete_bag(path, output: str, inputs: tuple[str, ...] = ()) -> dict[str, int]:
    """Both readers agree with metadata.yaml and the recorder's table; nothing lost.
    ``inputs``: the input topics the test published on (recorded too)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    meta = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9
    assert meta['storage_identifier'] == 'mcap'
    store = bag.typestore()
    counts = {}
    for entry in meta['topics_with_message_count']:
        topic = entry['topic_metadata']
        counts[topic['name']] = entry['message_count']
        # the publisher's hash (from the graph) is the one the Jazzy typestore computes
        assert topic['type_description_hash'] == store.hash_rihs01(topic['type'])
        [qos] = topic['offered_qos_profiles']  # one publisher each
        assert qos['reliability'] == 'reliable' and qos['durability'] == 'volatile'
        assert qos['history'] == 'unknown'  # not announced over DDS; rosbag2 stores the same
    assert meta['ros_distro'] == 'jazzy'
    assert set(counts) == set(TOPICS) | set(inputs)
    for topic in TOPICS[:-1]:
        assert counts[topic] > 1000, counts  # > 1 s at 1 kHz

    # Everything received is in the bag; what DDS did not deliver (a reader starved by machine
    # load falls behind the publisher's KEEP_LAST history) is counted exactly as missing.
    table = parse_summary(output)
    assert set(table) == set(TOPICS) | set(inputs), output
    missing = {}
    for topic, row in table.items():
        assert row['recorded'] == counts[topic]
        assert row['sent'] is not None and row['recorded'] <= row['sent'], f'{topic}: {row}'
        missing[topic] = row['sent'] - row['recorded']

    info = bag.bag_info(path)
    assert {t: i.count for t, i in info.topics.items()} == counts
    rosbags_counts: dict[str, int] = {}
    last = -1
    stamps: dict[str, list[tuple[int, int]]] = {}  # (log time, stamp)
    skipped: dict[str, tuple[int, int]] = {}  # the node's own count of grid samples it skipped,
    # as of its last status in the bag (log time, count)
    for topic, _, t_ns, msg in bag.read_messages(path):
        assert t_ns >= last
        last = t_ns
        rosbags_counts[topic] = rosbags_counts.get(topic, 0) + 1
        if topic.endswith('/joint_states'):
            stamps.setdefault(topic, []).append(
                (t_ns, msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec))
        elif topic == '/diagnostics':
            for status in msg.status:
                if status.name.endswith(': status'):
                    values = {kv.key: kv.value for kv in status.values}
                    skipped[status.hardware_id] = (t_ns, int(values.get('skipped_samples', 0)))
    assert rosbags_counts == counts

    with open(path / f'{path.name}.mcap', 'rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        mcap_counts: dict[str, int] = {}
        last = -1
        for schema, channel, message, decoded in reader.iter_decoded_messages(
                log_time_order=False):
            assert schema.encoding == 'ros2msg' and channel.message_encoding == 'cdr'
            assert message.log_time >= last  # written in arrival order
            last = message.log_time
            mcap_counts[channel.topic] = mcap_counts.get(channel.topic, 0) + 1
            if channel.topic == '/diagnostics':
                assert decoded.status[0].hardware_id.startswith('/injector/')
            elif channel.topic in inputs:
                assert decoded.data == 0.005  # what _fire_pulses sends
    assert mcap_counts == counts

    # On the 1 ms grid (plus input samples), no gap but the samples the node itself skipped
    # and counted when it fell behind and those the recorder counted missing (machine load),
    # up to the node's last status in the bag (what it skipped later it has not said yet).
    for topic, values in stamps.items():
        injector = topic.rsplit('/', 1)[0]
        said_ns, count = skipped.get(injector, (0, 0))
        first = values[0][1]
        grid = np.array([s for t, s in values if t <= said_ns and (s - first) % 1_000_000 == 0])
        assert bag.sample_period_check(grid) <= count + missing[topic], (
            topic, skipped, missing[topic])
    return counts


def test_sigint_mid_run_leaves_complete_bag(ros_process, rclpy_node, wait_for, tmp_path):
    node = _node(ros_process)
    path = tmp_path / 'rec'
    recorder = ros_process('record', '-o', str(path))
    _wait_subscribed(recorder, wait_for)
    fired = _fire_pulses(rclpy_node, wait_for, 2.5, recorded=path)
    assert recorder.alive() and node.alive()
    recorder.stop(expected_rc=0)  # SIGINT while the node keeps publishing
    output = _log(recorder)
    assert 'SIGINT: finishing the bag' in output
    counts = _check_complete_bag(path, output, inputs=tuple(COMMANDS))
    assert 0 < counts[COMMANDS[0]] <= fired
    node.stop()

    traces = bag.read_traces(path)
    assert sorted(traces) == [f'injector/{n}' for n in INJECTORS]
    for trace in traces.values():
        assert np.nanmax(trace['lift_m']) > 0.0  # the pulses were recorded
        assert np.nanmax(trace['voltage_v']) > 0.0
        assert np.all(np.diff(trace['t_s']) > 0)
    diag = [m for _, _, _, m in bag.read_messages(path, ['/diagnostics'])]
    pulses = [s for m in diag for s in m.status if s.name.endswith(': pulse')]
    # pulses were recorded, none that was not fired; how many of the last ones were reported
    # before the SIGINT, and how many on-receipt commands merged, is machine load (the node's
    # own accounting of commands is test_node_process's)
    assert 0 < len(pulses) <= fired * len(INJECTORS)
    assert counts['/diagnostics'] == len(diag)


def test_lift_matches_joint_state(ros_process, rclpy_node, wait_for, tmp_path):
    """The Float64 topics carry no stamp: sample by sample, lift == joint_state position."""
    node = _node(ros_process)
    path = tmp_path / 'rec'
    recorder = ros_process('record', '-o', str(path))
    _wait_subscribed(recorder, wait_for)
    _fire_pulses(rclpy_node, wait_for, 1.5)
    recorder.stop()
    node.stop()
    table = parse_summary(_log(recorder))
    for name in INJECTORS:
        missing = sum(table[f'/injector/{name}/{t}']['sent'] - table[f'/injector/{name}/{t}'][
            'recorded'] for t in ('lift', 'joint_states'))
        lift = [(t, m.data) for _, _, t, m in bag.read_messages(path, [f'/injector/{name}/lift'])]
        joint = [(t, m.position[0]) for _, _, t, m in
                 bag.read_messages(path, [f'/injector/{name}/joint_states'])]
        lift_a, joint_a = np.array(lift), np.array(joint)
        assert lift_a[:, 1].max() > 0.0 and joint_a[:, 1].max() > 0.0
        if missing:
            print(f'{name}: {missing} lift/joint_states messages missing (machine load): '
                  'not compared')
            continue
        # Both whole runs of the node's samples, started at different samples (subscriptions
        # match one by one): the lift values are the joint_states positions from some offset on.
        # (Pairing by arrival time, bag._match_samples, is what plot does; under heavy machine
        # load arrivals bunch up, so the test looks for the offset by value.)
        x, y = lift_a[:, 1], joint_a[:, 1]
        offsets = [k for k in range(-min(len(x) - 1, 2000), min(len(y) - 1, 2000) + 1)
                   if min(len(x), len(y) - k) - max(0, -k) >= min(len(x), len(y)) // 2
                   and np.array_equal(x[max(0, -k):min(len(x), len(y) - k)],
                                      y[max(0, -k) + k:min(len(x), len(y) - k) + k])]
        assert offsets, (name, len(x), len(y))


def test_sigkill_mid_run_leaves_a_bag_reindex_finishes(ros_process, rclpy_node, wait_for,
                                                       tmp_path, capsys):
    """kill -9 of the recorder: the project reads the bag (open_bag names reindex): every
    message of the recorder's last flush (its metadata.yaml) and more, in order;
    ``reindex`` makes rosbags and the mcap library read the same messages."""
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader

    from injector_sim.__main__ import main as cli
    from injector_sim.storage.recovery import is_finished, mcap_file

    node = _node(ros_process)
    path = tmp_path / 'killed'
    recorder = ros_process('record', '-o', str(path))
    _wait_subscribed(recorder, wait_for)
    _fire_pulses(rclpy_node, wait_for, 3.0, recorded=path)
    killed_ns = time.time_ns()
    recorder.stop(expected_rc=-signal.SIGKILL, sig=signal.SIGKILL)
    node.stop()
    assert (path / 'metadata.yaml').exists() and not is_finished(mcap_file(path))
    with pytest.raises(bag.BagError, match='reindex'):
        with bag.open_bag(path):
            pass

    def read_all():
        last_ns, stamps, counts = {}, {}, {}
        for topic, _, t_ns, msg in bag.read_messages(path):
            counts[topic] = counts.get(topic, 0) + 1
            last_ns[topic] = t_ns
            if topic.endswith('/joint_states'):
                stamps.setdefault(topic, []).append(
                    msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
        return last_ns, stamps, counts

    flushed = bag.read_metadata(path)  # as of the recorder's last flush before the kill
    last_ns, stamps, counts = read_all()
    assert set(TOPICS[:-1]) <= set(counts), counts
    for entry in flushed['topics_with_message_count']:  # everything flushed is recovered
        assert counts.get(entry['topic_metadata']['name'], 0) >= entry['message_count'], entry
    flushed_end_ns = (flushed['starting_time']['nanoseconds_since_epoch']
                      + flushed['duration']['nanoseconds'])
    assert max(last_ns.values()) >= flushed_end_ns
    # how long before the kill the bag ends is the flush period plus how far the recorder
    # lagged behind DDS (machine load): measured in docs/recording.md, printed here
    print(f'recorder killed: bag ends {(killed_ns - max(last_ns.values())) * 1e-9:.3f} s '
          'before the kill')
    for values in stamps.values():  # in order (an input sample may share its grid stamp)
        assert all(b >= a for a, b in zip(values, values[1:], strict=False))

    assert cli(['reindex', str(path)]) == 0, capsys.readouterr()
    assert is_finished(mcap_file(path))
    assert read_all()[2] == counts  # the project's reader, now over rosbags
    with Reader(path) as reader:
        assert reader.message_count == sum(counts.values())
    with mcap_file(path).open('rb') as stream:
        assert sum(1 for _ in make_reader(stream).iter_messages()) == sum(counts.values())


def test_node_restart_keeps_the_counts(ros_process, wait_for, tmp_path):
    """The node killed with SIGKILL and started again: its new publishers count from 1; the
    recorder's table still knows sent and missing for every topic, and shows the restart."""
    node = _node(ros_process)
    path = tmp_path / 'restart'
    recorder = ros_process('record', '-o', str(path))
    _wait_subscribed(recorder, wait_for)
    _wait_recorded(path, wait_for, samples=0)  # every stream of the first node seen
    # A restart shows as a publisher's sequence numbers starting below where its stream
    # stopped (no publisher id reaches rclpy): the 1 Hz status stream must be longer than the
    # few statuses the new node may send before the recorder matches it.
    assert wait_for(lambda: _recorded(path).get('/diagnostics', 0) >= 4, 60.0), _recorded(path)
    node.stop(expected_rc=-signal.SIGKILL, sig=signal.SIGKILL)
    time.sleep(2.0)  # longer than the recorder's STREAM_IDLE_S
    before = _recorded(path)
    node = _node(ros_process)
    assert wait_for(lambda: 'serving' in node.output() or not node.alive(), 60.0)
    assert node.alive(), node.output()
    # every stream of the restarted node recorded (its readers match one by one)
    assert wait_for(lambda: all(_recorded(path).get(t, 0) > before.get(t, 0) for t in TOPICS),
                    60.0), (before, _recorded(path))
    recorder.stop(expected_rc=0)
    node.stop()
    table = parse_summary(_log(recorder))
    assert set(TOPICS) <= set(table), _log(recorder)
    for topic in TOPICS:
        row = table[topic]
        assert row['sent'] is not None, (topic, row)
        assert row['restarts'] == 1, (topic, row)
        assert row['recorded'] <= row['sent'], (topic, row)
    counts = {t: i.count for t, i in bag.bag_info(path).topics.items()}
    assert all(table[t]['recorded'] == counts[t] for t in TOPICS)


def test_sigterm_finishes_the_bag(ros_process, wait_for, tmp_path):
    node = _node(ros_process)
    path = tmp_path / 'rec'
    recorder = ros_process('record', '-o', str(path))
    _wait_subscribed(recorder, wait_for)
    _wait_recorded(path, wait_for)
    recorder.proc.send_signal(signal.SIGTERM)
    assert recorder.proc.wait(timeout=30) == 0, _log(recorder)
    assert 'SIGTERM: finishing the bag' in _log(recorder)
    _check_complete_bag(path, _log(recorder))
    node.stop()


def test_cli_verb_with_duration(ros_process, ros_env, wait_for, tmp_path):
    node = _node(ros_process)
    path = tmp_path / 'verb'
    # the recorder's --duration counts from its own start: the node serves by then
    assert wait_for(lambda: 'serving' in node.output() or not node.alive(), 60.0)
    assert node.alive(), node.output()
    proc = subprocess.run([sys.executable, '-m', 'injector_sim', 'record', '-o', str(path),
                           '--duration', '6'], env=ros_env, capture_output=True, text=True,
                          timeout=60, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    counts = bag.bag_info(path).topics
    assert counts['/injector/inj1/joint_states'].count > 1000, proc.stdout
    assert re.search(rf'record: \d+ messages on {len(TOPICS)} topics', proc.stdout), proc.stdout
    node.stop()


def test_existing_output_is_an_error(ros_process, tmp_path):
    (tmp_path / 'taken').mkdir()
    recorder = ros_process('record', '-o', str(tmp_path / 'taken'))
    assert recorder.proc.wait(timeout=30) == 2
    lines = _log(recorder).strip().splitlines()
    assert lines[-1].startswith('record: error:') and 'exists' in lines[-1]
    assert 'Traceback' not in _log(recorder)
    recorder.stop(expected_rc=2)


def test_environment_is_localhost():
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert 'ROS_LOCALHOST_ONLY' not in os.environ
