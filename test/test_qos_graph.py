"""QoS of the running graph: every publisher has its topic's documented QoS, and no publisher/subscriber pair is
incompatible, including the reliable default subscription RViz, Foxglove and `ros2 topic echo` make.

The whole graph runs (sim_node, the onboard nodes with the gripper backend 'none', sysid_node) on loopback; the
test reads each endpoint's QoS from the DDS graph (get_publishers_info_by_topic) and checks every pair with
rclpy's own compatibility rule (qos_check_compatible).
"""
from __future__ import annotations

from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import (DurabilityPolicy, QoSCompatibility, QoSProfile, ReliabilityPolicy, qos_check_compatible)

from hdi_detector.nodes.qos import TOPIC_QOS
from hdi_detector.system.bringup import ONBOARD_NODES, onboard_specs
from hdi_detector.system.playback import message_class
from hdi_detector.system.processes import NodeSpec, ProcessGroup, wait_for
from hdi_detector.rosio.topics import ALL_TOPICS

ROOT = Path(__file__).resolve().parents[1]
RELIABILITY = {'reliable': ReliabilityPolicy.RELIABLE, 'best_effort': ReliabilityPolicy.BEST_EFFORT}
DURABILITY = {'volatile': DurabilityPolicy.VOLATILE, 'transient_local': DurabilityPolicy.TRANSIENT_LOCAL}
# What a user's tool subscribes with when it is not told otherwise (rclpy/rclcpp default: reliable, depth 10).
VIEWER_TOPICS = ('imu/data', 'odom', 'state/accel_world', 'features', 'detection', 'gripper/state', '/diagnostics')


def _absolute(topic: str) -> str:
    return topic if topic.startswith('/') else '/' + topic


def test_topic_table_is_the_documented_one():
    """doc/topics.md lists each topic of TOPIC_QOS with its reliability, and every graph topic has a QoS entry."""
    text = (ROOT / 'doc' / 'topics.md').read_text()
    rows = {line.split('|')[1].strip().strip('`'): line for line in text.splitlines()
            if line.startswith('| `')}
    for topic, (reliability, durability, depth) in TOPIC_QOS.items():
        name = _absolute(topic)
        assert name in rows, f'doc/topics.md has no row for {name}'
        cells = rows[name].replace('-', '_')
        assert reliability in cells and durability in cells, f'doc/topics.md: {name} is not {reliability}, {durability}'
    assert set(ALL_TOPICS) <= set(TOPIC_QOS)


@pytest.fixture
def graph(ros_env, tmp_path: Path):
    with ProcessGroup(tmp_path, int(ros_env['ROS_DOMAIN_ID'])) as group:
        group.start(NodeSpec('sim_node', 'sim_node', params={'platform': 'qdrone', 'scenario': 'hover',
                                                               'wait_for_subscribers': ['imu/data_raw:1']}))
        for spec in onboard_specs('qdrone', use_sim_time=True, nodes=ONBOARD_NODES + ('sysid_node',),
                                  overrides={'gripper_node': {'backend': 'none'}}):
            group.start(spec)
        yield group


def test_no_incompatible_pair_in_the_running_graph(graph, rclpy_context):
    node = rclpy.create_node('qos_probe', context=rclpy_context)
    viewer = QoSProfile(depth=10)
    for topic in VIEWER_TOPICS:   # what RViz / ros2 topic echo would open
        node.create_subscription(_type_of(topic), topic, lambda _m: None, viewer)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    expected = {t for t in TOPIC_QOS if t not in ('/clock',)}

    def all_published() -> bool:
        executor.spin_once(timeout_sec=0.05)
        return all(node.get_publishers_info_by_topic(_absolute(t)) for t in expected - {'sysid/result'}) \
            and not graph.dead()

    try:
        assert wait_for(all_published, 120.0), (
            f'missing publishers: {[t for t in expected if not node.get_publishers_info_by_topic(_absolute(t))]}; '
            f'dead: {graph.dead()}')
        checked = 0
        for topic in sorted(expected):
            pubs = node.get_publishers_info_by_topic(_absolute(topic))
            subs = node.get_subscriptions_info_by_topic(_absolute(topic))
            reliability, durability, _depth = TOPIC_QOS[topic]
            for pub in pubs:
                assert pub.qos_profile.reliability == RELIABILITY[reliability], (topic, pub.node_name)
                assert pub.qos_profile.durability == DURABILITY[durability], (topic, pub.node_name)
                for sub in subs:
                    compat, reason = qos_check_compatible(pub.qos_profile, sub.qos_profile)
                    assert compat != QoSCompatibility.ERROR, (
                        f'{topic}: {pub.node_name} -> {sub.node_name} incompatible: {reason}')
                    checked += 1
        # the chain's own links and the viewer's subscriptions were all seen
        assert checked >= 20
        for topic in VIEWER_TOPICS:
            names = {s.node_name for s in node.get_subscriptions_info_by_topic(_absolute(topic))}
            assert 'qos_probe' in names
    finally:
        executor.shutdown()
        node.destroy_node()


def _type_of(topic: str) -> type:
    return message_class('diagnostic_msgs/msg/DiagnosticArray' if topic == '/diagnostics' else ALL_TOPICS[topic])
