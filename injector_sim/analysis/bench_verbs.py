"""``characterize`` and ``identify --trace`` as a user runs them, on both presets: the CPU of each
process (with its sweep workers) from the kernel's rusage, the presets alternating over a few
runs, the medians and the extended preset's ratio to the paper's (the target: within 2x).

Most of either verb on the paper's preset is start-up (imports, compiled code loaded, the
sweep's worker processes), so the ratio is what a user waits for, not the models' speed ratio.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

from injector_sim.analysis.bench import child_cpu_s
from injector_sim.analysis.workloads import MODELS
from injector_sim.resources import example_path

EXTENDED_PARAMS = 'valtek_type30_extended.yaml'
"""The extended preset's params file among the shipped examples."""


def verb_commands(out_dir: Path) -> dict[str, dict[str, list[str]]]:
    """Per verb, per preset: the command line, its outputs under ``out_dir``."""
    verbs = {'characterize': ['characterize'],
             'identify --trace': ['identify', '--trace', str(example_path('example_trace.csv')),
                                  '--no-plot']}
    return {verb: {model: [sys.executable, '-m', 'injector_sim', *args, '--quiet', '--out',
                           str(out_dir / f'{args[0]}-{model}'),
                           *([] if model == 'paper'
                             else ['--params', str(example_path(EXTENDED_PARAMS))])]
                   for model in MODELS}
            for verb, args in verbs.items()}


def measure_verbs(runs: int = 3) -> list[dict]:
    """Each verb ``runs`` times per preset, the presets alternating (which first switching
    each run, so a drift of the machine's load meets both): :func:`verb_row` per verb.

    One uncounted run of each command comes first: the verbs run from this tree, whose numba
    cache is empty after a build (``warm_up`` fills the install's), and a first run that
    compiles would otherwise be a sample (37 s instead of 2.5 s for the paper's identify)."""
    rows = []
    with tempfile.TemporaryDirectory(prefix='injector_sim_bench_') as out:
        for verb, commands in verb_commands(Path(out)).items():
            for model in MODELS:
                child_cpu_s(commands[model])
            cpu: dict[str, list[float]] = {model: [] for model in MODELS}
            for k in range(runs):
                for model in (MODELS if k % 2 == 0 else MODELS[::-1]):
                    cpu[model].append(child_cpu_s(commands[model]))
            rows.append(verb_row(verb, cpu['paper'], cpu['extended']))
    return rows


def verb_row(verb: str, paper_cpu_s: Sequence[float], extended_cpu_s: Sequence[float]) -> dict:
    """The row of one verb: each preset's median CPU and range, the ratio of the medians."""
    paper, extended = statistics.median(paper_cpu_s), statistics.median(extended_cpu_s)
    return {'verb': verb, 'runs': len(paper_cpu_s),
            'paper_cpu_s': paper, 'paper_cpu_range_s': [min(paper_cpu_s), max(paper_cpu_s)],
            'extended_cpu_s': extended,
            'extended_cpu_range_s': [min(extended_cpu_s), max(extended_cpu_s)],
            'extended_over_paper': extended / paper}


def format_verb_rows(rows: Sequence[dict]) -> list[str]:
    """The table lines of :func:`measure_verbs`' rows."""
    lines = ['verbs as processes (CPU with workers, median of the runs, presets alternating):']
    for row in rows:
        (p_lo, p_hi), (e_lo, e_hi) = row['paper_cpu_range_s'], row['extended_cpu_range_s']
        lines.append(f"  {row['verb']:18} paper {row['paper_cpu_s']:6.2f} s ({p_lo:.2f}-"
                     f"{p_hi:.2f}), extended {row['extended_cpu_s']:6.2f} s ({e_lo:.2f}-"
                     f"{e_hi:.2f}): {row['extended_over_paper']:.2f}x, {row['runs']} runs")
    return lines
