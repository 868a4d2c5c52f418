"""What the release-path nodes share to guard their inputs and configuration (issue 20).

* :class:`NodeClock`: the node's own clock for stamp checks, kept current under the wait-set receive loop.
* :class:`StampGuardParams` / :func:`stamp_guard`: the two stamp-limit parameters and their guard.
* :class:`ParameterLockParams` / :func:`lock_parameters`: ``parameters_locked``, refusing every parameter change
  at run time.

(The parameter groups are mixed into each node's parameter dataclass: :mod:`hdi_detector.nodes.parameters`.)

NodeClock:

Under ``use_sim_time`` rclpy's TimeSource sets the node's ROS time from a ``/clock`` subscription that the
executor serves. The wait-set loop (``hdi_detector.nodes.sensor_loop``) gives the executor one callback
every 50 ms, so the node clock could lag the stream by that much and more after a stall, and fresh samples
would look stamped in the future. :meth:`NodeClock.refresh` takes the newest queued ``/clock`` message
itself (the TimeSource's own callback sets the time) before a batch is judged.
"""
from __future__ import annotations

from dataclasses import dataclass

from rclpy.node import Node

from hdi_detector.input_checks import (DEFAULT_MAX_AGE_S, DEFAULT_MAX_FUTURE_S, FUTURE, CheckedInput, StampGuard,
                                       stamp_descriptions)
from hdi_detector.nodes.parameters import param

_STAMP_TEXT = stamp_descriptions()


class NodeClock:
    """``now_s`` of the node's clock, refreshed from a queued ``/clock`` first (sim time)."""

    def __init__(self, node: Node) -> None:
        self._node = node
        self._clock = node.get_clock()
        self._sub = None
        self._lookups = 0
        self.now_s = self.refresh()

    def _clock_sub(self):
        # The TimeSource creates the subscription when use_sim_time is (or becomes) true: looked up again now
        # and then while it does not exist.
        if self._sub is None and self._lookups % 1000 == 0:
            self._sub = next((s for s in self._node.subscriptions if s.topic_name == '/clock'), None)
        self._lookups += 1
        return self._sub

    def refresh(self) -> float:
        """Apply the newest queued /clock message (if any) and return the node time [s] (also ``now_s``)."""
        sub = self._clock_sub()
        if sub is not None and self._node.context.ok():
            try:
                with sub.handle:
                    got = sub.handle.take_message(sub.msg_type, sub.raw)
            except Exception:  # noqa: BLE001 - the subscription went away (shutdown, use_sim_time switched off)
                self._sub, self._lookups, got = None, 1, None
            if got is not None:
                sub.callback(got[0])
        self.now_s = self._clock.now().nanoseconds * 1e-9
        return self.now_s


    def accept(self, check: CheckedInput, stamp_s: float) -> bool:
        """``check.stamp_ok`` against this clock; a stamp that looks future is judged again after one
        refresh (a long drain can outlast the clock reading taken at its start), so only a stamp ahead of
        the newest /clock counts as future."""
        reason = check.guard.check(stamp_s, self.now_s)
        if reason == FUTURE:
            self.refresh()
            reason = check.guard.check(stamp_s, self.now_s)
        return check.reject(reason) if reason else True


@dataclass(frozen=True)
class StampGuardParams:
    """The two stamp limits (read-only) of the nodes that judge input stamps against their own clock."""

    max_future_stamp_s: float = param(DEFAULT_MAX_FUTURE_S, _STAMP_TEXT['max_future_stamp_s'], (1e-3, 10.0),
                                      read_only=True)
    max_stamp_age_s: float = param(DEFAULT_MAX_AGE_S, _STAMP_TEXT['max_stamp_age_s'], (1e-3, 60.0), read_only=True)


def stamp_guard(p: StampGuardParams) -> StampGuard:
    """The guard of the declared stamp limits."""
    return StampGuard(p.max_future_stamp_s, p.max_stamp_age_s)


LOCKED_REASON = 'parameters are locked (parameter parameters_locked is true; restart the node to change them)'


@dataclass(frozen=True)
class ParameterLockParams:
    """``parameters_locked``: see :func:`lock_parameters`."""

    parameters_locked: bool = param(False, 'refuse every parameter change at run time (true on the vehicle '
                                    'configs; doc/security.md)', read_only=True)


def lock_parameters(node: Node, locked: bool) -> bool:
    """When ``locked`` (the declared ``parameters_locked``), refuse every later parameter change (``ros2 param
    set``, another node's SetParameters): on a shared DDS domain anyone can call a node's parameter services
    (issue 20: confirmation_steps=100000, normalisation_g=1000, beta=5 were all accepted). Call it once the node
    has declared all its parameters; returns ``locked``."""
    from rcl_interfaces.msg import SetParametersResult

    if locked:
        def refuse(params) -> SetParametersResult:
            # A declaration the node makes itself after this (node_main's 'lockstep') passes through here too;
            # nobody else can add a parameter (undeclared parameters are not allowed), so only changes are refused.
            if not any(node.has_parameter(p.name) for p in params):
                return SetParametersResult(successful=True)
            node.get_logger().warning(f'refused a change of {[p.name for p in params]}: parameters are locked')
            return SetParametersResult(successful=False, reason=LOCKED_REASON)
        node.add_on_set_parameters_callback(refuse)
    return bool(locked)
