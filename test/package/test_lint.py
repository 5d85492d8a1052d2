"""Linters as tests (like ament_flake8): ruff with the rules in pyproject.toml."""

import shutil
import subprocess
import sys


def _ruff() -> list[str]:
    try:
        import ruff  # noqa: F401
    except ImportError:
        exe = shutil.which('ruff')
        assert exe, 'ruff is not installed (bash scripts/bootstrap.sh installs it into .venv)'
        return [exe]
    return [sys.executable, '-m', 'ruff']


def test_ruff_check(repo_root):
    proc = subprocess.run(
        [*_ruff(), 'check', '--no-cache', '.'],
        cwd=repo_root, capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, f'ruff check found problems:\n{proc.stdout}{proc.stderr}'
