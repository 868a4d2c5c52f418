"""rosbag2 I/O for the whole project: the facade every bag access goes through, the one module that imports
``rosbags`` (and only its public API: ``rosbags.rosbag2`` Reader / Writer, ``rosbags.typesys``).

- :func:`typestore` is a ROS 2 Jazzy typestore with the ``hdi_detector_msgs`` types
  registered from their ``.msg`` files.
- :class:`BagWriter` writes rosbag2 bags (MCAP by default, zstd chunks on request; SQLite3 on request).
- :func:`read_bag` reads a bag back into numpy arrays per topic, on the
  ``header.stamp`` time base (the bag's receive time is kept as ``recv_s``); plain MCAP bags are read by
  :mod:`hdi_detector.rosio.mcap` and decoded column-wise by :mod:`hdi_detector.rosio.cdr`.
- :func:`iter_messages` yields a bag's raw messages in recorded order (the bag player, merging bags).

There is no rosbag2 on these machines; bags written here open with ``ros2 bag``
on a real Jazzy install and vice versa.
"""
from __future__ import annotations

import dataclasses
import functools
import os
import sys
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from rosbags.interfaces import Connection
from rosbags.rosbag2 import CompressionFormat, CompressionMode, Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from hdi_detector.rosio.cdr import decode_columns, decode_rows
from hdi_detector.rosio.mcap import McapFormatError, TopicMessages, read_mcap
from hdi_detector.rosio.stamps import ros_time

MSGS_PACKAGE = 'hdi_detector_msgs'
_YAML_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)  # libyaml: 10x faster on metadata.yaml
_TIME_TYPES = ('builtin_interfaces/msg/Time', 'builtin_interfaces/msg/Duration')
_STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}


class BagError(RuntimeError):
    """A bag could not be written or read; the message names the file."""


def _msg_dirs() -> Iterator[Path]:
    """Candidate folders holding hdi_detector_msgs' .msg files, most authoritative first."""
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            yield Path(prefix) / 'share' / MSGS_PACKAGE / 'msg'
    yield Path(sys.prefix) / 'share' / MSGS_PACKAGE / 'msg'
    yield Path(__file__).resolve().parents[2] / 'msg_defs' / 'msg'


def find_msg_dir() -> Path:
    """Return the folder of the installed (or source) hdi_detector_msgs .msg files."""
    for candidate in _msg_dirs():
        if any(candidate.glob('*.msg')):
            return candidate
    raise BagError(f'cannot find the {MSGS_PACKAGE} .msg files (searched AMENT_PREFIX_PATH, {sys.prefix}, msg_defs/)')


@functools.lru_cache(maxsize=1)
def typestore() -> Typestore:
    """ROS 2 Jazzy typestore with every hdi_detector_msgs type registered (cached)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict = {}
    for msg_file in sorted(find_msg_dir().glob('*.msg')):
        types.update(get_types_from_msg(msg_file.read_text(), f'{MSGS_PACKAGE}/msg/{msg_file.stem}'))
    store.register(types)
    return store


def time_msg(stamp_s: float) -> Any:
    """A rosbags builtin_interfaces/msg/Time for ``stamp_s`` seconds."""
    sec, nanosec = ros_time(stamp_s)
    return typestore().types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec)


def header_msg(stamp_s: float, frame_id: str = '') -> Any:
    """A rosbags std_msgs/msg/Header."""
    return typestore().types['std_msgs/msg/Header'](stamp=time_msg(stamp_s), frame_id=frame_id)


class BagWriter:
    """Write a rosbag2 bag. Use as a context manager; topics are added on first write.

    ``storage`` is ``'mcap'`` (default) or ``'sqlite3'``. ``compress`` zstd-compresses MCAP chunks (MCAP's
    own chunk compression, rosbags' ``CompressionMode.STORAGE``: read transparently by rosbags and ``ros2 bag``).
    The path must not exist yet (rosbag2's rule: a bag is never overwritten).
    """

    def __init__(self, path: str | os.PathLike, storage: str = 'mcap', compress: bool = False) -> None:
        if storage not in _STORAGES:
            raise ValueError(f'storage must be one of {sorted(_STORAGES)}, got {storage!r}')
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f'{self.path}: already exists; a bag is never overwritten')
        self._store = typestore()
        self._writer = Writer(self.path, version=9, storage_plugin=_STORAGES[storage])
        if compress and storage == 'mcap':
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._connections: dict[str, Connection] = {}
        self._open = False

    def __enter__(self) -> 'BagWriter':
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def open(self) -> None:
        """Create the bag on disk."""
        try:
            self._writer.open()
        except Exception as err:  # rosbags raises its own WriterError or OSError
            raise BagError(f'{self.path}: cannot create bag: {err}') from err
        self._open = True

    def close(self) -> None:
        """Finish the bag (writes metadata.yaml)."""
        if self._open:
            self._writer.close()
            self._open = False

    def add_topic(self, topic: str, msgtype: str) -> None:
        """Declare ``topic`` with ROS type ``msgtype`` (e.g. ``'sensor_msgs/msg/Imu'``)."""
        if topic in self._connections:
            if self._connections[topic].msgtype != msgtype:
                raise BagError(f'{self.path}: topic {topic} already has type {self._connections[topic].msgtype}')
            return
        if msgtype not in self._store.types:
            raise BagError(f'{self.path}: unknown message type {msgtype!r} for topic {topic}')
        self._connections[topic] = self._writer.add_connection(topic, msgtype, typestore=self._store)

    def write(self, topic: str, msgtype: str, msg: Any, stamp_ns_: int) -> None:
        """Write one message: a rosbags message object, or CDR bytes (e.g. from an rclpy raw subscription)."""
        self.add_topic(topic, msgtype)
        data = msg if isinstance(msg, (bytes, bytearray, memoryview)) else self._store.serialize_cdr(msg, msgtype)
        self._writer.write(self._connections[topic], int(stamp_ns_), data)

    def write_many(self, topics: Sequence[str], which: Sequence[int], stamps_ns: Sequence[int],
                   data: Sequence[bytes]) -> None:
        """Write CDR messages in this order: message i on ``topics[which[i]]`` (declared) at ``stamps_ns[i]``."""
        conns = [self._connections[t] for t in topics]
        write = self._writer.write
        for w, t_ns, raw in zip(which, stamps_ns, data):
            write(conns[w], t_ns, raw)


@dataclasses.dataclass
class TopicArrays:
    """One topic of a bag as numpy arrays, ordered as recorded.

    ``stamp_s`` is ``header.stamp`` (or the bag receive time for messages without a header);
    ``recv_s`` is the bag receive time. ``fields`` maps flattened dotted field names
    (``'linear_acceleration.x'``, ``'commands'``) to arrays whose first axis is the message index;
    Time fields become float seconds.
    """

    topic: str
    msgtype: str
    stamp_s: np.ndarray
    recv_s: np.ndarray
    fields: dict[str, np.ndarray]
    raw: Sequence[bytes] = dataclasses.field(default_factory=list, repr=False)
    """The raw CDR messages (a list, or a :class:`RawMessages` that makes the bytes objects on first use)."""

    @property
    def messages(self) -> list[Any]:
        """The messages deserialised as rosbags objects (decoded on demand)."""
        store = typestore()
        return [store.deserialize_cdr(r, self.msgtype) for r in self.raw]

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.fields[name]
        except KeyError:
            raise KeyError(f'{self.topic} ({self.msgtype}) has no field {name!r}; fields: {sorted(self.fields)}') from None

    def __len__(self) -> int:
        return len(self.stamp_s)


def _flatten(msg: Any, prefix: str, out: dict[str, Any]) -> None:
    msgtype = getattr(msg, '__msgtype__', None)
    if msgtype in _TIME_TYPES:
        out[prefix] = msg.sec + msg.nanosec * 1e-9
        return
    for name, _ in typestore().fielddefs[msgtype][1]:  # the fields, not the constants
        value = getattr(msg, name)
        name = f'{prefix}.{name}' if prefix else name
        if hasattr(value, '__msgtype__'):
            _flatten(value, name, out)
        elif isinstance(value, list) and value and hasattr(value[0], '__msgtype__'):
            out[name] = value  # sequences of messages stay as lists of objects
        else:
            out[name] = value


def _stack(values: list[Any]) -> np.ndarray:
    first = values[0]
    if isinstance(first, (str, list)):
        arr = np.empty(len(values), dtype=object)
        arr[:] = values
        return arr
    if isinstance(first, np.ndarray):
        if all(v.shape == first.shape for v in values):
            return np.stack(values)
        arr = np.empty(len(values), dtype=object)
        arr[:] = values
        return arr
    return np.asarray(values)


def _connections_for(reader: Reader, topics: Iterable[str] | None, path: Path,
                     optional_topics: Iterable[str] = ()) -> list[Connection]:
    if topics is None:
        return list(reader.connections)
    wanted = {t.lstrip('/') for t in topics}  # a bag may name topics with or without the leading '/'
    optional = {t.lstrip('/') for t in optional_topics}
    conns = [c for c in reader.connections if c.topic.lstrip('/') in wanted | optional]
    missing = wanted - {c.topic.lstrip('/') for c in conns}
    if missing:
        raise BagError(f'{path}: topics not in bag: {sorted(missing)}; bag has {sorted(c.topic for c in reader.connections)}')
    return conns


def read_bag(path: str | os.PathLike, topics: Iterable[str] | None = None,
             optional_topics: Iterable[str] = (), fields: Iterable[str] | None = None) -> dict[str, TopicArrays]:
    """Read ``topics`` (all when None; names with or without the leading '/') into arrays.

    ``optional_topics`` (with ``topics``) are read too where the bag has them. ``fields``: only these
    flattened fields and the fields below them (e.g. ``'header.stamp'``, ``'pose.position'``) are decoded
    (all when None). Keys of the result are topic names without the leading '/'. Raises
    :class:`BagError` naming the file when the bag is missing, truncated or corrupt, or lacks one of ``topics``.
    """
    path = Path(path)
    only = None
    if fields is not None:
        prefixes = tuple(fields)
        only = functools.lru_cache(maxsize=None)(
            lambda name: any(name == f or name.startswith(f + '.') for f in prefixes))
    try:
        raw = None
        info = _mcap_info(path)
        if info is not None:  # a plain MCAP bag: read directly, without opening it through rosbags
            raw = _entries(_connections_for(info, topics, path, optional_topics))
            if not _read_mcap_fast(info, raw):
                raw = None
        if raw is None:
            with Reader(path) as reader:
                conns = _connections_for(reader, topics, path, optional_topics)
                raw = _entries(conns)
                for conn, t_ns, data in reader.messages(connections=conns):
                    entry = raw[conn.topic]
                    entry['recv'].append(t_ns)
                    entry['raw'].append(bytes(data))
        result: dict[str, TopicArrays] = {}
        for topic, entry in raw.items():
            # The MCAP file's own schema gives the layout; building the full typestore costs ~0.3 s per process.
            defs = _schema_fielddefs(entry.get('schema'), entry['msgtype']) or typestore().fielddefs
            if entry['rows'] is not None:
                cols = decode_rows(defs, entry['msgtype'], entry['rows'], mixed_layouts=True, only=only)
            else:
                cols = decode_columns(defs, entry['msgtype'], list(entry['raw']), mixed_layouts=True, only=only)
            if cols is None:
                store = typestore()
                cols = flatten_messages([store.deserialize_cdr(r, entry['msgtype']) for r in entry['raw']])
                if only is not None:
                    cols = {name: col for name, col in cols.items() if only(name)}
            result[topic.lstrip('/')] = _topic_arrays(topic, entry, cols)
    except BagError:
        raise
    except Exception as err:  # rosbags raises ReaderError, struct/CDR errors, sqlite/mcap errors, OSError
        raise BagError(f'{path}: cannot read bag ({type(err).__name__}: {err})') from err
    return result


class RawMessages(Sequence):
    """A topic's raw CDR messages, made into ``bytes`` objects only when first asked for (a list's equal)."""

    def __init__(self, messages: TopicMessages) -> None:
        self._messages = messages
        self._list: list[bytes] | None = None

    def _items(self) -> list[bytes]:
        if self._list is None:
            self._list = self._messages.raw()
        return self._list

    def __getitem__(self, i):
        return self._items()[i]

    def __len__(self) -> int:
        return len(self._messages)

    def __iter__(self):
        return iter(self._items())

    def __eq__(self, other: object) -> bool:
        if isinstance(other, (list, RawMessages)):
            return self._items() == list(other)
        return NotImplemented

    def __repr__(self) -> str:
        return f'RawMessages({len(self)} messages)'


@dataclasses.dataclass(frozen=True)
class _Topic:
    """A topic as metadata.yaml lists it (the fields of rosbags' Connection that reading needs)."""

    topic: str
    msgtype: str
    msgcount: int


@dataclasses.dataclass(frozen=True)
class _McapInfo:
    """An MCAP bag's folder, files and topics from its metadata.yaml (what ``_read_mcap_fast`` reads)."""

    path: Path
    files: tuple[Path, ...]
    connections: tuple[_Topic, ...]


def _mcap_info(path: Path) -> _McapInfo | None:
    """The bag's files and topics when metadata.yaml describes an uncompressed MCAP bag whose files exist;
    None for anything else (rosbags then opens the bag and names what is wrong)."""
    try:
        info = (yaml.load((path / 'metadata.yaml').read_text(), Loader=_YAML_LOADER) or {}).get(
            'rosbag2_bagfile_information', {})
        if info.get('storage_identifier') != 'mcap' or info.get('compression_format'):
            return None
        files = tuple(path / f for f in info.get('relative_file_paths', []))
        if not files or any(f.suffix != '.mcap' or not f.exists() for f in files):
            return None
        topics = tuple(_Topic(t['topic_metadata']['name'], t['topic_metadata']['type'], int(t['message_count']))
                       for t in info['topics_with_message_count'])
    except (OSError, yaml.YAMLError, AttributeError, KeyError, TypeError, ValueError):
        return None
    return _McapInfo(path, files, topics)


@functools.lru_cache(maxsize=64)
def _parse_schema(name: str, text: str) -> dict | None:
    try:
        return get_types_from_msg(text, name)
    except Exception:  # noqa: BLE001 - rosbags' parser raises its own errors on a definition it cannot read
        return None


def _schema_fielddefs(schema: tuple[str, str, str] | None, msgtype: str) -> dict | None:
    """Field definitions of ``msgtype`` and its dependencies from an MCAP ros2msg schema, or None."""
    if schema is None or schema[0] != msgtype or schema[1] != 'ros2msg':
        return None
    defs = _parse_schema(schema[0], schema[2])
    return defs if defs and msgtype in defs else None


def _entries(conns) -> dict[str, dict[str, Any]]:
    return {c.topic: {'msgtype': c.msgtype, 'recv': [], 'raw': [], 'rows': None} for c in conns}


def _read_mcap_fast(info: _McapInfo, raw: dict[str, dict[str, Any]]) -> bool:
    """Fill ``raw`` from the MCAP bag ``info`` describes with :mod:`hdi_detector.rosio.mcap`; False to use
    rosbags instead (a file it cannot read, or counts that disagree with the metadata)."""
    files = info.files
    per_file: dict[str, list[TopicMessages]] = {topic: [] for topic in raw}
    try:
        for f in files:
            for topic, msgs in read_mcap(f).items():
                if topic in per_file:
                    per_file[topic].append(msgs)
    except McapFormatError:
        return False  # rosbags reads it (or names what is wrong with it)
    counts = {c.topic: c.msgcount for c in info.connections}
    for topic, parts in per_file.items():
        if sum(map(len, parts)) != counts.get(topic, sum(map(len, parts))):
            return False  # the summary disagrees: let rosbags decide
    for topic, parts in per_file.items():
        entry = raw[topic]
        if len(parts) == 1:
            entry['recv'], entry['raw'], entry['rows'] = parts[0].log_time_ns, RawMessages(parts[0]), parts[0].rows()
            entry['schema'] = parts[0].schema
        else:  # a split bag: files in order, as rosbags reads them
            entry['recv'] = [t for m in parts for t in m.log_time_ns.tolist()]
            entry['raw'] = [r for m in parts for r in m.raw()]
    return True


def flatten_messages(msgs: list[Any]) -> dict[str, np.ndarray]:
    """Flatten rosbags message objects of one type into dotted-name columns."""
    flat_rows: list[dict[str, Any]] = []
    for m in msgs:
        row: dict[str, Any] = {}
        _flatten(m, '', row)
        flat_rows.append(row)
    return {name: _stack([r[name] for r in flat_rows]) for name in (flat_rows[0] if flat_rows else {})}


def _topic_arrays(topic: str, entry: dict[str, Any], fields: dict[str, np.ndarray]) -> TopicArrays:
    recv_s = np.asarray(entry['recv'], dtype=np.int64) * 1e-9
    stamp_s = fields.get('header.stamp', recv_s)
    if entry['msgtype'] == 'rosgraph_msgs/msg/Clock' and 'clock' in fields:
        stamp_s = fields['clock']
    return TopicArrays(topic=topic, msgtype=entry['msgtype'], stamp_s=np.asarray(stamp_s, dtype=np.float64),
                       recv_s=recv_s, fields=fields, raw=entry['raw'])


@dataclasses.dataclass(frozen=True)
class RecordedMessage:
    """One message as recorded: topic, ROS type, bag receive time [ns] and raw CDR bytes."""

    topic: str
    msgtype: str
    stamp_ns: int
    data: bytes


def iter_messages(path: str | os.PathLike, topics: Iterable[str] = ()) -> Iterator[RecordedMessage]:
    """Yield the bag's messages in recorded (receive-time) order; ``topics`` empty means all."""
    path = Path(path)
    wanted = {t.lstrip('/') for t in topics}
    try:
        with Reader(path) as reader:
            conns = [c for c in reader.connections if not wanted or c.topic.lstrip('/') in wanted]
            missing = wanted - {c.topic.lstrip('/') for c in conns}
            if missing:
                raise BagError(f'{path}: topics not in bag: {sorted(missing)}')
            for conn, t_ns, data in reader.messages(connections=conns):
                yield RecordedMessage(conn.topic, conn.msgtype, t_ns, bytes(data))
    except BagError:
        raise
    except Exception as err:
        raise BagError(f'{path}: cannot read bag ({type(err).__name__}: {err})') from err


def bag_topics(path: str | os.PathLike) -> dict[str, str]:
    """Map each topic of a bag (without leading '/') to its message type."""
    path = Path(path)
    info = _mcap_info(path)
    if info is not None:
        # The topics rosbags' Reader lists come from the same metadata.yaml; its YAML parser (ruamel, pure
        # Python) took ~10 ms per bag, a tenth of a short bag's replay. Reading the files is read_bag's job.
        return {c.topic.lstrip('/'): c.msgtype for c in info.connections}
    try:
        with Reader(path) as reader:
            return {c.topic.lstrip('/'): c.msgtype for c in reader.connections}
    except Exception as err:
        raise BagError(f'{path}: cannot read bag ({type(err).__name__}: {err})') from err
