"""rosbag2 bags of the injector topics (MCAP storage, format version 9), ROS-free.

Built on the ``rosbags`` library: it writes the MCAP file (profile ``ros2``, ``ros2msg``
schemas, ``cdr`` messages) and ``metadata.yaml``; messages are serialized with its Jazzy
typestore, never by hand. Used by the live recorder (``injector_sim.ros.recorder``, which
stores the
CDR bytes it receives as they are), by ``simulate --bag`` (offline, simulated timestamps) and by
``plot BAG``.
"""

from __future__ import annotations

import bisect
import contextlib
import math
import operator
import queue
import threading
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from injector_sim.interface import (
    DIAGNOSTIC_ARRAY,
    DIAGNOSTICS_TOPIC,
    FLOAT64,
    FLOAT_OUTPUTS,
    JOINT_STATE,
    JOINT_STATE_TOPIC,
    OUTPUT_TOPICS,
    SIGNAL_NAMES,
    SIGNALS_TOPIC,
    is_plunger_joint,
    joint_name,
    split_output_topic,
)
from injector_sim.storage.report_codec import (
    PULSE_STATUS_SUFFIX,
    report_level_message,
    report_values,
    value_text,
)

FLOAT_COLUMNS = {topic.name: topic.sample_field for topic in FLOAT_OUTPUTS}
"""Float64 topic basename -> trace column (``injector_sim.analysis.simulate.TRACE_COLUMNS``)."""

DEFAULT_RATE_HZ = 1000.0
INFINITE_NS = 2**63 - 1  # RMW_DURATION_INFINITE


class BagError(ValueError):
    """A bag that cannot be written or read (missing, not a bag, corrupt)."""


@lru_cache(maxsize=1)
def typestore():
    """The ROS 2 Jazzy message types of rosbags (definitions, RIHS01 hashes, CDR serde)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def is_recorded(topic: str, msgtype: str) -> bool:
    """Whether the recorder records ``topic`` (injector topics and ``/diagnostics``)."""
    if topic == DIAGNOSTICS_TOPIC:
        return msgtype == DIAGNOSTIC_ARRAY
    return split_output_topic(topic, msgtype) is not None


# --- QoS --------------------------------------------------------------------------------------
def qos_time(ns: int):
    from rosbags.interfaces import QosTime

    ns = int(ns)
    return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)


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


# --- writing ----------------------------------------------------------------------------------
class BagWriter:
    """A rosbag2 bag being written: MCAP storage, metadata version 9. Not thread-safe."""

    def __init__(self, path: str | Path):
        from rosbags.rosbag2 import StoragePlugin, Writer, WriterError

        self.path = Path(path)
        try:
            self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
            self._writer.open()
        except (WriterError, OSError) as error:
            raise BagError(f'cannot create bag {self.path}: {error}') from None
        self._connections: list = []
        self.topics: dict[str, tuple[str, str]] = {}
        """topic -> (type, type_description_hash) of each connection, in order."""
        self.counts: dict[str, int] = {}
        self.closed = False

    def add_topic(self, topic: str, msgtype: str, *, type_hash: str | None = None,
                  qos: Sequence = ()) -> int:
        """Register ``topic``; returns the key for :meth:`write`. ``type_hash`` is the
        publisher's RIHS01 hash (default: the typestore's); ``qos`` the offered profiles."""
        store = typestore()
        if msgtype not in store.types:
            raise BagError(f'{topic}: message type {msgtype} is not in the Jazzy typestore')
        msgdef, _ = store.generate_msgdef(msgtype, ros_version=2)
        digest = type_hash or store.hash_rihs01(msgtype)
        connection = self._writer.add_connection(topic, msgtype, msgdef=msgdef, rihs01=digest,
                                                 offered_qos_profiles=list(qos))
        self._connections.append(connection)
        self.topics[topic] = (msgtype, digest)
        self.counts[topic] = 0
        return len(self._connections) - 1

    def write(self, key: int, t_ns: int, data: bytes | memoryview) -> None:
        """Store one CDR-serialized message with log time ``t_ns``."""
        connection = self._connections[key]
        self._writer.write(connection, t_ns, data)
        self.counts[connection.topic] += 1

    def write_message(self, key: int, t_ns: int, message) -> None:
        """Serialize a typestore message and store it."""
        msgtype = self._connections[key].msgtype
        self.write(key, t_ns, typestore().serialize_cdr(message, msgtype))

    def set_custom_data(self, key: str, value: str) -> None:
        self._writer.set_custom_data(key, value)

    def close(self) -> None:
        """Write the MCAP summary and metadata.yaml. Idempotent."""
        if not self.closed:
            self.closed = True
            self._writer.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class ThreadedBagWriter:
    """A :class:`BagWriter` fed through a queue by one writer thread, so whoever receives the
    messages never waits for the disk. Submit batches of ``(key, t_ns, data)``.

    Messages are written in log-time order: a batch comes with a horizon, a time before which
    every message has been submitted (for the recorder: the instant it began taking them);
    later ones are held back and merged with the next batch."""

    def __init__(self, path: str | Path):
        self.bag = BagWriter(path)
        self.path = self.bag.path
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._submitted = 0
        self._written = 0
        self.max_backlog = 0
        """Most messages ever submitted and not yet written."""
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name='bag-writer', daemon=True)
        self._thread.start()

    def add_topic(self, topic: str, msgtype: str, *, type_hash: str | None = None,
                  qos: Sequence = ()) -> int:
        with self._lock:  # the writer thread takes it per batch
            return self.bag.add_topic(topic, msgtype, type_hash=type_hash, qos=qos)

    def submit(self, batch: list[tuple[int, int, bytes]], horizon_ns: int | None = None
               ) -> None:
        """Queue ``batch``; ``horizon_ns``: no message submitted later has an earlier log time
        (None: write the batch as it comes, unsorted)."""
        if batch or horizon_ns is not None:
            self._submitted += len(batch)
            backlog = self._submitted - self._written
            if backlog > self.max_backlog:
                self.max_backlog = backlog
            self._queue.put((batch, horizon_ns))

    @property
    def backlog(self) -> int:
        return self._submitted - self._written

    def _run(self) -> None:
        held: list[tuple[int, int, bytes]] = []
        by_time = operator.itemgetter(1)
        while True:
            item = self._queue.get()
            if item is None:
                batch, horizon = held, None
                held = []
                batch.sort(key=by_time)
            else:
                batch, horizon = item
                if horizon is not None:
                    batch = held + batch
                    batch.sort(key=by_time)
                    cut = bisect.bisect_left(batch, horizon, key=by_time)
                    batch, held = batch[:cut], batch[cut:]
            if self.error is None:
                try:
                    with self._lock:
                        write = self.bag.write
                        for key, t_ns, data in batch:
                            write(key, t_ns, data)
                except BaseException as error:  # reported by close()
                    self.error = error
            self._written += len(batch)
            if item is None:
                return

    def close(self) -> None:
        """Write what is queued, then close the bag (summary, metadata.yaml)."""
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()
        self.bag.close()
        if self.error is not None:
            raise BagError(f'writing {self.path} failed: {self.error}') from self.error

    @property
    def counts(self) -> dict[str, int]:
        return self.bag.counts


# --- offline bags -----------------------------------------------------------------------------
def _stamp(t_ns: int):
    time_cls = typestore().types['builtin_interfaces/msg/Time']
    return time_cls(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)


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


def write_simulation_bag(result, path: str | Path, *, rate_hz: float = DEFAULT_RATE_HZ,
                         name: str = 'injector', start_ns: int = 0) -> dict[str, int]:
    """Write an offline run (``injector_sim.analysis.simulate.SimulationResult``) as a bag with the
    node's topics under ``/<name>``, resampled at ``rate_hz`` (the node's publish rate), log
    times and stamps = ``start_ns`` + simulated time. Returns messages per topic."""
    if not (math.isfinite(rate_hz) and rate_hz > 0.0):
        raise ValueError(f'--bag-rate {rate_hz!r}: expected a finite rate > 0 Hz')
    trace = result.trace
    t_src = np.asarray(trace['t_s'], dtype=float)
    t_end = float(t_src[-1])
    count = int(math.floor(t_end * rate_hz + 1e-9)) + 1
    t_grid = np.arange(count, dtype=float) / rate_hz
    t_ns = start_ns + np.rint(t_grid * 1e9).astype(np.int64)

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


@contextlib.contextmanager
def open_bag(path: str | Path) -> Iterator:
    """An open rosbags ``Reader``; any failure to open is a one-line :class:`BagError`."""
    from rosbags.rosbag2 import Reader

    path = Path(path)
    if not path.exists():
        raise BagError(f'bag {path} does not exist')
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
    """Topics (type, count, hash, offered QoS) and extent of a bag."""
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


def read_messages(path: str | Path, topics: Iterable[str] | None = None
                  ) -> Iterator[tuple[str, str, int, object]]:
    """``(topic, type, log_time_ns, message)`` in log-time order, deserialized with the
    typestore. Corrupt data raises :class:`BagError`."""
    wanted = None if topics is None else set(topics)
    store = typestore()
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
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec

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


def sample_period_check(stamps_ns: np.ndarray, rate_hz: float = DEFAULT_RATE_HZ) -> int:
    """Number of missing samples in a sorted series of stamps taken every 1/rate_hz."""
    if len(stamps_ns) < 2:
        return 0
    steps = np.diff(np.asarray(stamps_ns, dtype=np.int64)) * rate_hz * 1e-9
    return int(np.sum(np.maximum(np.rint(steps) - 1, 0)))
