"""A lean receive loop for the nodes on the sensor-to-detection path (estimator, feature, detector nodes).

rclpy's SingleThreadedExecutor rebuilds its wait set over every entity of the node (parameter services,
timers, guard conditions, all subscriptions) on each turn and dispatches one callback per turn; at the
kHz message rates of the detection chain that costs about as much CPU as the nodes' own work per message,
and on a two-core computer CPU time is latency. ``spin_sensor_loop`` waits on the few stream subscriptions
only, lets the node drain everything that has arrived, and gives the executor one turn every
``service_period_s`` for the rest (parameter services, anything else). It uses rclpy's implementation-level
WaitSet, the one rclpy's own ``wait_for_message`` uses. Single-threaded: the executor's turns and this
loop never run concurrently, so callbacks need no locks.

``test/bench/bench_estimation.py`` compares the estimator node under both loops.
"""
from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.node import Node
from rclpy.subscription import Subscription

SERVICE_PERIOD_S = 0.05        # executor turns for the parameter services
WAIT_TIMEOUT_NS = 20_000_000   # the loop re-checks shutdown at least this often
IO_LOOPS = ('waitset', 'executor')


def declare_io_loop(node: Node) -> str:
    """Declare the read-only ``io_loop`` parameter ('waitset', the default, or 'executor') and return it."""
    value = str(node.declare_parameter('io_loop', 'waitset', ParameterDescriptor(
        type=ParameterType.PARAMETER_STRING, read_only=True,
        description=("How stream messages are received: 'waitset' (a wait set on the stream subscriptions, "
                     "drained per wake-up; the executor serves parameters every 50 ms) or 'executor' "
                     "(rclpy.spin: one callback per executor turn, several times the CPU per message)"))).value)
    if value not in IO_LOOPS:
        raise ValueError(f"io_loop must be 'waitset' or 'executor', got {value!r}")
    return value


def take(sub: Subscription) -> Any | None:
    """The next queued message of ``sub``, or None (what the executor does before calling back)."""
    with sub.handle:
        got = sub.handle.take_message(sub.msg_type, sub.raw)
    return None if got is None else got[0]


def drain(sub: Subscription, limit: int) -> int:
    """Call ``sub``'s callback on up to ``limit`` queued messages; returns how many there were."""
    n = 0
    while n < limit:
        msg = take(sub)
        if msg is None:
            break
        sub.callback(msg)
        n += 1
    return n


def spin_sensor_loop(node: Node, subscriptions: Sequence[Subscription], drain_ready: Callable[[], None],
                     service_period_s: float = SERVICE_PERIOD_S) -> None:
    """Serve ``node`` until its context shuts down: wait on ``subscriptions`` only, call ``drain_ready()``
    (which takes and handles what has arrived, in the order the node needs), and give the executor one turn
    every ``service_period_s``. Exceptions raised by the node's handlers propagate, as out of rclpy.spin."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

    context = node.context
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    wait_set = _rclpy.WaitSet(len(subscriptions), 0, 0, 0, 0, 0, context.handle)
    next_service = 0.0
    try:
        while context.ok():
            wait_set.clear_entities()
            for sub in subscriptions:
                wait_set.add_subscription(sub.handle)
            wait_set.wait(WAIT_TIMEOUT_NS)  # returns on data or after the timeout (shutdown checks)
            drain_ready()
            now = time.monotonic()
            if now >= next_service:
                next_service = now + service_period_s
                executor.spin_once(timeout_sec=0.0)
    finally:
        executor.remove_node(node)
        executor.shutdown()


def spin_node(node: Node) -> None:
    """Serve ``node`` with the loop its ``io_loop`` parameter names: the wait-set loop over its
    ``stream_subscriptions``, drained by its ``drain()``, or plain ``rclpy.spin``."""
    if node.io_loop == 'waitset':
        spin_sensor_loop(node, node.stream_subscriptions, node.drain)
    else:
        rclpy.spin(node)
