"""A bag's ``metadata.yaml`` (rosbag2 format version 9), written atomically, ROS-free.

One home for what the bag writer puts there at the start, every flush and the end (so a bag
whose recorder was killed still has one) and what ``reindex`` writes for a recovered bag.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import yaml

METADATA_FILE = 'metadata.yaml'
METADATA_VERSION = 9
STORAGE_IDENTIFIER = 'mcap'
TYPESTORE_NAME = 'ros2_jazzy'
"""The rosbags typestore (``rosbags.typesys.Stores`` value) every bag is written with."""
ROS_DISTRO = TYPESTORE_NAME.removeprefix('ros2_')
"""The ROS distribution named in ``metadata.yaml``: the one of the message definitions."""


@dataclass(frozen=True)
class TopicEntry:
    """One topic of a bag as metadata.yaml lists it."""

    name: str
    msgtype: str
    type_hash: str
    offered_qos: Sequence
    """rosbags ``Qos`` profiles."""
    count: int


def metadata_dict(file_name: str, topics: Sequence[TopicEntry], start_ns: int, end_ns: int,
                  custom_data: Mapping[str, str] | None = None) -> dict:
    """``rosbag2_bagfile_information`` of a one-file MCAP bag (as rosbag2 writes it)."""
    from rosbags.rosbag2.metadata import dump_qos_v9

    count = sum(t.count for t in topics)
    start = start_ns if count else 0
    duration = max(0, end_ns - start_ns) if count else 0
    return {
        'version': METADATA_VERSION,
        'storage_identifier': STORAGE_IDENTIFIER,
        'relative_file_paths': [file_name],
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': count,
        'topics_with_message_count': [
            {'topic_metadata': {'name': t.name, 'type': t.msgtype,
                                'serialization_format': 'cdr',
                                'offered_qos_profiles': dump_qos_v9(list(t.offered_qos)),
                                'type_description_hash': t.type_hash},
             'message_count': t.count}
            for t in topics],
        'compression_format': '',
        'compression_mode': '',
        'files': [{'path': file_name, 'starting_time': {'nanoseconds_since_epoch': start},
                   'duration': {'nanoseconds': duration}, 'message_count': count}],
        'custom_data': dict(custom_data) if custom_data else None,
        'ros_distro': ROS_DISTRO,
    }


def write_metadata(bag_dir: str | Path, information: Mapping, *, live: bool = False) -> None:
    """Write ``metadata.yaml`` atomically (a reader or a crash sees the old or the new one).

    ``live`` (a recording's flushes): as JSON, which is YAML too (every reader parses it),
    because PyYAML's emitter costs 130 ms for 28 topics, a quarter of a core at two flushes a
    second, which a recorder of 28 topics at 1 kHz does not have; a finished bag gets the
    block style rosbag2 writes."""
    path = Path(bag_dir) / METADATA_FILE
    tmp = path.with_suffix('.yaml.tmp')
    document = {'rosbag2_bagfile_information': dict(information)}
    with tmp.open('w', encoding='utf8') as stream:
        if live:
            json.dump(document, stream, indent=1)
        else:
            yaml.safe_dump(document, stream, default_flow_style=False, sort_keys=False)
        stream.flush()
        os.fsync(stream.fileno())
    tmp.replace(path)
