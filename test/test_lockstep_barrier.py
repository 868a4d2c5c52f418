"""The lock-step protocol's pure logic: when is a batch consumed (Barrier), the ack's wire form, and the bag
player's lock-step batches (no rclpy, no DDS)."""
from __future__ import annotations

import struct

import pytest

from hdi_detector.nodes.lockstep import Ack, Barrier
from hdi_detector.rosio.bag import RecordedMessage
from hdi_detector.rosio.stamps import header_stamp_ns
from hdi_detector.system.playback import lockstep_batches

MS = 1_000_000


def _ack(node, inc='1-a', ins=None, outs=None, counts=None, matched=None, reaches=None):
    return Ack(node, inc, dict(ins or {}), dict(outs or {}), dict(counts or {}), dict(matched or {}),
               dict(reaches or {}))


def test_a_batch_is_consumed_when_every_link_has_the_newest_stamp():
    b = Barrier(sim_inputs=['/gripper/state'])
    b.on_ack(_ack('/estimator_node', ins={'/imu/data_raw': -1}))
    b.on_ack(_ack('/feature_node', ins={'/odom': -1}))
    assert b.blockers() == []                                   # nothing published yet
    b.published('/imu/data_raw', 10 * MS)
    assert b.blockers() == ['/estimator_node has /imu/data_raw up to -0.000 s of 0.010 s']
    b.on_ack(_ack('/estimator_node', ins={'/imu/data_raw': 10 * MS}, outs={'/odom': 10 * MS}))
    assert len(b.blockers()) == 1 and '/feature_node has /odom' in b.blockers()[0]
    b.on_ack(_ack('/feature_node', ins={'/odom': 10 * MS}))
    assert b.blockers() == []
    # A step that produces nothing (an IMU outage: no state) asks nothing downstream.
    b.on_ack(_ack('/estimator_node', ins={'/imu/data_raw': 10 * MS}, outs={'/odom': 10 * MS}))
    assert b.blockers() == []


def test_sim_node_waits_for_what_participants_sent_it_by_sequence_number():
    b = Barrier(sim_inputs=['/gripper/state'])
    b.on_ack(_ack('/gripper_node', counts={'/gripper/state': 2}))
    assert b.blockers() == []            # sent before sim_node matched it: not waited for until one arrives
    b.received('/gripper/state', 3)
    b.on_ack(_ack('/gripper_node', counts={'/gripper/state': 4}))
    assert b.blockers() == ['sim_node received /gripper/state up to message 3 of 4']
    b.received('/gripper/state', 4)
    assert b.blockers() == []


def test_a_restarted_participant_is_not_waited_for_on_what_came_before_it():
    b = Barrier()
    b.on_ack(_ack('/feature_node', outs={'/features': 2000 * MS}))
    assert b.on_ack(_ack('/detector_node', inc='2-b', ins={'/features': -1})) is True
    assert b.blockers() == []            # features of 2.000 s went out before this detector joined
    b.on_ack(_ack('/feature_node', outs={'/features': 2010 * MS}))
    assert b.blockers() == ['/detector_node has /features up to -0.000 s of 2.010 s']
    assert b.forget(['/detector_node', '/nobody']) == ['/detector_node'] and b.blockers() == []


def test_links_must_be_matched_on_both_sides():
    b = Barrier()
    b.on_ack(_ack('/feature_node', matched={'/odom': 1}, reaches={'/features': 1}))
    graph = {'/odom': (1, 2), '/features': (1, 2)}.get
    own = {'/imu/data_raw': (1, -1)}
    blockers = b.link_blockers(lambda t: graph(t, (0, 0)), own)
    assert blockers == ['/feature_node publishes /features to 1 of 2 subscriptions']
    b.on_ack(_ack('/feature_node', matched={'/odom': 1}, reaches={'/features': 2}))
    assert b.link_blockers(lambda t: graph(t, (0, 0)), own) == []
    assert b.link_blockers(lambda t: (1, 3), {'/imu/data_raw': (2, -1)}) != []   # sim_node's own publisher


def test_ack_wire_form_round_trips_and_refuses_garbage():
    a = _ack('/x', ins={'/a': 5}, outs={'/b': 6}, counts={'/b': 2}, matched={'/a': 1}, reaches={'/b': 3})
    assert Ack.from_pairs('/x', '1-a', a.to_pairs()) == a
    with pytest.raises(ValueError, match='is not'):
        Ack.from_pairs('/x', '1-a', [('q:/a', '1')])


def _rec(topic: str, stamp_ns: int) -> RecordedMessage:
    sec, ns = divmod(stamp_ns, 1_000_000_000)
    return RecordedMessage(topic, 'x', 0, b'\x00\x01\x00\x00' + struct.pack('<iI', sec, ns) + b'rest')


def test_bag_lockstep_batches_end_on_the_step_in_the_offline_merge_order():
    recs = [_rec('imu/data_raw', 10 * MS), _rec('mocap/pose', 10 * MS), _rec('imu/data_raw', 0),
            _rec('/setpoint', 10 * MS), _rec('motor_commands', 11 * MS), _rec('imu/data_raw', 9 * MS)]
    assert header_stamp_ns(recs[0].data) == 10 * MS
    batches = list(lockstep_batches(recs, 10 * MS))
    assert [b for b, _ in batches] == [0, 10 * MS, 20 * MS]
    assert [(r.topic, header_stamp_ns(r.data)) for r in batches[1][1]] == [
        ('imu/data_raw', 9 * MS), ('/setpoint', 10 * MS), ('mocap/pose', 10 * MS), ('imu/data_raw', 10 * MS)]
    with pytest.raises(ValueError):
        list(lockstep_batches(recs, 0))
