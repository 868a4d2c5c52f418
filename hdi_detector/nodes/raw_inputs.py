"""Read the few numbers a node needs straight from a message's CDR bytes, without building the message object.

The feature node takes four streams at up to the IMU rate. rclpy's conversion of a received message into its
Python object dominates the cost of each one (measured here, a loaded 2-core machine: nav_msgs/Odometry 190 us,
with its two 36-element covariances; geometry_msgs/Vector3Stamped 70 us), so a feature node fed 2x or 5x its
nominal rate spent its CPU building objects whose covariances it never reads, fell behind and lost whole
stretches of input (issue 20 item 5). Taken raw (``create_subscription(..., raw=True)``), the same message costs
the take plus one ``struct.unpack_from`` per field (under a microsecond).

Offsets come from ``hdi_detector.rosio.cdr.layout`` (the project's one CDR layout engine) over the first message
of each layout: these types have no sequences, so messages whose strings have the same lengths share one
layout, and the layout is cached by the message length and its frame_id length. A message that is not plain
little-endian CDR of the type, or whose layout cannot be derived, gives None (the caller counts it).
"""
from __future__ import annotations

import struct
from collections.abc import Sequence

from hdi_detector.rosio.cdr import CdrLayoutError, fielddefs_from_rclpy, layout, rclpy_msgtype

_CDR_LE = b'\x00\x01\x00\x00'
_STAMP = struct.Struct('<iI')
_CODES = {'<f8': 'd', '<f4': 'f'}
MAX_LAYOUTS = 8
"""Layouts kept per reader: one per distinct frame_id length in practice; a publisher cycling through string
lengths only costs the layout being derived again, never unbounded memory."""


class RawReader:
    """The header stamp and chosen numeric fields of one fixed-layout message type, from its CDR bytes."""

    def __init__(self, msg_class: type, fields: Sequence[str]) -> None:
        """``fields``: leaf names as ``rosio.cdr.layout`` gives them (``'pose.pose.position.x'``, ``'commands'``);
        each float64 / float32 scalar or fixed array is read in order into one flat tuple."""
        self._defs = fielddefs_from_rclpy(msg_class)
        self._type = rclpy_msgtype(msg_class)
        self._fields = tuple(fields)
        self._layouts: dict[tuple[int, bytes], tuple[struct.Struct, tuple[int, ...]] | None] = {}

    def _layout(self, data: bytes) -> tuple[struct.Struct, tuple[int, ...]] | None:
        try:
            leaves = {leaf[1]: leaf for leaf in layout(self._defs, self._type, data) if leaf[0] == 'num'}
            parts = [leaves[name] for name in self._fields]
        except (CdrLayoutError, KeyError, struct.error):
            return None
        if any(p[3] not in _CODES for p in parts):
            return None
        # One Struct over the span of the fields, with pad bytes ('x') between them: a single unpack per message.
        fmt, pos = '<', parts[0][2]
        start = pos
        for _, _, off, dtype, count in parts:
            if off < pos:
                return None   # fields must be named in serialisation order
            fmt += f'{off - pos}x' if off > pos else ''
            n = max(count, 1)
            fmt += f'{n}{_CODES[dtype]}'
            pos = off + n * struct.calcsize('<' + _CODES[dtype])
        return struct.Struct(fmt), (start + 4,)

    def read(self, data: bytes) -> tuple[float, tuple[float, ...]] | None:
        """``(stamp_s, values)`` of one serialised message (the stamp as ``rosio.stamps.header_s`` gives it), or
        None when it cannot be read as this type."""
        if len(data) < 16 or data[:4] != _CDR_LE:
            return None
        key = (len(data), bytes(data[12:16]))   # the length and the frame_id's length fix every offset
        got = self._layouts.get(key, False)
        if got is False:
            if len(self._layouts) >= MAX_LAYOUTS:
                self._layouts.clear()
            got = self._layouts[key] = self._layout(data)
        if got is None:
            return None
        unpack, (offset,) = got
        sec, nanosec = _STAMP.unpack_from(data, 4)
        return sec + nanosec * 1e-9, unpack.unpack_from(data, offset)
