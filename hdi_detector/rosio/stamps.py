"""ROS time stamps: seconds <-> builtin_interfaces/Time <-> integer nanoseconds, the project's one set of helpers.

Plain Python (numpy only for the array form): the nodes use it without loading the bag library. The names
say the direction: ``stamp_ns(stamp_s)`` seconds to nanoseconds, ``msg_stamp_ns(msg)`` a message's header
stamp to nanoseconds.
"""
from __future__ import annotations

import struct
from typing import Any

import numpy as np

NS_PER_S = 1_000_000_000
_HEADER_STAMP = struct.Struct('<iI')   # std_msgs/Header.stamp: the first field, after the 4-byte CDR encapsulation


def stamp_ns(stamp_s: float) -> int:
    """Seconds to integer nanoseconds (the bag timestamp unit), rounded to 1 ns."""
    return int(round(stamp_s * 1e9))


def stamps_ns(stamp_s: np.ndarray) -> np.ndarray:
    """:func:`stamp_ns` of an array of seconds (int64)."""
    return np.round(np.asarray(stamp_s) * 1e9).astype(np.int64)


def ros_time(stamp_s: float) -> tuple[int, int]:
    """Split seconds into (sec, nanosec) as builtin_interfaces/Time holds them (rounded to 1 ns)."""
    return divmod(stamp_ns(stamp_s), NS_PER_S)


def set_stamp(time_msg: Any, stamp_s: float) -> None:
    """Write ``stamp_s`` seconds into a builtin_interfaces/Time message (e.g. ``msg.header.stamp``)."""
    time_msg.sec, time_msg.nanosec = ros_time(stamp_s)


def time_ns(time_msg: Any) -> int:
    """A builtin_interfaces/Time message as integer nanoseconds."""
    return time_msg.sec * NS_PER_S + time_msg.nanosec


def time_s(time_msg: Any) -> float:
    """A builtin_interfaces/Time message (a stamp, a /clock) in seconds."""
    return time_msg.sec + time_msg.nanosec * 1e-9


def header_s(header: Any) -> float:
    """A std_msgs/Header's stamp in seconds."""
    return time_s(header.stamp)


def set_time_ns(time_msg: Any, t_ns: int) -> None:
    """Write integer nanoseconds into a builtin_interfaces/Time message."""
    time_msg.sec, time_msg.nanosec = divmod(int(t_ns), NS_PER_S)


def msg_stamp_ns(msg: Any) -> int | None:
    """A message's ``header.stamp`` in nanoseconds; None for a message without a header. Raw CDR bytes (a
    subscription taken raw, whose type starts with a std_msgs/Header) give their header's stamp."""
    if isinstance(msg, (bytes, bytearray)):
        return header_stamp_ns(msg) if len(msg) >= 12 else None
    header = getattr(msg, 'header', None)
    return None if header is None else time_ns(header.stamp)


def header_stamp_ns(data: bytes) -> int:
    """The header stamp of a raw CDR message whose first field is a std_msgs/Header [ns]."""
    sec, nanosec = _HEADER_STAMP.unpack_from(data, 4)
    return sec * NS_PER_S + nanosec
