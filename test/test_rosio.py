"""rosio: the one CDR layout engine (decode, serialise, templates), the MCAP reader's CRC checks, the bag facade.

The sample bags must decode exactly as they did before the engine was shared: ``test/data/bag_decode_digests.json``
holds digests of every array ``read_bag`` gave for bags/ with the code of commit 7682aa2 (before issue 18.3).
When bags/ was regenerated with the current generator (issue 19: absolute topic names, frame ``map`` instead of
``world``), only the digests of ``header.frame_id`` and of the raw bytes of the four topics with a world frame
changed (mocap/pose, setpoint, ground_truth/odom, ground_truth/interaction); every number, stamp and receive
time kept its digest, and the file was rewritten from the new bags. bags/ must also be what the generator
writes today (``test_sample_bag_is_what_the_generator_writes``).
"""
from __future__ import annotations

import builtins
import hashlib
import json
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
import yaml

from hdi_detector.rosio import bag as rosbag
from hdi_detector.rosio import cdr, mcap
from hdi_detector.rosio.stamps import stamp_ns

REPO = Path(__file__).resolve().parents[1]
BAGS = REPO / 'bags'
SIM_TYPES = ('sensor_msgs/msg/Imu', 'geometry_msgs/msg/PoseStamped', 'nav_msgs/msg/Odometry',
             'hdi_detector_msgs/msg/MotorCommands', 'hdi_detector_msgs/msg/InteractionLabel')


def _digest(x: np.ndarray) -> str:
    h = hashlib.sha256()
    h.update(f'{x.dtype.str}{x.shape}'.encode())
    h.update(repr(list(x)).encode() if x.dtype == object else np.ascontiguousarray(x).tobytes())
    return h.hexdigest()[:16]


@pytest.mark.parametrize('name', ['pull', 'twist', 'wind', 'payload_handover'])
def test_sample_bags_decode_as_recorded_before_the_move(name):
    want = json.loads((Path(__file__).parent / 'data' / 'bag_decode_digests.json').read_text())[name]
    got = rosbag.read_bag(BAGS / name)
    assert sorted(got) == sorted(want)
    for topic, arrays in got.items():
        w = want[topic]
        assert arrays.msgtype == w['msgtype'] and len(arrays) == w['n']
        assert _digest(arrays.stamp_s) == w['stamp_s'] and _digest(arrays.recv_s) == w['recv_s']
        assert hashlib.sha256(b''.join(arrays.raw)).hexdigest()[:16] == w['raw']
        assert {f: _digest(v) for f, v in arrays.fields.items()} == w['fields'], topic


def test_sample_bags_name_topics_absolutely():
    """As ``ros2 bag record`` stores them (a ROS user's own bags): /imu/data_raw, not imu/data_raw."""
    for meta in sorted(BAGS.glob('*/metadata.yaml')):
        info = yaml.safe_load(meta.read_text())['rosbag2_bagfile_information']
        names = [t['topic_metadata']['name'] for t in info['topics_with_message_count']]
        channels = [topic for f in info['relative_file_paths'] for topic in mcap.read_mcap(meta.parent / f)]
        assert len(names) == 6 and all(n.startswith('/') for n in names), (meta.parent.name, names)
        assert sorted(channels) == sorted(names), meta.parent.name


def test_bag_topics_from_metadata_equal_rosbags_reader():
    """bag_topics reads a plain MCAP bag's metadata.yaml itself: the same topics and types as rosbags' Reader."""
    from rosbags.rosbag2 import Reader
    for meta in sorted(BAGS.glob('*/metadata.yaml')):
        with Reader(meta.parent) as reader:
            want = {c.topic.lstrip('/'): c.msgtype for c in reader.connections}
        assert rosbag.bag_topics(meta.parent) == want, meta.parent.name


def test_sample_bag_is_what_the_generator_writes(tmp_path):
    """bags/README.md's command reproduces the sample bags byte for byte (the shortest one here: ~1 s)."""
    from hdi_detector.sim import generate
    name = 'payload_handover'
    assert generate.main(['--out', str(tmp_path), '--seed', '1', '--scenario', name]) == 0
    new, old = tmp_path / name, BAGS / name
    a, b = rosbag.read_bag(new), rosbag.read_bag(old)
    assert sorted(a) == sorted(b)
    for topic in a:   # first the messages, so a failure says whether only the compressed bytes moved
        assert a[topic].msgtype == b[topic].msgtype, topic
        np.testing.assert_array_equal(a[topic].recv_s, b[topic].recv_s, err_msg=topic)
        assert list(a[topic].raw) == list(b[topic].raw), f'{topic}: messages differ from bags/{name}'
    assert (new / 'metadata.yaml').read_text() == (old / 'metadata.yaml').read_text()
    # The same messages compressed by another zstd build could differ here without any message changing.
    assert (new / f'{name}.mcap').read_bytes() == (old / f'{name}.mcap').read_bytes(), 'same messages, other bytes'
    summary = json.loads((tmp_path / 'manifest.json').read_text())['flights_summary']
    shipped = json.loads((BAGS / 'manifest.json').read_text())['flights_summary']
    assert summary == [s for s in shipped if s['bag'] == name]


def _sample(store, msgtype: str):
    """A rosbags message of ``msgtype`` with distinct non-zero numbers and strings of several lengths."""
    types, counter = store.types, iter(range(1, 10_000))

    def build(mtype: str):
        if mtype == 'builtin_interfaces/msg/Time':
            return types[mtype](sec=1_700_000_000 + next(counter), nanosec=123_456_789)
        kwargs = {}
        for name, (node, detail) in store.fielddefs[mtype][1]:
            node = int(node)
            if node == cdr.NODE_NAME:
                kwargs[name] = build(detail)
            elif node == cdr.NODE_BASE and detail[0] == 'string':
                kwargs[name] = 'x' * (next(counter) % 7)
            elif node == cdr.NODE_BASE:
                kwargs[name] = _value(detail[0], next(counter))
            else:
                (_, (typ, _)), count = detail
                kwargs[name] = np.array([_value(typ, next(counter)) for _ in range(count)],
                                        dtype=np.dtype(cdr._PRIMITIVES[typ]).newbyteorder('='))
        return types[mtype](**kwargs)
    return build(msgtype)


def _value(typ: str, k: int):
    if typ == 'bool':
        return bool(k % 2)
    if typ.startswith('float'):
        return k * 0.25 + 0.125
    return k % 100


@pytest.mark.parametrize('msgtype', SIM_TYPES)
def test_serialize_fixed_and_templates_equal_rosbags(msgtype):
    store = rosbag.typestore()
    msg = _sample(store, msgtype)
    raw = store.serialize_cdr(msg, msgtype)
    leaves = cdr.layout(store.fielddefs, msgtype, raw)
    values = {}
    for leaf in leaves:
        value = msg
        for part in leaf[1].split('.'):
            value = getattr(value, part)
        values[leaf[1]] = value.sec * 1_000_000_000 + value.nanosec if leaf[0] == 'time' else value
    assert cdr.serialize_fixed(store.fielddefs, msgtype, values) == raw
    # A template of only the strings, columns written in: the same bytes again.
    strings = {leaf[1]: values[leaf[1]] for leaf in leaves if leaf[0] == 'str'}
    template = cdr.CdrTemplate(store.fielddefs, msgtype, cdr.serialize_fixed(store.fielddefs, msgtype, strings))
    columns = {name: np.asarray([v, v]) for name, v in values.items() if name not in strings}
    assert template.encode(columns) == [raw, raw]


@pytest.mark.parametrize('msgtype', SIM_TYPES)
def test_rclpy_field_definitions_give_the_typestore_layout(msgtype):
    import importlib
    pkg, _, name = msgtype.split('/')
    cls = getattr(importlib.import_module(f'{pkg}.msg'), name)
    store = rosbag.typestore()
    raw = store.serialize_cdr(_sample(store, msgtype), msgtype)
    assert cdr.rclpy_msgtype(cls) == msgtype
    assert cdr.layout(cdr.fielddefs_from_rclpy(cls), msgtype, raw) == cdr.layout(store.fielddefs, msgtype, raw)


def _uncompressed_bag(tmp_path: Path) -> Path:
    bag = tmp_path / 'plain'
    store = rosbag.typestore()
    Imu = store.types['sensor_msgs/msg/Imu']
    with rosbag.BagWriter(bag) as writer:
        for k in range(300):
            msg = _sample(store, 'sensor_msgs/msg/Imu')
            msg = Imu(header=rosbag.header_msg(10.0 + 0.001 * k, 'base_link'), orientation=msg.orientation,
                      orientation_covariance=msg.orientation_covariance, angular_velocity=msg.angular_velocity,
                      angular_velocity_covariance=msg.angular_velocity_covariance,
                      linear_acceleration=msg.linear_acceleration,
                      linear_acceleration_covariance=msg.linear_acceleration_covariance)
            writer.write('/imu/data_raw', 'sensor_msgs/msg/Imu', msg, stamp_ns(10.0 + 0.001 * k))
    return bag


def _chunks(data: bytes):
    """(record start, body start, end) of each top-level Chunk record."""
    pos = len(mcap.MAGIC)
    while pos < len(data) - len(mcap.MAGIC):
        op, length = struct.unpack_from('<BQ', data, pos)
        if op == mcap.OP_CHUNK:
            yield pos, pos + 9, pos + 9 + length
        pos += 9 + length


def _with_crcs(data: bytes) -> bytearray:
    """The file with every chunk's uncompressed CRC filled in (what ros2 bag record writes; rosbags writes 0)."""
    out = bytearray(data)
    for _, body, _ in _chunks(data):
        (size,) = struct.unpack_from('<Q', data, body + 16)
        (nlen,) = struct.unpack_from('<I', data, body + 28)
        assert nlen == 0   # uncompressed
        records = data[body + 32 + 8:body + 32 + 8 + size]
        struct.pack_into('<I', out, body + 24, zlib.crc32(records))
    return out


def test_mcap_chunk_crc_is_checked(tmp_path):
    bag = _uncompressed_bag(tmp_path)
    (mcap_file,) = bag.glob('*.mcap')
    want = mcap.read_mcap_messages(mcap_file)
    good = _with_crcs(mcap_file.read_bytes())
    mcap_file.write_bytes(bytes(good))
    assert mcap.read_mcap_messages(mcap_file) == want       # right CRCs: read as before
    assert rosbag.read_bag(bag)['imu/data_raw'].raw == [m for _, m in want['/imu/data_raw']]
    # One bit of one message's payload flipped: the record structure is intact, only the CRC can tell.
    bad = bytearray(good)
    _, body, _ = next(_chunks(bytes(good)))
    start = bytes(good).index(want['/imu/data_raw'][5][1], body)
    bad[start + 40] ^= 0x01
    mcap_file.write_bytes(bytes(bad))
    with pytest.raises(mcap.McapFormatError, match='CRC'):
        mcap.read_mcap(mcap_file)
    with pytest.raises(rosbag.BagError, match='checksum'):   # the fallback, rosbags, refuses it too
        rosbag.read_bag(bag)


def test_missing_decompressor_is_named(monkeypatch):
    real_import = builtins.__import__

    def no_lz4(name, *args, **kwargs):
        if name.startswith('lz4'):
            raise ImportError('no lz4 here')
        return real_import(name, *args, **kwargs)
    monkeypatch.setattr(builtins, '__import__', no_lz4)
    with pytest.raises(mcap.McapFormatError, match='install lz4'):
        mcap._lz4_decompress(b'')


def test_playback_reads_through_the_facade():
    """No module outside rosio imports rosbags (doc/architecture: every bag access goes through rosio.bag)."""
    offenders = []
    for path in (REPO / 'hdi_detector').rglob('*.py'):
        if path.parent.name == 'rosio':
            continue
        for line in path.read_text().splitlines():
            if line.lstrip().startswith(('import rosbags', 'from rosbags')):
                offenders.append(f'{path.relative_to(REPO)}: {line.strip()}')
    assert offenders == []
