"""mavlink_bridge_node over real DDS and loopback UDP: a pymavlink peer plays a simulated flight as PX4 would
send it (NED/FRD), the published ROS messages are checked (ENU/FLU values, stamps, QoS, frame ids), mocap is
forwarded back as ATT_POS_MOCAP, and a heartbeat loss and recovery shows on the diagnostics topic."""
from __future__ import annotations

import math
import socket
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import Imu

from hdi_detector.geometry import yaw_of
from hdi_detector.testing.autopilot_peer import AutopilotPeer, flight_log_schedule, send_scheduled
from hdi_detector.sim import load_scenario, run_scenario
from hdi_detector.system.processes import NodeSpec, ProcessGroup, executable
from hdi_detector_msgs.msg import MotorCommands

PLAY_S = 0.5
# Best effort like qos_profile_sensor_data (compatible with the bridge's publishers) but a deep history: this
# test's Python executor shares two busy cores and must not lose samples to a depth-5 reader queue.
DEEP_BEST_EFFORT = QoSProfile(depth=5000, reliability=ReliabilityPolicy.BEST_EFFORT)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _stamp_s(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


@pytest.fixture
def bridge_process(ros_env, tmp_path: Path):
    """mavlink_bridge_node in its own process, listening on a free loopback UDP port."""
    port = _free_udp_port()
    params = {'connection': f'udpin:127.0.0.1:{port}', 'target_system': 1, 'heartbeat_timeout_s': 0.5,
              'reconnect_period_s': 0.2, 'diagnostics_period_s': 0.2, 'forward_mocap': True}
    with ProcessGroup(tmp_path, int(ros_env['ROS_DOMAIN_ID'])) as group:
        proc = group.start(NodeSpec('mavlink_bridge_node', 'mavlink_bridge_node', params))
        yield proc, port, group


class Driver:
    """Subscribes to the bridge's topics on a spinning executor thread; records (receive wall time, message)."""

    def __init__(self, context) -> None:
        self.node = rclpy.create_node('mavlink_bridge_test_driver', context=context)
        self.got: dict[str, list] = {'imu': [], 'pose': [], 'motors': [], 'setpoint': [], 'diag': []}
        n = self.node
        n.create_subscription(Imu, 'imu/data_raw', lambda m: self._add('imu', m), DEEP_BEST_EFFORT)
        n.create_subscription(PoseStamped, 'mocap/pose', lambda m: self._add('pose', m), DEEP_BEST_EFFORT)
        n.create_subscription(MotorCommands, 'motor_commands', lambda m: self._add('motors', m), DEEP_BEST_EFFORT)
        n.create_subscription(PoseStamped, 'setpoint', lambda m: self._add('setpoint', m), 5000)  # reliable, deep
        n.create_subscription(DiagnosticArray, 'diagnostics', lambda m: self._add('diag', m), 10)
        self.mocap_pub = n.create_publisher(PoseStamped, 'mocap/external_pose', qos_profile_sensor_data)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(n)
        self.spinning = threading.Event()
        self.spinning.set()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while self.spinning.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def _add(self, key: str, msg) -> None:
        self.got[key].append((time.time(), msg))

    def diag_values(self) -> dict[str, str]:
        if not self.got['diag']:
            return {}
        return {kv.key: kv.value for kv in self.got['diag'][-1][1].status[0].values}

    def close(self) -> None:
        self.spinning.clear()
        self.thread.join(timeout=5.0)
        self.executor.shutdown()
        self.node.destroy_node()


def _until(predicate, timeout_s: float, action=None, period_s: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if action is not None:
            action()
        if predicate():
            return True
        time.sleep(period_s)
    return predicate()


def test_bridge_node_streams_a_simulated_px4_flight(rclpy_context, bridge_process) -> None:
    proc, port, group = bridge_process
    driver = Driver(rclpy_context)
    peer = AutopilotPeer(f'udpout:127.0.0.1:{port}')
    try:
        flight = run_scenario(load_scenario({'duration_s': 1.0}), seed=3)
        schedule = flight_log_schedule(flight, boot_start_s=100.0, t_end_s=PLAY_S)
        # warm-up: heartbeats and a few samples until every topic is matched and the link is up
        warm = flight_log_schedule(flight, boot_start_s=90.0, t_end_s=0.02)

        def warm_up() -> None:
            peer.heartbeat()
            for m in warm:
                send_scheduled(peer, m)
        ok = _until(lambda: all(driver.got[k] for k in ('imu', 'pose', 'motors', 'setpoint'))
                    and driver.diag_values().get('state') == 'up', 20.0, warm_up, 0.1)
        assert ok, f'bridge never came up: {group.log_text("mavlink_bridge_node")}'
        # Warm-up samples still in flight are told apart by their stamps: a stamp is never later than its
        # reception (checked below), so everything stamped before this instant is warm-up.
        t_clear = time.time()

        # play the flight in real time, heartbeats at 10 Hz
        t0 = time.monotonic()
        next_hb = t0
        for m in schedule:
            while time.monotonic() - t0 < m.boot_s - 100.0:
                time.sleep(0.0005)
            if time.monotonic() >= next_hb:
                peer.heartbeat()
                next_hb += 0.1
            send_scheduled(peer, m)
        sent = {k: sum(m.kind == k for m in schedule) for k in ('imu', 'position', 'motors', 'setpoint')}

        def stream(key: str) -> list:
            return [(rx, m) for rx, m in driver.got[key] if _stamp_s(m.header) > t_clear]
        _until(lambda: all(len(stream(k)) >= sent[s] for k, s in (('imu', 'imu'), ('motors', 'motors'),
                                                                  ('pose', 'position'), ('setpoint', 'setpoint'))), 3.0)
        for key in ('imu', 'pose', 'motors', 'setpoint'):
            driver.got[key] = stream(key)

        # ---- imu/data_raw: FLU, REP-145, raw (no orientation), stamps keep the autopilot's spacing
        imu = driver.got['imu']
        assert len(imu) >= 0.9 * sent['imu'], (len(imu), sent, driver.diag_values())
        exp = [m for m in schedule if m.kind == 'imu']
        exp_gyro = np.array([m.values[0] for m in exp])
        exp_acc = np.array([m.values[1] for m in exp])
        exp_boot = np.array([m.boot_s for m in exp])
        idx = []
        held = int(driver.diag_values().get('stamps_held', 0))
        for rx_wall, msg in imu:
            assert msg.header.frame_id == 'base_link' and msg.orientation_covariance[0] == -1.0
            acc = np.array([msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z])
            gyro = np.array([msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z])
            i = int(np.argmin(np.abs(exp_acc - acc).sum(axis=1) + np.abs(exp_gyro - gyro).sum(axis=1)))
            np.testing.assert_allclose(acc, exp_acc[i], atol=1e-5)
            np.testing.assert_allclose(gyro, exp_gyro[i], atol=1e-6)
            # never stamped later than it arrived, but for stamps the startup guard held (MonotonicStamps):
            # each may lead by at most half an autopilot step (0.5 ms here)
            assert _stamp_s(msg.header) <= rx_wall + 1e-6 + 0.5e-3 * held
            idx.append(i)
        assert np.mean([a[1].linear_acceleration.z for a in imu]) > 9.0  # hovering: +g on FLU z
        stamps = np.array([_stamp_s(m.header) for _, m in imu])
        offsets = stamps - exp_boot[idx]
        assert np.all(np.diff(offsets) <= 1e-6)   # the window-minimum offset never grows within the window
        assert np.all(np.diff(stamps) > 0)

        # ---- mocap/pose: ENU position + FLU->ENU attitude
        pose = driver.got['pose']
        assert len(pose) >= 0.8 * sent['position']
        exp_pos = np.array([m.values[0] for m in schedule if m.kind == 'position'])
        exp_q = np.array([m.values[0] for m in schedule if m.kind == 'attitude'])
        for _, msg in pose:
            assert msg.header.frame_id == 'map'
            p = np.array([msg.pose.position.x, msg.pose.position.y, msg.pose.position.z])
            i = int(np.argmin(np.abs(exp_pos - p).sum(axis=1)))
            np.testing.assert_allclose(p, exp_pos[i], atol=1e-5)
            o = msg.pose.orientation
            q = np.array([o.w, o.x, o.y, o.z])
            assert abs(abs(float(np.dot(q, exp_q[i]))) - 1.0) < 1e-6
        assert np.mean([m.pose.position.z for _, m in pose]) > 0.5  # 1 m up in ENU

        # ---- motor_commands: our numbering restored from the PX4 output order
        motors = driver.got['motors']
        assert len(motors) >= 0.9 * sent['motors']
        exp_u = np.array([m.values[0] for m in schedule if m.kind == 'motors'])
        for _, msg in motors:
            u = np.array(msg.commands, dtype=float)
            assert np.min(np.abs(exp_u - u).max(axis=1)) < 1e-5

        # ---- setpoint: ENU position, yaw quaternion
        sp = driver.got['setpoint']
        assert len(sp) >= 0.9 * sent['setpoint']
        for _, msg in sp:
            assert (msg.pose.position.x, msg.pose.position.y) == pytest.approx((0.0, 0.0), abs=1e-6)
            assert msg.pose.position.z == pytest.approx(1.0, abs=1e-6)
            o = msg.pose.orientation
            assert yaw_of([o.w, o.x, o.y, o.z]) == pytest.approx(0.0, abs=1e-6)

        # ---- mocap forwarding: mocap/external_pose (ENU) -> ATT_POS_MOCAP (NED) at the peer
        ext = PoseStamped()
        ext.header.frame_id = 'map'
        ext.header.stamp.sec, ext.header.stamp.nanosec = 42, 500_000_000
        ext.pose.position.x, ext.pose.position.y, ext.pose.position.z = 1.0, 2.0, 3.0
        ext.pose.orientation.w, ext.pose.orientation.z = math.cos(math.pi / 4), math.sin(math.pi / 4)  # north
        received: list = []

        def forward() -> None:
            peer.heartbeat()
            driver.mocap_pub.publish(ext)
            received.extend(m for m in peer.drain() if m.get_type() == 'ATT_POS_MOCAP')
        assert _until(lambda: bool(received), 5.0, forward, 0.05)
        mocap = received[0]
        assert mocap.time_usec == 42_500_000
        np.testing.assert_allclose([mocap.x, mocap.y, mocap.z], [2.0, 1.0, -3.0])
        np.testing.assert_allclose(mocap.q, [1.0, 0.0, 0.0, 0.0], atol=1e-6)

        # ---- link loss (the peer stops heartbeating) and recovery (it resumes), on the diagnostics topic
        # (the checks above ran without heartbeats, so the link may already have dropped once: count from here)
        assert _until(lambda: driver.diag_values().get('state') == 'up', 5.0, peer.heartbeat, 0.1)
        before = driver.diag_values()
        losses0, recoveries0 = int(before.get('link_losses', 0)), int(before.get('recoveries', 0))
        assert _until(lambda: driver.diag_values().get('state') == 'lost', 5.0)
        level = driver.got['diag'][-1][1].status[0].level
        assert level == DiagnosticStatus.ERROR
        assert _until(lambda: driver.diag_values().get('state') == 'up', 5.0, peer.heartbeat, 0.1)
        values = driver.diag_values()
        assert int(values['link_losses']) == losses0 + 1 and int(values['recoveries']) == recoveries0 + 1
        assert int(values['published_imu/data_raw']) >= len(imu)
        assert proc.poll() is None
        text = group.log_text('mavlink_bridge_node')
        assert 'link lost' in text and 'recovered' in text
    finally:
        peer.close()
        driver.close()


@pytest.mark.parametrize('param, expected', [
    ('connection:=bogus:1', "'bogus:1': not a MAVLink connection"),
    ('heartbeat_timeout_s:=-1.0', 'heartbeat_timeout_s out of range'),
])
def test_invalid_configuration_exits_with_a_clear_message(ros_env, param: str, expected: str) -> None:
    result = subprocess.run([executable('mavlink_bridge_node'), '--ros-args', '-p', param], env=ros_env,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert 'mavlink_bridge_node: invalid configuration' in result.stderr and expected in result.stderr
