"""``python -m injector_sim VERB ...``: small verbs over the library (ros2bag style)."""

from __future__ import annotations

import argparse
import importlib
import sys

from injector_sim.errors import InputError
from injector_sim.model.params import ParameterError

VERBS = {
    'simulate': ('injector_sim.verbs.simulate', 'run the model offline for a pulse or a train'),
    'characterize': ('injector_sim.verbs.characterize',
                     'sweep width x voltage x pressure: mass, dead time, ECU tables'),
    'record': ('injector_sim.verbs.record', 'record the injector topics to a rosbag2 bag (MCAP)'),
    'reindex': ('injector_sim.verbs.reindex',
                'finish a bag whose recorder was killed: readable by every reader again'),
    'plot': ('injector_sim.verbs.plot', 'plot the injectors in a bag (Fig. 5/6 panels)'),
    'bench': ('injector_sim.verbs.bench', 'benchmarks: stepper vs scipy, node CPU and latency'),
    'bringup': ('injector_sim.verbs.bringup',
                'start the bench: node, ECU demo and recorder (the launch file without launch)'),
    'two-hosts': ('injector_sim.verbs.two_hosts',
                  'the bench on two hosts (network namespaces) over a lossy link: what arrives'),
    'identify': ('injector_sim.verbs.identify',
                 'fit the model to a datasheet or a measured current trace'),
}
"""Verb name -> (module, help). A module provides add_arguments(parser) and run(args) -> int."""


def build_parser(verb: str | None = None) -> argparse.ArgumentParser:
    """The CLI parser; with ``verb``, only that verb's module is imported and its arguments
    declared (the other verbs are listed by name and help): a verb's start-up does not pay for
    the others' imports (scipy, rosbags, matplotlib)."""
    parser = argparse.ArgumentParser(prog='python -m injector_sim',
                                     description='Virtual low-pressure gas injector.')
    sub = parser.add_subparsers(dest='verb', metavar='VERB', required=True)
    for name, (module_name, help_text) in VERBS.items():
        verb_parser = sub.add_parser(name, help=help_text, description=help_text)
        if verb is None or name == verb:
            module = importlib.import_module(module_name)
            module.add_arguments(verb_parser)
            verb_parser.set_defaults(run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(argv[0] if argv and argv[0] in VERBS else None)
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except (InputError, ParameterError, FileNotFoundError) as error:
        print(f'error: {error}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
