"""The ROS-free serving core: injectors stepped on a clock's sample grid (see docs/node.md).

:class:`~injector_sim.serving.server.InjectorServer` owns the clock origin, the grid, the
backlog and the inputs; :class:`~injector_sim.serving.injector.ServedInjector` one injector's
stepper, fault, parameters and counters; :mod:`~injector_sim.serving.settings` declares the
serving settings and validates them. The ROS node (:mod:`injector_sim.ros.node`) only turns
topics and parameters into calls here and the returned batches into messages.
"""

from injector_sim.serving.injector import (
    COUNTERS,
    InjectorSummary,
    ServedInjector,
    ServedReport,
)
from injector_sim.serving.log import RateLimitedLog
from injector_sim.serving.server import Batch, InjectorServer, InputOutcome, InputStatus
from injector_sim.serving.settings import SERVING_SETTINGS, parse_faults, resolve_settings
from injector_sim.storage.report_codec import REPORT_COUNTERS

__all__ = ['COUNTERS', 'REPORT_COUNTERS', 'SERVING_SETTINGS', 'Batch', 'InjectorServer',
           'InjectorSummary', 'InputOutcome', 'InputStatus', 'RateLimitedLog', 'ServedInjector',
           'ServedReport', 'parse_faults', 'resolve_settings']
