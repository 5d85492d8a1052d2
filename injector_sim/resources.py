"""Locate files shipped with injector_sim (installed share dir or source tree)."""

from __future__ import annotations

import sys
from pathlib import Path

PACKAGE = 'injector_sim'
DEFAULT_PARAMS_FILE = 'valtek_type30.yaml'

_HERE = Path(__file__).resolve().parent


def _installed_prefix() -> Path | None:
    """Install prefix when this module lives in ``<prefix>/lib/pythonX.Y/site-packages``."""
    site = _HERE.parent
    if site.name not in ('site-packages', 'dist-packages'):
        return None
    py = site.parent
    if not py.name.startswith('python') or py.parent.name not in ('lib', 'lib64', 'local'):
        return None
    return py.parent.parent


def share_dir() -> Path | None:
    """``<prefix>/share/injector_sim`` of the ament prefix holding this module, if any."""
    prefix = _installed_prefix()
    if prefix is not None:
        candidate = prefix / 'share' / PACKAGE
        if candidate.is_dir():
            return candidate
    return None


def source_root() -> Path | None:
    """Repository root when running from a source checkout, else None."""
    root = _HERE.parent
    if (root / 'package.xml').is_file() and (root / 'setup.py').is_file():
        return root
    return None


def config_path(name: str) -> Path:
    """Path of ``config/<name>``: installed share copy first, then the source tree.

    As a last resort the ament index (AMENT_PREFIX_PATH) is asked, so a module imported from an
    unusual location still finds an installed copy.
    """
    candidates: list[Path] = []
    share = share_dir()
    if share is not None:
        candidates.append(share / 'config' / name)
    root = source_root()
    if root is not None:
        candidates.append(root / 'config' / name)
    for path in candidates:
        if path.is_file():
            return path
    indexed = _ament_share_dir()
    if indexed is not None and (indexed / 'config' / name).is_file():
        return indexed / 'config' / name
    tried = ', '.join(str(p) for p in candidates) or '(no share dir, no source tree)'
    raise FileNotFoundError(f'{PACKAGE}: config file {name!r} not found; tried {tried}')


def example_path(name: str) -> Path:
    """Path of a shipped example (``config/examples/<name>``: datasheets, traces)."""
    return config_path(f'examples/{name}')


def default_params_path() -> Path:
    """The default injector parameter file (ROS params-file format)."""
    return config_path(DEFAULT_PARAMS_FILE)


def _ament_share_dir() -> Path | None:
    try:
        from ament_index_python.packages import get_package_share_directory
    except ImportError:
        return None
    try:
        return Path(get_package_share_directory(PACKAGE))
    except (LookupError, OSError, ValueError):
        return None


if __name__ == '__main__':  # pragma: no cover - debugging aid
    sys.stdout.write(f'{default_params_path()}\n')
