"""Offline replay's fast paths give exactly what the nodes' objects give, fed message by message.

``replay_eval`` reads bags with the columnar MCAP reader, feeds the estimator and the extractor Python
floats (``Estimator.update_imu_floats``, ``FeatureExtractor.update_state_arrays``) and steps the
detector. The reference here is what the live nodes do: every message deserialised by rosbags, merged
in stamp order (ties: setpoint, motors, mocap, IMU), converted as the nodes convert it, through
``Estimator.update_imu`` (an ``EstimatorOutput`` per sample), ``FeatureExtractor.update_state`` and
``StreamingDetector.step``. Features, detections and metrics must agree bit for bit (1e-12 allowed on
features for the yaw's libm versus numpy atan2).
"""
from __future__ import annotations

import math
import struct
from pathlib import Path

import numpy as np
import pytest

from hdi_detector.rosio import bag as bag_io
from hdi_detector.rosio import mcap as mcap_fast
from hdi_detector.rosio.cdr import decode_columns
from hdi_detector.detection import StreamingDetector
from hdi_detector.estimation import Estimator
from hdi_detector.features.extractor import FeatureExtractor
from hdi_detector.geometry import yaw_of
from hdi_detector.artifact.pt import load_artifact
from hdi_detector.pipeline import IMU_TOPIC, LABEL_TOPIC, MOCAP_TOPIC, MOTORS_TOPIC, SETPOINT_TOPIC, label_steps
from hdi_detector.system.replay_eval import replay_bag

BAGS = Path(__file__).resolve().parents[1] / 'bags'
SAMPLE_BAGS = sorted(p.name for p in BAGS.iterdir() if (p / 'metadata.yaml').exists())


@pytest.fixture(scope='module')
def artifact():
    import torch
    torch.set_num_threads(1)
    return load_artifact()


def _stamp(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def _slow_read(bag: Path, monkeypatch) -> dict:
    """read_bag through rosbags' reader and message-by-message deserialisation (no fast path at all)."""
    with monkeypatch.context() as m:
        m.setattr(bag_io, '_mcap_info', lambda path: None)
        m.setattr(bag_io, '_read_mcap_fast', lambda reader, raw: False)
        m.setattr(bag_io, 'decode_columns', lambda *a, **k: None)
        return bag_io.read_bag(bag)


def reference_replay(bag: Path, artifact):
    """The nodes' path: rosbags messages in stamp order -> update_imu / update_state / step, one at a time."""
    store = bag_io.typestore()
    from rosbags.rosbag2 import Reader
    rank = {SETPOINT_TOPIC: 0, MOTORS_TOPIC: 1, MOCAP_TOPIC: 2, IMU_TOPIC: 3}
    queue, labels = [], []
    with Reader(bag) as reader:
        for k, (conn, _t, data) in enumerate(reader.messages()):
            topic = conn.topic.lstrip('/')
            if topic in rank or topic == LABEL_TOPIC:
                msg = store.deserialize_cdr(bytes(data), conn.msgtype)
                if topic == LABEL_TOPIC:
                    labels.append((_stamp(msg.header), int(msg.interaction)))
                else:
                    queue.append((round(_stamp(msg.header) * 1e9), rank[topic], k, topic, msg))
    queue.sort(key=lambda e: e[:3])
    est = Estimator()
    ex = FeatureExtractor(artifact.feature_set, artifact.feature_rate_hz)
    steps = []
    for _ns, _rank, _k, topic, msg in queue:
        t = _stamp(msg.header)
        if topic == IMU_TOPIC:
            w, a = msg.angular_velocity, msg.linear_acceleration
            out = est.update_imu(t, (w.x, w.y, w.z), (a.x, a.y, a.z))
            if out is not None and math.isfinite(out.mocap_age_s):
                steps += ex.update_state(out)
        elif topic == MOCAP_TOPIC:
            p, q = msg.pose.position, msg.pose.orientation
            est.update_mocap(t, (p.x, p.y, p.z), (q.w, q.x, q.y, q.z))  # ROS x, y, z, w -> [w, x, y, z]
        elif topic == MOTORS_TOPIC:
            ex.update_motors(t, list(msg.commands))
        else:
            p, q = msg.pose.position, msg.pose.orientation
            yaw = yaw_of((q.w, q.x, q.y, q.z))  # as feature_node
            ex.update_setpoint(t, (p.x, p.y, p.z), yaw)
    det = StreamingDetector(artifact, artifact.meta.confirmation_steps, 0.1, release_rule='auto')  # the node's default
    detections = [det.step(s.stamp_s, s.names, s.values) for s in steps]
    lab_t = np.array([t for t, _ in labels]) if labels else None
    lab = np.array([c for _, c in labels], dtype=np.int64) if labels else None
    return steps, detections, label_steps(np.array([s.stamp_s for s in steps]), lab_t, lab), est, ex


@pytest.mark.parametrize('name', SAMPLE_BAGS)
def test_fast_bag_reading_equals_rosbags_messages(name, monkeypatch):
    fast = bag_io.read_bag(BAGS / name)
    slow = _slow_read(BAGS / name, monkeypatch)
    assert sorted(fast) == sorted(slow)
    for topic in slow:
        f, s = fast[topic], slow[topic]
        assert sorted(f.fields) == sorted(s.fields), topic
        for field in s.fields:
            assert f[field].dtype == s[field].dtype and f[field].shape == s[field].shape, (topic, field)
            np.testing.assert_array_equal(f[field], s[field], err_msg=f'{topic} {field}')
        np.testing.assert_array_equal(f.stamp_s, s.stamp_s)
        np.testing.assert_array_equal(f.recv_s, s.recv_s)
        assert f.raw == s.raw and len(f.raw) == len(s.raw), topic


@pytest.mark.parametrize('name', SAMPLE_BAGS)
def test_replay_equals_the_nodes_objects_fed_message_by_message(name, artifact):
    steps, ref_det, ref_labels, est, ex = reference_replay(BAGS / name, artifact)
    got = replay_bag(BAGS / name, artifact, artifact.meta.confirmation_steps)
    table = got.evaluation.table
    assert len(steps) > 500 and len(table.t_s) == len(steps)
    np.testing.assert_array_equal(table.t_s, [s.stamp_s for s in steps])
    assert tuple(table.names) == tuple(steps[0].names)
    np.testing.assert_allclose(table.values, np.stack([s.values for s in steps]), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(table.labels, ref_labels)
    assert table.info['extractor_rejections'] == dict(ex.rejections)
    assert table.info['estimator_rejections'] == {k: v for k, v in est.rejections.items() if v}
    assert len(got.detections) == len(ref_det)
    for mine, ref in zip(got.detections, ref_det):
        assert (mine is None) == (ref is None)
        if ref is not None:
            assert (mine.stamp_s, mine.interaction, mine.consecutive_steps, mine.confirmed, mine.newly_confirmed,
                    mine.reset_reason) == (ref.stamp_s, ref.interaction, ref.consecutive_steps, ref.confirmed,
                                           ref.newly_confirmed, ref.reset_reason)
            np.testing.assert_array_equal(mine.probabilities, ref.probabilities)
    ev = got.evaluation
    ref_probs = np.stack([r.probabilities for r in ref_det])
    np.testing.assert_array_equal(ev.probs, ref_probs)
    np.testing.assert_array_equal(ev.pred, [int(r.interaction) for r in ref_det])


def test_update_imu_floats_is_update_imu():
    """The float path returns the state ``update_imu`` wraps (rejections and events alike)."""
    rng = np.random.default_rng(3)
    a, b = Estimator(), Estimator()
    stamps = np.arange(3000) * 1e-3
    stamps[1000] = stamps[999]          # duplicate
    stamps[1500:1560] -= 5.0            # a clock jump back
    stamps[2000:] += 0.2                # a gap
    gyro = rng.normal(0.0, 0.3, (3000, 3))
    accel = rng.normal([0.0, 0.0, 9.81], 2.0, (3000, 3))
    accel[700:720] = 0.0                # free fall
    gyro[800, 1] = np.nan
    for k, t in enumerate(stamps.tolist()):
        if k % 4 == 0:
            fix = ([0.01 * k, 0.0, 1.0], [math.cos(0.001 * k), 0.0, 0.0, math.sin(0.001 * k)])
            assert a.update_mocap(t, *fix) == b.update_mocap(t, *fix)
        out = a.update_imu(t, gyro[k], accel[k])
        g, f = gyro[k].tolist(), accel[k].tolist()
        state = b.update_imu_floats(t, g[0], g[1], g[2], f[0], f[1], f[2])
        assert (out is None) == (state is None)
        if out is not None:
            assert out.q_wxyz.tolist() == list(state[0]) and out.position_m.tolist() == list(state[1])
            assert out.accel_world_mps2.tolist() == list(state[2]) and out.mocap_age_s == state[3]
            ref = b.last_output()
            for field in ('q_wxyz', 'position_m', 'velocity_mps', 'accel_world_mps2', 'angular_velocity_rps'):
                np.testing.assert_array_equal(getattr(out, field), getattr(ref, field))
    assert a.rejections == b.rejections and a.events == b.events
    assert sum(a.rejections.values()) > 0 and a.events['clock_jump'] == 1 and a.events['imu_gap'] >= 1


def _records(data: bytes):
    """(opcode, record start, record end) of each top-level record, by the reader's own walker."""
    for op, body, end in mcap_fast._iter_records(data, len(mcap_fast.MAGIC), len(data) - len(mcap_fast.MAGIC)):
        yield op, body - 9, end


def test_mcap_reader_without_or_with_a_wrong_message_index_walks_the_chunk(tmp_path):
    src = next((BAGS / 'twist').glob('*.mcap')).read_bytes()
    want = mcap_fast.read_mcap_messages(next((BAGS / 'twist').glob('*.mcap')))
    # No message index at all: every chunk is walked record by record.
    kept = b''.join(src[a:b] for op, a, b in _records(src) if op != mcap_fast.OP_MESSAGE_INDEX)
    (tmp_path / 'noindex.mcap').write_bytes(src[:8] + kept + src[-8:])
    assert mcap_fast.read_mcap_messages(tmp_path / 'noindex.mcap') == want
    # One index entry pointing at the wrong record: that chunk is walked instead.
    bad = bytearray(src)
    _, a, _ = next(r for r in _records(src) if r[0] == mcap_fast.OP_MESSAGE_INDEX)
    offset_at = a + 9 + 2 + 4 + 8  # first (log_time, offset) pair: its offset
    struct.pack_into('<Q', bad, offset_at, struct.unpack_from('<Q', bad, offset_at)[0] + 1)
    (tmp_path / 'badindex.mcap').write_bytes(bytes(bad))
    assert mcap_fast.read_mcap_messages(tmp_path / 'badindex.mcap') == want


def test_mixed_string_layouts_decode_in_groups():
    """InteractionLabel with 'none' / 'twist' names (same message length, other string length)."""
    store = bag_io.typestore()
    cls = store.types['hdi_detector_msgs/msg/InteractionLabel']
    v3 = store.types['geometry_msgs/msg/Vector3']
    msgs = [cls(header=bag_io.header_msg(0.01 * k, 'world'), interaction=k % 3, interaction_name=name,
                force_n=v3(x=float(k), y=0.0, z=-1.0), torque_nm=v3(x=0.0, y=0.1 * k, z=0.0),
                wind_mps=v3(x=0.5, y=0.0, z=0.0), payload_attached=bool(k % 2))
            for k, name in enumerate(['none', 'twist', 'pull', 'twist', 'wind', 'none', 'push'])]
    raws = [bytes(store.serialize_cdr(m, cls.__msgtype__)) for m in msgs]
    assert decode_columns(store.fielddefs, cls.__msgtype__, raws) is None  # one layout only, by default
    got = decode_columns(store.fielddefs, cls.__msgtype__, raws, mixed_layouts=True)
    want = bag_io.flatten_messages(msgs)
    assert got is not None and sorted(got) == sorted(want)
    for name in want:
        assert got[name].dtype == want[name].dtype, name
        np.testing.assert_array_equal(got[name], want[name], err_msg=name)


def test_read_bag_fields_decodes_only_those():
    bag = BAGS / 'twist'
    full = bag_io.read_bag(bag)
    part = bag_io.read_bag(bag, topics=['imu/data_raw', 'ground_truth/interaction'], optional_topics=['nothing/here'],
                           fields=['header.stamp', 'angular_velocity', 'interaction'])
    assert sorted(part) == ['ground_truth/interaction', 'imu/data_raw']
    assert sorted(part['imu/data_raw'].fields) == ['angular_velocity.x', 'angular_velocity.y', 'angular_velocity.z',
                                                   'header.stamp']
    assert sorted(part['ground_truth/interaction'].fields) == ['header.stamp', 'interaction']
    for topic, arrays in part.items():
        for name, col in arrays.fields.items():
            np.testing.assert_array_equal(col, full[topic][name])
