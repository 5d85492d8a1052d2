"""The recorder's per-topic count of what the publishers sent, from DDS publication sequence
numbers: gaps, a publisher restarted (numbers from 1 again), two publishers at once, the tail."""

from __future__ import annotations

from injector_sim.ros.recorder import _Topic, parse_summary


def topic(*seq_runs: range) -> _Topic:
    """Runs taken 10 s apart (a restart lasts longer than STREAM_IDLE_S)."""
    t = _Topic('/injector/current', 'std_msgs/msg/Float64', object, None, 0, 1)
    for k, run in enumerate(seq_runs):
        t.account(list(run), now_s=10.0 * k)
    return t


def test_contiguous_and_gaps():
    t = topic(range(5, 105))
    assert (t.count, t.sent(), t.restarts) == (100, 100, 0)
    t.account([110, None, 111])
    assert (t.count, t.sent(), t.seq_gaps) == (103, 107, 5)


def test_restarted_publisher_is_counted_not_unknown():
    """Node killed after its 900th message, restarted: its new publisher starts at 1, the
    recorder (subscribed all along) gets 4.. on: 1-3 were sent and missed."""
    t = topic(range(100, 901), range(4, 501))
    assert t.restarts == 1
    assert t.sent() == (900 - 100 + 1) + 500
    assert t.sent() - t.count == 3
    t.account([501, 502, 950], now_s=11.0)  # past the old one's last number, with a gap
    assert (t.restarts, t.sent() - t.count) == (1, 3 + 447)


def test_two_publishers_at_once_are_unknown():
    t = topic(range(500, 510))
    t.account([20, 510, 21], now_s=0.5)
    assert t.sent() is None and t.restarts is None


def test_tail_losses_count():
    t = topic(range(1, 101))
    t.tail_seq = 104  # the first message sent after the stop: 101-103 never arrived
    assert t.sent() - t.count == 3


def test_summary_table_parses_with_and_without_restarts():
    text = ('/injector/current  std_msgs/msg/Float64  10  12  2  1\n'
            '/injector/lift     std_msgs/msg/Float64  10  ?   ?\n'
            '/diagnostics  diagnostic_msgs/msg/DiagnosticArray  10  ?  ?  ?\n')
    rows = parse_summary(text)
    assert rows['/injector/current'] == {'type': 'std_msgs/msg/Float64', 'recorded': 10,
                                         'sent': 12, 'restarts': 1}
    assert rows['/injector/lift']['sent'] is None and rows['/injector/lift']['restarts'] == 0
    assert rows['/diagnostics']['restarts'] is None
