"""The replay of a run whose node took a scheduled injection late: the late pulse and the one
after it (which began from the state the late one left) are not compared, and counted; every
other pulse replays identical. The node is the serving core fed at delayed receipt instants,
the replay the same inputs at their send times, as a bag holds them."""

from types import SimpleNamespace

from injector_sim.analysis.replay import (
    RecordedInput,
    RecordedRun,
    describe,
    replay_run,
    summary_dict,
)
from injector_sim.interface import SCHEDULE_TOPIC
from injector_sim.model.params import InjectorParams
from injector_sim.serving import InjectorServer
from injector_sim.stamps import sec_nanosec
from injector_sim.storage.report_codec import report_values, value_text

MS = 1_000_000
T0_NS = 1_797_597_430_000_123_457
SPACING_NS = 40 * MS
LEAD_NS = 100 * MS
WIDTH_S = 3e-3
LATE_INDEX = 5
"""The injection whose message the node receives 35 ms after its start (machine load): it
still runs when the next one starts."""


def _message(start_ns: int) -> SimpleNamespace:
    sec, nanosec = sec_nanosec(start_ns)
    zero = SimpleNamespace(sec=0, nanosec=0)
    return SimpleNamespace(header=SimpleNamespace(stamp=SimpleNamespace(sec=sec, nanosec=nanosec)),
                           joint_names=['inj1'],
                           points=[SimpleNamespace(time_from_start=zero, positions=[WIDTH_S])])


def _run() -> RecordedRun:
    starts = [T0_NS + LEAD_NS + k * SPACING_NS for k in range(12)]
    sent = [(start - LEAD_NS, _message(start)) for start in starts]
    received = [t + (LEAD_NS + 35 * MS if k == LATE_INDEX else 300_000)
                for k, (t, _) in enumerate(sent)]
    now = [0]
    server = InjectorServer(InjectorParams(), {'injector_names': ['inj1']}, clock=lambda: now[0])
    reports: list[dict[str, str]] = []

    def collect(batches) -> None:
        reports.extend({k: value_text(v) for k, v in report_values(
            s.report, s.origin_ns, s.served_values).items()} for b in batches for s in b.reports)

    events = sorted([(t, k) for k, t in enumerate(received)]
                    + [(T0_NS + i * MS, -1) for i in range(700)])
    for t_ns, k in events:
        now[0] = t_ns
        if k < 0:
            collect(server.catch_up())
        else:
            msg = sent[k][1]
            collect(server.schedule(starts[k], msg.joint_names, [(0, [WIDTH_S])]).batches)
    return RecordedRun('/injector', ['inj1'],
                       [RecordedInput(t, '', SCHEDULE_TOPIC, m) for t, m in sent],
                       {'/injector/inj1': reports}, end_ns=T0_NS + 700 * MS)


def test_the_pulse_after_a_late_one_is_not_compared_and_counted():
    result = replay_run(_run(), InjectorParams())
    late_start_ns = T0_NS + LEAD_NS + LATE_INDEX * SPACING_NS
    after = [p for p in result.pulses if p.after_late_in_run]
    assert [p.start_ns for p in after] == [late_start_ns + SPACING_NS], after
    assert 'off the seat' in after[0].recorded['warnings']  # the state the late pulse left
    assert not after[0].identical  # what the replay cannot reproduce from the bag
    compared = [p for p in result.pulses if p.compared]
    assert len(compared) >= 8 and all(p.identical for p in compared), [
        p for p in compared if not p.identical]
    assert summary_dict(result)['after_late_in_run'] == 1
    assert '1 more pulses right after one the node started late' in describe(result)
