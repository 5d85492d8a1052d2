"""injector_sim.storage.bag: offline bags (simulate --bag), read back by two independent readers
(rosbags and the mcap library's ROS 2 decoder), metadata, plot round trip, bad bags."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest
import yaml

from injector_sim.__main__ import main as cli
from injector_sim.analysis.simulate import pulse_train, simulate
from injector_sim.interface import split_output_topic
from injector_sim.model.automaton.stepper import InjectorStepper
from injector_sim.model.params import InjectorParams
from injector_sim.storage import bag
from injector_sim.storage.bag_writer import ThreadedBagWriter
from injector_sim.storage.report_codec import REPORT_FIELDS, decode_report_values

INJECTOR_TOPICS = [f'/injector/{t}'
                   for t in ('voltage', 'current', 'lift', 'force', 'mass_flow', 'joint_states',
                             'signals')]
TYPES = {**{t: bag.FLOAT64 for t in INJECTOR_TOPICS[:5]},
         '/injector/joint_states': bag.JOINT_STATE, '/injector/signals': bag.JOINT_STATE,
         '/diagnostics': bag.DIAGNOSTIC_ARRAY}


@pytest.fixture(scope='module')
def run():
    """Three 5 ms pulses every 20 ms, sampled every 10 us (1 kHz grid points included)."""
    return simulate(InjectorParams(), pulse_train(0.005, 3, 0.02))


@pytest.fixture(scope='module')
def offline_bag(run, tmp_path_factory):
    path = tmp_path_factory.mktemp('bags') / 'offline'
    counts = bag.write_simulation_bag(run, path)
    return path, counts


def expected_samples(run, rate_hz=1000.0) -> int:
    return int(math.floor(run.trace['t_s'][-1] * rate_hz + 1e-9)) + 1


def at_grid(run, column: str, rate_hz=1000.0) -> np.ndarray:
    t = np.arange(expected_samples(run, rate_hz)) / rate_hz
    return np.interp(t, run.trace['t_s'], run.trace[column])


def test_counts_and_types(run, offline_bag):
    path, counts = offline_bag
    n = expected_samples(run)
    assert n == 62  # 61 ms at 1 kHz
    assert counts == {**dict.fromkeys(INJECTOR_TOPICS, n), '/diagnostics': 3}
    info = bag.bag_info(path)
    assert info.storage == 'mcap' and info.version == 9
    assert {t: i.msgtype for t, i in info.topics.items()} == TYPES
    assert {t: i.count for t, i in info.topics.items()} == counts
    assert info.start_ns == 0 and info.message_count == sum(counts.values())


def test_metadata_yaml(offline_bag):
    path, _ = offline_bag
    meta = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9
    assert meta['storage_identifier'] == 'mcap'
    assert meta['relative_file_paths'] == ['offline.mcap']
    store = bag.typestore()
    for entry in meta['topics_with_message_count']:
        topic = entry['topic_metadata']
        assert topic['serialization_format'] == 'cdr'
        assert topic['type_description_hash'] == store.hash_rihs01(topic['type'])
        assert topic['type_description_hash'].startswith('RIHS01_')
        [qos] = topic['offered_qos_profiles']
        assert qos['reliability'] == 'reliable' and qos['durability'] == 'volatile'
        assert qos['deadline'] == {'sec': 9223372036, 'nsec': 854775807}
    # the well-known Jazzy hashes (rosbag2 / `ros2 topic info -v` print the same)
    assert store.hash_rihs01(bag.FLOAT64) == (
        'RIHS01_705ba9c3d1a09df43737eb67095534de36fd426c0587779bda2bc51fe790182a')


def test_rosbags_reader_values_and_order(run, offline_bag):
    path, _ = offline_bag
    messages = list(bag.read_messages(path))
    times = [t for _, _, t, _ in messages]
    assert times == sorted(times)
    by_topic: dict[str, list] = {}
    for topic, _, t_ns, msg in messages:
        by_topic.setdefault(topic, []).append((t_ns, msg))
    n = expected_samples(run)
    grid_ns = [round(k * 1e6) for k in range(n)]
    for base, column in bag.FLOAT_COLUMNS.items():
        rows = by_topic[f'/injector/{base}']
        assert [t for t, _ in rows] == grid_ns
        np.testing.assert_array_equal([m.data for _, m in rows], at_grid(run, column))
    rows = by_topic['/injector/joint_states']
    assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in rows] == grid_ns
    assert all(list(m.name) == ['plunger'] for _, m in rows)
    np.testing.assert_array_equal([m.position[0] for _, m in rows], at_grid(run, 'lift_m'))
    np.testing.assert_array_equal([m.velocity[0] for _, m in rows],
                                  at_grid(run, 'velocity_m_per_s'))
    np.testing.assert_array_equal([m.effort[0] for _, m in rows], at_grid(run, 'net_force_n'))
    assert max(m.position[0] for _, m in rows) > 0.0  # the pulses opened it
    reports = [m.status[0] for _, m in by_topic['/diagnostics']]
    assert [s.name for s in reports] == ['/injector: pulse'] * 3
    values = {kv.key: kv.value for kv in reports[0].values}
    assert float(values['opening_delay_s']) == pytest.approx(run.reports[0].opening_delay_s)


def test_offline_bag_reports_carry_injected_mass(run, offline_bag):
    """Regression: offline bags omitted injected_mass_kg (their field list had drifted from the
    node's); both now encode through storage.report_codec."""
    path, _ = offline_bag
    statuses = [m.status[0] for topic, _, _, m in bag.read_messages(path)
                if topic == '/diagnostics']
    for status, report in zip(statuses, run.reports, strict=True):
        values = decode_report_values({kv.key: kv.value for kv in status.values})
        assert set(REPORT_FIELDS) <= set(values)
        assert values['injected_mass_kg'] == pytest.approx(report.injected_mass_kg, rel=1e-8)
        assert values['injected_mass_kg'] > 0.0


def test_mcap_reader_agrees(run, offline_bag):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path, counts = offline_bag
    with open(path / 'offline.mcap', 'rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        assert {s.name: s.encoding for s in summary.schemas.values()} == {
            t: 'ros2msg' for t in set(TYPES.values())}
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == set(TYPES)
        assert all(c.message_encoding == 'cdr' for c in channels.values())
        assert all('offered_qos_profiles' in c.metadata for c in channels.values())
        seen: dict[str, list] = {}
        last = -1
        for schema, channel, message, decoded in reader.iter_decoded_messages(
                log_time_order=True):
            assert schema.name == TYPES[channel.topic]
            assert message.log_time >= last
            last = message.log_time
            seen.setdefault(channel.topic, []).append(decoded)
    assert {t: len(v) for t, v in seen.items()} == counts
    np.testing.assert_array_equal([m.data for m in seen['/injector/current']],
                                  at_grid(run, 'current_a'))
    k = list(seen['/injector/signals'][0].name).index('current_a')
    np.testing.assert_array_equal([m.position[k] for m in seen['/injector/signals']],
                                  at_grid(run, 'current_a'))
    np.testing.assert_array_equal([m.effort[0] for m in seen['/injector/joint_states']],
                                  at_grid(run, 'net_force_n'))


def test_read_traces(run, offline_bag):
    path, _ = offline_bag
    traces = bag.read_traces(path)
    assert list(traces) == ['injector']
    trace = traces['injector']
    n = expected_samples(run)
    np.testing.assert_allclose(trace['t_s'], np.arange(n) / 1000.0, atol=1e-12)
    for column in ('voltage_v', 'current_a', 'lift_m', 'electromagnetic_force_n', 'net_force_n'):
        np.testing.assert_array_equal(trace[column], at_grid(run, column))


def test_rate_option(run, tmp_path):
    counts = bag.write_simulation_bag(run, tmp_path / 'b', rate_hz=200.0)
    assert counts['/injector/current'] == expected_samples(run, 200.0)
    with pytest.raises(ValueError, match='bag-rate'):
        bag.write_simulation_bag(run, tmp_path / 'c', rate_hz=0.0)


def test_existing_bag_is_not_overwritten(offline_bag):
    path, _ = offline_bag
    with pytest.raises(bag.BagError, match='exists'):
        bag.BagWriter(path)


def test_threaded_writer(tmp_path):
    writer = ThreadedBagWriter(tmp_path / 'tw')
    key = writer.add_topic('/x/current', bag.FLOAT64)
    data = bag.typestore().serialize_cdr(bag.float64_message(1.5), bag.FLOAT64)
    for k in range(10):
        writer.submit([(key, k * 1000 + j, data) for j in range(100)])
    writer.close()
    assert writer.counts == {'/x/current': 1000}
    assert bag.bag_info(tmp_path / 'tw').topics['/x/current'].count == 1000
    assert {m.data for _, _, _, m in bag.read_messages(tmp_path / 'tw')} == {1.5}


def test_match_samples_recovers_offset():
    """Batches of 10 samples every 10 ms; the stamp-less topic starts 13 samples late."""
    rng = np.random.default_rng(1)
    k = np.arange(3000)
    ref = (k // 10 + 1) * 10e6 + (k % 10) * 20e3 + rng.uniform(0, 5e3, k.size)
    x = ref[13:] - 150e3 + rng.uniform(0, 5e3, k.size - 13)  # published 150 us earlier
    np.testing.assert_array_equal(bag._match_samples(x, ref), np.arange(13, 3000))
    np.testing.assert_array_equal(bag._match_samples(ref[5:-7], ref), np.arange(5, 2993))


def test_topic_classification():
    split = split_output_topic
    assert split('/injector/inj1/current', bag.FLOAT64) == ('/injector/inj1', 'current')
    assert split('/injector/joint_states', bag.JOINT_STATE) == ('/injector', 'joint_states')
    assert split('/injector/current', bag.JOINT_STATE) is None
    assert split('/injector/command', bag.FLOAT64) is None
    assert bag.is_recorded('/diagnostics', bag.DIAGNOSTIC_ARRAY)
    assert not bag.is_recorded('/rosout', 'rcl_interfaces/msg/Log')
    for topic, msgtype in (('/injector/inj1/command', bag.FLOAT64),
                           ('/injector/inj1/gate', 'std_msgs/msg/Bool'),
                           ('/injector/schedule', 'trajectory_msgs/msg/JointTrajectory'),
                           ('/injector/supply_voltage', bag.FLOAT64)):
        assert bag.is_recorded(topic, msgtype), topic  # the inputs: a bag can be replayed
    assert not bag.is_recorded('/injector/gate', bag.FLOAT64)


def test_simulate_bag_plot_round_trip(tmp_path, capsys):
    bag_dir, png = tmp_path / 'sim', tmp_path / 'plot.png'
    assert cli(['simulate', '--pulses', '2', '--period', '0.02', '--bag', str(bag_dir)]) == 0
    info = bag.bag_info(bag_dir)
    assert info.topics['/injector/joint_states'].count == 42  # 41 ms at 1 kHz
    assert info.topics['/diagnostics'].count == 2
    assert cli(['plot', str(bag_dir), '--out', str(png)]) == 0
    assert png.stat().st_size > 10_000
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert cli(['plot', str(bag_dir), '--out', str(tmp_path / 'w.png'), '--start', '0.02',
                '--duration', '0.01']) == 0


def _plot_error(args, capsys) -> str:
    capsys.readouterr()
    assert cli(['plot', *args]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert 'Traceback' not in captured.err
    return lines[0]


def test_plot_missing_bag(tmp_path, capsys):
    line = _plot_error([str(tmp_path / 'nope'), '--out', str(tmp_path / 'x.png')], capsys)
    assert line.startswith('error:') and 'does not exist' in line


def test_plot_not_a_bag(tmp_path, capsys):
    (tmp_path / 'empty').mkdir()
    line = _plot_error([str(tmp_path / 'empty'), '--out', str(tmp_path / 'x.png')], capsys)
    assert 'not a rosbag2 bag' in line


def test_plot_corrupt_bags(offline_bag, tmp_path, capsys):
    path, _ = offline_bag
    truncated = tmp_path / 'offline'
    shutil.copytree(path, truncated)
    data = (truncated / 'offline.mcap').read_bytes()
    (truncated / 'offline.mcap').write_bytes(data[: len(data) // 2])
    assert 'error:' in _plot_error([str(truncated), '--out', str(tmp_path / 'x.png')], capsys)
    garbled = tmp_path / 'garbled'
    shutil.copytree(path, garbled)
    (garbled / 'metadata.yaml').write_text('not: [valid')
    assert 'error:' in _plot_error([str(garbled), '--out', str(tmp_path / 'x.png')], capsys)
    flipped = tmp_path / 'flipped'
    shutil.copytree(path, flipped)
    raw = bytearray(data)
    for i in range(200, len(raw) - 200, 97):
        raw[i] ^= 0xFF
    (flipped / 'offline.mcap').write_bytes(bytes(raw))
    assert 'error:' in _plot_error([str(flipped), '--out', str(tmp_path / 'x.png')], capsys)
    assert not (tmp_path / 'x.png').exists()


def test_simulate_bag_holds_exact_samples_at_its_rate(tmp_path):
    """``simulate --bag`` samples the model at the bag's own rate: every message is the
    stepper's state at its stamp, not an interpolation of a finer trace."""
    bag_dir = tmp_path / 'exact'
    assert cli(['simulate', '--bag', str(bag_dir), '--bag-rate', '2000']) == 0
    stepper = InjectorStepper(InjectorParams())
    stepper.command_pulse(1e-3, 0.005)
    rows = [m for topic, _, _, m in bag.read_messages(bag_dir)
            if topic == '/injector/joint_states']
    assert len(rows) > 30
    for k, msg in enumerate(rows):
        sample = stepper.advance_to(k * (1.0 / 2000))
        assert msg.position[0] == sample.lift_m and msg.velocity[0] == sample.velocity_m_per_s


def test_bags_with_the_legacy_joint_state_topic_read_as_before(tmp_path):
    """Bags recorded before the topic became ``joint_states`` (joint ``plunger``)."""
    assert split_output_topic('/injector/inj1/joint_state', bag.JOINT_STATE) == (
        '/injector/inj1', 'joint_states')
    path = tmp_path / 'legacy'
    with bag.BagWriter(path) as writer:
        joints = writer.add_topic('/injector/inj1/joint_state', bag.JOINT_STATE)
        current = writer.add_topic('/injector/inj1/current', bag.FLOAT64)
        for k in range(5):
            t_ns = 1_000_000_000 + k * 1_000_000
            writer.write_message(joints, t_ns, bag.joint_state_message(
                t_ns, 1e-6 * k, 0.1 * k, -1.0, joint='plunger'))
            writer.write_message(current, t_ns, bag.float64_message(0.5 * k))
    (trace,) = bag.read_traces(path).values()
    np.testing.assert_array_equal(trace['lift_m'], [1e-6 * k for k in range(5)])
    np.testing.assert_array_equal(trace['current_a'], [0.5 * k for k in range(5)])
    np.testing.assert_allclose(trace['t_s'], [1e-3 * k for k in range(5)], atol=1e-15)
