"""A message's serialised form with the places of its stamp and per-sample values: the node
publishes each sample as bytes (docs/performance.md, "The cheaper publish path")."""

from __future__ import annotations

import struct
from collections.abc import Sequence

from rclpy.serialization import deserialize_message, serialize_message

from injector_sim.stamps import sec_nanosec


class Wire:
    """The serialised form of a message with the places of its stamp and of its per-sample
    doubles, so a sample is published as bytes. The message is serialised once by rclpy with
    marker values in those fields, the markers are located, and per sample only those bytes are
    rewritten: what is sent is the message that publishing it would send (CDR padding bytes
    aside, which rclpy's serialiser leaves unset), without rclpy converting the message (a
    JointState's name list above all) and serialising it on every publish.

    ``doubles``: the message's float64 fields that change per sample (a scalar, or an array of
    fixed length), in the order :meth:`serialised` takes their values."""

    _STAMP = (1_234_567_891, 987_654_321)

    def __init__(self, msg, doubles: Sequence[str]) -> None:
        sizes = [1 if isinstance(getattr(msg, f), float) else len(getattr(msg, f))
                 for f in doubles]
        markers = [float.fromhex(f'0x1.{k + 1:013x}p-1000') for k in range(sum(sizes))]
        first = 0
        for field, n in zip(doubles, sizes, strict=True):
            value = markers[first:first + n]
            setattr(msg, field, value[0] if isinstance(getattr(msg, field), float) else value)
            first += n
        stamped = hasattr(msg, 'header')
        if stamped:
            msg.header.stamp.sec, msg.header.stamp.nanosec = self._STAMP
        data = serialize_message(msg)
        data = data[:_serialised_size(data, type(msg))]
        order = '<' if data[1] & 1 else '>'  # the CDR encapsulation header says
        self.template = bytearray(data)
        self.stamp: tuple[struct.Struct, int] | None = None
        if stamped:
            packer = struct.Struct(order + 'iI')
            self.stamp = (packer, _located(data, packer, self._STAMP))
        self.runs: list[tuple[struct.Struct, int, int, int]] = []
        """(packer, offset, index of the first value, value count) of each field."""
        first = 0
        for n in sizes:
            packer = struct.Struct(f'{order}{n}d')
            self.runs.append((packer, _located(data, packer, markers[first:first + n]),
                              first, n))
            first += n

    def serialised(self, t_ns: int, values: Sequence[float]) -> bytes:
        """The message stamped ``t_ns`` (if it has a header) with ``values`` (the doubles).
        Rewrites one buffer: callers hold the node's lock, as every publish does."""
        buf = self.template
        if self.stamp is not None:
            packer, offset = self.stamp
            packer.pack_into(buf, offset, *sec_nanosec(t_ns))
        for packer, offset, first, n in self.runs:
            packer.pack_into(buf, offset, *values[first:first + n])
        return bytes(buf)


def _serialised_size(data: bytes, msg_class: type) -> int:
    """The length of the message in ``data``: the shortest prefix that deserialises.
    rclpy's ``serialize_message`` returns the serialiser's size estimate, which for a JointState
    with empty arrays is longer than the message (8 bytes of whatever the buffer held); a
    publish sends the message only, and a strict reader (rosbags) rejects the longer form."""
    size = len(data)
    while size > 4:
        try:
            deserialize_message(data[:size - 1], msg_class)
        except RuntimeError:  # rclpy raises RMWError for a truncated message
            return size
        size -= 1
    return size


def _located(data: bytes, packer: struct.Struct, values: Sequence) -> int:
    """The one offset in ``data`` of ``values`` packed by ``packer``."""
    packed = packer.pack(*values)
    if data.count(packed) != 1:
        raise ValueError('marker values not found exactly once in the serialised message')
    return data.index(packed)
