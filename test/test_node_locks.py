"""parameters_locked / services_locked on the safety-relevant nodes (issue 20: anyone on the DDS domain could
set confirmation_steps=100000, normalisation_g=1000, beta=5, or start an identification)."""
from __future__ import annotations

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter

from hdi_detector.testing.random_model import random_artifact


@pytest.fixture(scope='module')
def artifact_path(tmp_path_factory):
    return random_artifact(tmp_path_factory.mktemp('lock') / 'r.pt', np.random.default_rng(2), units=8,
                           dense_units=4, feature_rate_hz=100.0)


def _nodes(artifact_path):
    from hdi_detector.nodes.detector_node import DetectorNode
    from hdi_detector.nodes.estimator_node import EstimatorNode
    from hdi_detector.nodes.feature_node import FeatureNode

    return [(EstimatorNode, [], Parameter('beta', value=0.2)),
            (FeatureNode, [Parameter('feature_set', value='six_ez'), Parameter('feature_rate_hz', value=100.0)],
             Parameter('normalisation_g', value=2.0)),
            (DetectorNode, [Parameter('model_path', value=str(artifact_path))],
             Parameter('confirmation_steps', value=7))]


@pytest.mark.parametrize('locked', [False, True])
def test_parameter_changes_refused_when_locked(rclpy_context, artifact_path, locked: bool) -> None:
    for make, overrides, change in _nodes(artifact_path):
        node = make(context=rclpy_context,
                    parameter_overrides=overrides + [Parameter('parameters_locked', value=locked)])
        try:
            before = node.get_parameter(change.name).value
            result = node.set_parameters([change])[0]
            assert result.successful is (not locked), (make.__name__, result.reason)
            if locked:
                assert 'locked' in result.reason and node.get_parameter(change.name).value == before
                # use_sim_time too (a clock switch would re-time every stamp check)
                assert not node.set_parameters([Parameter('use_sim_time', value=True)])[0].successful
            # The lock itself is read-only.
            assert not node.set_parameters([Parameter('parameters_locked', value=not locked)])[0].successful
        finally:
            node.destroy_node()


def test_feature_node_g_follows_the_lock(rclpy_context) -> None:
    from hdi_detector.nodes.feature_node import FeatureNode

    node = FeatureNode(context=rclpy_context, parameter_overrides=[
        Parameter('feature_set', value='six_ez'), Parameter('feature_rate_hz', value=100.0),
        Parameter('parameters_locked', value=True)])
    try:
        assert not node.set_parameters([Parameter('normalisation_g', value=1000.0)])[0].successful
        assert node.extractor.normalisation_g == 1.0
    finally:
        node.destroy_node()


def test_vehicle_configs_lock_the_release_path() -> None:
    """The shipped vehicle parameter files lock parameters and the gripper's and sysid's services."""
    from pathlib import Path

    import yaml

    for name in ('qdrone', 'qdrone_payload'):
        cfg = yaml.safe_load((Path(__file__).resolve().parent.parent / 'config' / f'{name}.yaml').read_text())
        for node in ('estimator_node', 'feature_node', 'detector_node', 'gripper_node', 'sysid_node'):
            assert cfg[node]['ros__parameters']['parameters_locked'] is True, (name, node)
        assert cfg['gripper_node']['ros__parameters']['services_locked'] is True
        assert cfg['sysid_node']['ros__parameters']['services_locked'] is True


def test_node_clock_reads_sim_time_and_survives_the_clock_subscription_going_away(rclpy_context) -> None:
    """NodeClock takes a queued /clock itself (the wait-set loop serves the executor rarely); when the
    TimeSource's subscription is destroyed (shutdown, use_sim_time switched off) it keeps the last time."""
    import time

    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock

    from hdi_detector.nodes.node_guard import NodeClock
    from hdi_detector.system.processes import wait_for

    node = rclpy.create_node('clock_user', context=rclpy_context,
                             parameter_overrides=[Parameter('use_sim_time', value=True)])
    talker = rclpy.create_node('clock_talker', context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(talker)
    try:
        pub = talker.create_publisher(Clock, '/clock', 10)
        clock = NodeClock(node)
        assert clock.now_s == 0.0
        msg = Clock()
        msg.clock.sec = 42

        def got_it() -> bool:
            pub.publish(msg)
            ex.spin_once(timeout_sec=0.01)
            time.sleep(0.01)
            return clock.refresh() == 42.0
        assert wait_for(got_it, 20.0)
        sub = next(s for s in node.subscriptions if s.topic_name == '/clock')
        node.destroy_subscription(sub)
        assert clock.refresh() == 42.0
    finally:
        ex.shutdown()
        talker.destroy_node()
        node.destroy_node()
