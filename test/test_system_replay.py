"""Bag replay: the offline evaluation, and the same bag re-run through the live nodes with /clock."""
from __future__ import annotations

import time

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from conftest import REPO_ROOT
from hdi_detector.artifact.pt import load_artifact
from hdi_detector.nodes.lockstep import Participant
from hdi_detector.system.processes import NodeSpec, ProcessGroup
from hdi_detector.system.replay_eval import find_bags, main as replay_main, replay_bag

BAGS = REPO_ROOT / 'bags'
WARM_UP_S = 0.5  # live and offline may differ before this (the live graph joins the bag late)


def test_replay_eval_cli_prints_metrics_and_writes_report(tmp_path, capsys):
    assert replay_main([str(BAGS / 'twist'), '--report', str(tmp_path / 'rep')]) == 0
    out = capsys.readouterr().out
    assert 'Events per class' in out and 'x real time' in out
    assert (tmp_path / 'rep' / 'report.md').exists() and (tmp_path / 'rep' / 'confusion.png').exists()


def test_replay_eval_refuses_what_is_not_a_bag(tmp_path, capsys):
    (tmp_path / 'notabag.txt').write_text('x')
    assert replay_main([str(tmp_path / 'notabag.txt')]) == 2
    assert 'not a bag folder' in capsys.readouterr().err
    assert find_bags([str(BAGS)])  # the shipped sample bags are found recursively


@pytest.mark.xfail(strict=False, reason='intermittent, open (issue 17): the sensor streams are best effort and DDS '
                   'drops a sample now and then; a lost sample the live chain needs is sent again (lockstep.Resender, '
                   'no stall), but one that arrives after the step it belongs to (or a lost middle '
                   'sample) changes the live computation. 18 Dec: passed 3 of 3 alone (load 7 to 11) and 5 of 6 under '
                   '/tmp/stress.sh 2 (the failure\'s output not kept); the fix is reliable sensor QoS in lock-step on '
                   'both sides (the estimator and feature nodes\' subscriptions)')
@pytest.mark.slow
def test_live_detections_equal_offline_on_the_same_bag(tmp_path, private_domain):
    """The bag played lock-step into the live estimator, feature and detector nodes (each batch consumed before
    the next, in the offline path's merge order): the live graph computes what replay_eval computes, on every
    step, whatever the load: the same steps, the same class at each (100 %), the same confirmed events."""
    from hdi_detector_msgs.msg import Detection

    bag = BAGS / 'pull'
    art = load_artifact()
    offline = replay_bag(bag, art, art.meta.confirmation_steps)
    off_t = np.round(offline.evaluation.table.t_s, 6)
    assert all(r is not None for r in offline.detections)
    off_cls = np.array([r.interaction for r in offline.detections])
    off_p = np.stack([r.probabilities for r in offline.detections])

    domain, rclpy_context = private_domain   # a stray endpoint of an earlier test would change the barrier
    node = rclpy.create_node('replay_listener', context=rclpy_context,
                             parameter_overrides=[Parameter('use_sim_time', value=True)])
    live: list[Detection] = []
    node.create_subscription(Detection, 'detection', live.append, 10000)
    # The listener takes part in the lock-step too: the player waits for it to have every detection.
    listener = Participant(node, publish_acks=True)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    chain = ('estimator_node', 'feature_node', 'detector_node')
    with ProcessGroup(tmp_path / 'logs', domain) as group:
        for name in chain:
            group.start(NodeSpec(name, name, params={'use_sim_time': True, 'lockstep': True}))
        player = group.start(NodeSpec('bag_player', 'bag_player', params={
            'bag': str(bag), 'start_delay_s': 0.5, 'lockstep': True,
            'lockstep_participants': ['/' + n for n in chain + ('replay_listener',)],
            'wait_for_subscribers': ['imu/data_raw', 'mocap/pose', 'motor_commands', 'setpoint']}))
        deadline = time.monotonic() + 600
        while player.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
            listener.flush()
        assert player.returncode == 0, group.log_text('bag_player')
    executor.shutdown()
    node.destroy_node()

    live_t = np.round([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in live], 6)
    np.testing.assert_array_equal(live_t, off_t, err_msg=f'{len(live)} live detections for {len(off_t)} offline steps')
    live_cls = np.array([m.interaction for m in live])
    differ = off_t[live_cls != off_cls]
    assert differ.size == 0, f'live and offline classes differ at {differ.tolist()} s'
    # Probabilities to 1e-4: the message carries float32, and the offline path's float arithmetic
    # (Estimator.update_imu_floats, FeatureExtractor.update_state_floats) differs from the nodes' numpy calls in
    # the last bits, which the LSTM state carries along (measured: at most 5e-6 over the 1200 steps).
    np.testing.assert_allclose(np.stack([m.probabilities for m in live]), off_p, rtol=0, atol=1e-4)
    live_conf = [t for t, m in zip(live_t, live) if m.confirmed and m.consecutive_steps == m.confirmation_steps]
    off_conf = [round(r.stamp_s, 6) for r in offline.detections if r.newly_confirmed]
    assert len(off_conf) >= 2 and live_conf == off_conf, (live_conf, off_conf)
