"""A tiny ECU: one pulse of ``width_s`` on every injector each ``period_s``, while enabled.

Parameters: ``injector_topics`` (topic prefixes, e.g. ``['/injector/inj1']``: it publishes
``std_msgs/Float64`` on ``<prefix>/command``), ``width_s``, ``period_s``, ``enabled``.
"""

import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from std_msgs.msg import Float64


class Ecu(Node):
    def __init__(self):
        super().__init__('ecu')
        topics = self.declare_parameter('injector_topics', ['/injector/inj1']).value
        self.width_s = self.declare_parameter('width_s', 0.004).value
        period_s = self.declare_parameter('period_s', 0.05).value
        self.declare_parameter('enabled', True)
        self.pubs = [self.create_publisher(Float64, t.rstrip('/') + '/command', 10)
                     for t in topics]
        self.create_timer(period_s, self.tick)

    def tick(self):
        if self.get_parameter('enabled').value:
            for pub in self.pubs:
                pub.publish(Float64(data=self.width_s))


def main(args=None):
    rclpy.init(args=args)
    node = Ecu()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
