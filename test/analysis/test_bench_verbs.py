"""bench_verbs: the commands of the verbs' rows and the row from the runs' CPU."""

import sys
from pathlib import Path

import pytest

from injector_sim.analysis.bench_verbs import format_verb_rows, verb_commands, verb_row
from injector_sim.resources import example_path


def test_each_verb_runs_both_presets_into_its_own_output():
    commands = verb_commands(Path('/tmp/out'))
    assert set(commands) == {'characterize', 'identify --trace'}
    for by_model in commands.values():
        paper, extended = by_model['paper'], by_model['extended']
        assert paper[:3] == [sys.executable, '-m', 'injector_sim']
        assert '--params' not in paper and '--quiet' in paper
        assert extended[:extended.index('--out')] == paper[:paper.index('--out')]
        assert extended[-2:] == ['--params', str(example_path('valtek_type30_extended.yaml'))]
        outs = {cmd[cmd.index('--out') + 1] for cmd in (paper, extended)}
        assert len(outs) == 2 and all(out.startswith('/tmp/out/') for out in outs)
    assert '--no-plot' in commands['identify --trace']['paper']


def test_the_row_is_the_medians_and_their_ratio():
    row = verb_row('identify --trace', [6.0, 9.0, 6.5], [7.0, 7.2, 13.0])
    assert row['paper_cpu_s'] == 6.5 and row['extended_cpu_s'] == 7.2
    assert row['paper_cpu_range_s'] == [6.0, 9.0] and row['extended_cpu_range_s'] == [7.0, 13.0]
    assert row['extended_over_paper'] == pytest.approx(7.2 / 6.5)
    (_, line) = format_verb_rows([row])
    assert 'paper   6.50 s (6.00-9.00)' in line and '1.11x, 3 runs' in line


def test_a_first_run_that_compiles_is_not_a_sample(monkeypatch):
    """Each command runs once uncounted first (the tree's numba cache may be cold)."""
    from injector_sim.analysis import bench_verbs

    seen: set[tuple[str, ...]] = set()

    def cpu_s(command):
        first = tuple(command) not in seen
        seen.add(tuple(command))
        return 37.0 if first else 2.5

    monkeypatch.setattr(bench_verbs, 'child_cpu_s', cpu_s)
    rows = bench_verbs.measure_verbs(runs=1)
    assert [row['verb'] for row in rows] == ['characterize', 'identify --trace']
    assert all(row['paper_cpu_s'] == row['extended_cpu_s'] == 2.5 for row in rows)
