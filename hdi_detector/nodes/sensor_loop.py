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
from dataclasses import dataclass
from typing import Any

import rclpy
from rclpy.node import Node
from rclpy.subscription import Subscription

from hdi_detector.nodes.lockstep import take_hook
from hdi_detector.nodes.parameters import param

SERVICE_PERIOD_S = 0.05        # executor turns for the parameter services
WAIT_TIMEOUT_NS = 20_000_000   # the loop re-checks shutdown at least this often
IO_LOOPS = ('waitset', 'executor')


@dataclass(frozen=True)
class IoLoopParams:
    """``io_loop`` (read-only) of the nodes on the sensor-to-detection path; check it with :func:`check_io_loop`."""

    io_loop: str = param('waitset', "How stream messages are received: 'waitset' (a wait set on the stream "
                         "subscriptions, drained per wake-up; the executor serves parameters every 50 ms) or "
                         "'executor' (rclpy.spin: one callback per executor turn, several times the CPU per message)",
                         read_only=True)


def check_io_loop(p: IoLoopParams) -> str:
    """The declared ``io_loop``; ValueError unless it is 'waitset' or 'executor'."""
    if p.io_loop not in IO_LOOPS:
        raise ValueError(f"io_loop must be 'waitset' or 'executor', got {p.io_loop!r}")
    return p.io_loop


def take(sub: Subscription) -> Any | None:
    """The next queued message of ``sub``, or None (what the executor does before calling back)."""
    with sub.handle:
        got = sub.handle.take_message(sub.msg_type, sub.raw)
    if got is None:
        return None
    hook = take_hook(sub)
    if hook is not None:
        hook(got[0])   # lock-step: what this node has consumed
    return got[0]


def drain(sub: Subscription, limit: int) -> int:
    """Call ``sub``'s callback on up to ``limit`` queued messages; returns how many there were."""
    callback = getattr(sub.callback, '__wrapped__', sub.callback)   # take() has recorded it already
    n = 0
    while n < limit:
        msg = take(sub)
        if msg is None:
            break
        callback(msg)
        n += 1
    return n


def spin_sensor_loop(node: Node, subscriptions: Sequence[Subscription], drain_ready: Callable[[], None],
                     service_period_s: float = SERVICE_PERIOD_S, after_drain: Callable[[], None] | None = None) -> None:
    """Serve ``node`` until its context shuts down: wait on ``subscriptions`` only, call ``drain_ready()``
    (which takes and handles what has arrived, in the order the node needs), then ``after_drain()`` (the
    lock-step ack), and give the executor one turn every ``service_period_s``. Exceptions raised by the node's
    handlers propagate, as out of rclpy.spin; a shutdown (Ctrl-C, SIGTERM) between two turns ends the loop
    quietly (the wait set cannot be used once the context is shut down: RCLError 'failed to initialize wait set')."""
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

    context = node.context
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    wait_set = _rclpy.WaitSet(len(subscriptions), 0, 0, 0, 0, 0, context.handle)
    next_service = 0.0
    try:
        while context.ok():
            try:
                wait_set.clear_entities()
                for sub in subscriptions:
                    wait_set.add_subscription(sub.handle)
                wait_set.wait(WAIT_TIMEOUT_NS)  # returns on data or after the timeout (shutdown checks)
            except Exception:
                if context.ok():
                    raise
                break   # shut down while waiting: nothing more will arrive
            try:
                drain_ready()
                if after_drain is not None:
                    after_drain()
            except Exception:
                if context.ok():
                    raise
                break   # shut down while taking or publishing
            now = time.monotonic()
            if now >= next_service:
                next_service = now + service_period_s
                try:
                    executor.spin_once(timeout_sec=0.0)
                except ExternalShutdownException:
                    break
                if after_drain is not None:
                    after_drain()
    finally:
        executor.remove_node(node)
        executor.shutdown()


def spin_node(node: Node) -> None:
    """Serve ``node`` with the loop its ``io_loop`` parameter names: the wait-set loop over its
    ``stream_subscriptions``, drained by its ``drain()``, or plain ``rclpy.spin``; a lock-step participant
    (``node.lockstep_participant``, set by node_main) acks after each drain."""
    participant = getattr(node, 'lockstep_participant', None)
    acking = participant is not None and participant.enabled
    if node.io_loop == 'waitset':
        spin_sensor_loop(node, node.stream_subscriptions, node.drain,
                         after_drain=participant.flush if acking else None)
    elif acking:
        from hdi_detector.nodes.lockstep import spin_acking
        spin_acking(node, participant)
    else:
        rclpy.spin(node)
