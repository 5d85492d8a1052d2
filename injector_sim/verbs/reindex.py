"""``reindex BAG``: finish a bag a killed recorder left (rosbag2's name for the repair)."""

from __future__ import annotations

import argparse

from injector_sim.storage.recovery import reindex


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('bag', metavar='BAG', help='bag directory (metadata.yaml and .mcap)')


def run(args: argparse.Namespace) -> int:
    read = reindex(args.bag)
    if read.finished:
        print(f'reindex: {args.bag} is finished already: nothing to do')
        return 0
    torn = read.file_bytes - read.intact_bytes
    print(f'reindex: {args.bag}: {read.messages} messages on {len(read.channels)} topics '
          f'recovered from {read.intact_bytes} of {read.file_bytes} bytes ({torn} torn bytes '
          'discarded); the bag is finished (summary, footer, metadata.yaml)')
    return 0
