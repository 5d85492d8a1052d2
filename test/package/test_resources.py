"""injector_sim.resources: where the default parameter file is found."""

from pathlib import Path

import pytest

from injector_sim import resources


def test_source_tree_is_found(repo_root):
    assert Path(resources.__file__).resolve().parent == repo_root / 'injector_sim'
    assert resources.source_root() == repo_root
    assert resources.share_dir() is None


def test_default_params_path_in_source_tree(repo_root):
    assert resources.default_params_path() == repo_root / 'config' / 'valtek_type30.yaml'


def test_missing_config_raises():
    import pytest

    with pytest.raises(FileNotFoundError, match='no_such_file'):
        resources.config_path('no_such_file.yaml')


def test_executables_are_the_console_scripts(repo_root):
    """resources.EXECUTABLES (what find_executable and bench fall back to) is setup.py's list."""
    import re

    text = (repo_root / 'setup.py').read_text()
    scripts = dict(re.findall(r"'(\w+) = ([\w.]+):main'", text))
    assert scripts == resources.EXECUTABLES


def test_find_executable_prefers_an_install_and_says_what_is_missing(tmp_path):
    import sys

    assert resources.find_executable('record', prefixes=[tmp_path]) == [
        sys.executable, '-m', 'injector_sim.ros.recorder']
    exe = tmp_path / 'lib' / 'injector_sim' / 'record'
    exe.parent.mkdir(parents=True)
    exe.write_text('#!/bin/sh\n')
    exe.chmod(0o755)
    assert resources.find_executable('record', prefixes=['', tmp_path]) == [str(exe)]
    with pytest.raises(FileNotFoundError, match=r"no executable 'ecu'; it has \['record'\]"):
        resources.find_executable('ecu', prefixes=[tmp_path])
    with pytest.raises(FileNotFoundError, match="'my_ecu' is not in the given prefixes"):
        resources.find_executable('ecu', 'my_ecu', prefixes=[tmp_path / 'none'])
