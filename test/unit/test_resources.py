"""injector_sim.resources: where the default parameter file is found."""

from pathlib import Path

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
