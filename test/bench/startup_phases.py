"""Run one onboard node with start-up phase marks (test/bench/bench_onboard_memory.py --phases).

    python test/bench/startup_phases.py NODE [node arguments ...]

Prints ``PHASE <what> <CLOCK_MONOTONIC s> cpu <process CPU s>`` on stderr at: the interpreter start, the node
module imported, the ROS participant created, the receive loop entered, the first message in on each
subscription and the first message out on each topic. CLOCK_MONOTONIC is the machine's, so the benchmark puts
these next to the moment it started the process and the moment its probe saw the first message: what the
node's own start-up costs, what waiting for its inputs costs, and what discovery adds.
"""
from __future__ import annotations

import importlib
import sys
import time

MARKS: dict[str, float] = {}
SILENT_TOPICS = ('/rosout', '/parameter_events')


def mark(what: str) -> None:
    """Print phase ``what`` the first time it happens."""
    if what not in MARKS:
        MARKS[what] = time.monotonic()
        print(f'PHASE {what} {MARKS[what]:.4f} cpu {time.process_time():.3f}', file=sys.stderr, flush=True)


def instrument() -> None:
    """Wrap rclpy's Node construction, publish, subscription callbacks and the receive loops with marks (the
    node classes look these up at call time, so wrapping after the node module is imported is enough)."""
    import rclpy
    import rclpy.node
    import rclpy.publisher

    import hdi_detector.nodes.sensor_loop as sensor_loop

    node_init = rclpy.node.Node.__init__

    def init(self, *args, **kwargs):
        mark('node_init_begin')
        node_init(self, *args, **kwargs)
        mark('participant_created')
    rclpy.node.Node.__init__ = init

    publish = rclpy.publisher.Publisher.publish

    def pub(self, msg):
        if self.topic_name not in SILENT_TOPICS:
            mark(f'first_publish {self.topic_name}')
        return publish(self, msg)
    rclpy.publisher.Publisher.publish = pub

    create_subscription = rclpy.node.Node.create_subscription

    def subscribe(self, msg_type, topic, callback, *args, **kwargs):
        def first(msg, _callback=callback, _topic=topic):
            mark(f'first_in {_topic}')
            return _callback(msg)
        return create_subscription(self, msg_type, topic, first, *args, **kwargs)
    rclpy.node.Node.create_subscription = subscribe

    for owner, name in ((sensor_loop, 'spin_sensor_loop'), (rclpy, 'spin')):
        def spin(*args, _orig=getattr(owner, name), **kwargs):
            mark('spin_start')
            return _orig(*args, **kwargs)
        setattr(owner, name, spin)


def main() -> int:
    mark('start')
    name = sys.argv[1]
    module = importlib.import_module(f'hdi_detector.nodes.{name}')
    mark('imported')
    instrument()
    sys.argv = [name, *sys.argv[2:]]
    return module.main()


if __name__ == '__main__':
    sys.exit(main())
