"""package.xml: an ament_python package of format 3 with the package's version, declaring what
the installed package imports and nothing it does not (a user with a real ROS install gets
every dependency from ``rosdep install``, or the README's pip step where rosdep has no key).
The one test file that parses it."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import catkin_pkg.package

from injector_sim.resources import PACKAGE

REPO = Path(__file__).resolve().parents[2]

ROSDEP_KEY = {
    'ament_index_python': 'ament_index_python',
    'diagnostic_msgs': 'diagnostic_msgs',
    'matplotlib': 'python3-matplotlib',
    'numba': 'python3-numba',
    'numpy': 'python3-numpy',
    'rcl_interfaces': 'rcl_interfaces',
    'rclpy': 'rclpy',
    'rosbags': 'python3-rosbags-pip',
    'scipy': 'python3-scipy',
    'sensor_msgs': 'sensor_msgs',
    'std_msgs': 'std_msgs',
    'std_srvs': 'std_srvs',
    'rosgraph_msgs': 'rosgraph_msgs',
    'trajectory_msgs': 'trajectory_msgs',
    'lifecycle_msgs': 'lifecycle_msgs',
    'yaml': 'python3-yaml',
}
"""Top-level import name -> its rosdep key (rosdistro rosdep/base.yaml and python.yaml)."""
TEST_ONLY = {'pytest': 'python3-pytest'}
"""Imported by the pytest plugin (injector_sim.testing), which runs in a user's tests."""


def imported_top_level_modules(root: Path) -> dict[str, set[str]]:
    """Third-party top-level modules imported anywhere under ``root`` (function-level and lazy
    imports included), with the files that import them."""
    found: dict[str, set[str]] = {}
    for path in root.rglob('*.py'):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.partition('.')[0]
                if top not in sys.stdlib_module_names and top != 'injector_sim':
                    found.setdefault(top, set()).add(str(path.relative_to(REPO)))
    return found


def parsed() -> catkin_pkg.package.Package:
    return catkin_pkg.package.parse_package(str(REPO / 'package.xml'))


def declared() -> tuple[set[str], set[str]]:
    package = parsed()
    return ({d.name for d in package.exec_depends}, {d.name for d in package.test_depends})


def test_package_xml_is_the_ament_python_package_of_this_version():
    import injector_sim

    package = parsed()
    assert package.name == PACKAGE
    assert package.package_format == 3
    assert package.get_build_type() == 'ament_python'
    assert [m.email for m in package.maintainers] == ['injector-sim@example.com']
    assert package.version == injector_sim.__version__


def test_every_import_of_the_package_is_declared():
    exec_keys, test_keys = declared()
    missing = []
    for module, files in sorted(imported_top_level_modules(REPO / 'injector_sim').items()):
        if module in TEST_ONLY:
            if TEST_ONLY[module] not in test_keys | exec_keys:
                missing.append(f'{module} ({TEST_ONLY[module]}), imported by {sorted(files)}')
            continue
        assert module in ROSDEP_KEY, f'{module} ({sorted(files)}) has no rosdep key here'
        if ROSDEP_KEY[module] not in exec_keys:
            missing.append(f'{module} ({ROSDEP_KEY[module]}), imported by {sorted(files)}')
    assert not missing, 'package.xml lacks exec_depend for: ' + '; '.join(missing)


def test_package_xml_declares_nothing_the_package_does_not_import():
    exec_keys, _ = declared()
    used = {ROSDEP_KEY[m] for m in imported_top_level_modules(REPO / 'injector_sim')
            if m in ROSDEP_KEY}
    assert exec_keys - used == set(), 'declared but never imported'
