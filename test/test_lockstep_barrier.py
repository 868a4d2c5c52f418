"""The lock-step protocol's pure logic: when is a batch consumed (Barrier), the ack's wire form, and the bag
player's lock-step batches (no rclpy, no DDS)."""
from __future__ import annotations

import struct

import pytest

from hdi_detector.nodes.lockstep import Ack, Barrier, Resender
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


def test_lacking_names_the_producers_topics_behind_with_the_oldest_stamp_taken():
    b = Barrier()
    b.on_ack(_ack('/estimator_node', ins={'/imu/data_raw': 10 * MS, '/mocap/pose': 8 * MS}, outs={'/odom': 10 * MS}))
    b.on_ack(_ack('/feature_node', ins={'/odom': 0, '/motor_commands': 10 * MS}))
    b.published('/imu/data_raw', 20 * MS)
    b.published('/mocap/pose', 8 * MS)
    b.published('/motor_commands', 20 * MS)
    # The producer's topics only: /odom is the estimator's to publish, not the simulator's to send again.
    assert b.lacking() == {'/imu/data_raw': 10 * MS, '/motor_commands': 10 * MS}


def test_resender_gives_back_only_what_is_lacking_and_only_after_the_stall():
    r = Resender(['/imu/data_raw', '/mocap/pose'], resend_after_s=1.0)
    r.start_batch(100.0)
    for k in (11, 12, 13):
        r.keep('/imu/data_raw', k * MS, f'imu{k}')
    r.keep('/setpoint', 13 * MS, 'reliable: not kept')
    r.keep('/mocap/pose', 12 * MS, 'mocap12')
    assert r.due({'/imu/data_raw': 12 * MS}, 100.5) == []            # not stalled long enough yet
    assert r.due({'/imu/data_raw': 12 * MS}, 101.0) == [('/imu/data_raw', 'imu13')]   # after what it has
    assert r.due({'/imu/data_raw': 12 * MS}, 101.5) == []            # the next resend a stall later
    assert r.due({'/imu/data_raw': 10 * MS, '/setpoint': 0}, 102.0) == [
        ('/imu/data_raw', 'imu11'), ('/imu/data_raw', 'imu12'), ('/imu/data_raw', 'imu13')]
    assert r.resent == {'/imu/data_raw': 4}
    r.start_batch(103.0)                                               # a new batch forgets the last one
    assert r.due({'/imu/data_raw': 0}, 104.0) == []
