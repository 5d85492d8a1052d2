"""injector_sim: a virtual low-pressure gas injector served as a ROS 2 node.

The core (params, physics, drivers, stepper, reference, simulate) is ROS-free; ``node`` is the
thin rclpy layer on top. See docs/architecture.md.
"""

__version__ = '0.1.0'
