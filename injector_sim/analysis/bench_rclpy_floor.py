"""The rclpy floor of the scaling benchmark: a bare rclpy publisher of the node's output
messages, what rclpy itself costs (:mod:`injector_sim.analysis.bench_scaling`), run as
``python -m injector_sim.analysis.bench_rclpy_floor NODE_NAME inj1,inj2,..``.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from collections.abc import Sequence

from injector_sim.interface import OUTPUT_TOPICS, SIGNALS_TOPIC
from injector_sim.stamps import NS_PER_S, set_stamp


def floor_main(argv: Sequence[str]) -> int:
    """A bare rclpy publisher: what rclpy itself costs for the node's output. Per injector
    the node's output topics (same types and QoS), and, like the node's sampler, a thread that
    wakes at 200 Hz and publishes the due 1 kHz grid samples on every topic that has a
    subscriber, each sample a message of the straightforward rclpy kind (one reused message,
    its fields set, publish()); a status per injector on /diagnostics every second with its
    ``samples`` count. No model, no inputs. Runs until SIGINT or SIGTERM, then exits 0."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64, Header

    from injector_sim.interface import DIAGNOSTICS_TOPIC, JOINT_STATE, SIGNAL_NAMES, joint_name
    from injector_sim.ros.qos import DIAGNOSTICS_QOS, output_qos
    from injector_sim.serving import SERVING_SETTINGS
    from injector_sim.storage.report_codec import STATUS_SUFFIX

    node_name, names = argv[0], [n for n in argv[1].split(',') if n]
    period_ns = round(NS_PER_S / SERVING_SETTINGS['publish_rate_hz'].default)
    batch_s = 1.0 / SERVING_SETTINGS['batch_rate_hz'].default
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)  # SIGINT: see the end
    node = rclpy.create_node(node_name)
    qos = output_qos()
    outputs = []  # per injector: [(publisher, message, kind)]
    for name in names:
        topics = []
        for topic in OUTPUT_TOPICS:
            if topic.name == SIGNALS_TOPIC:
                msg, what = JointState(name=list(SIGNAL_NAMES)), 'signals'
            elif topic.msg_type == JOINT_STATE:
                msg, what = JointState(name=[joint_name(name)]), 'joint'
            else:
                msg, what = Float64(), 'float'
            topics.append((node.create_publisher(type(msg), f'~/{name}/{topic.name}', qos),
                           msg, what))
        outputs.append(topics)
    samples = dict.fromkeys(names, 0)
    diagnostics = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, DIAGNOSTICS_QOS)
    stopping = threading.Event()

    def publish_status() -> None:
        now = node.get_clock().now().to_msg()
        diagnostics.publish(DiagnosticArray(header=Header(stamp=now), status=[DiagnosticStatus(
            name=f'{node.get_fully_qualified_name()}/{n}{STATUS_SUFFIX}', hardware_id=n,
            values=[KeyValue(key='samples', value=str(samples[n]))]) for n in names]))

    def publish_loop() -> None:
        next_ns = time.time_ns() // period_ns * period_ns
        while not stopping.wait(batch_s):
            due = range(next_ns + period_ns, time.time_ns() + 1, period_ns)
            if not due:
                continue
            next_ns = due[-1]
            for name, topics in zip(names, outputs, strict=True):
                for publisher, msg, what in topics:
                    if not publisher.get_subscription_count():
                        continue
                    for t_ns in due:
                        value = t_ns * 1e-12
                        if what == 'float':
                            msg.data = value
                        else:
                            set_stamp(msg.header.stamp, t_ns)
                            if what == 'joint':
                                msg.position, msg.velocity, msg.effort = [value], [value], [value]
                            else:
                                msg.position = [value] * len(SIGNAL_NAMES)
                        publisher.publish(msg)
                samples[name] += len(due)

    node.create_timer(1.0, publish_status)
    thread = threading.Thread(target=publish_loop, name='floor_publisher', daemon=True)
    thread.start()
    # SIGINT stops the publisher thread before the context is shut down, never during a publish
    signal.signal(signal.SIGINT, lambda *_: stopping.set())
    signal.signal(signal.SIGTERM, lambda *_: stopping.set())
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    while not stopping.is_set():
        executor.spin_once(timeout_sec=0.1)
    thread.join(timeout=5)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    if len(sys.argv) != 3:
        sys.exit('usage: python -m injector_sim.analysis.bench_rclpy_floor NODE_NAME NAME,NAME,..')
    sys.exit(floor_main(sys.argv[1:]))
