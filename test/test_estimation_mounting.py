"""An IMU mounted rotated: samples rotated into base_link give the same estimate as a base-aligned IMU; without the
mounting the attitude is wrong. Pure logic, then estimator_node over DDS with imu_mounting_rpy_rad set."""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest

from hdi_detector.estimation import Estimator, EstimatorParams
from hdi_detector.estimation.mounting import ImuMounting
from hdi_detector.geometry import yaw_of

# an upside-down flight controller turned 90 degrees (a common mistake, and a common real mount)
MOUNT_RPY = (math.pi, 0.0, math.pi / 2)
YAW_RAD = math.radians(30.0)


def _elementary(rpy) -> np.ndarray:
    r, p, y = rpy
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def test_rotation_is_urdf_rpy():
    rng = np.random.default_rng(7)
    for rpy in rng.uniform(-math.pi, math.pi, size=(20, 3)):
        m = np.array(ImuMounting(rpy).matrix)
        np.testing.assert_allclose(m, _elementary(rpy), atol=1e-12)
        np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(m) == pytest.approx(1.0)
    # yaw 90: the IMU's x axis points along base_link's y
    assert ImuMounting((0, 0, math.pi / 2)).rotate((1, 0, 0)) == pytest.approx((0, 1, 0), abs=1e-12)
    # upside down: the IMU's z (its top) points down
    assert ImuMounting((math.pi, 0, 0)).rotate((0, 0, 1)) == pytest.approx((0, 0, -1), abs=1e-12)
    ident = ImuMounting()
    assert ident.identity and ident.to_base((1, 2, 3), (4, 5, 6)) == ((1, 2, 3), (4, 5, 6))


@pytest.mark.parametrize('bad', [(0.0, 0.0), (0.0, math.nan, 0.0), (1, 2, 3, 4)])
def test_bad_mounting_is_refused(bad):
    with pytest.raises(ValueError, match='three finite angles'):
        ImuMounting(bad)


def _flight(seed: int, n: int = 2000) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """Base-frame samples of a vehicle rocking gently (rates about x and y, gravity plus noise)."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        t = 1.0 + k * 1e-3
        gyro = np.array([0.2 * math.sin(2 * math.pi * 0.5 * t), 0.1 * math.cos(2 * math.pi * 0.3 * t), 0.05])
        accel = np.array([0.0, 0.0, 9.81]) + rng.normal(0.0, 0.05, 3)
        out.append((t, gyro + rng.normal(0.0, 0.002, 3), accel))
    return out


def _run(samples, mount: ImuMounting | None) -> tuple[list, Estimator]:
    est = Estimator(EstimatorParams())
    q_mocap = (math.cos(YAW_RAD / 2), 0.0, 0.0, math.sin(YAW_RAD / 2))
    outs = []
    for k, (t, gyro, accel) in enumerate(samples):
        if k % 4 == 0:
            est.update_mocap(t, (1.0, 2.0, 3.0), q_mocap)
        if mount is not None:
            gyro, accel = mount.to_base(gyro, accel)
        outs.append(est.update_imu(t, gyro, accel))
    return outs, est


def test_rotated_imu_with_its_mounting_gives_the_base_frame_estimate():
    base = _flight(seed=3)
    mount = ImuMounting(MOUNT_RPY)
    rt = np.array(mount.matrix).T     # base_link -> IMU frame: what the rotated IMU measures
    in_imu = [(t, rt @ g, rt @ a) for t, g, a in base]
    ref, _ = _run(base, None)
    fixed, _ = _run(in_imu, mount)
    wrong, _ = _run(in_imu, None)
    q_ref = np.array([o.q_wxyz for o in ref[-500:]])
    q_fix = np.array([o.q_wxyz for o in fixed[-500:]])
    np.testing.assert_allclose(q_fix, q_ref, atol=1e-9)
    np.testing.assert_allclose([o.accel_world_mps2 for o in fixed[-500:]], [o.accel_world_mps2 for o in ref[-500:]],
                               atol=1e-9)
    # without the mounting the accelerometer says the vehicle is upside down
    tilt_wrong = [2 * math.degrees(math.asin(min(1.0, math.hypot(o.q_wxyz[1], o.q_wxyz[2])))) for o in wrong[-100:]]
    assert min(tilt_wrong) > 90.0


def test_estimator_node_applies_the_mounting(rclpy_context, ros_env, tmp_path: Path):
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, qos_profile_sensor_data
    from sensor_msgs.msg import Imu

    from rosgraph_msgs.msg import Clock as ClockMsg

    from hdi_detector.system.processes import NodeSpec, ProcessGroup

    mount = ImuMounting(MOUNT_RPY)
    rt = np.array(mount.matrix).T
    with ProcessGroup(tmp_path, int(ros_env['ROS_DOMAIN_ID'])) as group:
        proc = group.start(NodeSpec('estimator_node', 'estimator_node', params={
            'use_sim_time': True, 'imu_mounting_rpy_rad': list(MOUNT_RPY)}))
        node = rclpy.create_node('mount_driver', context=rclpy_context)
        executor = SingleThreadedExecutor(context=rclpy_context)
        executor.add_node(node)
        got: dict[str, list] = {'odom': [], 'imu/data': []}
        node.create_subscription(Odometry, 'odom', got['odom'].append, QoSProfile(depth=500))   # reliable, as RViz
        node.create_subscription(Imu, 'imu/data', got['imu/data'].append, QoSProfile(depth=500))
        pub_imu = node.create_publisher(Imu, 'imu/data_raw', qos_profile_sensor_data)
        pub_mocap = node.create_publisher(PoseStamped, 'mocap/pose', qos_profile_sensor_data)
        # The node judges stamps against its sim clock (issue 20): /clock leads each sample, as sim_node does.
        pub_clock = node.create_publisher(ClockMsg, '/clock', 10)
        clock = ClockMsg()
        try:
            deadline = time.monotonic() + 30.0
            while time.monotonic() < deadline and proc.poll() is None and not (
                    pub_imu.get_subscription_count() and node.count_publishers('odom')):
                executor.spin_once(timeout_sec=0.05)
            assert proc.poll() is None and pub_imu.get_subscription_count(), group.log_text('estimator_node')
            clock.clock.sec = 1
            for _ in range(20):   # the node's clock at the first stamp before the stream starts
                pub_clock.publish(clock)
                executor.spin_once(timeout_sec=0.02)
            f_imu, w_imu = rt @ np.array([0.0, 0.0, 9.81]), rt @ np.array([1e-4, 0.0, 0.0])
            for k in range(300):
                sec, nsec = divmod(10**9 + k * 10**6, 10**9)
                clock.clock.sec, clock.clock.nanosec = sec, nsec
                pub_clock.publish(clock)
                if k % 4 == 0:
                    pose = PoseStamped()
                    pose.header.frame_id = 'map'
                    pose.header.stamp.sec, pose.header.stamp.nanosec = sec, nsec
                    pose.pose.position.z = 1.0
                    pose.pose.orientation.w, pose.pose.orientation.z = math.cos(YAW_RAD / 2), math.sin(YAW_RAD / 2)
                    pub_mocap.publish(pose)
                imu = Imu()
                imu.header.frame_id = 'imu_link'
                imu.header.stamp.sec, imu.header.stamp.nanosec = sec, nsec
                imu.orientation_covariance[0] = -1.0
                imu.angular_velocity.x, imu.angular_velocity.y, imu.angular_velocity.z = w_imu.tolist()
                imu.linear_acceleration.x, imu.linear_acceleration.y, imu.linear_acceleration.z = f_imu.tolist()
                pub_imu.publish(imu)
                executor.spin_once(timeout_sec=0.002)
            quiet = time.monotonic() + 2.0
            while time.monotonic() < quiet and len(got['odom']) < 200:
                executor.spin_once(timeout_sec=0.05)
        finally:
            executor.shutdown()
            node.destroy_node()
    assert len(got['odom']) >= 200, len(got['odom'])
    odom = got['odom'][-1]
    assert odom.header.frame_id == 'odom' and odom.child_frame_id == 'base_link'
    o = odom.pose.pose.orientation
    assert math.hypot(o.x, o.y) < math.sin(math.radians(1.0))          # level, not upside down
    assert yaw_of((o.w, o.x, o.y, o.z)) == pytest.approx(YAW_RAD, abs=math.radians(1.0))
    imu = got['imu/data'][-1]
    assert imu.header.frame_id == 'base_link'                            # rotated into the body frame
    assert imu.linear_acceleration.z == pytest.approx(9.81, abs=1e-9)
    assert odom.twist.twist.angular.x == pytest.approx(1e-4, abs=1e-12)
