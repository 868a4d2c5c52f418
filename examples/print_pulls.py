"""Print every confirmed pull that ``detector_node`` publishes on ``detection``.

Run it beside the node graph (the demo, ``bringup``, or a vehicle):

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST python examples/print_pulls.py

``detection`` is published for every feature step; a pull is a command only once
``confirmed`` is true (the detector's n-consecutive rule). Each pull is printed
once, at the step it becomes confirmed.
"""
from __future__ import annotations

import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from hdi_detector.rosio.stamps import header_s
from hdi_detector_msgs.msg import Detection


class PullPrinter(Node):
    """Logs the first confirmed step of each pull event."""

    def __init__(self) -> None:
        super().__init__('pull_printer')
        # Best effort matches any publisher's reliability; depth 50 rides out bursts.
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.BEST_EFFORT)
        self._in_pull = False
        self.create_subscription(Detection, 'detection', self._on_detection, qos)

    def _on_detection(self, msg: Detection) -> None:
        pull = msg.confirmed and msg.interaction == Detection.PULL
        if pull and not self._in_pull:
            t_s = header_s(msg.header)
            p = dict(zip(msg.class_names, msg.probabilities))
            self.get_logger().info(
                f'confirmed pull at {t_s:.3f} s (p_pull {p.get("pull", float("nan")):.2f}, '
                f'n {msg.confirmation_steps}, model {msg.model_id})')
        self._in_pull = pull


def main() -> None:
    """Spin the printer until Ctrl-C."""
    rclpy.init()
    node = PullPrinter()
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
