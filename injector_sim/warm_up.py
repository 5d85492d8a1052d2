"""Fill numba's on-disk cache of the installed package, so that no served process compiles.

``ros2 run injector_sim warm_up`` (``scripts/bootstrap.sh`` runs it after every colcon build;
after a ``colcon build`` of your own, run it once). It runs each packaged preset through the
model's public entry points, sampled (the stepper the node serves with) and events only (the
path of ``simulate --json`` and ``characterize``), a pulse train that re-opens before the
plunger seats: whatever the model construction and its automaton compile is compiled here,
with no list of kernels, and cached beside the installed modules (numba's ``cache=True``, or
``NUMBA_CACHE_DIR``), where the node's first start finds it (docs/performance.md, Start-up).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from injector_sim.analysis.simulate import pulse_train, simulate
from injector_sim.model.params import load_params_file
from injector_sim.model.solver import jit
from injector_sim.resources import default_params_path, example_path

EXTENDED_PRESET = 'valtek_type30_extended.yaml'


def preset_names() -> dict[str, Path]:
    """The packaged params files by preset: the paper's (the node's default), the extended."""
    return {'paper': default_params_path(), 'extended': example_path(EXTENDED_PRESET)}


def preset_paths() -> list[Path]:
    """The packaged params files: the paper's preset (the node's default), the extended one."""
    return list(preset_names().values())


def warm_up(paths: Sequence[Path]) -> list[tuple[Path, float]]:
    """Run each params file sampled and events only; (path, wall seconds) of each."""
    pulses = pulse_train(4.5e-3, pulses=2, period_s=5.5e-3)
    done = []
    for path in paths:
        started = time.perf_counter()
        params = load_params_file(path)
        simulate(params, pulses, sample_period_s=1e-4)
        simulate(params, pulses, sample_period_s=None)
        done.append((path, time.perf_counter() - started))
    return done


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='warm_up', description=__doc__.split('\n')[0])
    parser.add_argument('params', nargs='*', type=Path,
                        help='params files to warm up for (default: the packaged presets)')
    args = parser.parse_args(argv)
    if not jit.ENABLED:
        print('warm_up: numba is off (INJECTOR_SIM_JIT=0 or not installed): nothing to compile')
        return 0
    for path, seconds in warm_up(args.params or preset_paths()):
        print(f'warm_up: {path.name}: {seconds:.1f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
