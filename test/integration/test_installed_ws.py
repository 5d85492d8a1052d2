"""installed_ws (the install the node tests use) matches the sources under test."""

import pytest

pytestmark = pytest.mark.integration


def test_installed_ws_is_current(installed_ws, repo_root):
    assert (installed_ws / 'lib' / 'injector_sim' / 'node').is_file()
    [site] = installed_ws.glob('lib/python3*/site-packages')
    for source in sorted((repo_root / 'injector_sim').glob('*.py')):
        installed = site / 'injector_sim' / source.name
        assert installed.read_bytes() == source.read_bytes(), f'{installed} is stale'
