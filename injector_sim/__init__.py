"""injector_sim: a virtual low-pressure gas injector served as a ROS 2 node.

Rooms: ``model`` (the physics and its automata), ``serving`` (the node's timing, ROS-free),
``ros`` (the rclpy shell: node, recorder, ECU node, pytest plugin), ``storage`` (bags, the
report codec), ``analysis`` (offline studies), ``ecu`` and the CLI ``verbs``; only ``ros``
imports rclpy. See docs/architecture.md.
"""

__version__ = '0.1.0'
