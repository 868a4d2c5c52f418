"""estimator_node over real DDS (loopback): raw IMU + mocap from this process in, imu/data, odom, accel_world out."""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu

from hdi_detector.estimation import EstimatorParams
from hdi_detector.geometry import wrap_angle_array, yaw_of
from hdi_detector.system.processes import NodeSpec, ProcessGroup

N_IMU = 240
NAN_AT = 100          # this sample carries NaN: no output for its stamp
DUPLICATE_AT = 200    # this sample repeats the previous stamp: rejected
# Stamps the node must judge against its own (sim) clock and reject (issue 20): far future, a forward jump
# beyond max_future_stamp_s, too old, and zero.
BAD_STAMP_NS = {150: 1000 * 10**9, 160: 500_000_000, 170: -5 * 10**9, 180: None}
YAW_RAD = math.radians(30.0)
POSITION = (1.0, 2.0, 3.0)


def _imu(k: int, stamp_ns: int) -> Imu:
    msg = Imu()
    msg.header.frame_id = 'base_link'
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 10**9)
    msg.orientation_covariance[0] = -1.0  # raw: no orientation
    msg.angular_velocity.x = 1e-4  # tiny rates (ahrs' exact-zero quirk is not at stake here)
    msg.linear_acceleration.z = math.nan if k == NAN_AT else 9.81
    return msg


def _mocap(stamp_ns: int) -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = 'map'
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 10**9)
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = POSITION
    msg.pose.orientation.w = math.cos(YAW_RAD / 2)
    msg.pose.orientation.z = math.sin(YAW_RAD / 2)
    return msg


def _stamp_ns(header) -> int:
    return header.stamp.sec * 10**9 + header.stamp.nanosec


@pytest.fixture(params=['waitset', 'executor'])
def estimator_process(request, ros_env, tmp_path: Path):
    """estimator_node as its own process (both receive loops), in sim time: the test's /clock drives its clock."""
    with ProcessGroup(tmp_path, int(ros_env['ROS_DOMAIN_ID'])) as group:
        group.start(NodeSpec('estimator_node', 'estimator_node',
                             params={'use_sim_time': True, 'log_throttle_s': 0.0, 'beta': 0.1,
                                     'io_loop': request.param}))
        yield group


def test_node_fuses_imu_and_mocap_over_dds(rclpy_context, estimator_process) -> None:
    group = estimator_process
    proc = group.procs['estimator_node']
    node = rclpy.create_node('estimator_node_test_driver', context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    got: dict[str, dict[int, object]] = {'imu/data': {}, 'odom': {}, 'state/accel_world': {}}
    for topic, msg_type in (('imu/data', Imu), ('odom', Odometry), ('state/accel_world', Vector3Stamped)):
        # Best effort like the publisher, with a deep queue: this process drains three topics between sends.
        node.create_subscription(msg_type, topic, lambda m, t=topic: got[t].__setitem__(_stamp_ns(m.header), m),
                                 QoSProfile(depth=2 * N_IMU, reliability=ReliabilityPolicy.BEST_EFFORT))
    pub_imu = node.create_publisher(Imu, 'imu/data_raw', qos_profile_sensor_data)
    pub_mocap = node.create_publisher(PoseStamped, 'mocap/pose', qos_profile_sensor_data)
    pub_clock = node.create_publisher(Clock, '/clock', 10)
    try:
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and proc.poll() is None and not (
                pub_imu.get_subscription_count() and pub_mocap.get_subscription_count()
                and pub_clock.get_subscription_count() and all(node.count_publishers(t) for t in got)):
            executor.spin_once(timeout_sec=0.05)
        assert proc.poll() is None, 'estimator_node exited early'
        assert pub_imu.get_subscription_count() and all(node.count_publishers(t) for t in got)

        t0_ns = 1_000_000_000  # stamps from 1 s: a sim-time-like clock unrelated to wall time
        # The node's /clock reader may match our writer after ours matched it (discovery is asymmetric): give
        # it the start time for a moment first, or its first samples are judged against a clock still at 0.
        warm = Clock()
        warm.clock.sec = 1
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            pub_clock.publish(warm)
            executor.spin_once(timeout_sec=0.02)
        sent = []
        for k in range(N_IMU):
            stamp_ns = t0_ns + (k - 1 if k == DUPLICATE_AT else k) * 1_000_000
            if k % 4 == 0:
                clock = Clock()
                clock.clock.sec, clock.clock.nanosec = divmod(stamp_ns, 10**9)
                pub_clock.publish(clock)  # like sim_node: the clock, then the samples of its tick
                pub_mocap.publish(_mocap(stamp_ns))
            if k in BAD_STAMP_NS:
                offset = BAD_STAMP_NS[k]
                pub_imu.publish(_imu(k, 0 if offset is None else stamp_ns + offset))
            pub_imu.publish(_imu(k, stamp_ns))
            if k not in (NAN_AT, DUPLICATE_AT):
                sent.append(stamp_ns)
            # Paced (about 500 Hz wall) so the node's best-effort input queue never overflows on a loaded machine.
            executor.spin_once(timeout_sec=0.002)
            for _ in range(3):
                executor.spin_once(timeout_sec=0.0)
        # Collect until everything is in, or nothing more has come for 1 s (best effort may lose a few).
        deadline = time.monotonic() + 5.0
        quiet_until, seen = time.monotonic() + 1.0, -1
        while time.monotonic() < min(deadline, quiet_until) and min(len(v) for v in got.values()) < len(sent):
            executor.spin_once(timeout_sec=0.05)
            total = sum(len(v) for v in got.values())
            if total != seen:
                seen, quiet_until = total, time.monotonic() + 1.0
    finally:
        executor.shutdown()
        node.destroy_node()

    # Best effort over loopback loses nothing in practice; allow a little for a loaded machine.
    for topic, by_stamp in got.items():
        assert len(by_stamp) >= 0.9 * len(sent), (topic, len(by_stamp), len(sent))
        assert set(by_stamp) <= set(sent), f'{topic}: output for a rejected sample'
    nan_stamp = t0_ns + NAN_AT * 1_000_000
    assert nan_stamp not in got['odom']

    last = max(set(got['odom']) & set(got['state/accel_world']) & set(got['imu/data']))
    odom: Odometry = got['odom'][last]
    assert odom.header.frame_id == 'odom' and odom.child_frame_id == 'base_link'
    p = odom.pose.pose.position
    assert (p.x, p.y, p.z) == pytest.approx(POSITION, abs=0.01)
    o = odom.pose.pose.orientation
    assert yaw_of((o.w, o.x, o.y, o.z)) == pytest.approx(YAW_RAD, abs=math.radians(0.5))
    assert math.hypot(o.x, o.y) < math.sin(math.radians(0.5))  # level (the accelerometer said so)
    cov = odom.pose.covariance
    assert 0.0 < cov[0] < 1e-4 and cov[0] == cov[7] == cov[14] and cov[35] > 0.0
    assert odom.twist.covariance[0] > 0.0 and odom.twist.covariance[35] > 0.0
    accel: Vector3Stamped = got['state/accel_world'][last]
    assert accel.header.frame_id == 'odom'
    assert math.hypot(accel.vector.x, accel.vector.y, accel.vector.z) < 0.01  # gravity removed
    imu: Imu = got['imu/data'][last]
    assert imu.header.frame_id == 'base_link' and imu.linear_acceleration.z == 9.81  # raw copied through
    assert (imu.orientation.w, imu.orientation.z) == (o.w, o.z)
    assert imu.orientation_covariance[0] > 0.0  # orientation present now (raw had -1)

    assert group.stop('estimator_node') == 0
    text = group.log_text('estimator_node')
    assert "'imu_nonfinite': 1" in text and "'imu_duplicate_stamp': 1" in text, text
    assert "'imu.future_stamp': 2" in text and "'imu.stale_stamp': 2" in text, text
    assert 'rejected a sample (imu_nonfinite); so far: imu_nonfinite 1' in text


def test_node_parameters_have_descriptors_and_retune_live(rclpy_context) -> None:
    """Every EstimatorParams field is a ROS parameter with description and range; changes apply without a reset;
    out-of-range or inconsistent values are refused."""
    from rclpy.parameter import Parameter

    from hdi_detector.nodes.estimator_node import EstimatorNode

    node = EstimatorNode(context=rclpy_context)
    try:
        d = node.describe_parameter('beta')
        assert d.description and d.floating_point_range[0].from_value > 0.0
        assert node.describe_parameter('mocap_outlier_reset_count').integer_range[0].from_value == 1
        assert node.get_parameter('mocap_timeout_s').value == 0.1
        assert node.set_parameters([Parameter('beta', value=0.05)])[0].successful
        assert node.estimator.params.beta == 0.05
        assert not node.set_parameters([Parameter('beta', value=50.0)])[0].successful  # outside the range
        # In range on its own, but above accel_max_mps2: the cross-field check refuses it.
        assert not node.set_parameters([Parameter('accel_max_correction_mps2', value=400.0)])[0].successful
        assert node.estimator.params.accel_max_correction_mps2 == EstimatorParams().accel_max_correction_mps2
    finally:
        node.destroy_node()


def test_node_counts_and_survives_bad_messages(rclpy_context) -> None:
    """Bad samples straight into the callback: counted, no output, no exception; free fall is logged as handled."""
    from hdi_detector.nodes.estimator_node import EstimatorNode

    node = EstimatorNode(context=rclpy_context)
    try:
        base_ns = time.time_ns()  # the node runs on wall time here: stamps near its clock
        node._node_clock.refresh()
        for k, (az, wx) in enumerate([(9.81, 0.0), (math.nan, 0.0), (9.81, math.inf), (0.0, 0.1), (9.81, 0.0)]):
            node._process_imu(_imu(0, base_ns + k * 1_000_000) if az == 9.81 and wx == 0.0 else
                              _bad_imu(base_ns + k * 1_000_000, az, wx))
        est = node.estimator
        assert est.rejections['imu_nonfinite'] == 2 and est.events['accel_free_fall'] == 1
        # Stamps against the node's clock: the future, the past, zero; and a mocap fix outside the flight volume.
        for stamp_ns in (base_ns + 10**12, base_ns - 5 * 10**9, 0):
            node._process_imu(_imu(0, stamp_ns))
            node._process_mocap(_mocap(stamp_ns))
        far = _mocap(base_ns + 6_000_000)
        far.pose.position.z = 1e300
        node._process_mocap(far)
        assert dict(node.input_rejections) == {'imu.future_stamp': 1, 'imu.stale_stamp': 2, 'mocap.future_stamp': 1,
                                               'mocap.stale_stamp': 2, 'mocap.out_of_range': 1}
        assert node.imu_samples_in == 8 and not est.has_mocap
    finally:
        node.destroy_node()


def _bad_imu(stamp_ns: int, az: float, wx: float) -> Imu:
    msg = _imu(0, stamp_ns)
    msg.linear_acceleration.z = az
    msg.angular_velocity.x = wx
    return msg


@pytest.mark.parametrize('bad', ['beta:=50.0', 'accel_max_correction_mps2:=400.0', 'beta:=1'])
def test_node_exits_clearly_on_bad_parameters(ros_env, bad: str) -> None:
    """Out of range, inconsistent with another parameter, or the wrong type: a one-line reason and exit code 2."""
    import subprocess

    from hdi_detector.system.processes import executable

    done = subprocess.run([executable('estimator_node'), '--ros-args', '-p', bad], env=ros_env,
                          capture_output=True, text=True, timeout=30)
    assert done.returncode == 2, done.stderr
    assert 'estimator_node: bad parameters:' in done.stderr and bad.split(':=')[0] in done.stderr


def _n_matched(est: dict[int, Odometry], truth: dict[int, Odometry]) -> int:
    """Ground-truth stamps (250 Hz) with an estimate, after the first second of estimates."""
    if not est:
        return 0
    first = min(est) + 1_000_000_000
    return sum(1 for k in truth if k >= first and k in est)


def test_node_on_live_simulator(rclpy_context, ros_env, tmp_path: Path) -> None:
    """sim_node (its /clock, IMU, mocap) -> estimator_node (use_sim_time) over DDS: odom against ground_truth/odom
    matched by stamp. Same bounds as the offline accuracy tests (hover: tilt < 1 deg, yaw < 2 deg)."""
    from hdi_detector.estimation.quaternion import euler_zyx_from_q

    node = rclpy.create_node('estimator_live_check', context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    est: dict[int, Odometry] = {}
    truth: dict[int, Odometry] = {}
    qos = QoSProfile(depth=10000, reliability=ReliabilityPolicy.BEST_EFFORT)
    node.create_subscription(Odometry, 'odom', lambda m: est.__setitem__(_stamp_ns(m.header), m), qos)
    node.create_subscription(Odometry, 'ground_truth/odom', lambda m: truth.__setitem__(_stamp_ns(m.header), m), qos)
    with ProcessGroup(tmp_path, int(ros_env['ROS_DOMAIN_ID'])) as group:
        group.start(NodeSpec('estimator_node', 'estimator_node', params={'use_sim_time': True}))
        group.start(NodeSpec('sim_node', 'sim_node', params={'scenario': 'hover', 'seed': 1}))
        try:
            deadline = time.monotonic() + 30.0
            while not est and time.monotonic() < deadline and not group.dead():
                executor.spin_once(timeout_sec=0.05)
            # Until 2.4 s of matched samples after the first second (sim time: a loaded machine slows sim_node down).
            end = time.monotonic() + 25.0
            while time.monotonic() < end and not group.dead() and _n_matched(est, truth) < 600:
                for _ in range(50):
                    executor.spin_once(timeout_sec=0.01)
        finally:
            executor.shutdown()
            node.destroy_node()
        assert not group.dead(), (group.log_text('sim_node')[-2000:], group.log_text('estimator_node')[-2000:])
    first = min(est) + 1_000_000_000  # after the first second of estimates
    common = sorted(k for k in set(est) & set(truth) if k >= first)
    assert len(common) > 400, (len(est), len(truth), len(common))

    def quats(msgs):
        return np.array([[m.pose.pose.orientation.w, m.pose.pose.orientation.x, m.pose.pose.orientation.y,
                          m.pose.pose.orientation.z] for m in msgs])

    err = euler_zyx_from_q(quats(est[k] for k in common)) - euler_zyx_from_q(quats(truth[k] for k in common))
    err[:, 2] = wrap_angle_array(err[:, 2])
    rms_deg = np.degrees(np.sqrt(np.mean(err ** 2, axis=0)))
    assert rms_deg[0] < 1.0 and rms_deg[1] < 1.0 and rms_deg[2] < 2.0, rms_deg
    pos_err = np.array([[est[k].pose.pose.position.z - truth[k].pose.pose.position.z] for k in common])
    assert np.sqrt(np.mean(pos_err ** 2)) < 0.005
