"""Bag replay: the offline evaluation, and the same bag re-run through the live nodes with /clock."""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from conftest import REPO_ROOT, TEST_DOMAIN_ID
from hdi_detector.learning.artifact import load_artifact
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


@pytest.mark.slow
def test_live_detections_equal_offline_on_the_same_bag(tmp_path, rclpy_context):
    from hdi_detector_msgs.msg import Detection

    bag = BAGS / 'pull'
    art = load_artifact()
    offline = replay_bag(bag, art, art.meta.confirmation_steps)
    off_t = offline.evaluation.table.t_s
    off_cls = np.array([r.interaction if r is not None else -1 for r in offline.detections])

    node = rclpy.create_node('replay_listener', context=rclpy_context,
                             parameter_overrides=[Parameter('use_sim_time', value=True)])
    live: list[Detection] = []
    node.create_subscription(Detection, 'detection', live.append, 1000)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    with ProcessGroup(tmp_path / 'logs', TEST_DOMAIN_ID) as group:
        for name in ('estimator_node', 'feature_node', 'detector_node'):
            group.start(NodeSpec(name, name, params={'use_sim_time': True}))
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not {'estimator_node', 'feature_node', 'detector_node'} <= set(
                node.get_node_names()):
            executor.spin_once(timeout_sec=0.1)
        player = group.start(NodeSpec('bag_player', 'bag_player', params={
            'bag': str(bag), 'start_delay_s': 0.5, 'rate': 0.5,
            'wait_for_subscribers': ['imu/data_raw', 'mocap/pose', 'motor_commands', 'setpoint']}))
        while player.poll() is None and time.monotonic() < deadline + 60:
            executor.spin_once(timeout_sec=0.02)
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.02)
        assert player.returncode == 0, group.log_text('bag_player')
    executor.shutdown()
    node.destroy_node()

    live_t = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in live])
    live_cls = np.array([m.interaction for m in live])
    assert len(live) >= 0.85 * len(off_t), f'{len(live)} live detections for {len(off_t)} offline steps'
    common, i_off, i_live = np.intersect1d(np.round(off_t, 6), np.round(live_t, 6), return_indices=True)
    assert len(common) >= 0.85 * len(off_t)
    # The live LSTM starts a step late: mocap arrives with its latency (the fix stamped 0 is logged at 2 ms, after
    # three IMU samples), so live the first position, and the first feature step, come one step later than offline,
    # where the streams merge by header stamp. Its class differs during the warm-up (about 0.15 s); compare after.
    after = common > WARM_UP_S
    same = off_cls[i_off] == live_cls[i_live]
    agree = np.mean(same[after])
    assert agree >= 0.99, (f'live and offline classes agree on {agree:.4f} of the steps after the warm-up; '
                           f'they differ at {common[after & ~same].tolist()} s')
    live_conf = [round(t, 6) for t, m in zip(live_t, live) if m.confirmed and m.consecutive_steps == m.confirmation_steps]
    off_conf = [round(r.stamp_s, 6) for r in offline.detections if r is not None and r.newly_confirmed]
    # The live graph joins the bag a few steps late (discovery), so the first half second may differ; after
    # it, every confirmed event matches the offline one to within one feature step (mocap arrival order).
    live_conf = [t for t in live_conf if t > WARM_UP_S]
    off_conf = [t for t in off_conf if t > WARM_UP_S]
    assert len(live_conf) == len(off_conf) and len(off_conf) >= 2, (live_conf, off_conf)
    np.testing.assert_allclose(live_conf, off_conf, atol=1.01 / art.feature_rate_hz)
