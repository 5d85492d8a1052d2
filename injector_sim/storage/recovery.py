"""Bags a killed recorder left behind: read the intact part, and ``reindex`` them, ROS-free.

A recorder killed with ``kill -9`` (or a power loss) leaves metadata.yaml as of its last flush
and an MCAP file without its summary and footer, which rosbags and the mcap readers refuse. The
file is a sequence of whole records up to the last flush (the writer closes a chunk, syncs it
and rewrites metadata.yaml every ``bag_writer.FLUSH_PERIOD_S``), then perhaps a torn one.
:func:`stream_messages` reads the records one by one, as the MCAP format allows, and stops at
the first torn one; :func:`reindex` (rosbag2's name for the repair) rewrites them as a finished
bag (summary, footer, metadata.yaml) that every reader opens.
"""

from __future__ import annotations

import shutil
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from injector_sim.storage.bag_metadata import METADATA_FILE

MCAP_MAGIC = b'\x89MCAP0\r\n'
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_DATA_END = (
    0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x0F)
_RECORD_HEAD = struct.Struct('<BQ')
RECOVERED_KEY = 'injector_sim.recovered'
"""custom_data key ``reindex`` sets: the messages recovered and the bytes discarded."""


def recover_hint(path: str | Path) -> str:
    """What to run to finish an unfinished bag (in every message that meets one)."""
    return f'python -m injector_sim reindex {path}'


@dataclass
class Channel:
    """An MCAP channel as its record declares it (topic, type, rosbag2 channel metadata)."""

    id: int
    topic: str
    msgtype: str
    metadata: dict[str, str] = field(default_factory=dict)


@dataclass
class StreamRead:
    """What a stream read found: the channels, how far the intact records reach."""

    channels: dict[int, Channel] = field(default_factory=dict)
    intact_bytes: int = 0
    file_bytes: int = 0
    finished: bool = False
    """Whether the file ends with the footer and magic (a properly closed bag)."""
    messages: int = 0


def mcap_file(bag: str | Path) -> Path:
    """The MCAP file of a bag directory (or the file itself)."""
    bag = Path(bag)
    if bag.is_file():
        return bag
    files = sorted(bag.glob('*.mcap'))
    if len(files) != 1:
        from injector_sim.storage.bag_writer import BagError

        raise BagError(f'{bag}: expected one .mcap file in the bag, found {len(files)}')
    return files[0]


def is_finished(path: str | Path) -> bool:
    """Whether an MCAP file was closed (it ends with the magic after its footer)."""
    path = Path(path)
    size = path.stat().st_size
    if size < 2 * len(MCAP_MAGIC):
        return False
    with path.open('rb') as stream:
        stream.seek(size - len(MCAP_MAGIC))
        return stream.read() == MCAP_MAGIC


def _string(data: memoryview, at: int) -> tuple[str, int]:
    (n,) = struct.unpack_from('<I', data, at)
    return bytes(data[at + 4:at + 4 + n]).decode(), at + 4 + n


def _channel(data: memoryview) -> Channel:
    channel_id, _schema_id = struct.unpack_from('<HH', data, 0)
    topic, at = _string(data, 4)
    _encoding, at = _string(data, at)
    (size,) = struct.unpack_from('<I', data, at)
    at, end = at + 4, at + 4 + size
    metadata = {}
    while at < end:
        key, at = _string(data, at)
        metadata[key], at = _string(data, at)
    return Channel(channel_id, topic, '', metadata)


def _records(data: memoryview) -> Iterator[tuple[int, memoryview, int]]:
    """(opcode, content, end offset) of each whole record in ``data``; stops at a torn one."""
    at, size = 0, len(data)
    while at + _RECORD_HEAD.size <= size:
        opcode, length = _RECORD_HEAD.unpack_from(data, at)
        start = at + _RECORD_HEAD.size
        if start + length > size:
            return
        yield opcode, data[start:start + length], start + length
        at = start + length


def stream_messages(path: str | Path, read: StreamRead | None = None
                    ) -> Iterator[tuple[Channel, int, int, memoryview]]:
    """``(channel, log_time_ns, publish_time_ns, data)`` of every message in the intact
    records of an MCAP file, in file order (the bag writer writes in log-time order); ``read``
    is filled in as the file is read (channels, intact bytes, whether it was finished)."""
    read = read if read is not None else StreamRead()
    schemas: dict[int, str] = {}
    raw = Path(path).read_bytes()
    data = memoryview(raw)
    read.file_bytes = len(raw)
    if bytes(data[:len(MCAP_MAGIC)]) != MCAP_MAGIC:
        from injector_sim.storage.bag_writer import BagError

        raise BagError(f'{path} is not an MCAP file (no magic)')
    body = data[len(MCAP_MAGIC):]
    read.intact_bytes = len(MCAP_MAGIC)

    def handle(opcode: int, content: memoryview) -> Iterator:
        if opcode == OP_SCHEMA:
            schema_id, = struct.unpack_from('<H', content, 0)
            schemas[schema_id], _ = _string(content, 2)
        elif opcode == OP_CHANNEL:
            channel = _channel(content)
            schema_id, = struct.unpack_from('<H', content, 2)
            channel.msgtype = schemas.get(schema_id, '')
            read.channels.setdefault(channel.id, channel)
        elif opcode == OP_MESSAGE:
            channel_id, _sequence, log_time, publish_time = struct.unpack_from(
                '<HIQQ', content, 0)
            read.messages += 1
            yield read.channels[channel_id], log_time, publish_time, content[22:]

    for opcode, content, end in _records(body):
        if opcode == OP_CHUNK:
            compression, at = _string(content, 28)
            if compression:
                from injector_sim.storage.bag_writer import BagError

                raise BagError(f'{path}: compressed chunks ({compression}) are not supported')
            (size,) = struct.unpack_from('<Q', content, at)
            for inner, inner_content, _ in _records(content[at + 8:at + 8 + size]):
                yield from handle(inner, inner_content)
        elif opcode == OP_DATA_END:
            read.intact_bytes = len(MCAP_MAGIC) + end
            break
        else:
            yield from handle(opcode, content)
        read.intact_bytes = len(MCAP_MAGIC) + end
    read.finished = is_finished(path)


def _metadata_topics(bag: Path) -> dict[str, dict]:
    """Per topic, the metadata.yaml entry the recorder last wrote (none if there is none)."""
    from injector_sim.storage.bag import read_metadata

    if not (bag / METADATA_FILE).exists():
        return {}
    meta = read_metadata(bag)
    return {entry['topic_metadata']['name']: entry['topic_metadata']
            for entry in meta.get('topics_with_message_count') or []}


def reindex(bag: str | Path) -> StreamRead:
    """Rewrite an unfinished bag as a finished one in place: every message of its intact
    records, its topics with their hashes and offered QoS (from metadata.yaml, else the MCAP
    channels), a summary and metadata.yaml. A finished bag is left as it is."""
    from rosbags.rosbag2.metadata import parse_qos

    from injector_sim.storage.bag import read_metadata
    from injector_sim.storage.bag_writer import BagError, BagWriter

    bag = Path(bag)
    if not bag.is_dir():
        raise BagError(f'bag {bag} is not a bag directory')
    source = mcap_file(bag)
    read = StreamRead()
    if is_finished(source):
        read.finished = True
        return read
    topics = _metadata_topics(bag)
    custom = {}
    if (bag / METADATA_FILE).exists():
        custom = dict(read_metadata(bag).get('custom_data') or {})
    work = bag / '.reindex'
    if work.exists():
        shutil.rmtree(work)
    work.mkdir()
    try:
        writer = BagWriter(work / source.stem)
        keys: dict[int, int] = {}
        for channel, t_ns, publish_ns, data in stream_messages(source, read):
            key = keys.get(channel.id)
            if key is None:
                known = topics.get(channel.topic, {})
                qos = parse_qos(known.get('offered_qos_profiles')
                                or channel.metadata.get('offered_qos_profiles', ''))
                key = keys[channel.id] = writer.add_topic(
                    channel.topic, channel.msgtype, qos=qos,
                    type_hash=known.get('type_description_hash'))
            writer.write(key, t_ns, data, publish_ns)
        for channel in read.channels.values():  # topics subscribed but never received
            if channel.id not in keys and channel.msgtype:
                known = topics.get(channel.topic, {})
                keys[channel.id] = writer.add_topic(
                    channel.topic, channel.msgtype,
                    qos=parse_qos(known.get('offered_qos_profiles')
                                  or channel.metadata.get('offered_qos_profiles', '')),
                    type_hash=known.get('type_description_hash'))
        for key, value in custom.items():
            writer.set_custom_data(key, value)
        writer.set_custom_data(RECOVERED_KEY, (
            f'{read.messages} messages, {read.file_bytes - read.intact_bytes} torn bytes '
            'discarded'))
        writer.close()
        rewritten = work / source.stem / f'{source.stem}.mcap'
        rewritten.replace(source)
        (work / source.stem / METADATA_FILE).replace(bag / METADATA_FILE)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return read
