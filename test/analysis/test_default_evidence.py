"""docs/model.md's "default by evidence" tables are what the code gives: every cell recomputed
from both presets and compared to the printed digit (0.001 ms, 0.01 %; verdicts as words)."""

from __future__ import annotations

import re

import pytest

from injector_sim.analysis.default_evidence import TABLES, presets
from injector_sim.resources import source_root

NUMBER = re.compile(r'[-+]?\d+\.\d+|[-+]?\d+')
WORDS = re.compile(r'[a-z][a-z /]+')


def _doc_rows(header: tuple[str, ...]) -> list[list[str]]:
    """Rows of the docs/model.md table with this header."""
    lines = (source_root() / 'docs' / 'model.md').read_text().splitlines()
    start = lines.index('| ' + ' | '.join(header) + ' |')
    rows = []
    for line in lines[start + 2:]:
        if not line.startswith('|'):
            break
        rows.append([cell.strip() for cell in line.strip('|').split('|')])
    return rows


@pytest.fixture(scope='module')
def models():
    return presets()


@pytest.mark.parametrize('name', list(TABLES))
def test_documented_table_is_what_the_code_gives(models, name):
    header, make = TABLES[name]
    computed = make(models)
    documented = _doc_rows(header)
    assert len(documented) == len(computed), name
    for doc_row, row in zip(documented, computed, strict=True):
        assert len(doc_row) == len(row), (doc_row, row)
        for doc_cell, cell in zip(doc_row, row, strict=True):
            doc_values = [float(x) for x in NUMBER.findall(doc_cell)]
            assert doc_values == pytest.approx([float(x) for x in NUMBER.findall(cell)],
                                               abs=0.0015), (doc_cell, cell)
            assert WORDS.findall(doc_cell) == WORDS.findall(cell), (doc_cell, cell)

