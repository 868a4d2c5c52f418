"""estimator_node: Madgwick attitude fused with motion capture (thin ROS wrapper of hdi_detector.estimation).

Subscribes (qos_profile_sensor_data's best effort + volatile, queue depth 200):
  imu/data_raw  sensor_msgs/Imu          body FLU, REP-145, ~1 kHz; dt from header.stamp
  mocap/pose    geometry_msgs/PoseStamped world ENU, ~250 Hz
Publishes (reliable, depth 50, as imu_filter_madgwick and robot_localization publish: hdi_detector.nodes.qos; one
message each per accepted IMU sample, or for odom and accel one per state_rate_hz period when that is set, all with
the IMU sample's stamp):
  imu/data           sensor_msgs/Imu            the raw sample + orientation (imu_filter_madgwick convention);
                                                only while it has a subscriber (checked every 64 samples)
  odom               nav_msgs/Odometry          world -> base_link pose, body-frame twist, covariances
  state/accel_world  geometry_msgs/Vector3Stamped linear acceleration, world ENU, gravity removed [m/s^2]
  /diagnostics       diagnostic_msgs/DiagnosticArray 1 Hz: input rates, staleness, rejections (nodes.diagnostics)
Parameters: one per EstimatorParams field (same name, range and description), plus world_frame_id,
base_frame_id, mocap_frame_id, imu_mounting_rpy_rad, output_reliability, log_throttle_s, state_rate_hz,
io_loop (hdi_detector.nodes.sensor_loop), and max_future_stamp_s / max_stamp_age_s: a sample stamped beyond them
of this node's own clock (sim time under use_sim_time) is rejected and counted (``input_rejections``, issue 20),
as is a mocap position outside the flight volume. Parameter changes apply at once without resetting the state.

Covariances (row-major 6x6, [x, y, z, rot x, rot y, rot z]): position and linear velocity from the position Kalman
filter (isotropic, so identical in world and body frames); roll/pitch from EstimatorParams.tilt_sigma_rad (Madgwick
has no covariance: the simulator's measured error, rounded up); yaw from yaw_sigma_rad growing with mocap age at
yaw_drift_rps (pi^2 before any mocap); angular velocity gyro_noise_rps^2. Cross terms are zero (not estimated).
"""
from __future__ import annotations

import dataclasses
import math
import sys
import time
from collections import Counter
from dataclasses import dataclass

from geometry_msgs.msg import PoseStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, qos_profile_sensor_data
from sensor_msgs.msg import Imu

from hdi_detector.frames import MAP_FRAME, ODOM_FRAME
from hdi_detector.health import RateCheck
from hdi_detector.nodes.diagnostics import Diagnostics
from hdi_detector.nodes.node_main import run_node
from hdi_detector.nodes.qos import estimate_qos
from hdi_detector.estimation import Estimator, EstimatorParams
from hdi_detector.estimation.decimation import StateDecimator
from hdi_detector.estimation.mounting import ImuMounting
from hdi_detector.input_checks import CheckedInput, Limits, check_vector
from hdi_detector.nodes.node_guard import NodeClock, ParameterLockParams, StampGuardParams, lock_parameters, stamp_guard
from hdi_detector.nodes.parameters import LogThrottleParams, declare_parameters, param, read_parameters
from hdi_detector.nodes.sensor_loop import IoLoopParams, check_io_loop, spin_node, take
from hdi_detector.rosio.stamps import msg_stamp_ns, time_s


SENSOR_QUEUE_DEPTH = 200
DRAIN_LIMIT = 200


@dataclass(frozen=True)
class EstimatorNodeParams(IoLoopParams, StampGuardParams, LogThrottleParams, ParameterLockParams):
    """The node's own parameters (EstimatorParams, the estimator's tuning, are declared beside them)."""

    world_frame_id: str = param(ODOM_FRAME, 'frame_id of odom and state/accel_world (ENU; REP-105 odom, as '
                                'robot_localization)', read_only=True)
    mocap_frame_id: str = param(MAP_FRAME, 'frame_id mocap/pose is expected in (REP-105 map; taken as coinciding '
                                'with world_frame_id: the mocap-fused estimate does not drift, so no map -> odom '
                                'offset arises)', read_only=True)
    base_frame_id: str = param('base_link', 'child_frame_id of odom (FLU body)', read_only=True)
    # tf2_ros is not among the pip-installed ROS packages this project runs on, so the mounting is a parameter
    # (the static transform base_link <- imu a URDF or static_transform_publisher would give).
    imu_mounting_rpy_rad: tuple[float, ...] = param((0.0, 0.0, 0.0), (
        'rotation base_link <- IMU frame as URDF origin rpy [rad] (roll, pitch, yaw about fixed X, Y, Z); raw '
        'samples are rotated into base_link before estimation, and imu/data is then stamped base_frame_id'),
        read_only=True)
    state_rate_hz: float = param(0.0, (
        'Publish odom and state/accel_world at this rate (the first sample at or after each k / rate grid point, '
        'with the mean world acceleration since the last one), 0 = every IMU sample. Set it to the model\'s '
        'feature rate: the features stay the same and the feature node reads 20x fewer messages.'),
        (0.0, 1000.0), read_only=True)
    output_reliability: str = param('reliable', "QoS reliability of imu/data, odom, state/accel_world: 'reliable' "
                                    "(what RViz and robot_localization users expect) or 'best_effort'",
                                    read_only=True)


class EstimatorNode(Node):
    """IMU + mocap in, attitude / odometry / world acceleration out; every rejected sample counted and logged."""

    parameter_types = (EstimatorNodeParams, EstimatorParams)

    def __init__(self, **kwargs) -> None:
        """Declare parameters, build the estimator, create the endpoints (extra kwargs go to rclpy Node)."""
        super().__init__('estimator_node', **kwargs)
        self._fields = {f.name for f in dataclasses.fields(EstimatorParams)}
        p = declare_parameters(self, EstimatorNodeParams)
        self._estimator = Estimator(declare_parameters(self, EstimatorParams))   # ValueError: inconsistent
        self._mount = ImuMounting(list(p.imu_mounting_rpy_rad))
        self.io_loop = check_io_loop(p)
        # Stamps are judged against this node's own clock (sim time under use_sim_time), both ways.
        guard = stamp_guard(p)
        self._node_clock = NodeClock(self)
        self._limits = Limits()
        self.input_rejections: Counter[str] = Counter()
        self._imu_check = CheckedInput('imu', guard, self.input_rejections)
        self._mocap_check = CheckedInput('mocap', guard, self.input_rejections)
        state_rate_hz = p.state_rate_hz
        self._decimator = StateDecimator(state_rate_hz)
        self._throttle_s = p.log_throttle_s
        self.add_on_set_parameters_callback(self._on_set_parameters)

        world, base, self._mocap_frame = p.world_frame_id, p.base_frame_id, p.mocap_frame_id
        # Reused output messages: publish() serialises at once, so filling them in place is safe and saves
        # constructing three messages per 1 kHz sample.
        self._odom = Odometry()
        self._odom.header.frame_id = world
        self._odom.child_frame_id = base
        self._accel = Vector3Stamped()
        self._accel.header.frame_id = world
        self._pose_cov = self._odom.pose.covariance
        self._twist_cov = self._odom.twist.covariance
        self._gyro_var = -1.0

        out_qos = estimate_qos(p.output_reliability)
        self._pub_imu = self.create_publisher(Imu, 'imu/data', out_qos)
        self._pub_odom = self.create_publisher(Odometry, 'odom', out_qos)
        self._pub_accel = self.create_publisher(Vector3Stamped, 'state/accel_world', out_qos)
        # Sensor-data QoS (best effort, volatile) with a deeper queue: 200 ms of 1 kHz IMU survive the node being
        # descheduled (a loaded machine) instead of being overwritten after 5 samples; drain then catches up.
        sensor_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=SENSOR_QUEUE_DEPTH,
                                reliability=qos_profile_sensor_data.reliability,
                                durability=qos_profile_sensor_data.durability)
        self._imu_sub = self.create_subscription(Imu, 'imu/data_raw', self._on_imu, sensor_qos)
        self._mocap_sub = self.create_subscription(PoseStamped, 'mocap/pose', self._on_mocap, sensor_qos)
        self._mocap_frame_warned = False
        self._next_log_s: dict[str, float] = {}
        self.imu_samples_in = 0
        self._imu_listened = True
        self._events_logged = 0
        self.mocap_fixes_in = 0
        self.diagnostics = Diagnostics(self)
        self.diagnostics.add_rates('inputs', [RateCheck('imu/data_raw', lambda: self.imu_samples_in, stale_s=0.5),
                                             RateCheck('mocap/pose', lambda: self.mocap_fixes_in, stale_s=1.0)],
                                   extra=lambda: {f'rejected.{k}': v for k, v in self._estimator.rejections.items()})
        self.get_logger().info(f'estimating {world} -> {base} (beta {self._estimator.params.beta:g}, mocap timeout '
                               f'{self._estimator.params.mocap_timeout_s:g} s)')
        self.parameters_locked = lock_parameters(self, p.parameters_locked)

    # ------------------------------------------------------------------ parameters
    def _on_set_parameters(self, params) -> SetParametersResult:
        overrides = {p.name: p.value for p in params if p.name in self._fields}
        for p in params:
            if p.name == 'log_throttle_s':
                self._throttle_s = float(p.value)
        if not overrides:
            return SetParametersResult(successful=True)
        try:
            new = read_parameters(self, EstimatorParams, overrides)  # cross-field checks (accel thresholds ordering)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._estimator.set_params(new)
        self._gyro_var = -1.0
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ callbacks
    def _on_imu(self, msg: Imu) -> None:
        self._node_clock.refresh()
        self._process_imu(msg)
        self.drain()

    def _on_mocap(self, msg: PoseStamped) -> None:
        self._node_clock.refresh()
        self._process_mocap(msg)
        self.drain()

    def drain(self) -> None:
        """Process what else has already arrived before handing back to the executor, in stamp order.

        rclpy's SingleThreadedExecutor costs more CPU per callback (it rebuilds its wait set each time) than the
        estimator itself; taking the queued samples here amortises that over a burst. A backlog is merged by stamp
        (a fix goes in once the IMU has reached its stamp), so a burst of mocap never runs ahead of the IMU time. The
        bound keeps the executor serving the parameter services under a flood.
        """
        self._node_clock.refresh()  # one clock reading per batch: the samples are judged against it
        fix = None
        for _ in range(DRAIN_LIMIT):
            if fix is None:
                fix = take(self._mocap_sub)
            sample = take(self._imu_sub)
            if sample is None:
                if fix is None:
                    return
                self._process_mocap(fix)
                fix = None
                continue
            if fix is not None and msg_stamp_ns(fix) <= msg_stamp_ns(sample):
                self._process_mocap(fix)
                fix = None
            self._process_imu(sample)
        if fix is not None:
            self._process_mocap(fix)

    def _process_imu(self, msg: Imu) -> None:
        self.imu_samples_in += 1
        stamp = msg.header.stamp
        stamp_s = time_s(stamp)
        if not self._node_clock.accept(self._imu_check, stamp_s):
            self._warn_input(self._imu_check)
            return
        w, a = msg.angular_velocity, msg.linear_acceleration
        if not self._mount.identity:   # rotated in place: imu/data and odom's twist are then in base_link too
            (w.x, w.y, w.z), (a.x, a.y, a.z) = self._mount.to_base((w.x, w.y, w.z), (a.x, a.y, a.z))
            msg.header.frame_id = self._odom.child_frame_id
        est = self._estimator
        out = est.update_imu(stamp_s, (w.x, w.y, w.z), (a.x, a.y, a.z))
        if out is None:
            self._warn_rejection()
            return
        if est.event_count != self._events_logged:
            self._log_event()
        qw, qx, qy, qz = out.q_wxyz.tolist()
        px, py, pz = out.position_m.tolist()
        vx, vy, vz = out.velocity_mps.tolist()
        ex, ey, ez = out.accel_world_mps2.tolist()
        tilt_var = est.tilt_variance_rad2()
        yaw_var = est.yaw_variance_rad2(out.mocap_age_s)

        # imu/data: the raw message itself, with the orientation filled in (imu_filter_madgwick does the same).
        # Only while someone listens (checked every 64 samples): serialising a 1 kHz Imu nobody reads costs the
        # detection chain CPU, and on a small computer CPU time is latency.
        if self.imu_samples_in & 63 == 1:
            self._imu_listened = self._pub_imu.get_subscription_count() > 0
        if self._imu_listened:
            o = msg.orientation
            o.w, o.x, o.y, o.z = qw, qx, qy, qz
            oc = msg.orientation_covariance
            oc[0] = oc[4] = tilt_var
            oc[8] = yaw_var
            self._pub_imu.publish(msg)
        if not math.isfinite(out.mocap_age_s):
            # No mocap fix yet: the position is unknown, and a zero position would read downstream as a
            # metre-sized z error (a phantom pull). Attitude (imu/data) is valid from the first sample.
            return
        accel_out = self._decimator.push(out.stamp_s, (ex, ey, ez))
        if accel_out is None:
            return
        ex, ey, ez = accel_out

        odom = self._odom
        odom.header.stamp = stamp
        pose = odom.pose.pose
        pose.position.x, pose.position.y, pose.position.z = px, py, pz
        ori = pose.orientation
        ori.w, ori.x, ori.y, ori.z = qw, qx, qy, qz
        # Twist in the child (body FLU) frame: v_body = R^T v_world.
        r00, r01, r02 = 1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy - qw * qz), 2.0 * (qx * qz + qw * qy)
        r10, r11, r12 = 2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qx * qx + qz * qz), 2.0 * (qy * qz - qw * qx)
        r20, r21, r22 = 2.0 * (qx * qz - qw * qy), 2.0 * (qy * qz + qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy)
        lin = odom.twist.twist.linear
        lin.x = r00 * vx + r10 * vy + r20 * vz
        lin.y = r01 * vx + r11 * vy + r21 * vz
        lin.z = r02 * vx + r12 * vy + r22 * vz
        odom.twist.twist.angular = w
        pc = self._pose_cov
        pc[0] = pc[7] = pc[14] = est.position_variance_m2()
        pc[21] = pc[28] = tilt_var
        pc[35] = yaw_var
        tc = self._twist_cov
        tc[0] = tc[7] = tc[14] = est.velocity_variance_m2s2()
        if self._gyro_var < 0.0:
            self._gyro_var = est.params.gyro_noise_rps ** 2
            tc[21] = tc[28] = tc[35] = self._gyro_var
        self._pub_odom.publish(odom)

        acc = self._accel
        acc.header.stamp = stamp
        vec = acc.vector
        vec.x, vec.y, vec.z = ex, ey, ez
        self._pub_accel.publish(acc)

    def _process_mocap(self, msg: PoseStamped) -> None:
        self.mocap_fixes_in += 1
        stamp = msg.header.stamp
        stamp_s = time_s(stamp)
        p, q = msg.pose.position, msg.pose.orientation
        if not self._node_clock.accept(self._mocap_check, stamp_s):
            self._warn_input(self._mocap_check)
            return
        reason = check_vector((p.x, p.y, p.z), self._limits.position_abs_m)
        if reason:
            self._mocap_check.reject(reason)
            self._warn_input(self._mocap_check)
            return
        if not self._mocap_frame_warned and msg.header.frame_id not in ('', self._mocap_frame, self._odom.header.frame_id):
            self._mocap_frame_warned = True
            self.get_logger().warning(f'mocap/pose frame_id {msg.header.frame_id!r} is not mocap_frame_id '
                                      f'{self._mocap_frame!r}: treated as the ENU world frame anyway')
        # ROS x, y, z, w -> numpy order [w, x, y, z].
        if not self._estimator.update_mocap(stamp_s, (p.x, p.y, p.z), (q.w, q.x, q.y, q.z)):
            self._warn_rejection()

    def _warn_rejection(self) -> None:
        est = self._estimator
        self._warn_throttled('rejected a sample', est.last_rejection, est.rejections)

    def _warn_input(self, check: CheckedInput) -> None:
        self._warn_throttled('rejected an input before the estimator', check.last_reason, self.input_rejections)

    def _log_event(self) -> None:
        # Handled conditions (free fall, stamp gap, mocap timeout/reset): the sample was used, but say so.
        est = self._estimator
        self._events_logged = est.event_count
        self._warn_throttled('handled', est.last_event, est.events)

    def _warn_throttled(self, what: str, reason: str | None, counts: dict[str, int]) -> None:
        # Throttled here rather than with the logger's throttle_duration_sec: rclpy resolves the caller's source
        # location (inspect, file stats) on every call even when it then suppresses the message, ~100 us per call,
        # which a stream of bad 1 kHz samples cannot afford. Wall clock on purpose: with use_sim_time and a paused
        # /clock a node-clock throttle would stay silent. One throttle per kind of message.
        now = time.monotonic()
        if now < self._next_log_s.get(what, -math.inf):
            return
        self._next_log_s[what] = now + self._throttle_s
        text = ', '.join(f'{k} {v}' for k, v in counts.items() if v)
        self.get_logger().warning(f'{what} ({reason}); so far: {text}')

    @property
    def stream_subscriptions(self) -> tuple:
        """The IMU and mocap subscriptions (what the wait-set loop waits on)."""
        return (self._imu_sub, self._mocap_sub)

    @property
    def estimator(self) -> Estimator:
        """The estimator (tests and diagnostics read its counters)."""
        return self._estimator


def main(args: list[str] | None = None) -> int:
    """Run the node until Ctrl-C; exit status 2 on bad parameters (out of range or inconsistent)."""
    def summary(node: EstimatorNode) -> str:
        est = node.estimator
        return (f'IMU samples in {node.imu_samples_in}, mocap fixes in {node.mocap_fixes_in}; '
                f'rejections: {est.rejections}; input rejections: {dict(node.input_rejections)}; '
                f'events: {est.events}')

    # rclpy's experimental EventsExecutor (Jazzy) was tried and rejected: it delivered nothing to this node and
    # ignored SIGINT.
    return run_node('estimator_node', EstimatorNode, args=args, spin=spin_node,
                    start_errors=(ValueError, ParameterException), start_exit=2, start_what='bad parameters',
                    summary=summary)


if __name__ == '__main__':
    sys.exit(main())
