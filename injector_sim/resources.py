"""Locate files shipped with injector_sim (installed share dir or source tree)."""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path

PACKAGE = 'injector_sim'
DEFAULT_PARAMS_FILE = 'valtek_type30.yaml'
EXECUTABLES = {
    'node': 'injector_sim.ros.node',
    'record': 'injector_sim.ros.recorder',
    'ecu_demo': 'injector_sim.ros.ecu_node',
    'warm_up': 'injector_sim.warm_up',
}
"""The installed executables (``lib/injector_sim/<name>``, setup.py's console_scripts) -> the
module each runs (its ``main``)."""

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


def doc_path(name: str) -> Path:
    """Path of a user doc: the installed copy (``share/injector_sim/doc/<name>``, setup.py),
    else the source tree's ``docs/<name>``."""
    share = share_dir()
    candidates = [share / 'doc' / name] if share is not None else []
    root = source_root()
    if root is not None:
        candidates.append(root / 'docs' / name)
    for path in candidates:
        if path.is_file():
            return path
    tried = ', '.join(str(p) for p in candidates) or '(no share dir, no source tree)'
    raise FileNotFoundError(f'{PACKAGE}: doc {name!r} not found; tried {tried}')


def example_path(name: str) -> Path:
    """Path of a shipped example (``config/examples/<name>``: datasheets, traces)."""
    return config_path(f'examples/{name}')


def default_params_path() -> Path:
    """The default injector parameter file (ROS params-file format)."""
    return config_path(DEFAULT_PARAMS_FILE)


def find_executable(name: str, package: str = PACKAGE,
                    prefixes: Iterable[Path | str] | None = None) -> list[str]:
    """The command line of executable ``name`` of ``package``, the one way to find one:
    ``<prefix>/lib/<package>/<name>`` of the first of ``prefixes`` that has it (default: the
    ament index, the AMENT_PREFIX_PATH entries that install ``package``: what ``ros2 run
    package name`` starts, ros2cli or not); else, for injector_sim's own executables
    (:data:`EXECUTABLES`), ``python -m <module>`` of this interpreter. FileNotFoundError says
    what is missing (the package, or which executables it has)."""
    searched = prefixes is not None
    if prefixes is None:
        prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
                    if p and (Path(p) / 'share' / 'ament_index' / 'resource_index' / 'packages'
                              / package).is_file()]
    prefixes = [Path(p) for p in prefixes if str(p)]
    for prefix in prefixes:
        exe = prefix / 'lib' / package / name
        if exe.is_file() and os.access(exe, os.X_OK):
            return [str(exe)]
    if package == PACKAGE and name in EXECUTABLES:
        return [sys.executable, '-m', EXECUTABLES[name]]
    for prefix in prefixes:
        if (prefix / 'lib' / package).is_dir():
            available = sorted(p.name for p in (prefix / 'lib' / package).glob('*'))
            raise FileNotFoundError(f'package {package} (in {prefix}) has no executable '
                                    f'{name!r}; it has {available}')
    where = 'in the given prefixes' if searched else 'on AMENT_PREFIX_PATH'
    raise FileNotFoundError(f'package {package!r} is not {where} (source the '
                            "workspace's install/setup.bash, or scripts/ros_env.sh)")


def installed_env(prefix: Path | str, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """``base`` (default: this process's environment) with the install ``prefix`` on top, as
    its ``local_setup.bash`` would put it: on AMENT_PREFIX_PATH, and its site-packages on
    PYTHONPATH, where an installed executable finds its package (and metadata) when nobody
    sourced the workspace."""
    env = dict(os.environ if base is None else base)
    prefix = Path(prefix)
    sites = sorted(prefix.glob('lib/python3*/site-packages'))
    for var, path in (('AMENT_PREFIX_PATH', prefix), ('PYTHONPATH', sites[-1] if sites else None)):
        if path is None:
            continue
        parts = [p for p in env.get(var, '').split(os.pathsep) if p and p != str(path)]
        env[var] = os.pathsep.join([str(path), *parts])
    return env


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
