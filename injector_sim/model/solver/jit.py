"""Optional numba compilation of the MOVING hot path, from the one Python source.

The equations (:mod:`~injector_sim.model.elements.physics`), the Dormand-Prince step and the
Hermite
dense output (:mod:`~injector_sim.model.solver.integrator`) are plain Python functions marked
:func:`jitable`: Python callers call them as they are (``register_jitable`` returns the function
itself), and :func:`kernel` functions that call them get them compiled in. Every
:func:`kernel` is compiled: the knot extension loops of a MOVING trajectory
(:mod:`~injector_sim.model.solver.kernels`, :mod:`~injector_sim.model.solver.extended_kernels`),
so one call
integrates many steps without returning to the interpreter, and
:func:`~injector_sim.model.automaton.compiled_extended.run_schedule`, a whole run of the
automaton.

``INJECTOR_SIM_JIT=0`` (or numba missing) runs the very same kernels as Python functions.
``NUMBA_DISABLE_JIT=1`` has the same effect through numba itself. Compiled code is cached on
disk (numba's ``cache=True``, in ``__pycache__`` or ``NUMBA_CACHE_DIR``), so only the first
process after an install pays the compilation (see docs/performance.md).
"""

from __future__ import annotations

import os
import sys

numba = None
if os.environ.get('INJECTOR_SIM_JIT', '1') != '0':
    # numba imports ``coverage`` when installed (colcon's test tooling brings it: 0.04-0.1 s of
    # every start) to report compiled lines to a running coverage; none runs unless it was
    # imported first, so it is kept out of numba's import then.
    _without_coverage = 'coverage' not in sys.modules
    if _without_coverage:
        sys.modules['coverage'] = None  # an ImportError inside numba
    try:
        import numba
        from numba.extending import register_jitable
    except ImportError:  # pragma: no cover - numba is a declared dependency
        numba = None
    finally:
        if _without_coverage:
            del sys.modules['coverage']

ENABLED = numba is not None
"""Whether :func:`kernel` compiles (numba importable and not switched off; when off, numba is
not even imported)."""


def jitable(fn):
    """Mark a scalar function callable from kernels; Python calls it unchanged."""
    if numba is None:
        return fn
    return register_jitable(fn)


def kernel(fn):
    """Compile ``fn`` (no fastmath, cached on disk) when :data:`ENABLED`; else ``fn`` itself."""
    if not ENABLED:
        return fn
    return numba.njit(cache=True, fastmath=False, nogil=True)(fn)
