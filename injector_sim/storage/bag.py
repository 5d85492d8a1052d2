"""rosbag2 bags of the injector topics (MCAP storage, format version 9), ROS-free.

Built on the ``rosbags`` library: it writes the MCAP file (profile ``ros2``, ``ros2msg``
schemas, ``cdr`` messages; ``storage.bag_writer``) and ``metadata.yaml``
(``storage.bag_metadata``); messages are serialized with its Jazzy typestore, never by hand.
Used by the live recorder (``injector_sim.ros.recorder``, which stores the CDR bytes it
receives as they are), by ``simulate --bag`` (offline, simulated timestamps), by ``plot BAG``
and ``simulate --replay BAG``. A bag a killed recorder left is read from its intact records
(``storage.recovery``) until ``reindex`` finishes it.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from injector_sim.errors import InputError
from injector_sim.interface import (
    CLOCK_TOPIC,
    CLOCK_TYPE,
    DIAGNOSTIC_ARRAY,
    DIAGNOSTICS_TOPIC,
    FLOAT64,
    FLOAT_OUTPUTS,
    JOINT_STATE,
    JOINT_STATE_TOPIC,
    OUTPUT_TOPICS,
    SAMPLE_RATE_HZ,
    SIGNAL_NAMES,
    SIGNALS_TOPIC,
    is_plunger_joint,
    joint_name,
    split_input_topic,
    split_output_topic,
)
from injector_sim.stamps import NS_PER_S, sec_nanosec, stamp_ns
from injector_sim.storage.bag_writer import (
    INFINITE_NS,
    BagError,
    BagWriter,
    typestore,
)
from injector_sim.storage.recovery import (
    StreamRead,
    is_finished,
    mcap_file,
    recover_hint,
    stream_messages,
)
from injector_sim.storage.report_codec import (
    PULSE_STATUS_SUFFIX,
    report_level_message,
    report_values,
    value_text,
)

FLOAT_COLUMNS = {topic.name: topic.sample_field for topic in FLOAT_OUTPUTS}
"""Float64 topic basename -> trace column (``injector_sim.analysis.simulate.TRACE_COLUMNS``)."""



def is_recorded(topic: str, msgtype: str) -> bool:
    """Whether the recorder records ``topic``: the injectors' outputs and inputs, the node's
    inputs and ``/diagnostics``."""
    if topic == DIAGNOSTICS_TOPIC:
        return msgtype == DIAGNOSTIC_ARRAY
    if topic == CLOCK_TOPIC:
        return msgtype == CLOCK_TYPE
    return (split_output_topic(topic, msgtype) is not None
            or split_input_topic(topic, msgtype) is not None)


# --- QoS --------------------------------------------------------------------------------------
def qos_time(ns: int):
    from rosbags.interfaces import QosTime

    return QosTime(*sec_nanosec(ns))


def make_qos(*, history: int = 1, depth: int = 10, reliability: int = 1, durability: int = 2,
             deadline_ns: int = INFINITE_NS, lifespan_ns: int = INFINITE_NS,
             liveliness: int = 1, liveliness_lease_duration_ns: int = INFINITE_NS,
             avoid_ros_namespace_conventions: bool = False):
    """A rosbags ``Qos`` from rmw enum values (history 1 keep_last, 2 keep_all, 3 unknown;
    reliability 1 reliable, 2 best_effort; durability 1 transient_local, 2 volatile; liveliness
    1 automatic) and durations in ns (infinite = 2**63-1, as rosbag2 stores it)."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability

    return Qos(QosHistory(int(history)), int(depth), QosReliability(int(reliability)),
               QosDurability(int(durability)), qos_time(deadline_ns), qos_time(lifespan_ns),
               QosLiveliness(int(liveliness)), qos_time(liveliness_lease_duration_ns),
               bool(avoid_ros_namespace_conventions))


# --- offline bags -----------------------------------------------------------------------------
def _stamp(t_ns: int):
    time_cls = typestore().types['builtin_interfaces/msg/Time']
    sec, nanosec = sec_nanosec(t_ns)
    return time_cls(sec=sec, nanosec=nanosec)


def float64_message(value: float):
    return typestore().types[FLOAT64](data=float(value))


def joint_state_message(t_ns: int, lift_m: float, velocity_m_per_s: float, net_force_n: float,
                        joint: str = joint_name('')):
    types = typestore().types
    header = types['std_msgs/msg/Header'](stamp=_stamp(t_ns), frame_id='')
    return types[JOINT_STATE](header=header, name=[joint],
                              position=np.array([lift_m], dtype=np.float64),
                              velocity=np.array([velocity_m_per_s], dtype=np.float64),
                              effort=np.array([net_force_n], dtype=np.float64))


def signals_message(t_ns: int, values: Sequence[float]):
    """The ``signals`` JointState: :data:`~injector_sim.interface.SIGNAL_NAMES` and values."""
    types = typestore().types
    header = types['std_msgs/msg/Header'](stamp=_stamp(t_ns), frame_id='')
    empty = np.zeros(0, dtype=np.float64)
    return types[JOINT_STATE](header=header, name=list(SIGNAL_NAMES),
                              position=np.array(values, dtype=np.float64),
                              velocity=empty, effort=empty)


def diagnostics_message(t_ns: int, statuses: Iterable[tuple[int, str, str, str,
                                                             Mapping[str, object]]]):
    """A DiagnosticArray of ``(level, name, message, hardware_id, values)`` statuses."""
    types = typestore().types
    status_cls = types['diagnostic_msgs/msg/DiagnosticStatus']
    key_value = types['diagnostic_msgs/msg/KeyValue']
    header = types['std_msgs/msg/Header'](stamp=_stamp(t_ns), frame_id='')
    status = [status_cls(level=int(level), name=name, message=message, hardware_id=hardware_id,
                         values=[key_value(key=k, value=value_text(v))
                                 for k, v in values.items()])
              for level, name, message, hardware_id, values in statuses]
    return types[DIAGNOSTIC_ARRAY](header=header, status=status)


def offline_qos():
    """The node's sample QoS (reliable, volatile) as a recorder discovers it: the history
    policy and depth are not announced over DDS, so they read unknown and 0."""
    return make_qos(history=3, depth=0, reliability=1, durability=2)


def pulse_status(label: str, report, start_ns: int = 0) -> tuple[int, str, str, str, dict]:
    """The node's diagnostic status for a finished pulse (``PulseReport``) of injector
    ``label`` (``/injector``): level, name, message, hardware_id, values."""
    level, message = report_level_message(report)
    return level, label + PULSE_STATUS_SUFFIX, message, label, report_values(report, start_ns)


def report_time_s(report, t_end_s: float) -> float:
    """When a pulse report is final: at full close (else at the end of the run)."""
    end = report.start_s + (report.width_s or 0.0)
    if report.full_close_s is not None:
        return min(end + report.full_close_s, t_end_s)
    return t_end_s


def write_simulation_bag(result, path: str | Path, *, rate_hz: float = SAMPLE_RATE_HZ,
                         name: str = 'injector', start_ns: int = 0) -> dict[str, int]:
    """Write an offline run (``injector_sim.analysis.simulate.SimulationResult``) as a bag with the
    node's topics under ``/<name>``, resampled at ``rate_hz`` (the node's publish rate), log
    times and stamps = ``start_ns`` + simulated time. Returns messages per topic."""
    if not (math.isfinite(rate_hz) and rate_hz > 0.0):
        raise InputError(f'--bag-rate {rate_hz!r}: expected a finite rate > 0 Hz')
    trace = result.trace
    t_src = np.asarray(trace['t_s'], dtype=float)
    t_end = float(t_src[-1])
    count = int(math.floor(t_end * rate_hz + 1e-9)) + 1
    t_grid = np.arange(count, dtype=float) / rate_hz
    t_ns = start_ns + np.rint(t_grid * NS_PER_S).astype(np.int64)

    on_grid = len(t_src) == count and np.allclose(t_src, t_grid, rtol=0.0, atol=1e-12)

    def column(key: str) -> np.ndarray:
        """Samples at the grid instants: as they are when the run was sampled on the bag's
        grid, else interpolated."""
        values = np.asarray(trace[key], dtype=float)
        return values if on_grid else np.interp(t_grid, t_src, values)

    floats = {base: column(col) for base, col in FLOAT_COLUMNS.items()}
    velocity = column('velocity_m_per_s')
    net_force = column('net_force_n')
    signals = np.column_stack([column(name) for name in SIGNAL_NAMES])
    qos = [offline_qos()]
    prefix = '/' + name.strip('/')
    reports = sorted(((report_time_s(r, t_end), k, r) for k, r in enumerate(result.reports)),
                     key=lambda item: item[0])
    with BagWriter(path) as bag:
        keys = {base: bag.add_topic(f'{prefix}/{base}', msgtype, qos=qos)
                for base, msgtype, _ in OUTPUT_TOPICS}
        diag = bag.add_topic(DIAGNOSTICS_TOPIC, DIAGNOSTIC_ARRAY, qos=qos)
        store = typestore()
        f64 = store.types[FLOAT64]
        r = 0
        for k in range(count):
            stamp = int(t_ns[k])
            for base, values in floats.items():
                bag.write(keys[base], stamp, store.serialize_cdr(f64(data=float(values[k])),
                                                                 FLOAT64))
            bag.write_message(keys[JOINT_STATE_TOPIC], stamp, joint_state_message(
                stamp, floats['lift'][k], velocity[k], net_force[k]))
            bag.write_message(keys[SIGNALS_TOPIC], stamp, signals_message(stamp, signals[k]))
            while r < len(reports) and (k == count - 1 or reports[r][0] <= t_grid[k]):
                _, _, report = reports[r]
                # published with the first sample once the pulse is final, as the node does
                bag.write_message(diag, stamp, diagnostics_message(
                    stamp, [pulse_status(prefix, report, start_ns)]))
                r += 1
        bag.set_custom_data('injector_sim.source', 'simulate')
        bag.set_custom_data('injector_sim.rate_hz', repr(float(rate_hz)))
        return dict(bag.counts)


# --- reading ----------------------------------------------------------------------------------
@dataclass
class TopicInfo:
    name: str
    msgtype: str
    count: int
    type_hash: str
    qos: list = field(default_factory=list)


@dataclass
class BagInfo:
    path: Path
    storage: str
    version: int
    start_ns: int
    duration_ns: int
    message_count: int
    topics: dict[str, TopicInfo]
    finished: bool = True
    """False for a bag its recorder did not finish (read from its intact records)."""


@contextlib.contextmanager
def open_bag(path: str | Path) -> Iterator:
    """An open rosbags ``Reader``; any failure to open is a one-line :class:`BagError`."""
    from rosbags.rosbag2 import Reader

    path = Path(path)
    if not path.exists():
        raise BagError(f'bag {path} does not exist')
    if unfinished_mcap(path) is not None:
        raise BagError(f'bag {path} was not finished (its recorder was killed?): run '
                       f'`{recover_hint(path)}` to make it readable by every reader')
    if path.is_dir() and not (path / 'metadata.yaml').exists():
        raise BagError(f'{path} is not a rosbag2 bag (no metadata.yaml)')
    try:
        reader = Reader(path)
        reader.open()
    except Exception as error:  # rosbags raises several kinds on corrupt input
        raise BagError(f'cannot open bag {path}: {_one_line(error)}') from None
    try:
        yield reader
    finally:
        with contextlib.suppress(Exception):
            reader.close()


def unfinished_mcap(path: str | Path) -> Path | None:
    """The MCAP file of a bag directory its writer did not finish (a killed recorder), else
    None: read with :mod:`injector_sim.storage.recovery` until ``reindex`` finishes it."""
    path = Path(path)
    files = sorted(path.glob('*.mcap')) if path.is_dir() else []
    if len(files) == 1 and not is_finished(files[0]):
        return files[0]
    return None


def _one_line(error: BaseException) -> str:
    text = ' '.join(str(error).split()) or type(error).__name__
    return text if len(text) <= 200 else text[:197] + '...'


def read_metadata(path: str | Path) -> dict:
    """``rosbag2_bagfile_information`` of a bag directory's metadata.yaml."""
    import yaml

    meta_path = Path(path) / 'metadata.yaml'
    try:
        data = yaml.safe_load(meta_path.read_text())
        return dict(data['rosbag2_bagfile_information'])
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as error:
        raise BagError(f'cannot read {meta_path}: {_one_line(error)}') from None


def bag_info(path: str | Path) -> BagInfo:
    """Topics (type, count, hash, offered QoS) and extent of a bag; of an unfinished one
    (``finished`` False), what its intact records hold."""
    if (unfinished := unfinished_mcap(path)) is not None:
        return _unfinished_info(Path(path), unfinished)
    with open_bag(path) as reader:
        topics: dict[str, TopicInfo] = {}
        for connection in reader.connections:
            info = topics.get(connection.topic)
            if info is None:
                topics[connection.topic] = TopicInfo(
                    connection.topic, connection.msgtype, connection.msgcount, connection.digest,
                    list(getattr(connection.ext, 'offered_qos_profiles', [])))
            else:
                info.count += connection.msgcount
        meta = read_metadata(path) if Path(path).is_dir() else {}
        return BagInfo(Path(path), meta.get('storage_identifier', ''), meta.get('version', 0),
                       reader.start_time,
                       reader.duration, reader.message_count, topics)


def _unfinished_info(path: Path, mcap: Path) -> BagInfo:
    read = StreamRead()
    topics: dict[str, TopicInfo] = {}
    start_ns, end_ns = INFINITE_NS, 0
    for channel, t_ns, _, _ in stream_messages(mcap, read):
        info = topics.get(channel.topic)
        if info is None:
            info = topics[channel.topic] = TopicInfo(channel.topic, channel.msgtype, 0, '')
        info.count += 1
        start_ns, end_ns = min(start_ns, t_ns), max(end_ns, t_ns)
    meta = read_metadata(path) if (path / 'metadata.yaml').exists() else {}
    for entry in meta.get('topics_with_message_count') or []:
        topic = entry['topic_metadata']
        if topic['name'] in topics:
            topics[topic['name']].type_hash = topic.get('type_description_hash', '')
    count = sum(t.count for t in topics.values())
    return BagInfo(path, meta.get('storage_identifier', 'mcap'), meta.get('version', 0),
                   start_ns if count else 0, end_ns - start_ns if count else 0, count, topics,
                   finished=False)


def read_messages(path: str | Path, topics: Iterable[str] | None = None
                  ) -> Iterator[tuple[str, str, int, object]]:
    """``(topic, type, log_time_ns, message)`` in log-time order, deserialized with the
    typestore. Corrupt data raises :class:`BagError`."""
    wanted = None if topics is None else set(topics)
    store = typestore()
    if (unfinished := unfinished_mcap(path)) is not None:
        for topic, msgtype, t_ns, _, message in read_sent_messages(unfinished, wanted):
            yield topic, msgtype, t_ns, message
        return
    with open_bag(path) as reader:
        connections = [c for c in reader.connections if wanted is None or c.topic in wanted]
        if not connections:
            return
        try:
            for connection, t_ns, data in reader.messages(connections=connections):
                yield (connection.topic, connection.msgtype, t_ns,
                       store.deserialize_cdr(data, connection.msgtype))
        except BagError:
            raise
        except Exception as error:
            raise BagError(f'bag {path} is corrupt: {_one_line(error)}') from None


def read_sent_messages(path: str | Path, topics: Iterable[str] | None = None
                       ) -> Iterator[tuple[str, str, int, int, object]]:
    """``(topic, type, log_time_ns, publish_time_ns, message)`` in file order (log-time order
    for the recorder's bags), from the MCAP records themselves, finished or not: the publish
    time is the publisher's send time where the recorder stored it, else the log time."""
    path = Path(path)
    if not path.exists():
        raise BagError(f'bag {path} does not exist')
    wanted = None if topics is None else set(topics)
    store = typestore()
    try:
        for channel, t_ns, publish_ns, data in stream_messages(mcap_file(path)):
            if wanted is None or channel.topic in wanted:
                yield (channel.topic, channel.msgtype, t_ns, publish_ns,
                       store.deserialize_cdr(data, channel.msgtype))
    except BagError:
        raise
    except Exception as error:
        raise BagError(f'bag {path} is corrupt: {_one_line(error)}') from None


def _injector_name(namespace: str) -> str:
    return namespace.strip('/') or '/'


def read_traces(path: str | Path) -> dict[str, dict[str, np.ndarray]]:
    """Per injector (name -> trace), what the bag holds as trace columns: ``voltage_v``,
    ``current_a``, ``electromagnetic_force_n`` (Float64 topics), ``lift_m``,
    ``velocity_m_per_s`` and ``net_force_n`` (joint_states, or joint_state in older bags). Times
    ``t_s`` are the joint_states stamps (sample instants) from the first one on; each Float64
    sample is matched to its instant (see :func:`_match_samples`), NaN where a topic has no
    sample."""
    series: dict[str, dict[str, list]] = {}
    for topic, msgtype, t_ns, msg in read_messages(path):
        found = split_output_topic(topic, msgtype)
        if found is None:
            continue
        namespace, base = found
        if base == SIGNALS_TOPIC:
            continue  # the same values as the other topics (read_messages gives them)
        per = series.setdefault(namespace, {})
        if base == JOINT_STATE_TOPIC:  # also the legacy joint_state of older bags
            joints = [k for k, n in enumerate(msg.name) if is_plunger_joint(n)]
            if len(joints) == 1:
                i = joints[0]
            elif len(msg.name) == 1:
                i = 0
            else:
                continue
            stamp = stamp_ns(msg.header.stamp)

            def pick(values, i=i):
                return float(values[i]) if len(values) > i else math.nan

            per.setdefault(JOINT_STATE_TOPIC, []).append(
                (t_ns, stamp, pick(msg.position), pick(msg.velocity), pick(msg.effort)))
        else:
            per.setdefault(base, []).append((t_ns, float(msg.data)))
    traces: dict[str, dict[str, np.ndarray]] = {}
    for namespace in sorted(series):
        trace = _trace_of(series[namespace])
        if trace:
            traces[_injector_name(namespace)] = trace
    return traces


def _trace_of(per: dict[str, list]) -> dict[str, np.ndarray]:
    joint = per.get(JOINT_STATE_TOPIC)
    if joint:
        rows = np.array(sorted(joint, key=lambda row: row[0]), dtype=float)
        log_ns, base_ns = rows[:, 0], rows[:, 1]
    else:
        first = next((per[b] for b in FLOAT_COLUMNS if per.get(b)), None)
        if first is None:
            return {}
        log_ns = base_ns = np.array([row[0] for row in first], dtype=float)
    trace = {'t_s': (base_ns - base_ns[0]) * 1e-9}
    if joint:
        trace['lift_m'] = rows[:, 2]
        trace['velocity_m_per_s'] = rows[:, 3]
        trace['net_force_n'] = rows[:, 4]
    for base, col in FLOAT_COLUMNS.items():
        samples = per.get(base)
        if not samples or (base == 'lift' and joint):
            continue  # the joint_state position is the same lift, stamped
        values = np.array([row[1] for row in samples], dtype=float)
        index = _match_samples(np.array([row[0] for row in samples], dtype=float), log_ns)
        data = np.full(len(base_ns), math.nan)
        ok = (index >= 0) & (index < len(base_ns))
        data[index[ok]] = values[ok]
        trace[col] = data
    return trace


def _match_samples(x_log: np.ndarray, ref_log: np.ndarray, max_offset: int = 1000,
                   window: int = 20000) -> np.ndarray:
    """Index into the reference series (joint_state, stamped) of each stamp-less sample.

    A recording loses nothing, so the samples of a topic are a contiguous run of the node's
    sample instants: sample i is reference sample i + offset, the offset depending only on when
    each subscription started. The node publishes a batch of samples topic after topic, so a
    sample arrives close to its reference twin and a batch later than the one before: the
    offset is the one with the least mean arrival-time difference (over the first ``window``
    samples)."""
    n, m = len(x_log), len(ref_log)
    if n == 0 or m == 0:
        return np.full(n, -1)
    best, best_cost = 0, math.inf
    for offset in range(-min(n - 1, max_offset), min(m - 1, max_offset) + 1):
        i0 = max(0, -offset)
        i1 = min(n, m - offset, i0 + window)
        if i1 - i0 < min(n, m, window) // 2:
            continue  # too little overlap to judge
        cost = float(np.mean(np.abs(x_log[i0:i1] - ref_log[i0 + offset:i1 + offset])))
        if cost < best_cost:
            best, best_cost = offset, cost
    return np.arange(n) + best


def sample_period_check(stamps_ns: np.ndarray, rate_hz: float = SAMPLE_RATE_HZ) -> int:
    """Number of missing samples in a sorted series of stamps taken every 1/rate_hz."""
    if len(stamps_ns) < 2:
        return 0
    steps = np.diff(np.asarray(stamps_ns, dtype=np.int64)) * rate_hz * 1e-9
    return int(np.sum(np.maximum(np.rint(steps) - 1, 0)))
