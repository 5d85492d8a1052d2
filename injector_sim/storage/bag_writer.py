"""Writing rosbag2 bags (MCAP storage, format version 9) over rosbags, crash-safe, ROS-free.

``BagWriter`` writes one bag from one thread; ``ThreadedBagWriter`` feeds it from a queue so
the live recorder never waits for the disk. A recording hands its MCAP chunk to the OS every
``HAND_OVER_PERIOD_S`` and syncs it every ``FLUSH_PERIOD_S``: a killed recorder leaves
metadata.yaml and an MCAP missing only its summary (``injector_sim.storage.recovery``); a writer
more than ``MAX_LAG_S`` behind drops (and counts) what waited longer, so a kill loses at most
about a second whatever the load.
"""

from __future__ import annotations

import bisect
import collections
import math
import operator
import os
import queue
import struct
import threading
import time
from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path

from injector_sim.errors import InputError
from injector_sim.storage.bag_metadata import (
    ROS_DISTRO,
    TYPESTORE_NAME,
    TopicEntry,
    metadata_dict,
    write_metadata,
)

INFINITE_NS = 2**63 - 1  # RMW_DURATION_INFINITE
FLUSH_PERIOD_S = 0.5
"""How often a live recording syncs its file to disk (``fsync``) and rewrites metadata.yaml:
what a power loss can lose (docs/recording.md)."""
HAND_OVER_PERIOD_S = 0.2
"""How often a live recording closes its MCAP chunk and writes it to the OS, without waiting
for the disk: what a killed recorder loses beyond its lag (a process's writes outlive it)."""
MAX_LAG_S = 0.5
"""A batch that waited longer than this in a recording's queue is dropped, counted
(:attr:`ThreadedBagWriter.dropped`): a writer starved of CPU would otherwise queue without
bound, and a kill would lose the whole queue (3-8 s measured at load 5-7)."""
DROPPED_KEY = 'injector_sim.dropped_behind'
"""metadata.yaml custom data: messages the writer dropped so far (a killed bag tells it too)."""


_OP_MESSAGE = 0x05
_MESSAGE_HEAD = struct.Struct('<BQHIQQ')
"""An MCAP message record before its data: opcode, record length, channel, sequence, log time,
publish time."""
_MESSAGE_FIELDS_BYTES = 22
"""Channel, sequence, log time and publish time: the record length less the data."""
_ROSBAGS_CHUNK_BYTES = 2**20
"""rosbags closes a chunk once it holds more than this."""


class BagError(InputError):
    """A bag that cannot be written or read (missing, not a bag, corrupt)."""


@lru_cache(maxsize=1)
def typestore():
    """The ROS 2 Jazzy message types of rosbags (definitions, RIHS01 hashes, CDR serde)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores(TYPESTORE_NAME))


class BagWriter:
    """A rosbag2 bag being written: MCAP storage, metadata version 9. Not thread-safe.

    metadata.yaml is written at once and at every :meth:`flush`; with ``flush_period_s`` the
    writer flushes by itself that often (a recording), and with ``hand_over_period_s`` hands
    its chunk to the OS that often (:meth:`hand_over`), so a killed writer leaves a bag whose
    MCAP lacks only its summary: ``storage.recovery`` reads it, ``reindex`` finishes it."""

    def __init__(self, path: str | Path, *, flush_period_s: float | None = None,
                 hand_over_period_s: float | None = None):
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
        self.file_name = self._writer.storage.path.name
        self.flush_period_s = flush_period_s
        self.hand_over_period_s = hand_over_period_s
        self.flushes = 0
        self._next_flush_s = self._next_hand_over_s = self._next_due_s = math.inf
        self._schedule(flushed=True)
        self._write_metadata()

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

    def write(self, key: int, t_ns: int, data: bytes | memoryview,
              publish_ns: int | None = None) -> None:
        """Store one CDR-serialized message with log time ``t_ns`` (the reception) and MCAP
        publish time ``publish_ns`` (the publisher's send time, rosbag2's send_timestamp;
        default: the log time).

        The record goes straight into rosbags' pending MCAP chunk, as its ``McapWriter.write``
        would put it (with the publish time, which rosbags sets to the log time) and with its
        bookkeeping (chunk index and times, channel statistics, the writer's counts and
        extent): a third of the CPU of ``Writer.write`` per message, which a recorder of 28
        topics at 1 kHz needs to keep up (pinned by test_bag_recovery.py)."""
        connection = self._connections[key]
        writer = self._writer
        storage = writer.storage
        chunk = storage.chunk
        bio = chunk.bio
        cid = connection.id
        chunk.msgs[cid].append((t_ns, bio.tell()))
        bio.write(_MESSAGE_HEAD.pack(_OP_MESSAGE, _MESSAGE_FIELDS_BYTES + len(data), cid, 0,
                                     t_ns, t_ns if publish_ns is None else publish_ns))
        bio.write(data)
        if t_ns < chunk.message_start_time:
            chunk.message_start_time = t_ns
        if t_ns > chunk.message_end_time:
            chunk.message_end_time = t_ns
        if t_ns < storage.message_start_time:
            storage.message_start_time = t_ns
        if t_ns > storage.message_end_time:
            storage.message_end_time = t_ns
        storage.channel_stats[cid] += 1
        writer.counts[cid] += 1
        if t_ns < writer.min_timestamp:
            writer.min_timestamp = t_ns
        if t_ns > writer.max_timestamp:
            writer.max_timestamp = t_ns
        self.counts[connection.topic] += 1
        if bio.tell() > _ROSBAGS_CHUNK_BYTES:
            storage.close_chunk()
        if time.monotonic() >= self._next_due_s:
            self.flush_if_due()

    def write_batch(self, messages: Sequence[tuple]) -> None:
        """:meth:`write` each of ``messages`` (``(key, t_ns, data)`` or ``(key, t_ns, data,
        publish_ns)``), the same records and bookkeeping with the per-message work cut to
        the record itself (a third of :meth:`write`'s CPU: what a recorder starved of CPU
        keeps up with)."""
        if not messages:
            return
        writer = self._writer
        storage = writer.storage
        ids = [c.id for c in self._connections]
        pack = _MESSAGE_HEAD.pack
        keys: list[int] = []
        add_key = keys.append
        low, high = writer.min_timestamp, writer.max_timestamp
        index, count = 0, len(messages)
        while index < count:
            chunk = storage.chunk
            bio, by_channel = chunk.bio, chunk.msgs
            write = bio.write
            offset = bio.tell()
            first, last = chunk.message_start_time, chunk.message_end_time
            while index < count and offset <= _ROSBAGS_CHUNK_BYTES:
                message = messages[index]
                key, t_ns, data = message[0], message[1], message[2]
                publish_ns = message[3] if len(message) > 3 and message[3] is not None else t_ns
                cid = ids[key]
                by_channel[cid].append((t_ns, offset))
                write(pack(_OP_MESSAGE, _MESSAGE_FIELDS_BYTES + len(data), cid, 0, t_ns,
                           publish_ns))
                write(data)
                offset += _MESSAGE_HEAD.size + len(data)
                if t_ns < first:
                    first = t_ns
                if t_ns > last:
                    last = t_ns
                add_key(key)
                index += 1
            chunk.message_start_time, chunk.message_end_time = first, last
            low, high = min(low, first), max(high, last)
            if offset > _ROSBAGS_CHUNK_BYTES:
                storage.close_chunk()
        storage.message_start_time = min(storage.message_start_time, low)
        storage.message_end_time = max(storage.message_end_time, high)
        writer.min_timestamp, writer.max_timestamp = low, high
        connections = self._connections
        for key, n in collections.Counter(keys).items():
            cid = ids[key]
            storage.channel_stats[cid] += n
            writer.counts[cid] += n
            self.counts[connections[key].topic] += n
        if time.monotonic() >= self._next_due_s:
            self.flush_if_due()

    def write_message(self, key: int, t_ns: int, message) -> None:
        """Serialize a typestore message and store it."""
        msgtype = self._connections[key].msgtype
        self.write(key, t_ns, typestore().serialize_cdr(message, msgtype))

    def set_custom_data(self, key: str, value: str) -> None:
        self._writer.set_custom_data(key, value)

    def hand_over(self) -> None:
        """Close the MCAP chunk (if it holds messages) and write it to the OS: everything
        written so far survives a kill (not a power loss)."""
        if self.closed:
            return
        storage = self._writer.storage  # rosbags' McapWriter (pinned by test_bag.py)
        if storage.chunk.msgs:
            storage.close_chunk()
        storage.bio.flush()
        self._schedule(flushed=False)

    def flush(self) -> None:
        """:meth:`hand_over`, then sync the file to disk and rewrite metadata.yaml: everything
        written so far survives a kill or a power loss."""
        if self.closed:
            return
        self.hand_over()
        os.fsync(self._writer.storage.bio.fileno())
        self._write_metadata(live=True)
        self.flushes += 1
        self._schedule(flushed=True)

    def _schedule(self, flushed: bool) -> None:
        now_s = time.monotonic()
        if flushed and self.flush_period_s is not None:
            self._next_flush_s = now_s + self.flush_period_s
        if self.hand_over_period_s is not None:
            self._next_hand_over_s = now_s + self.hand_over_period_s
        self._next_due_s = min(self._next_flush_s, self._next_hand_over_s)

    def flush_if_due(self) -> None:
        """:meth:`flush` or :meth:`hand_over` when its period is over."""
        now_s = time.monotonic()
        if now_s >= self._next_flush_s:
            self.flush()
        elif now_s >= self._next_hand_over_s:
            self.hand_over()

    def _write_metadata(self, live: bool = False) -> None:
        writer = self._writer
        topics = [TopicEntry(c.topic, c.msgtype, c.digest, c.ext.offered_qos_profiles,
                             writer.counts[c.id]) for c in writer.connections]
        write_metadata(self.path, metadata_dict(self.file_name, topics, writer.min_timestamp,
                                                writer.max_timestamp, writer.custom_data),
                       live=live)

    def close(self) -> None:
        """Write the MCAP summary and metadata.yaml. Idempotent."""
        if not self.closed:
            storage = self._writer.storage
            close_storage = storage.close

            def close_with_distro(version: int, metadata: str) -> None:
                # rosbags names itself as the distribution in the MCAP's copy of the metadata
                close_storage(version, metadata.replace('ros_distro: rosbags',
                                                        f'ros_distro: {ROS_DISTRO}'))

            storage.close = close_with_distro
            self._writer.close()
            self._write_metadata()
            self.closed = True

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class ThreadedBagWriter:
    """A :class:`BagWriter` fed through a queue by one writer thread, so whoever receives the
    messages never waits for the disk. Submit batches of ``(key, t_ns, data)`` or ``(key,
    t_ns, data, publish_ns)``.

    Messages are written in log-time order: a batch comes with a horizon, a time before which
    every message has been submitted (for the recorder: the instant it began taking them);
    later ones are held back and merged with the next batch. With ``max_lag_s`` a batch that
    waited longer than that in the queue is dropped and counted (:attr:`dropped`)."""

    def __init__(self, path: str | Path, *, flush_period_s: float | None = None,
                 hand_over_period_s: float | None = None, max_lag_s: float | None = None):
        self.bag = BagWriter(path, flush_period_s=flush_period_s,
                             hand_over_period_s=hand_over_period_s)
        self.path = self.bag.path
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._submitted = 0
        self._written = 0
        self.max_backlog = 0
        """Most messages ever submitted and not yet written."""
        self.max_lag_ns = None if max_lag_s is None else round(max_lag_s * 1e9)
        self.dropped: collections.Counter = collections.Counter()
        """Per topic key: messages dropped because their batch waited beyond ``max_lag_s``."""
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name='bag-writer', daemon=True)
        self._thread.start()

    def add_topic(self, topic: str, msgtype: str, *, type_hash: str | None = None,
                  qos: Sequence = ()) -> int:
        with self._lock:  # the writer thread takes it per batch
            return self.bag.add_topic(topic, msgtype, type_hash=type_hash, qos=qos)

    def submit(self, batch: list[tuple], horizon_ns: int | None = None
               ) -> None:
        """Queue ``batch``; ``horizon_ns``: no message submitted later has an earlier log time
        (None: write the batch as it comes, unsorted)."""
        if batch or horizon_ns is not None:
            self._submitted += len(batch)
            backlog = self._submitted - self._written
            if backlog > self.max_backlog:
                self.max_backlog = backlog
            self._queue.put((batch, horizon_ns, time.monotonic_ns()))

    @property
    def backlog(self) -> int:
        return self._submitted - self._written

    def _drop_if_late(self, batch: list[tuple], submitted_ns: int) -> list[tuple]:
        """``batch``, or nothing when it waited beyond ``max_lag_ns`` (counted)."""
        if self.max_lag_ns is None or time.monotonic_ns() - submitted_ns <= self.max_lag_ns:
            return batch
        self.dropped.update(m[0] for m in batch)
        with self._lock:
            self.bag.set_custom_data(DROPPED_KEY, str(self.dropped.total()))
        return []

    def _run(self) -> None:
        held: list[tuple] = []
        by_time = operator.itemgetter(1)
        periods = [p for p in (self.bag.flush_period_s, self.bag.hand_over_period_s)
                   if p is not None]
        timeout_s = min(periods) if periods else None
        while True:
            try:
                item = self._queue.get(timeout=timeout_s)
            except queue.Empty:  # nothing to write: flush what was, on time
                if self.error is None:
                    try:
                        with self._lock:
                            self.bag.flush_if_due()
                    except BaseException as error:  # reported by close()
                        self.error = error
                continue
            if item is None:
                batch, horizon = held, None
                held = []
                batch.sort(key=by_time)
            else:
                batch, horizon, submitted_ns = item
                dropped = len(batch)
                batch = self._drop_if_late(batch, submitted_ns)
                dropped -= len(batch)
                if horizon is not None:
                    batch = held + batch
                    batch.sort(key=by_time)
                    cut = bisect.bisect_left(batch, horizon, key=by_time)
                    batch, held = batch[:cut], batch[cut:]
            if self.error is None:
                try:
                    with self._lock:
                        self.bag.write_batch(batch)
                        self.bag.flush_if_due()  # also when all was dropped or held back
                except BaseException as error:  # reported by close()
                    self.error = error
            self._written += len(batch) + (0 if item is None else dropped)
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
