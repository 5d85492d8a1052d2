"""The pytest plugin users load with ``pytest_plugins = ['injector_sim.testing']``.

Its home is :mod:`injector_sim.ros.testing`; this module is the stable public name."""

from injector_sim.ros.testing import *  # noqa: F403
from injector_sim.ros.testing import (
    __all__,  # noqa: F401
    __getattr__,  # noqa: F401  (deprecated names)
)
