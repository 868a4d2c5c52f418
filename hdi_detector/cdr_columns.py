"""Columnar decoding of fixed-layout CDR messages: a whole topic into numpy arrays at once.

Bag replay reads tens of thousands of IMU messages per flight minute; deserialising each one in
Python dominated the offline evaluation. Messages of one topic whose layout has no sequences and
whose strings have the same length in every message share one byte layout, so each numeric field
is a strided view of the stacked raw bytes; messages whose strings differ in length are decoded in
groups, one layout each. :func:`decode_columns` returns None when that does not hold (the caller then
deserialises message by message), so it never gives a wrong answer.
"""
from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

import numpy as np

_PRIMITIVES = {
    'bool': '?', 'byte': 'u1', 'char': 'u1', 'uint8': 'u1', 'int8': 'i1', 'uint16': '<u2', 'int16': '<i2',
    'uint32': '<u4', 'int32': '<i4', 'uint64': '<u8', 'int64': '<i8', 'float32': '<f4', 'float64': '<f8',
}
_TIME_TYPES = ('builtin_interfaces/msg/Time', 'builtin_interfaces/msg/Duration')
_CDR_LE_HEADER = b'\x00\x01\x00\x00'
_LE_HEADER = np.frombuffer(_CDR_LE_HEADER, dtype=np.uint8)
NODE_BASE, NODE_NAME, NODE_ARRAY, NODE_SEQUENCE = 1, 2, 3, 4


class _Unsupported(Exception):
    pass


def _align(offset: int, size: int) -> int:
    return (offset + size - 1) // size * size


def layout(fielddefs: dict, msgtype: str, sample: bytes) -> list[tuple]:
    """Leaves of ``msgtype`` with their byte offsets in ``sample`` (CDR little endian, after the header).

    Each leaf is ``('num', name, offset, dtype, count)``, ``('time', name, offset)`` or
    ``('str', name, offset, nbytes)``. Raises _Unsupported for sequences or big-endian data.
    """
    if sample[:4] != _CDR_LE_HEADER:
        raise _Unsupported('not little-endian plain CDR')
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
                    raise _Unsupported(typ)
            elif node == NODE_ARRAY:
                (elem_node, elem_detail), count = detail
                if int(elem_node) != NODE_BASE or elem_detail[0] not in _PRIMITIVES:
                    raise _Unsupported('array of non-primitives')
                dt = _PRIMITIVES[elem_detail[0]]
                size = np.dtype(dt).itemsize
                offset = _align(offset, size)
                leaves.append(('num', full, offset, dt, count))
                offset += size * count
            else:
                raise _Unsupported('sequence')
        return offset

    end = walk(msgtype, '', 0)
    if end > len(body):
        raise _Unsupported('layout longer than the message')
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
        except (_Unsupported, struct.error, KeyError):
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
