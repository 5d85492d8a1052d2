"""warm_up fills numba's cache so that a later process compiles nothing: after it ran on an
empty NUMBA_CACHE_DIR, a fresh process running the presets loads every compiled function of
injector_sim from the cache (no miss), whichever functions the model compiles."""

import json
import os
import subprocess
import sys

import pytest

from injector_sim.model.solver import jit

CACHE_STATS = """
import json, sys
from numba.core.dispatcher import Dispatcher
from injector_sim.warm_up import preset_paths, warm_up
warm_up(preset_paths())
dispatchers = {id(obj): obj for name, module in list(sys.modules.items())
               if name.startswith('injector_sim') for obj in vars(module).values()
               if isinstance(obj, Dispatcher)}.values()
print(json.dumps({'dispatchers': len(dispatchers),
                  'hits': sum(sum(d.stats.cache_hits.values()) for d in dispatchers),
                  'misses': sum(sum(d.stats.cache_misses.values()) for d in dispatchers)}))
"""


@pytest.mark.skipif(not jit.ENABLED, reason='numba switched off (INJECTOR_SIM_JIT=0)')
def test_after_warm_up_a_fresh_process_compiles_nothing(tmp_path, repo_root):
    env = {**os.environ, 'NUMBA_CACHE_DIR': str(tmp_path / 'numba'),
           'PYTHONPATH': str(repo_root)}
    warm = subprocess.run([sys.executable, '-m', 'injector_sim.warm_up'], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=900)
    assert warm.returncode == 0, warm.stdout + warm.stderr
    assert 'valtek_type30_extended.yaml' in warm.stdout
    assert any((tmp_path / 'numba').rglob('*.nbi'))
    after = subprocess.run([sys.executable, '-c', CACHE_STATS], cwd=tmp_path, env=env,
                           capture_output=True, text=True, timeout=900)
    assert after.returncode == 0, after.stderr
    stats = json.loads(after.stdout.strip().splitlines()[-1])
    assert stats['dispatchers'] > 0 and stats['hits'] > 0, stats
    assert stats['misses'] == 0, stats
