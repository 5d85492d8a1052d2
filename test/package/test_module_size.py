"""No module of the package is over MAX_MODULE_LINES lines: a longer one is split by
responsibility (docs/architecture.md names the rooms and their modules)."""

from pathlib import Path

MAX_MODULE_LINES = 600


def module_lines(package: Path) -> dict[str, int]:
    """Lines of every Python module under ``package``, by path relative to its parent."""
    return {str(path.relative_to(package.parent)): len(path.read_text().splitlines())
            for path in sorted(package.rglob('*.py'))}


def test_module_lines_counts_every_line(tmp_path):
    package = tmp_path / 'pkg'
    (package / 'sub').mkdir(parents=True)
    (package / '__init__.py').write_text('')
    (package / 'sub' / 'long.py').write_text('x = 1\n' * (MAX_MODULE_LINES + 1))
    assert module_lines(package) == {'pkg/__init__.py': 0,
                                     'pkg/sub/long.py': MAX_MODULE_LINES + 1}


def test_no_module_is_over_the_limit(repo_root):
    lines = module_lines(repo_root / 'injector_sim')
    assert len(lines) > 50, 'the package was not found'
    over = {path: count for path, count in lines.items() if count > MAX_MODULE_LINES}
    assert not over, (f'modules over {MAX_MODULE_LINES} lines (split them by responsibility): '
                      + ', '.join(f'{path} ({count})' for path, count in
                                  sorted(over.items(), key=lambda item: -item[1])))
