"""Pure logic of the bag player: a time-ordered, paced stream of a bag's raw messages.

Bags are read through the facade (:func:`hdi_detector.rosio.bag.iter_messages`). Here, where ``ros2 bag play``
is not installed, the ``bag_player`` node publishes these into the
live graph with ``/clock``; on a real install ``ros2 bag play --clock`` serves the same purpose.
"""
from __future__ import annotations

import glob
import importlib
import importlib.util
import os
import re
from collections.abc import Iterable, Iterator
from pathlib import Path

from hdi_detector.rosio.bag import BagError, BagWriter, RecordedMessage, iter_messages
from hdi_detector.rosio.stamps import header_stamp_ns

_MSG_TYPE = re.compile(r'^([a-z][a-z0-9_]*)/msg/([A-Z][A-Za-z0-9]*)$')


def message_class(msgtype: str) -> type:
    """The rclpy message class of a ROS type name like ``'sensor_msgs/msg/Imu'``.

    The name comes from a bag, i.e. from whoever wrote the file: only ``package/msg/Name`` of an installed
    ROS interface package (its rosidl type support next to it) is imported; anything else, a dotted module
    path included, is refused before any import (issue 20: the player imported whatever a bag named).
    """
    match = _MSG_TYPE.match(msgtype)
    if match is None:
        raise BagError(f'message type {msgtype!r} is not a ROS message type name (package/msg/Name)')
    pkg, name = match.groups()
    spec = importlib.util.find_spec(pkg)  # locates the package without importing (running) it
    locations = list(spec.submodule_search_locations or []) if spec is not None else []
    if not any(glob.glob(os.path.join(loc, f'{pkg}_s__rosidl_typesupport_c*')) for loc in locations):
        raise BagError(f'message type {msgtype!r}: {pkg!r} is not an installed ROS interface package')
    try:
        return getattr(importlib.import_module(f'{pkg}.msg'), name)
    except (ImportError, AttributeError) as err:
        raise BagError(f'message type {msgtype!r} is not available to rclpy: {err}') from err


class Pacer:
    """Maps bag time to wall time at a playback rate: ``due_wall_s(t_ns)`` is when to publish."""

    def __init__(self, first_stamp_ns: int, wall_start_s: float, rate: float) -> None:
        if not rate > 0.0:
            raise ValueError(f'playback rate must be > 0, got {rate}')
        self.first_stamp_ns = first_stamp_ns
        self.wall_start_s = wall_start_s
        self.rate = rate

    def due_wall_s(self, stamp_ns: int) -> float:
        """Wall time [s] at which the message recorded at ``stamp_ns`` is due."""
        return self.wall_start_s + (stamp_ns - self.first_stamp_ns) * 1e-9 / self.rate


# Lock-step replay order at equal header stamps (the offline path's, hdi_detector.pipeline.merged_order): inputs
# stamped at a boundary before the state that closes it, a mocap fix before the IMU sample of the same instant.
_TIE_RANK = {'setpoint': 0, 'motor_commands': 1, 'mocap/pose': 2, 'imu/data_raw': 3}


def lockstep_batches(messages: Iterable[RecordedMessage], step_ns: int) -> Iterator[tuple[int, list[RecordedMessage]]]:
    """``(boundary_ns, batch)`` in time order: every message stamped in (boundary - step, boundary], in the
    offline path's merge order (header stamp; ties setpoint, motor commands, mocap, IMU, then the rest; then as
    recorded). Fed batch by batch, each consumed before the next, the live nodes see exactly the order the offline
    evaluation processes, so their detections are the offline ones. Every message needs a std_msgs/Header."""
    if step_ns <= 0:
        raise ValueError(f'lock-step batch must be > 0 ns, got {step_ns}')
    keyed = []
    for i, rec in enumerate(messages):
        t = header_stamp_ns(rec.data)
        keyed.append((-(-t // step_ns) * step_ns, t, _TIE_RANK.get(rec.topic.lstrip('/'), len(_TIE_RANK)), i, rec))
    keyed.sort(key=lambda k: k[:4])
    batch: list[RecordedMessage] = []
    boundary = None
    for b, _, _, _, rec in keyed:
        if boundary is not None and b != boundary:
            yield boundary, batch
            batch = []
        boundary = b
        batch.append(rec)
    if batch:
        yield boundary, batch


def merge_bags(sources: Iterable[str | Path], target: str | Path) -> dict[str, int]:
    """Write the messages of ``sources`` into the new bag ``target`` in log-time order (raw, unchanged); the
    messages per topic."""
    import heapq

    counts: dict[str, int] = {}
    streams = [iter_messages(p) for p in sources]
    with BagWriter(target) as writer:
        for rec in heapq.merge(*streams, key=lambda r: r.stamp_ns):
            topic = '/' + rec.topic.lstrip('/')
            writer.add_topic(topic, rec.msgtype)
            writer.write(topic, rec.msgtype, rec.data, rec.stamp_ns)
            counts[topic.lstrip('/')] = counts.get(topic.lstrip('/'), 0) + 1
    return counts
