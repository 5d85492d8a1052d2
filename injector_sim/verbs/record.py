"""``record``: record the injector topics and /diagnostics to a rosbag2 bag (MCAP)."""

from __future__ import annotations

import argparse

from injector_sim.ros import recorder


def add_arguments(parser: argparse.ArgumentParser) -> None:
    recorder.add_arguments(parser)


def run(args: argparse.Namespace) -> int:
    return recorder.record(args)
