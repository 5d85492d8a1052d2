"""A bag writer killed with SIGKILL mid-recording: the project's reader reads what it flushed
(and open_bag names ``reindex``), ``reindex`` finishes the bag, rosbags and the mcap library
then read it; at most one flush period plus the writer's queue is lost."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import time

import pytest
import yaml

from injector_sim.__main__ import main as cli
from injector_sim.storage import bag
from injector_sim.storage.bag_metadata import ROS_DISTRO
from injector_sim.storage.bag_writer import (
    DROPPED_KEY,
    FLUSH_PERIOD_S,
    BagWriter,
    ThreadedBagWriter,
)
from injector_sim.storage.recovery import is_finished, mcap_file, stream_messages

WRITER = textwrap.dedent("""
    import sys, time
    from injector_sim.storage import bag
    from injector_sim.storage.bag_writer import ThreadedBagWriter, FLUSH_PERIOD_S
    writer = ThreadedBagWriter(sys.argv[1], flush_period_s=FLUSH_PERIOD_S)
    key = writer.add_topic('/injector/current', bag.FLOAT64, qos=[bag.offline_qos()])
    store, n = bag.typestore(), 0
    while True:
        batch = []
        for _ in range(20):
            data = store.serialize_cdr(bag.float64_message(n), bag.FLOAT64)
            batch.append((key, time.time_ns(), data))
            n += 1
        writer.submit(batch, time.time_ns())
        print(n, batch[-1][1], flush=True)
        time.sleep(0.005)
""")


@pytest.fixture
def killed_bag(tmp_path):
    """A bag whose writer was killed with SIGKILL after about 3 s; (path, last line printed:
    messages submitted and the last log time)."""
    path = tmp_path / 'killed'
    log = tmp_path / 'writer.log'
    with log.open('w') as out:
        process = subprocess.Popen([sys.executable, '-c', WRITER, str(path)], stdout=out)
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and log.read_text().count('\n') < 100:
            time.sleep(0.05)  # started (the interpreter's start-up is machine load)
        time.sleep(3.0)
        process.send_signal(signal.SIGKILL)
        process.wait()
    last = log.read_text().splitlines()[-1].split()
    return path, int(last[0]), int(last[1])


def test_killed_writer_bag_is_read_then_reindexed(killed_bag, capsys):
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader

    path, submitted, last_submitted_ns = killed_bag
    assert (path / 'metadata.yaml').exists()  # written early, rewritten at every flush
    assert not is_finished(mcap_file(path))
    with pytest.raises(bag.BagError, match='reindex'):
        with bag.open_bag(path):
            pass
    messages = list(bag.read_messages(path))  # the project's reader reads the intact part
    values = [m.data for _, _, _, m in messages]
    assert values == [float(k) for k in range(len(values))]  # in order, none torn or doubled
    assert not bag.bag_info(path).finished
    lost_s = (last_submitted_ns - messages[-1][2]) * 1e-9
    assert 0.0 <= lost_s <= 1.0, lost_s

    assert cli(['reindex', str(path)]) == 0
    assert 'recovered' in capsys.readouterr().out
    assert is_finished(mcap_file(path))
    with Reader(path) as reader:
        assert reader.message_count == len(values)
    with mcap_file(path).open('rb') as stream:
        assert sum(1 for _ in make_reader(stream).iter_messages()) == len(values)
    meta = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == len(values) and meta['ros_distro'] == ROS_DISTRO
    assert [m.data for _, _, _, m in bag.read_messages(path)] == values
    assert cli(['reindex', str(path)]) == 0  # a finished bag is left as it is
    assert 'nothing to do' in capsys.readouterr().out


def test_flush_makes_every_written_message_recoverable(tmp_path):
    path = tmp_path / 'flushed'
    writer = BagWriter(path, flush_period_s=FLUSH_PERIOD_S)
    key = writer.add_topic('/injector/lift', bag.FLOAT64)
    for k in range(10):
        writer.write_message(key, k, bag.float64_message(k))
    writer.flush()  # what a kill leaves: no summary, no footer
    messages = list(stream_messages(mcap_file(path)))
    assert [(c.topic, c.msgtype, t) for c, t, _, _ in messages] == [
        ('/injector/lift', bag.FLOAT64, k) for k in range(10)]
    meta = bag.read_metadata(path)
    assert meta['message_count'] == 10 and meta['ros_distro'] == ROS_DISTRO
    writer.close()
    assert bag.read_metadata(path)['ros_distro'] == ROS_DISTRO


def test_rosbags_internals_the_flush_rests_on(tmp_path):
    """BagWriter.flush closes rosbags' pending MCAP chunk and syncs its file."""
    writer = BagWriter(tmp_path / 'internals')
    storage = writer._writer.storage
    assert callable(storage.close_chunk) and hasattr(storage.chunk, 'msgs')
    assert storage.bio.fileno() >= 0
    writer.close()


def test_publish_times_are_stored_and_read_back_by_mcap(tmp_path):
    """The recorder stores the publisher's send time as MCAP publish time (rosbag2's
    send_timestamp), also across rosbags' 1 MiB chunks and through reindex."""
    from mcap.reader import make_reader

    path = tmp_path / 'sent'
    writer = BagWriter(path)
    key = writer.add_topic('/injector/lift', bag.FLOAT64)
    payload = bag.typestore().serialize_cdr(bag.float64_message(0.5), bag.FLOAT64)
    count = 60_000  # about 3 MiB: several chunks
    for k in range(count):
        writer.write(key, 1_000 + 10 * k, payload, publish_ns=990 + 10 * k)
    writer.close()
    with mcap_file(path).open('rb') as stream:
        times = [(m.log_time, m.publish_time) for _, _, m in make_reader(stream).iter_messages()]
    assert times == [(1_000 + 10 * k, 990 + 10 * k) for k in range(count)]
    sent = [(t, p) for _, _, t, p, _ in bag.read_sent_messages(path)]
    assert sent == times


def test_a_hand_over_makes_messages_recoverable_without_a_sync(tmp_path):
    """What a kill leaves after a hand-over (chunk written to the OS, no fsync): the messages
    are read back; a flush writes metadata.yaml as JSON, a YAML document."""
    path = tmp_path / 'handed'
    writer = BagWriter(path, flush_period_s=FLUSH_PERIOD_S, hand_over_period_s=60.0)
    key = writer.add_topic('/injector/lift', bag.FLOAT64, qos=[bag.offline_qos()])
    for k in range(5):
        writer.write_message(key, k + 1, bag.float64_message(k))
    writer.hand_over()
    assert [t for _, t, _, _ in stream_messages(mcap_file(path))] == [1, 2, 3, 4, 5]
    writer.flush()
    text = (path / 'metadata.yaml').read_text()
    assert text.lstrip().startswith('{')  # live: JSON, a YAML document
    assert yaml.safe_load(text)['rosbag2_bagfile_information']['message_count'] == 5
    writer.close()
    assert not (path / 'metadata.yaml').read_text().lstrip().startswith('{')  # block style


def test_a_writer_behind_drops_and_counts_what_waited_too_long(tmp_path):
    """A batch that waited beyond max_lag_s in the queue (the writer held up: here by its
    lock) is dropped and counted, in the writer and the bag's metadata; the rest is written."""
    path = tmp_path / 'behind'
    writer = ThreadedBagWriter(path, flush_period_s=FLUSH_PERIOD_S, max_lag_s=0.5)
    first = writer.add_topic('/injector/lift', bag.FLOAT64)
    second = writer.add_topic('/injector/current', bag.FLOAT64)
    data = bag.typestore().serialize_cdr(bag.float64_message(1.0), bag.FLOAT64)
    with writer._lock:  # the writer thread takes it to write a batch
        writer.submit([(first, 1_000 + k, data) for k in range(10)], 2_000)
        writer.submit([(second, 2_000 + k, data) for k in range(7)], 3_000)
        time.sleep(1.0)  # the second batch waits at least this long
    writer.close()
    assert writer.dropped[second] == 7
    assert writer.dropped[first] in (0, 10)  # only if the thread itself waited 0.5 s first
    meta = bag.read_metadata(path)
    kept = 17 - writer.dropped.total()
    assert meta['message_count'] == kept == len(list(bag.read_messages(path)))
    assert meta['custom_data'][DROPPED_KEY] == str(writer.dropped.total())
