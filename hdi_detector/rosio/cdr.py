"""The one CDR layout engine: byte offsets of a fixed-layout message's fields, to decode and to encode.

:func:`layout` walks a message type's field definitions over one serialised sample (CDR little endian,
XCDR1 as rmw_fastrtps and rosbags write it) and gives every leaf field its byte offset. The same leaves
serve three users:

- decoding (bag replay): :func:`decode_columns` / :func:`decode_rows` turn a whole topic into numpy arrays
  at once. Bag replay reads tens of thousands of IMU messages per flight minute; deserialising each one
  in Python dominated the offline evaluation. Messages of one topic whose layout has no sequences and
  whose strings have the same length in every message share one byte layout, so each numeric field is a
  strided view of the stacked raw bytes; messages whose strings differ in length are decoded in groups,
  one layout each. They return None when that does not hold (the caller then deserialises message by
  message), so they never give a wrong answer;
- encoding many messages (the simulator's bag writer): :class:`CdrTemplate` ``encode`` writes columns of
  numbers into copies of one serialised template message;
- encoding one message per sample (the MAVLink bridge's high-rate topics): :class:`CdrTemplate` ``fill``
  writes a stamp and a few numbers into the template with ``struct.pack_into`` (rclpy publishes bytes
  for 27 us where a sensor_msgs/Imu message object costs 60 to 180 us).

Field definitions come in rosbags' form (``{msgtype: (constants, [(name, (node, detail)), ...])}``, from a
typestore or an MCAP schema) or from rclpy message classes (:func:`fielddefs_from_rclpy`), so onboard
nodes use the engine without loading the bag library.
"""
from __future__ import annotations

import importlib
import struct
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from hdi_detector.rosio.stamps import NS_PER_S

_PRIMITIVES = {
    'bool': '?', 'byte': 'u1', 'char': 'u1', 'uint8': 'u1', 'int8': 'i1', 'uint16': '<u2', 'int16': '<i2',
    'uint32': '<u4', 'int32': '<i4', 'uint64': '<u8', 'int64': '<i8', 'float32': '<f4', 'float64': '<f8',
}
_TIME_TYPES = ('builtin_interfaces/msg/Time', 'builtin_interfaces/msg/Duration')
_CDR_LE_HEADER = b'\x00\x01\x00\x00'
_LE_HEADER = np.frombuffer(_CDR_LE_HEADER, dtype=np.uint8)
NODE_BASE, NODE_NAME, NODE_ARRAY, NODE_SEQUENCE = 1, 2, 3, 4


class CdrLayoutError(ValueError):
    """The message has no fixed layout this engine handles (a sequence, big endian, a missing field)."""


def _align(offset: int, size: int) -> int:
    return (offset + size - 1) // size * size


def layout(fielddefs: dict, msgtype: str, sample: bytes) -> list[tuple]:
    """Leaves of ``msgtype`` with their byte offsets in ``sample`` (CDR little endian, after the header).

    Each leaf is ``('num', name, offset, dtype, count)``, ``('time', name, offset)`` or
    ``('str', name, offset, nbytes)``, in serialisation order. Raises CdrLayoutError for sequences or
    big-endian data.
    """
    if sample[:4] != _CDR_LE_HEADER:
        raise CdrLayoutError('not little-endian plain CDR')
    body = memoryview(sample)[4:]
    leaves: list[tuple] = []

    def walk(mtype: str, prefix: str, offset: int) -> int:
        if mtype in _TIME_TYPES:
            offset = _align(offset, 4)
            leaves.append(('time', prefix, offset))
            return offset + 8
        for name, (node, detail) in fielddefs[mtype][1]:
            full = f'{prefix}.{name}' if prefix else name
            node = int(node)
            if node == NODE_NAME:
                offset = walk(detail, full, offset)
            elif node == NODE_BASE:
                typ = detail[0]
                if typ == 'string':
                    offset = _align(offset, 4)
                    (n,) = struct.unpack_from('<I', body, offset)
                    leaves.append(('str', full, offset + 4, n))
                    offset += 4 + n
                elif typ in _PRIMITIVES:
                    size = np.dtype(_PRIMITIVES[typ]).itemsize
                    offset = _align(offset, size)
                    leaves.append(('num', full, offset, _PRIMITIVES[typ], 0))
                    offset += size
                else:
                    raise CdrLayoutError(typ)
            elif node == NODE_ARRAY:
                (elem_node, elem_detail), count = detail
                if int(elem_node) != NODE_BASE or elem_detail[0] not in _PRIMITIVES:
                    raise CdrLayoutError('array of non-primitives')
                dt = _PRIMITIVES[elem_detail[0]]
                size = np.dtype(dt).itemsize
                offset = _align(offset, size)
                leaves.append(('num', full, offset, dt, count))
                offset += size * count
            else:
                raise CdrLayoutError('sequence')
        return offset

    end = walk(msgtype, '', 0)
    if end > len(body):
        raise CdrLayoutError('layout longer than the message')
    return leaves


def decode_columns(fielddefs: dict, msgtype: str, raw: list[bytes], mixed_layouts: bool = False,
                   only: Callable[[str], bool] | None = None) -> dict[str, np.ndarray] | None:
    """Decode a topic's raw CDR messages into flattened columns, or None if they do not share a layout.

    Column names, dtypes and shapes equal those of message-by-message flattening: scalars as
    float64 / int64 / bool, fixed arrays in their element dtype, Time fields as float seconds,
    strings as object arrays of str. ``mixed_layouts``: messages whose strings differ in length are
    decoded in groups of one layout each (instead of None). ``only``: decode just the columns whose
    flattened name it accepts.
    """
    if not raw:
        return None
    lengths = np.fromiter(map(len, raw), dtype=np.int64, count=len(raw))
    if np.all(lengths == lengths[0]):
        return decode_rows(fielddefs, msgtype, np.frombuffer(b''.join(raw), dtype=np.uint8).reshape(len(raw), -1),
                           mixed_layouts, only)
    if not mixed_layouts:
        return None
    cols: dict[str, Any] | None = None
    for length in np.unique(lengths).tolist():  # one fixed layout per message length (strings differ)
        idx = np.flatnonzero(lengths == length)
        rows = np.frombuffer(b''.join([raw[i] for i in idx.tolist()]), dtype=np.uint8).reshape(len(idx), -1)
        part = decode_rows(fielddefs, msgtype, rows, True, only)
        if part is None:
            return None
        cols = _scatter(cols, part, idx, len(raw))
        if cols is None:
            return None
    return cols


def decode_rows(fielddefs: dict, msgtype: str, rows: np.ndarray, mixed_layouts: bool = False,
                only: Callable[[str], bool] | None = None) -> dict[str, np.ndarray] | None:
    """``decode_columns`` of messages given as an (n, length) uint8 matrix (all of one length).

    With ``mixed_layouts``, messages whose strings differ in length (the same total length, thanks to
    alignment padding) are decoded in groups of one layout each; else they give None.
    """
    n = len(rows)
    if n == 0 or rows.ndim != 2 or rows.shape[1] < 4 or np.any(rows[:, :4] != _LE_HEADER):
        return None
    todo = np.arange(n)
    cols: dict[str, Any] | None = None
    while len(todo):
        try:
            leaves = layout(fielddefs, msgtype, rows[todo[0]].tobytes())
        except (CdrLayoutError, struct.error, KeyError):
            return None
        same = np.ones(len(todo), dtype=bool)
        for leaf in leaves:  # a message has this layout iff its string lengths are the layout's
            if leaf[0] == 'str':
                offset = 4 + leaf[2]
                field_len = np.ascontiguousarray(rows[todo, offset - 4:offset]).view('<u4')[:, 0]
                same &= field_len == leaf[3]
        idx = todo[same]
        if len(idx) < n and not mixed_layouts:
            return None
        wanted = leaves if only is None else [leaf for leaf in leaves if only(leaf[1])]
        part = _decode_layout(wanted, rows if len(idx) == n else rows[idx])
        if len(idx) == n:
            return part
        cols = _scatter(cols, part, idx, n)
        if cols is None:
            return None
        todo = todo[~same]
    return cols


def _scatter(cols: dict[str, Any] | None, part: dict[str, np.ndarray], idx: np.ndarray,
             n: int) -> dict[str, Any] | None:
    """Place ``part`` (rows ``idx`` of n) into ``cols``; None when the parts disagree in columns or dtypes."""
    if cols is None:
        cols = {name: np.empty((n,) + col.shape[1:], dtype=col.dtype) for name, col in part.items()}
    elif sorted(cols) != sorted(part) or any(cols[k].dtype != v.dtype or cols[k].shape[1:] != v.shape[1:]
                                             for k, v in part.items()):
        return None
    for name, col in part.items():
        cols[name][idx] = col
    return cols


def _decode_layout(leaves: list[tuple], rows: np.ndarray) -> dict[str, np.ndarray]:
    """Columns of messages (n, length) uint8 that all share the layout ``leaves``."""
    n = len(rows)
    rows = rows[:, 4:]  # the CDR header
    cols: dict[str, Any] = {}
    for leaf in leaves:
        kind, name, offset = leaf[0], leaf[1], leaf[2]
        if kind == 'time':
            block = np.ascontiguousarray(rows[:, offset:offset + 8])
            sec = block[:, :4].copy().view('<i4')[:, 0].astype(np.float64)
            nsec = block[:, 4:].copy().view('<u4')[:, 0].astype(np.float64)
            cols[name] = sec + nsec * 1e-9
        elif kind == 'str':
            nbytes = leaf[3]
            block = rows[:, offset:offset + nbytes - 1]  # drop the terminating NUL
            arr = np.empty(n, dtype=object)
            if np.all(block == block[0]):
                arr[:] = [bytes(block[0]).decode()] * n
            else:  # a few distinct strings (names, frame ids): decode each once
                distinct, inverse = np.unique(block, axis=0, return_inverse=True)
                arr[:] = np.array([bytes(b).decode() for b in distinct], dtype=object)[inverse.reshape(-1)]
            cols[name] = arr
        else:
            dt, count = np.dtype(leaf[3]), leaf[4]
            width = max(count, 1)
            block = np.ascontiguousarray(rows[:, offset:offset + dt.itemsize * width]).view(dt)
            if count == 0:
                col = block[:, 0]
                if dt.kind == 'f':
                    col = col.astype(np.float64)
                elif dt.kind in 'iu':
                    col = col.astype(np.int64)
                cols[name] = col
            else:
                cols[name] = block.astype(dt.newbyteorder('='))
    return cols


# ----------------------------------------------------------------------------------------------- encoding
_STRUCT_CODES = {'?': '?', 'u1': 'B', 'i1': 'b', '<u2': 'H', '<i2': 'h', '<u4': 'I', '<i4': 'i', '<u8': 'Q',
                 '<i8': 'q', '<f4': 'f', '<f8': 'd'}


class CdrTemplate:
    """A serialised message whose numeric fields are rewritten: many messages at once, or one per sample.

    ``sample`` is one serialised message of ``msgtype`` holding everything that stays the same (frame ids,
    covariances, strings: they fix the layout). Field names are :func:`layout`'s flattened leaf names
    (``'header.stamp'``, ``'angular_velocity.x'``, ``'commands'``); a message-valued name
    (``'angular_velocity'``) stands for its leaves in order when they lie back to back. ``fill_fields``
    are the groups :meth:`fill` writes after the ``'header.stamp'``.
    """

    def __init__(self, fielddefs: dict, msgtype: str, sample: bytes, fill_fields: Sequence[str] = ()) -> None:
        self.msgtype = msgtype
        self.leaves = {leaf[1]: leaf for leaf in layout(fielddefs, msgtype, sample)}
        self.template = np.frombuffer(bytes(sample), dtype=np.uint8)
        self._buf = bytearray(sample)
        self._groups = [self._packer(name) for name in fill_fields]
        self._stamp = self._packer('header.stamp') if 'header.stamp' in self.leaves else None

    def _packer(self, name: str) -> tuple[int, struct.Struct]:
        """(offset in the message, packer) of a leaf, or of a message's leaves lying back to back."""
        leaves = [self.leaves[name]] if name in self.leaves else [
            leaf for full, leaf in self.leaves.items() if full.startswith(name + '.')]
        if not leaves:
            raise CdrLayoutError(f'{self.msgtype} has no field {name!r}')
        fmt, start = '', leaves[0][2]
        end = start
        for leaf in leaves:
            if leaf[0] == 'str':
                raise CdrLayoutError(f'{self.msgtype}.{leaf[1]}: a string fixes the layout; it is set in the sample')
            if leaf[2] != end:
                raise CdrLayoutError(f'{self.msgtype}.{name}: fields not back to back (padding at {end})')
            if leaf[0] == 'time':
                fmt, end = fmt + 'iI', end + 8
            else:
                count = max(leaf[4], 1)
                fmt, end = fmt + _STRUCT_CODES[leaf[3]] * count, end + np.dtype(leaf[3]).itemsize * count
        return 4 + start, struct.Struct('<' + fmt)   # 4: the CDR encapsulation header

    def fill(self, stamp_ns: int, *groups: Sequence[float]) -> bytes:
        """The message with ``header.stamp`` = ``stamp_ns`` and ``fill_fields`` = ``groups`` (one sequence each)."""
        buf = self._buf
        offset, packer = self._stamp
        packer.pack_into(buf, offset, *divmod(int(stamp_ns), NS_PER_S))
        for (offset, packer), values in zip(self._groups, groups, strict=True):
            packer.pack_into(buf, offset, *values)
        return bytes(buf)

    def encode(self, columns: Mapping[str, Any]) -> list[bytes]:
        """One message per row: each column (a leaf name: values, first axis the message) written into a copy.

        Time fields take integer nanoseconds; fixed arrays take (n, count) values; the rest stays the sample's.
        """
        n = len(next(iter(columns.values())))
        buf = np.tile(self.template, (n, 1))
        for name, values in columns.items():
            leaf = self.leaves.get(name)
            if leaf is None or leaf[0] == 'str':
                raise CdrLayoutError(f'{self.msgtype} has no numeric field {name!r}')
            at = 4 + leaf[2]
            if leaf[0] == 'time':
                ns = np.asarray(values, dtype=np.int64)
                parts = [((ns // NS_PER_S).astype('<i4')), ((ns % NS_PER_S).astype('<u4'))]
            else:
                parts = [np.asarray(values).astype(leaf[3])]
            for col in parts:
                col = np.ascontiguousarray(col)
                width = col.itemsize * max(col.size // n, 1) if n else 0
                buf[:, at:at + width] = col.view(np.uint8).reshape(n, width)
                at += width
        width = buf.shape[1]
        flat = buf.tobytes()
        return [flat[i:i + width] for i in range(0, n * width, width)]


def serialize_fixed(fielddefs: dict, msgtype: str, values: Mapping[str, Any] | None = None) -> bytes:
    """Serialise a message without sequences (CDR little endian) from leaf values; the rest zero or ''.

    ``values`` maps :func:`layout`'s leaf names to numbers, fixed arrays, strings or (Time fields) integer
    nanoseconds. The bytes equal rosbags' serialisation of the same message (tested; rclpy's differ only in
    the padding bytes, which it leaves unset).
    """
    values = dict(values or {})
    out = bytearray(_CDR_LE_HEADER)

    def pad(size: int) -> None:
        out.extend(bytes(_align(len(out) - 4, size) - (len(out) - 4)))

    def walk(mtype: str, prefix: str) -> None:
        if mtype in _TIME_TYPES:
            pad(4)
            out.extend(struct.pack('<iI', *divmod(int(values.pop(prefix, 0)), NS_PER_S)))
            return
        for name, (node, detail) in fielddefs[mtype][1]:
            full = f'{prefix}.{name}' if prefix else name
            node = int(node)
            if node == NODE_NAME:
                walk(detail, full)
            elif node == NODE_BASE and detail[0] == 'string':
                text = str(values.pop(full, '')).encode() + b'\x00'
                pad(4)
                out.extend(struct.pack('<I', len(text)) + text)
            elif node == NODE_BASE and detail[0] in _PRIMITIVES:
                dt = np.dtype(_PRIMITIVES[detail[0]])
                pad(dt.itemsize)
                out.extend(np.asarray(values.pop(full, 0), dtype=dt).tobytes())
            elif node == NODE_ARRAY and int(detail[0][0]) == NODE_BASE and detail[0][1][0] in _PRIMITIVES:
                dt = np.dtype(_PRIMITIVES[detail[0][1][0]])
                pad(dt.itemsize)
                arr = np.broadcast_to(np.asarray(values.pop(full, 0), dtype=dt), (detail[1],))
                out.extend(arr.tobytes())
            else:
                raise CdrLayoutError(f'{mtype}.{name}: no fixed layout')

    walk(msgtype, '')
    if values:
        raise CdrLayoutError(f'{msgtype} has no fields {sorted(values)}')
    return bytes(out)


# rclpy's names of the primitive types (``get_fields_and_field_types``) in rosbags' (and the .msg files') spelling.
_RCLPY_PRIMITIVES = {'boolean': 'bool', 'octet': 'byte', 'float': 'float32', 'double': 'float64', 'string': 'string',
                     **{t: t for t in ('char', 'uint8', 'int8', 'uint16', 'int16', 'uint32', 'int32', 'uint64',
                                       'int64')}}


def _rosbags_name(rclpy_type: str) -> str:
    pkg, name = rclpy_type.split('/')
    return f'{pkg}/msg/{name}'


def fielddefs_from_rclpy(msg_class: type) -> dict:
    """Field definitions in rosbags' form of an rclpy message class and the types it nests (no bag library)."""
    defs: dict = {}

    def node(field_type: str) -> tuple:
        base, _, count = field_type.partition('[')
        if field_type.startswith('sequence<') or (count and not count[:-1].isdigit()):
            return (NODE_SEQUENCE, None)   # layout() refuses these: no fixed layout
        if count:
            return (NODE_ARRAY, (node(base), int(count[:-1])))
        if base in _RCLPY_PRIMITIVES:
            return (NODE_BASE, (_RCLPY_PRIMITIVES[base], 0))
        pkg, name = base.split('/')
        add(getattr(importlib.import_module(f'{pkg}.msg'), name))
        return (NODE_NAME, _rosbags_name(base))

    def add(cls: type) -> str:
        name = f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"
        if name not in defs:
            defs[name] = ([], [])   # placed first: a type nested twice is walked once
            defs[name][1].extend((f, node(t)) for f, t in cls.get_fields_and_field_types().items())
        return name

    add(msg_class)
    return defs


def rclpy_msgtype(msg_class: type) -> str:
    """The ROS type name (``'sensor_msgs/msg/Imu'``) of an rclpy message class."""
    return f"{msg_class.__module__.split('.')[0]}/msg/{msg_class.__name__}"
