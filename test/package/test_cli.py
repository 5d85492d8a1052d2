"""``python -m injector_sim``: bad input is one clear line with exit 2, a bug its traceback."""

import pytest

from injector_sim import __main__ as cli
from injector_sim.verbs import simulate


@pytest.mark.parametrize('argv', [['--reference-seconds', '0'], ['--seconds', 'nan'],
                                  ['--node-seconds', '-1'], ['--workload-models', 'nope'],
                                  ['--simulate-pairs', '0']])
def test_bench_refuses_bad_values_in_one_line(argv, capsys):
    assert cli.main(['bench', *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith('error: --') and err.count('\n') == 1, err


def test_a_bug_is_not_reported_as_bad_input(monkeypatch):
    def broken(args):
        raise ValueError('a bug, not the input')

    monkeypatch.setattr(simulate, 'run', broken)
    with pytest.raises(ValueError, match='a bug'):
        cli.main(['simulate'])
