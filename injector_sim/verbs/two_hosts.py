"""``two-hosts``: the bench on two hosts made of network namespaces, over a lossy link.

The node serving the injectors on host A, the ECU demo and the recorder on host B, joined by a
veth with random loss each way (``injector_sim.ros.two_hosts``; root, iproute2 and nftables).
One run per loss level; the table says what became of the injections the ECU sent and what the
recorder missed (docs/multi_machine.md)."""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

from injector_sim.errors import InputError

EMPTY_PROFILE = ('<?xml version="1.0" encoding="UTF-8" ?>\n'
                 '<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"><profiles>'
                 '<participant profile_name="fast_dds_defaults" is_default_profile="true">'
                 '<rtps/></participant></profiles></dds>\n')
"""A Fast DDS profile that changes nothing: ``--dds-profile none`` (the before of a change)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--loss', default='0,5,20', metavar='P,P',
                        help='random loss on the link each way, percent per run (default '
                             '0,5,20)')
    parser.add_argument('--seconds', type=float, default=20.0, metavar='S',
                        help='injection time per run (default 20)')
    parser.add_argument('--rpm', type=float, default=2000.0, help='engine speed (default 2000)')
    parser.add_argument('--cylinders', type=int, default=4, metavar='N',
                        help='injectors served and commanded (default 4)')
    parser.add_argument('--publish-rate-hz', type=float, metavar='HZ',
                        help="the node's output rate (default: its own, 1 kHz)")
    parser.add_argument('--dds-profile', metavar='FILE',
                        help="a Fast DDS profile instead of the project's "
                             "config/fastdds_profile.xml; 'none': Fast DDS's defaults")
    parser.add_argument('--install', metavar='DIR', help='colcon install prefix (default: '
                        'the one on AMENT_PREFIX_PATH)')
    parser.add_argument('--out', metavar='DIR',
                        help='logs and bags of the runs (default: a new temporary dir)')
    parser.add_argument('--json', action='store_true', help='print the runs as JSON')


def run(args: argparse.Namespace) -> int:
    from injector_sim.resources import find_executable
    from injector_sim.ros import two_hosts
    from injector_sim.ros.network import enforce_network_rule

    reason = two_hosts.unavailable_reason()
    losses = [float(p) for p in args.loss.split(',') if p.strip()]
    if reason is None and any(p > 0.0 for p in losses):
        reason = two_hosts.loss_unavailable_reason()
    if reason is not None:
        print(f'two-hosts: {reason}', file=sys.stderr)
        return 1
    node = find_executable('node')
    if not args.install and len(node) != 1:
        raise InputError('two-hosts starts the installed node: build it (scripts/bootstrap.sh) '
                         'or give --install')
    install = Path(args.install) if args.install else Path(node[0]).parent.parent.parent
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix='injector_sim_two_hosts_'))
    out.mkdir(parents=True, exist_ok=True)
    profile = None
    if args.dds_profile == 'none':
        profile = out / 'fast_dds_defaults.xml'
        profile.write_text(EMPTY_PROFILE)
    elif args.dds_profile:
        profile = Path(args.dds_profile).resolve()
    domain = enforce_network_rule()  # this machine's rule; SUBNET only inside the hosts
    runs = []
    for loss in losses:
        print(f'two-hosts: {loss:g} % loss, {args.seconds:g} s at {args.rpm:g} rpm '
              f'(logs {out}/{loss:g}pct)', file=sys.stderr, flush=True)
        runs.append(two_hosts.run_two_hosts(
            install, out / f'{loss:g}pct', os.environ, domain, loss_percent=loss,
            seconds=args.seconds, rpm=args.rpm, cylinders=args.cylinders,
            publish_rate_hz=args.publish_rate_hz, dds_profile=profile))
    if args.json:
        print(json.dumps([r.as_dict() for r in runs], indent=2, default=str))
    else:
        print(table(runs, args))
    return 0 if all(r.started and r.cylinders for r in runs) else 1


def table(runs: list, args: argparse.Namespace) -> str:
    """The runs as rows: injections (the ECU's and the node's counts) and recorded samples."""
    rate = f'{args.publish_rate_hz:g} Hz' if args.publish_rate_hz else '1 kHz'
    lines = [f'two hosts: node ({args.cylinders} injectors, outputs at {rate}) | ECU demo + '
             f'recorder, {args.seconds:g} s at {args.rpm:g} rpm, DDS profile '
             f"{args.dds_profile or 'config/fastdds_profile.xml'}",
             f"{'loss':>5} {'sent':>6} {'executed':>8} {'merged':>6} {'late':>11} "
             f"{'lost':>5} {'ECU missed':>10} {'late max':>8} {'samples':>8} "
             f"{'missing':>8} {'rcvbuf err':>10}"]
    for r in runs:
        if not r.cylinders:
            lines.append(f'{r.loss_percent:4g}% not measured (started {r.started}; logs {r.logs})')
            continue
        f = r.accounting()
        late_max = max((c['max_lateness_s'] or 0.0) for c in r.cylinders)
        rec = r.recorder
        missing = '?' if rec.get('missing') is None else str(rec['missing'])
        stale = '' if r.node_counts_final() else (
            "  (node's last status missed by the recorder: executed, merged, lost are old)")
        lines.append(
            f"{r.loss_percent:4g}% {f['sent']:6d} {f['executed']:8d} {f['merged']:6d} "
            f"{f['late']:5d} {100 * f['late'] / max(f['sent'], 1):4.1f} % "
            f"{f['never_reached']:5d} {f['missing']:10d} {late_max:7.3f}s "
            f"{rec.get('recorded', 0):8d} {missing:>8} "
            f"{r.udp[1].get('RcvbufErrors', 0) if len(r.udp) > 1 else '?':>10}{stale}")
    lines.append('sent: by the ECU; executed: pulses the node ran, merged: into another pulse; '
                 'late: started on receipt; lost: never reached the node; ECU missed: commands '
                 'no report matched; samples/missing: the recorder across the link; rcvbuf '
                 "err: datagrams host B's kernel dropped (socket buffer full)")
    return '\n'.join(lines)
