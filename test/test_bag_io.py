"""Bag I/O: round trips of every custom type in both storages, rclpy <-> rosbags interop, corrupt bags."""
from __future__ import annotations

import dataclasses
import importlib
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from hdi_detector.rosio import bag as bag_io

CUSTOM_TYPES = sorted(p.stem for p in bag_io.find_msg_dir().glob('*.msg'))


def rclpy_class(msgtype: str):
    pkg, _, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def fill(msg, seed: int):
    """Give every field of an rclpy message a distinct, exactly representable value."""
    counter = [seed]

    def nxt() -> float:
        counter[0] += 1
        return counter[0] + 0.25

    for name, ftype in msg.get_fields_and_field_types().items():
        current = getattr(msg, name)
        base = ftype.split('<')[-1].rstrip('>').split('[')[0]
        is_seq = ftype.startswith('sequence<') or '[' in ftype
        if base == 'builtin_interfaces/Time':
            current.sec, current.nanosec = 12, 345_000_000
            continue
        if hasattr(current, 'get_fields_and_field_types'):
            fill(current, seed + 100)
            continue
        size = len(current) if '[' in ftype and not ftype.endswith('[]') and not ftype.startswith('sequence') else 3
        if base == 'string':
            value = [f's{i}_{seed}' for i in range(size)] if is_seq else f'text_{name}_{seed}'
        elif base == 'boolean':
            value = [True, False, True][:size] if is_seq else True
        elif base.startswith(('float', 'double')):
            value = [nxt() for _ in range(size)] if is_seq else nxt()
        elif base.startswith(('uint', 'int', 'octet', 'byte', 'char')):
            value = [int(nxt()) % 100 for _ in range(size)] if is_seq else int(nxt()) % 100
        else:
            raise AssertionError(f'unhandled field type {ftype} of {name}')
        setattr(msg, name, value)
    return msg


def assert_same(rb, rc, path: str = '') -> None:
    """Compare a rosbags message object with an rclpy (or rosbags) one, field by field."""
    for field in dataclasses.fields(rb):
        if field.name.startswith('__'):
            continue
        a, b = getattr(rb, field.name), getattr(rc, field.name)
        where = f'{path}.{field.name}'
        if hasattr(a, '__msgtype__'):
            assert_same(a, b, where)
        elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray) or (isinstance(a, list) and a and not isinstance(a[0], str)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=where)
        else:
            assert a == b, where


@pytest.mark.parametrize('name', CUSTOM_TYPES)
def test_rclpy_rosbags_interop_both_ways(name):
    msgtype = f'hdi_detector_msgs/msg/{name}'
    store = bag_io.typestore()
    original = fill(rclpy_class(msgtype)(), seed=7)
    from_rclpy = store.deserialize_cdr(serialize_message(original), msgtype)
    assert_same(from_rclpy, original)
    back = deserialize_message(bytes(store.serialize_cdr(from_rclpy, msgtype)), rclpy_class(msgtype))
    assert_same(from_rclpy, back)


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_round_trip_every_custom_type(tmp_path: Path, storage: str):
    store = bag_io.typestore()
    originals = {}
    bag = tmp_path / f'bag_{storage}'
    with bag_io.BagWriter(bag, storage=storage) as writer:
        for i, name in enumerate(CUSTOM_TYPES):
            msgtype = f'hdi_detector_msgs/msg/{name}'
            rc = fill(rclpy_class(msgtype)(), seed=10 * i)
            rb = store.deserialize_cdr(serialize_message(rc), msgtype)
            originals[name] = rc
            writer.write(f'/t_{name}', msgtype, rb, 1_000_000 * (i + 1))
            # the same message once more as raw CDR bytes, as the live recorder writes it
            writer.write(f'/t_{name}', msgtype, serialize_message(rc), 1_000_000 * (i + 1) + 1)
    data = bag_io.read_bag(bag)
    assert sorted(data) == sorted(f't_{n}' for n in CUSTOM_TYPES)
    for name, rc in originals.items():
        topic = data[f't_{name}']
        assert len(topic) == 2
        for m in topic.messages:
            assert_same(m, rc)
        np.testing.assert_allclose(topic.stamp_s, 12.345)  # header.stamp, not the receive time


def test_imu_arrays_use_header_stamp(tmp_path: Path):
    store = bag_io.typestore()
    Imu = store.types['sensor_msgs/msg/Imu']
    Vector3 = store.types['geometry_msgs/msg/Vector3']
    Quaternion = store.types['geometry_msgs/msg/Quaternion']
    cov = np.zeros(9)
    bag = tmp_path / 'imu'
    with bag_io.BagWriter(bag) as writer:
        for k in range(5):
            msg = Imu(header=bag_io.header_msg(100.0 + 0.001 * k, 'base_link'),
                      orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=cov,
                      angular_velocity=Vector3(x=0.1 * k, y=0.0, z=0.0), angular_velocity_covariance=cov,
                      linear_acceleration=Vector3(x=0.0, y=0.0, z=9.81), linear_acceleration_covariance=cov)
            writer.write('/imu/data_raw', 'sensor_msgs/msg/Imu', msg, 5_000_000_000 + k)
    imu = bag_io.read_bag(bag, topics=['imu/data_raw'])['imu/data_raw']
    np.testing.assert_allclose(imu.stamp_s, 100.0 + 0.001 * np.arange(5), atol=1e-9)
    np.testing.assert_allclose(imu['angular_velocity.x'], 0.1 * np.arange(5))
    assert imu['linear_acceleration_covariance'].shape == (5, 9)
    np.testing.assert_allclose(imu.recv_s, 5.0 + 1e-9 * np.arange(5))
    with pytest.raises(KeyError, match='no field'):
        imu['nope']


def test_writer_refuses_existing_path(tmp_path: Path):
    with pytest.raises(bag_io.BagError, match='already exists'):
        bag_io.BagWriter(tmp_path)


def test_missing_topic_is_named(tmp_path: Path):
    bag = tmp_path / 'b'
    with bag_io.BagWriter(bag) as writer:
        writer.write('/x', 'std_msgs/msg/Float64', bag_io.typestore().types['std_msgs/msg/Float64'](data=1.0), 1)
    with pytest.raises(bag_io.BagError, match='topics not in bag'):
        bag_io.read_bag(bag, topics=['imu/data_raw'])


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_truncated_or_corrupt_bag_names_the_file(tmp_path: Path, storage: str):
    bag = tmp_path / f'flight_{storage}'
    Float64 = bag_io.typestore().types['std_msgs/msg/Float64']
    with bag_io.BagWriter(bag, storage=storage) as writer:
        for k in range(2000):
            writer.write('/x', 'std_msgs/msg/Float64', Float64(data=float(k)), k + 1)
    data_file = next(p for p in bag.iterdir() if p.suffix in ('.mcap', '.db3'))
    raw = data_file.read_bytes()
    data_file.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(bag_io.BagError, match=str(bag)):
        bag_io.read_bag(bag)
    data_file.write_bytes(b'garbage' * 100)
    with pytest.raises(bag_io.BagError, match=str(bag)):
        bag_io.read_bag(bag)


def test_missing_bag_names_the_file(tmp_path: Path):
    with pytest.raises(bag_io.BagError, match='nowhere'):
        bag_io.read_bag(tmp_path / 'nowhere')


COLUMNAR_TYPES = ['sensor_msgs/msg/Imu', 'geometry_msgs/msg/PoseStamped', 'nav_msgs/msg/Odometry',
                  'geometry_msgs/msg/Vector3Stamped', 'std_msgs/msg/Bool', 'rosgraph_msgs/msg/Clock',
                  'hdi_detector_msgs/msg/MotorCommands', 'hdi_detector_msgs/msg/InteractionLabel',
                  'hdi_detector_msgs/msg/GripperState', 'hdi_detector_msgs/msg/ControllerOverride',
                  'hdi_detector_msgs/msg/SystemIdentification', 'hdi_detector_msgs/msg/Detection']


@pytest.mark.parametrize('msgtype', COLUMNAR_TYPES)
def test_columnar_decode_equals_message_by_message(msgtype):
    from hdi_detector.rosio.cdr import decode_columns

    store = bag_io.typestore()
    raws = []
    for seed in range(6):
        msg = fill(rclpy_class(msgtype)(), seed=seed)
        if hasattr(msg, 'header'):
            msg.header.frame_id = f'frame{seed}'  # same length, different content
        raws.append(bytes(serialize_message(msg)))
    slow = bag_io.flatten_messages([store.deserialize_cdr(r, msgtype) for r in raws])
    fast = decode_columns(store.fielddefs, msgtype, raws)
    if msgtype.endswith('Detection'):
        assert fast is None  # has sequences: falls back to message-by-message decoding
        return
    assert fast is not None and sorted(fast) == sorted(slow)
    for name in slow:
        assert fast[name].dtype == slow[name].dtype, name
        assert fast[name].shape == slow[name].shape, name
        np.testing.assert_array_equal(fast[name], slow[name], err_msg=name)


def test_columnar_decode_refuses_unequal_layouts():
    from hdi_detector.rosio.cdr import decode_columns

    store = bag_io.typestore()
    msgtype = 'geometry_msgs/msg/PoseStamped'
    a, b = fill(rclpy_class(msgtype)(), 1), fill(rclpy_class(msgtype)(), 2)
    a.header.frame_id, b.header.frame_id = 'world', 'map'
    assert decode_columns(store.fielddefs, msgtype, [bytes(serialize_message(m)) for m in (a, b)]) is None


def test_fast_mcap_reader_equals_rosbags(monkeypatch):
    """The fast MCAP path returns exactly what rosbags' reader returns (sample bag, zstd chunks)."""
    bag = Path(__file__).resolve().parents[1] / 'bags' / 'twist'
    fast = bag_io.read_bag(bag)
    monkeypatch.setattr(bag_io, '_read_mcap_fast', lambda reader, raw: False)
    slow = bag_io.read_bag(bag)
    assert sorted(fast) == sorted(slow)
    for topic in fast:
        np.testing.assert_array_equal(fast[topic].recv_s, slow[topic].recv_s)
        assert fast[topic].raw == slow[topic].raw, topic


def test_fast_mcap_reader_refuses_a_truncated_file(tmp_path):
    from hdi_detector.rosio.mcap import McapFormatError, read_mcap_messages

    src = next((Path(__file__).resolve().parents[1] / 'bags' / 'twist').glob('*.mcap'))
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(src.read_bytes()[:-100])
    with pytest.raises(McapFormatError, match='cut.mcap'):
        read_mcap_messages(cut)
