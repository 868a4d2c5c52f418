"""A minimal, fast reader of the MCAP files rosbag2 writes: all messages of a file, grouped by topic.

rosbags' MCAP reader parses every record in Python objects and merges the channels by time; for a
minute of a 1 kHz flight that was most of the offline evaluation's time. This reader decompresses
chunks (zstd, lz4 or none) in C, checks each chunk's CRC-32 of its uncompressed records where the
writer stored one (as rosbags does: 0 means none, which is what rosbags writes; ``ros2 bag record``
writes them), and locates a chunk's messages from the Message Index records that
follow it (offsets per channel) with numpy, so no Python code runs per message. The index is checked
against the chunk (every indexed offset holds a message record of that channel and log time, and the
indexed records plus the non-message records between them tile the chunk exactly); a chunk without a
usable index is walked record by record with ``struct.unpack_from``. It reads only what bag replay
needs (topic, log time, raw CDR, the channel's schema) and raises :class:`McapFormatError` on anything it does not
understand or that fails its checks, so the caller can fall back to rosbags (which checks the summary too,
and names what is wrong).

The decompressors are imported when a chunk needs one: ``zstd`` (``compression.zstd`` on Python 3.14,
the ``backports.zstd`` package before) and ``lz4`` (the ``lz4`` package) are rosbags' own requirements;
a missing one is a :class:`McapFormatError` naming the package to install.
"""
from __future__ import annotations

import struct
import zlib
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

MAGIC = b'\x89MCAP0\r\n'
OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_MESSAGE_INDEX, OP_DATA_END = 0x03, 0x04, 0x05, 0x06, 0x07, 0x0F
_REC = struct.Struct('<BQ')
_MSG = struct.Struct('<HIQQ')
_U16, _U32, _U64 = struct.Struct('<H'), struct.Struct('<I'), struct.Struct('<Q')
_MSG_HEAD = 9 + 22  # record header (opcode, length) + channel id, sequence, log time, publish time


class McapFormatError(ValueError):
    """The file is not an MCAP file this reader handles (truncated, corrupt, or an unknown compression)."""


@dataclass
class TopicMessages:
    """One topic's messages in log-time order: log times and the raw CDR bytes, kept in the chunk buffers.

    ``raw()`` gives a list of bytes; ``rows()`` the messages stacked as an (n, length) uint8 matrix
    when all have the same length (what columnar CDR decoding needs, without a bytes object each).
    """

    log_time_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    schema: tuple[str, str, str] | None = None
    """The channel's schema (name, encoding, definition text), e.g. ('sensor_msgs/msg/Imu', 'ros2msg', ...)."""
    _segments: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=list, repr=False)
    _order: np.ndarray | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return len(self.log_time_ns)

    def lengths(self) -> np.ndarray:
        """Byte length of each message (log-time order)."""
        n = np.concatenate([seg[2] for seg in self._segments]) if self._segments else np.zeros(0, np.int64)
        return n if self._order is None else n[self._order]

    def rows(self) -> np.ndarray | None:
        """(n, length) uint8 matrix of the messages, or None when their lengths differ."""
        lengths = self.lengths()
        if len(lengths) == 0 or lengths[0] < 4 or np.any(lengths != lengths[0]):
            return None  # none, shorter than a CDR header, or of several lengths
        n = int(lengths[0])
        # A window of n bytes at every offset (a view), indexed by the message starts: one copy, no index matrix.
        rows = np.concatenate([sliding_window_view(buf, n)[starts] for buf, starts, _ in self._segments])
        return rows if self._order is None else rows[self._order]

    def raw(self) -> list[bytes]:
        """The messages as bytes objects (log-time order)."""
        out: list[bytes] = []
        for buf, starts, lengths in self._segments:
            blob = buf.base if isinstance(buf.base, bytes) else buf.tobytes()
            out.extend(blob[s:s + n] for s, n in zip(starts.tolist(), lengths.tolist()))
        return out if self._order is None else [out[i] for i in self._order.tolist()]


class _Collector:
    """Per-topic segments (buffer, start offsets, lengths, log times) in file order."""

    def __init__(self) -> None:
        self.channels: dict[int, str] = {}
        self.channel_schema: dict[int, int] = {}
        self.schemas: dict[int, tuple[str, str, str]] = {}
        self.parts: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]] = defaultdict(list)

    def add_listed(self, msgs: list[tuple[int, int, bytes]]) -> None:
        """Messages found by walking records: (channel id, log time, data)."""
        by_topic: dict[str, list[tuple[int, bytes]]] = defaultdict(list)
        for channel_id, log_time, data in msgs:
            topic = self.channels.get(channel_id)
            if topic is None:
                raise McapFormatError(f'message on unknown channel {channel_id}')
            by_topic[topic].append((log_time, data))
        for topic, items in by_topic.items():
            lengths = np.array([len(d) for _, d in items], dtype=np.int64)
            starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
            buf = np.frombuffer(b''.join(d for _, d in items), dtype=np.uint8)
            self.parts[topic].append((buf, starts, lengths, np.array([t for t, _ in items], dtype=np.int64)))

    def note(self, op: int, buf, body: int) -> None:
        """Remember a schema or channel record."""
        if op == OP_CHANNEL:
            channel_id, schema_id = _U16.unpack_from(buf, body)[0], _U16.unpack_from(buf, body + 2)[0]
            self.channels[channel_id], _ = _string(buf, body + 4)
            self.channel_schema[channel_id] = schema_id
        elif op == OP_SCHEMA:
            (schema_id,) = _U16.unpack_from(buf, body)
            name, p = _string(buf, body + 2)
            encoding, p = _string(buf, p)
            text, _ = _string(buf, p)
            self.schemas[schema_id] = (name, encoding, text)

    def result(self) -> dict[str, TopicMessages]:
        out = {}
        schema_of = {}
        for channel_id, topic in self.channels.items():
            schema_of.setdefault(topic, self.schemas.get(self.channel_schema.get(channel_id, 0)))
        for topic, parts in self.parts.items():
            times = np.concatenate([p[3] for p in parts])
            order = None
            if len(times) > 1 and np.any(times[1:] < times[:-1]):
                order = np.argsort(times, kind='stable')  # log-time order, file order among equal times
                times = times[order]
            out[topic] = TopicMessages(times, schema_of.get(topic), [(p[0], p[1], p[2]) for p in parts], order)
        return out


def _string(buf, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    return bytes(buf[pos:pos + n]).decode(), pos + n


def _iter_records(buf, start: int, end: int):
    """(opcode, body start, record end) of each record in buf[start:end]."""
    pos = start
    while pos < end:
        if pos + 9 > end:
            raise McapFormatError('truncated record header')
        op, length = _REC.unpack_from(buf, pos)
        body = pos + 9
        pos = body + length
        if pos > end:
            raise McapFormatError(f'record 0x{op:02x} runs past the end of its container')
        yield op, body, pos


def _walk(buf, start: int, end: int, out: _Collector, msgs: list | None) -> None:
    """Walk the records of a chunk (or a stretch of one): schemas and channels are noted, messages listed.

    ``msgs`` None: a message record here is an error (a stretch between indexed messages must hold none).
    """
    for op, body, pos in _iter_records(buf, start, end):
        if op == OP_MESSAGE:
            if msgs is None:
                raise McapFormatError('message record missing from the message index')
            channel_id, _seq, log_time, _pub = _MSG.unpack_from(buf, body)
            msgs.append((channel_id, log_time, bytes(buf[body + 22:pos])))
        else:
            out.note(op, buf, body)


def _zstd_decompress(raw) -> bytes:
    try:  # Python 3.14
        from compression import zstd
    except ImportError:  # the venv's Python 3.12: the backport rosbags requires too
        try:
            from backports import zstd
        except ImportError as exc:
            raise McapFormatError('zstd-compressed chunk: install backports.zstd (a rosbags requirement)') from exc
    try:
        return zstd.decompress(raw)
    except zstd.ZstdError as exc:
        raise McapFormatError(f'zstd: {exc}') from exc


def _lz4_decompress(raw) -> bytes:
    try:
        from lz4.frame import decompress
    except ImportError as exc:
        raise McapFormatError('lz4-compressed chunk: install lz4 (a rosbags requirement)') from exc
    return decompress(raw)


_DECOMPRESSORS = {'': bytes, 'zstd': _zstd_decompress, 'lz4': _lz4_decompress}


def _decompress(buf, body: int) -> bytes:
    (size,) = _U64.unpack_from(buf, body + 16)  # after message start/end time: uncompressed size
    (crc,) = _U32.unpack_from(buf, body + 24)
    compression, p = _string(buf, body + 28)
    (nbytes,) = _U64.unpack_from(buf, p)
    p += 8
    decompress = _DECOMPRESSORS.get(compression)
    if decompress is None:
        raise McapFormatError(f'unknown chunk compression {compression!r}')
    data = decompress(buf[p:p + nbytes])
    if len(data) != size:
        raise McapFormatError('chunk decompressed to the wrong size')
    if crc and zlib.crc32(data) != crc:  # 0: the writer stored no CRC (rosbags never does)
        raise McapFormatError('chunk CRC mismatch')
    return data


def _indexed_chunk(data: bytes, index: list[tuple[int, np.ndarray]], out: _Collector) -> bool:
    """Add a chunk's messages located through its message index; False when the index does not fit."""
    if not index:
        return False
    buf = np.frombuffer(data, dtype=np.uint8)
    size = len(buf)
    offsets, channel_ids, times = [], [], []
    for channel_id, recs in index:
        offsets.append(recs[:, 1].astype(np.int64))
        times.append(recs[:, 0].astype(np.int64))
        channel_ids.append(np.full(len(recs), channel_id, dtype=np.int64))
    off = np.concatenate(offsets)
    t = np.concatenate(times)
    ch = np.concatenate(channel_ids)
    if len(off) == 0 or off.min() < 0 or off.max() > size - _MSG_HEAD:
        return False
    head = sliding_window_view(buf, _MSG_HEAD)[off]  # each indexed record's header, (n, 31)
    length = np.ascontiguousarray(head[:, 1:9]).view('<u8')[:, 0].astype(np.int64)
    if (np.any(head[:, 0] != OP_MESSAGE) or np.any(length < 22)
            or np.any(np.ascontiguousarray(head[:, 9:11]).view('<u2')[:, 0] != ch)
            or np.any(np.ascontiguousarray(head[:, 15:23]).view('<u8')[:, 0].astype(np.int64) != t)):
        return False
    order = np.argsort(off, kind='stable')
    off, t, ch, length = off[order], t[order], ch[order], length[order]
    end = off + 9 + length
    if end[-1] > size or np.any(off[1:] < end[:-1]):
        return False
    # Stretches not covered by indexed messages must hold only other records (schemas, channels).
    gap_starts = np.concatenate([[0], end])
    gap_ends = np.concatenate([off, [size]])
    for a, b in zip(gap_starts[gap_starts < gap_ends].tolist(), gap_ends[gap_starts < gap_ends].tolist()):
        _walk(data, a, b, out, None)
    starts = off + _MSG_HEAD
    lengths = length - 22
    for channel_id in np.unique(ch).tolist():
        topic = out.channels.get(channel_id)
        if topic is None:
            raise McapFormatError(f'message on unknown channel {channel_id}')
        sel = ch == channel_id
        out.parts[topic].append((buf, starts[sel], lengths[sel], t[sel]))
    return True


def read_mcap(path: str | Path) -> dict[str, TopicMessages]:
    """``{topic: TopicMessages}`` of an MCAP file, each topic in log-time order (file order among ties)."""
    data = Path(path).read_bytes()
    if not data.startswith(MAGIC) or not data.endswith(MAGIC):
        raise McapFormatError(f'{path}: not a complete MCAP file (magic missing)')
    try:
        return _read(memoryview(data), len(MAGIC), len(data) - len(MAGIC))
    except (struct.error, UnicodeDecodeError, RuntimeError) as exc:  # lz4 raises RuntimeError on bad frames
        raise McapFormatError(f'{path}: {type(exc).__name__}: {exc}') from exc
    except McapFormatError as exc:
        raise McapFormatError(f'{path}: {exc}') from exc


def _read(buf: memoryview, start: int, end: int) -> dict[str, TopicMessages]:
    out = _Collector()
    chunk: bytes | None = None  # the last chunk, decompressed, until its message index has been read
    index: list[tuple[int, np.ndarray]] = []

    def finish_chunk() -> None:
        if chunk is not None and not _indexed_chunk(chunk, index, out):
            msgs: list = []
            _walk(chunk, 0, len(chunk), out, msgs)
            out.add_listed(msgs)

    top_level: list = []  # messages outside chunks
    for op, body, pos in _iter_records(buf, start, end):
        if op == OP_MESSAGE_INDEX:
            (channel_id,) = _U16.unpack_from(buf, body)
            (nbytes,) = _U32.unpack_from(buf, body + 2)
            if nbytes % 16 or body + 6 + nbytes > pos:
                raise McapFormatError('malformed message index')
            # (log time, offset) pairs
            recs = np.frombuffer(buf, dtype='<u8', count=nbytes // 8, offset=body + 6).reshape(-1, 2)
            index.append((channel_id, recs))
            continue
        finish_chunk()
        chunk, index = None, []
        out.note(op, buf, body)
        if op == OP_CHUNK:
            chunk = _decompress(buf, body)
        elif op == OP_MESSAGE:
            channel_id, _seq, log_time, _pub = _MSG.unpack_from(buf, body)
            top_level.append((channel_id, log_time, bytes(buf[body + 22:pos])))
            continue
        elif op == OP_DATA_END:
            break
        if top_level:
            out.add_listed(top_level)
            top_level = []
    finish_chunk()
    if top_level:
        out.add_listed(top_level)
    return out.result()


def read_mcap_messages(path: str | Path) -> dict[str, list[tuple[int, bytes]]]:
    """``{topic: [(log_time_ns, cdr_bytes), ...]}`` in log-time order per topic."""
    return {topic: list(zip(m.log_time_ns.tolist(), m.raw())) for topic, m in read_mcap(path).items()}
