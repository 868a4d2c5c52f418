"""Print every confirmed touch the detector reports: the smallest node that uses hdi_detector's output.

    python3 examples/print_confirmed.py            # beside a running detector_node (or a replayed bag)
"""
import rclpy
from rclpy.node import Node

from hdi_detector_msgs.msg import Detection


class PrintConfirmed(Node):
    """Subscribes to detection (reliable, the detector's QoS) and prints each newly confirmed interaction."""

    def __init__(self) -> None:
        super().__init__('print_confirmed')
        self._last = Detection.NONE
        self.create_subscription(Detection, 'detection', self.on_detection, 10)

    def on_detection(self, msg: Detection) -> None:
        current = msg.interaction if msg.confirmed else Detection.NONE
        if current != Detection.NONE and current != self._last:
            t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            p = msg.probabilities[msg.class_names.index(msg.interaction_name)]
            print(f'{t:.3f} s: confirmed {msg.interaction_name} (p={p:.2f}, {msg.consecutive_steps} steps, '
                  f'model {msg.model_id})', flush=True)
        self._last = current


def main() -> None:
    rclpy.init()
    node = PrintConfirmed()
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
