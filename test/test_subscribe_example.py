"""examples/print_confirmed.py prints a confirmed pull once (not once per confirmed step)."""
from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import rclpy
from rclpy.executors import SingleThreadedExecutor

ROOT = Path(__file__).resolve().parents[1]


def test_example_prints_each_confirmed_touch_once(ros_env, rclpy_context):
    from hdi_detector_msgs.msg import Detection
    proc = subprocess.Popen([sys.executable, str(ROOT / 'examples' / 'print_confirmed.py')], env=ros_env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    node = rclpy.create_node('example_feeder', context=rclpy_context)
    pub = node.create_publisher(Detection, 'detection', 10)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 60.0
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline and proc.poll() is None:
            executor.spin_once(timeout_sec=0.05)
        assert pub.get_subscription_count() == 1, proc.stderr.read() if proc.poll() is not None else 'no subscriber'
        # none x3, pull confirmed for 3 steps, none, twist confirmed once
        steps = [(0, False)] * 3 + [(1, True)] * 3 + [(0, False)] + [(2, True)]
        for k, (cls, confirmed) in enumerate(steps):
            m = Detection(interaction=cls, interaction_name=('none', 'pull', 'twist')[cls], confirmed=confirmed,
                          class_names=['none', 'pull', 'twist'], probabilities=[0.1, 0.8, 0.1] if cls == 1 else
                          [0.1, 0.1, 0.8] if cls == 2 else [0.8, 0.1, 0.1], consecutive_steps=k, model_id='m')
            m.header.stamp.sec = k
            pub.publish(m)
            executor.spin_once(timeout_sec=0.05)
        time.sleep(1.0)
    finally:
        # The feeder must leave the graph whatever happens: a publisher left on 'detection' in this process
        # would be an untrusted publisher to every later flight's gripper (issue 20 refuses those).
        executor.shutdown()
        node.destroy_node()
        proc.send_signal(signal.SIGINT)   # the example's Ctrl-C path
        try:
            out, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
    lines = [line for line in out.splitlines() if 'confirmed' in line]
    assert lines == ['3.000 s: confirmed pull (p=0.80, 3 steps, model m)',
                     '7.000 s: confirmed twist (p=0.80, 7 steps, model m)'], (out, err)
