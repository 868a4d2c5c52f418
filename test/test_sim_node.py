"""sim_node over real DDS on loopback: its topics arrive in this process, and opening the gripper drops the payload."""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import qos_profile_sensor_data

from hdi_detector.system.processes import NodeSpec, ProcessGroup

WAIT_S = 30.0


@pytest.fixture
def sim_proc(tmp_path: Path):
    scenario = tmp_path / 'carry.yaml'
    scenario.write_text('name: carry\nplatform: qdrone_payload\nduration_s: 600.0\n'
                        'setpoints:\n  - {t_s: 0.0, position_m: [0.0, 0.0, 1.0], yaw_rad: 0.0}\n')
    with ProcessGroup(tmp_path / 'logs', domain_id=int(os.environ['ROS_DOMAIN_ID'])) as group:
        group.start(NodeSpec('sim_node', 'sim_node', params={
            'scenario': str(scenario), 'real_time_factor': 1.0, 'seed': 3}))
        yield group


class _Peer:
    """Test-side node collecting everything the simulator publishes."""

    def __init__(self, ctx) -> None:
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import Odometry
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import Imu
        from std_msgs.msg import Bool

        from hdi_detector_msgs.msg import GripperState, InteractionLabel, MotorCommands

        self.node = rclpy.create_node('sim_test_peer', context=ctx)
        self.got: dict[str, list] = {k: [] for k in ('clock', 'imu', 'mocap', 'motors', 'setpoint', 'odom', 'label')}
        sub = self.node.create_subscription
        sub(Clock, '/clock', self.got['clock'].append, 10)
        sub(Imu, 'imu/data_raw', self.got['imu'].append, qos_profile_sensor_data)
        sub(PoseStamped, 'mocap/pose', self.got['mocap'].append, qos_profile_sensor_data)
        sub(MotorCommands, 'motor_commands', self.got['motors'].append, qos_profile_sensor_data)
        sub(PoseStamped, 'setpoint', self.got['setpoint'].append, 10)
        sub(Odometry, 'ground_truth/odom', self.got['odom'].append, qos_profile_sensor_data)
        sub(InteractionLabel, 'ground_truth/interaction', self.got['label'].append, 10)
        self.GripperState = GripperState
        self.Bool = Bool
        self.gripper = self.node.create_publisher(GripperState, 'gripper/state', 10)
        self.hold = self.node.create_publisher(Bool, 'control/hold_position', 10)
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(self.node)

    def wait(self, cond, proc, wait_s: float = WAIT_S, tick=None) -> bool:
        deadline = time.monotonic() + wait_s
        while not cond() and time.monotonic() < deadline and proc.poll() is None:
            if tick is not None:
                tick()
            self.executor.spin_once(timeout_sec=0.02)
        return cond()

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


def _stamp_s(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def test_topics_arrive_and_gripper_open_drops_payload(rclpy_context, sim_proc):
    proc = sim_proc.procs['sim_node']
    peer = _Peer(rclpy_context)
    try:
        assert peer.wait(lambda: all(len(v) >= 20 for v in peer.got.values()) and len(peer.got['imu']) >= 500,
                         proc), f'topics missing: { {k: len(v) for k, v in peer.got.items()} }\n' \
                                f'{sim_proc.log_text("sim_node")}'
        imu = peer.got['imu']
        assert imu[-1].header.frame_id == 'base_link' and imu[-1].orientation_covariance[0] == -1.0
        az = np.array([m.linear_acceleration.z for m in imu[-200:]])
        assert abs(np.mean(az) - 9.81) < 0.3                          # REP-145: +g on z while hovering
        stamps = np.array([_stamp_s(m) for m in imu])
        # 1 kHz stamps on the sim clock's grid. The IMU is best effort (sensor QoS): a loaded machine may drop
        # samples on the way to this Python subscriber, so gaps are whole periods, never a stamp off the grid.
        steps = np.diff(stamps) / 0.001
        assert np.all(steps >= 1 - 1e-6) and np.allclose(steps, np.round(steps), atol=1e-6), steps
        assert np.min(np.diff(stamps)) == pytest.approx(0.001)
        mocap = peer.got['mocap'][-1]
        assert mocap.header.frame_id == 'map' and abs(mocap.pose.position.z - 1.0) < 0.05
        assert abs(mocap.pose.orientation.w) > 0.99                    # ROS x,y,z,w fields, level and yaw 0
        clock = peer.got['clock'][-1].clock
        assert clock.sec + clock.nanosec * 1e-9 > 0.2
        assert peer.got['odom'][-1].child_frame_id == 'base_link'
        label = peer.got['label'][-1]
        assert label.payload_attached and label.interaction_name == 'none'
        before = np.mean([np.mean(m.commands) for m in peer.got['motors'][-200:]])

        # The gripper node reports the servo open: the simulator drops the payload mass.
        def open_gripper() -> None:
            peer.gripper.publish(peer.GripperState(is_open=True, state=3, state_name='released'))

        assert peer.wait(lambda: not peer.got['label'][-1].payload_attached, proc, tick=open_gripper), \
            sim_proc.log_text('sim_node')
        n = len(peer.got['motors'])
        assert peer.wait(lambda: len(peer.got['motors']) > n + 3000, proc)
        after = np.mean([np.mean(m.commands) for m in peer.got['motors'][-500:]])
        assert after < before - 0.01                                  # lighter: lower hover command
        assert 'payload released' in sim_proc.log_text('sim_node')
    finally:
        peer.close()
    assert proc.poll() is None, sim_proc.log_text('sim_node')


def test_sim_time_held_until_subscribers_match(rclpy_context, tmp_path):
    """wait_for_subscribers: nothing of the flight is lost to discovery, the first IMU sample (t = 0) reaches the
    subscriber that came up after the simulator; a bad entry or an unknown topic is refused at start-up."""
    from sensor_msgs.msg import Imu

    domain = int(os.environ['ROS_DOMAIN_ID'])
    with ProcessGroup(tmp_path / 'logs', domain_id=domain) as group:
        proc = group.start(NodeSpec('sim_node', 'sim_node', params={
            'scenario': 'hover', 'real_time_factor': 1.0, 'wait_for_subscribers': ['imu/data_raw:1']}))
        time.sleep(1.5)   # the simulator is up and would be 1.5 s into the flight without the wait
        node = rclpy.create_node('late_subscriber', context=rclpy_context)
        got: list = []
        node.create_subscription(Imu, 'imu/data_raw', got.append, qos_profile_sensor_data)
        executor = SingleThreadedExecutor(context=rclpy_context)
        executor.add_node(node)
        deadline = time.monotonic() + WAIT_S
        while len(got) < 50 and time.monotonic() < deadline and proc.poll() is None:
            executor.spin_once(timeout_sec=0.02)
        executor.shutdown()
        node.destroy_node()
        assert len(got) >= 50, group.log_text('sim_node')
        assert _stamp_s(got[0]) < 0.05, f'first sample at {_stamp_s(got[0]):.3f} s: the flight started unheard'
        assert 'subscribers matched after' in group.log_text('sim_node')
        for bad in (['imu/data_raw:0'], ['no/such_topic']):
            spec = NodeSpec('sim_bad', 'sim_node', params={'scenario': 'hover', 'wait_for_subscribers': bad})
            bad_proc = group.start(spec)
            assert bad_proc.wait(timeout=WAIT_S) == 1, group.log_text('sim_bad')
            assert 'wait_for_subscribers' in group.log_text('sim_bad')


def test_altitude_gains_set_at_run_time(rclpy_context, sim_proc):
    """kp_z / kd_z through the parameter service: applied (and read back), bad values refused, node alive."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import GetParameters, SetParameters

    proc = sim_proc.procs['sim_node']
    peer = _Peer(rclpy_context)
    try:
        set_cli = peer.node.create_client(SetParameters, '/sim_node/set_parameters')
        get_cli = peer.node.create_client(GetParameters, '/sim_node/get_parameters')
        assert peer.wait(lambda: set_cli.service_is_ready() and get_cli.service_is_ready(), proc)

        def call(cli, req):
            fut = cli.call_async(req)
            assert peer.wait(fut.done, proc), sim_proc.log_text('sim_node')
            return fut.result()

        def set_gains(kp, kd):
            return [r.successful for r in call(set_cli, SetParameters.Request(parameters=[
                Parameter(name=n, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=v))
                for n, v in (('kp_z', kp), ('kd_z', kd))])).results]

        assert [v.double_value for v in call(get_cli, GetParameters.Request(names=['kp_z', 'kd_z'])).values] == \
            [40.0, 18.0]   # the profile's
        assert set_gains(52.5, 21.25) == [True, True]
        assert [v.double_value for v in call(get_cli, GetParameters.Request(names=['kp_z', 'kd_z'])).values] == \
            [52.5, 21.25]
        assert 'altitude gains kp_z 52.5, kd_z 21.25' in sim_proc.log_text('sim_node')
        assert set_gains(-1.0, 21.25)[0] is False   # outside the descriptor's range
        assert peer.wait(lambda: len(peer.got['clock']) > 50, proc)   # still stepping
    finally:
        peer.close()
    assert proc.poll() is None, sim_proc.log_text('sim_node')
