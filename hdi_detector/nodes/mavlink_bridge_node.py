"""mavlink_bridge_node: a PX4 / ArduPilot autopilot as the pipeline's sensor source (thin wrapper of MavlinkBridge).

Publishes (the simulator's live topics, REP-103: world ENU, body FLU; stamps = autopilot time mapped to ROS time):
  imu/data_raw    sensor_msgs/Imu                  qos_profile_sensor_data; HIGHRES_IMU or SCALED_IMU; frame base_link;
                                                   orientation_covariance[0] = -1 (raw: no orientation)
  mocap/pose      geometry_msgs/PoseStamped        qos_profile_sensor_data; LOCAL_POSITION_NED + ATTITUDE_QUATERNION
  motor_commands  hdi_detector_msgs/MotorCommands  qos_profile_sensor_data; ACTUATOR_OUTPUT_STATUS or SERVO_OUTPUT_RAW
  setpoint        geometry_msgs/PoseStamped        reliable; POSITION_TARGET_LOCAL_NED (position + yaw)
  /diagnostics    diagnostic_msgs/DiagnosticArray  reliable; link state, heartbeat age, clock offset, counters;
                                                   every diagnostics_period_s and at once on a link change
Subscribes (only with forward_mocap:=true):
  <mocap_input_topic> geometry_msgs/PoseStamped (ENU) -> ATT_POS_MOCAP to the autopilot

MAVLink is read on a thread of its own (select with a short timeout, then a non-blocking drain), which
also publishes; the executor only runs the diagnostics timer and the mocap subscription, so nothing
blocks it. A lock serialises every use of the (single-threaded) MavlinkBridge.
"""
from __future__ import annotations

import math
import sys
import threading
import time
from dataclasses import dataclass

from geometry_msgs.msg import PoseStamped
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.time import Time
from sensor_msgs.msg import Imu

from hdi_detector.health import ERROR, OK, WARN, Status
from hdi_detector.nodes.diagnostics import Diagnostics
from hdi_detector.nodes.node_main import run_node
from hdi_detector.nodes.parameters import config_from, declare_parameters, param
from hdi_detector.mavlink.bridge import MavlinkBridge
from hdi_detector.mavlink.samples import (AttitudeSample, BridgeConfig, ImuSample, LinkEvent, LinkState, MotorSample,
                                          PoseSample, SetpointSample)
from hdi_detector.rosio.cdr import CdrTemplate, fielddefs_from_rclpy, rclpy_msgtype
from hdi_detector.rosio.stamps import header_s, stamp_ns, time_ns
from hdi_detector_msgs.msg import MotorCommands

_BATCH = 8  # messages decoded per lock hold in the reader thread
_BATCHES_PER_SUPERVISION = 64
_LEVELS = {LinkState.UP: OK, LinkState.WAITING: WARN, LinkState.LOST: ERROR, LinkState.DISCONNECTED: ERROR}


_B = BridgeConfig   # the defaults are its own where it has the field


# Every parameter is read once at start-up (the link is built from them), hence read-only: a runtime change
# would be accepted and silently ignored otherwise.
@dataclass(frozen=True)
class MavlinkBridgeNodeParams:
    """mavlink_bridge_node's parameters (all read-only); the fields named like BridgeConfig's make it."""

    connection: str = param(_B.connection, (
        'MAVLink connection: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, or a serial device '
        '(/dev/ttyACM0, /dev/ttyUSB0:921600). udpin/tcpin listen on HOST only: the default is loopback (an autopilot '
        'on this computer, or PX4 SITL); give the one interface the autopilot is on, never 0.0.0.0 on a vehicle '
        'whose other networks are not trusted (anyone reaching it can inject IMU and setpoints)'), read_only=True)
    baud: int = param(_B.baud, 'Serial baud rate (serial devices only)', (1200, 12_000_000), read_only=True)
    source_system: int = param(_B.source_system, "Our MAVLink system id (normally the vehicle's)", (1, 255),
                               read_only=True)
    source_component: int = param(_B.source_component, 'Our MAVLink component id (192 = '
                                  'MAV_COMP_ID_ONBOARD_COMPUTER2; the MAVLink gripper backend uses 191)', (1, 255),
                                  read_only=True)
    target_system: int = param(_B.target_system, 'Autopilot system id; 0 = lock onto the first autopilot heartbeat',
                               (0, 255), read_only=True)
    target_component: int = param(_B.target_component, 'Autopilot component id (1 = MAV_COMP_ID_AUTOPILOT1); 0 = '
                                  'any', (0, 255), read_only=True)
    heartbeat_timeout_s: float = param(_B.heartbeat_timeout_s, 'Link declared lost after this long without an '
                                       'autopilot heartbeat [s]', (0.05, 60.0), read_only=True)
    heartbeat_period_s: float = param(_B.heartbeat_period_s, 'Period of our own HEARTBEAT to the autopilot [s]',
                                      (0.05, 10.0), read_only=True)
    reconnect_period_s: float = param(_B.reconnect_period_s, 'While lost or unopened: reopen the connection this '
                                      'often [s]', (0.05, 60.0), read_only=True)
    time_window_s: float = param(_B.time_window_s, 'Sliding window of the min(receive - autopilot time) clock '
                                 'offset [s]', (0.1, 600.0), read_only=True)
    reboot_backstep_s: float = param(_B.reboot_backstep_s, 'Autopilot time going back by more than this = reboot '
                                     '[s]', (0.001, 3600.0), read_only=True)
    pwm_min_us: float = param(_B.pwm_min_us, 'Actuator output value mapped to command 0 (PWM us; 0.0 for outputs '
                              'already normalised)', (-3000.0, 3000.0), read_only=True)
    pwm_max_us: float = param(_B.pwm_max_us, 'Actuator output value mapped to command 1 (PWM us; 1.0 for outputs '
                              'already normalised)', (-3000.0, 3000.0), read_only=True)
    motor_map: tuple[int, ...] = param(_B.motor_map, (
        '1-based autopilot output channel of our motors 1..4 (MotorCommands.msg numbering); default [4, 2, 3, 1] '
        'keeps spin direction on a PX4/ArduPilot quad-x, [2, 4, 1, 3] keeps positions'), read_only=True)
    imu_source: str = param(_B.imu_source, "'auto' (HIGHRES_IMU once seen, else SCALED_IMU), 'highres' or 'scaled'",
                            read_only=True)
    imu_instance: int = param(_B.imu_instance, 'HIGHRES_IMU id (IMU instance) to publish', (0, 255), read_only=True)
    motor_source: str = param(_B.motor_source, "'auto' (ACTUATOR_OUTPUT_STATUS once seen), 'actuator_output_status' "
                              "or 'servo_output_raw'", read_only=True)
    attitude_max_age_s: float = param(_B.attitude_max_age_s, 'mocap/pose needs an attitude within this of the '
                                      'position [s]', (0.001, 10.0), read_only=True)
    answer_timesync: bool = param(_B.answer_timesync, "Answer the autopilot's TIMESYNC requests with our ROS time",
                                  read_only=True)
    forward_mocap: bool = param(False, 'Forward mocap_input_topic to the autopilot as ATT_POS_MOCAP (as MAVROS '
                                'mocap)', read_only=True)
    mocap_input_topic: str = param('mocap/external_pose', 'External (e.g. VRPN) pose to forward, ENU world',
                                   read_only=True)
    imu_rate_hz: float = param(0.0, 'Stream rate requested for the IMU message on link up; 0 = leave', (0.0, 2000.0),
                               read_only=True)
    attitude_rate_hz: float = param(0.0, 'Rate requested for ATTITUDE_QUATERNION; 0 = leave', (0.0, 2000.0),
                                    read_only=True)
    position_rate_hz: float = param(0.0, 'Rate requested for LOCAL_POSITION_NED; 0 = leave', (0.0, 2000.0),
                                    read_only=True)
    motor_rate_hz: float = param(0.0, 'Rate requested for the motor output message; 0 = leave', (0.0, 2000.0),
                                 read_only=True)
    setpoint_rate_hz: float = param(0.0, 'Rate requested for POSITION_TARGET_LOCAL_NED; 0 = leave', (0.0, 2000.0),
                                    read_only=True)
    frame_id: str = param('base_link', 'frame_id of imu/data_raw and motor_commands (FLU body)', read_only=True)
    world_frame_id: str = param('map', 'frame_id of mocap/pose and setpoint (ENU; REP-105 map, as MAVROS '
                                'local_position)', read_only=True)
    diagnostics_period_s: float = param(1.0, 'Period of the diagnostics message [s]', (0.05, 60.0), read_only=True)
    poll_timeout_s: float = param(0.01, 'Reader thread: select timeout (bounds supervision latency) [s]',
                                  (0.0005, 1.0), read_only=True)


def _rates(p: MavlinkBridgeNodeParams) -> dict[str, float]:
    imu = 'SCALED_IMU' if p.imu_source == 'scaled' else 'HIGHRES_IMU'
    motor = 'SERVO_OUTPUT_RAW' if p.motor_source == 'servo_output_raw' else 'ACTUATOR_OUTPUT_STATUS'
    wanted = {imu: p.imu_rate_hz, 'ATTITUDE_QUATERNION': p.attitude_rate_hz, 'LOCAL_POSITION_NED': p.position_rate_hz,
              motor: p.motor_rate_hz, 'POSITION_TARGET_LOCAL_NED': p.setpoint_rate_hz}
    return {name: rate for name, rate in wanted.items() if rate > 0.0}


def config_from_parameters(p: MavlinkBridgeNodeParams) -> BridgeConfig:
    """BridgeConfig from the node's parameter values (raises ValueError on an inconsistent set)."""
    return config_from(BridgeConfig, p, message_rates_hz=_rates(p))


def _clamped_ns(stamp_s: float) -> int:
    # Clamped at 0: in sim time before the first /clock the mapped stamps sit at or just below zero.
    return max(stamp_ns(stamp_s), 0)


def _stamp(stamp_s: float):
    return Time(nanoseconds=_clamped_ns(stamp_s)).to_msg()


_PROBE_NS = 1_234_567_890_123_456_789
_PROBES = {Imu: ((0.125, -0.25, 0.5), (1.5, -2.5, 9.75)), PoseStamped: ((1.0, -2.0, 3.0), (0.5, -0.5, 0.5, 0.5)),
           MotorCommands: ((0.125, 0.25, 0.5, 0.75),)}


def _probe_matches(msg, msg_type) -> bool:
    stamp_ok = time_ns(msg.header.stamp) == _PROBE_NS
    groups = _PROBES[msg_type]
    if msg_type is Imu:
        w, a = msg.angular_velocity, msg.linear_acceleration
        values = ((w.x, w.y, w.z), (a.x, a.y, a.z))
    elif msg_type is PoseStamped:
        p, o = msg.pose.position, msg.pose.orientation
        values = ((p.x, p.y, p.z), (o.x, o.y, o.z, o.w))
    else:
        values = (tuple(float(u) for u in msg.commands),)
    return stamp_ok and values == groups


class MavlinkBridgeNode(Node):
    """See the module doc."""

    parameter_types = (MavlinkBridgeNodeParams,)

    def __init__(self, **kwargs) -> None:
        """Declare parameters, build the bridge, start the reader thread (extra kwargs go to rclpy Node)."""
        super().__init__('mavlink_bridge_node', **kwargs)
        p = declare_parameters(self, MavlinkBridgeNodeParams)
        clock = self.get_clock()
        # Stamps on the node clock (sim time works); supervision on the monotonic clock (never stalls). Without
        # sim time the ROS clock is the system clock: read it directly (rclpy's Clock.now() costs ~15 us).
        sim_time = bool(self.get_parameter('use_sim_time').value)
        now_s = (lambda: clock.now().nanoseconds * 1e-9) if sim_time else time.time
        self.bridge = MavlinkBridge(config_from_parameters(p), now_s=now_s)
        self._frame_id, self._world_frame_id, self._poll_timeout_s = p.frame_id, p.world_frame_id, p.poll_timeout_s
        self._lock = threading.Lock()
        self._published: dict[str, int] = {'imu/data_raw': 0, 'mocap/pose': 0, 'motor_commands': 0, 'setpoint': 0}
        self._last_rejected = 0

        self._pub_imu = self.create_publisher(Imu, 'imu/data_raw', qos_profile_sensor_data)
        self._pub_pose = self.create_publisher(PoseStamped, 'mocap/pose', qos_profile_sensor_data)
        self._pub_motors = self.create_publisher(MotorCommands, 'motor_commands', qos_profile_sensor_data)
        self._pub_setpoint = self.create_publisher(PoseStamped, 'setpoint', 10)
        if p.forward_mocap:
            self.create_subscription(PoseStamped, p.mocap_input_topic, self._on_mocap, qos_profile_sensor_data)
        self.diagnostics = Diagnostics(self, p.diagnostics_period_s)
        self.diagnostics.add(self._link_status)

        # Reused messages: publish() serialises at once, so refilling them is safe (and cheaper at 1 kHz).
        self._imu = Imu()
        self._imu.header.frame_id = self._frame_id
        self._imu.orientation_covariance[0] = -1.0  # REP-145 raw IMU: no orientation estimate
        self._pose = PoseStamped()
        self._pose.header.frame_id = self._world_frame_id
        self._setpoint = PoseStamped()
        self._setpoint.header.frame_id = self._world_frame_id
        self._motors = MotorCommands()
        self._motors.header.frame_id = self._frame_id
        # High-rate topics publish pre-serialised CDR with the numbers written in (rosio.cdr.CdrTemplate):
        # measured here 27 us per Imu instead of 60 to 180 us through the message object.
        self._fast_imu = self._fast_template(Imu, self._imu, ('angular_velocity', 'linear_acceleration'))
        self._fast_pose = self._fast_template(PoseStamped, self._pose, ('pose.position', 'pose.orientation'))
        self._fast_motors = self._fast_template(MotorCommands, self._motors, ('commands',))

        self._running = True
        self._thread = threading.Thread(target=self._reader, name='mavlink_reader', daemon=True)
        self._thread.start()
        mocap = f', forwarding {p.mocap_input_topic} as ATT_POS_MOCAP' if p.forward_mocap else ''
        if self.bridge.spec.listens_on_every_interface:
            self.get_logger().warning(f'MAVLink bridge listens on every interface ({self.bridge.spec.describe()}): '
                                      'anyone who can reach this computer can inject IMU, pose and setpoints; '
                                      'bind the autopilot\'s interface instead (doc/security.md)')
        self.get_logger().info(f'MAVLink on {self.bridge.spec.describe()} (heartbeat timeout '
                               f'{self.bridge.config.heartbeat_timeout_s:g} s, motor_map '
                               f'{list(self.bridge.motors.motor_map)}){mocap}')

    # ------------------------------------------------------------------ reader thread
    def _reader(self) -> None:
        bridge, lock = self.bridge, self._lock
        while self._running:
            try:
                bridge.wait(self._poll_timeout_s)  # blocks outside the lock: mocap forwarding stays free
                for _ in range(_BATCHES_PER_SUPERVISION):  # bounded: a flood cannot starve supervision
                    # Small batches: a burst is published as it is decoded, not after the whole drain.
                    with lock:
                        outputs = bridge.poll(_BATCH)
                    for out in outputs:
                        self._publish(out)
                    if not outputs:
                        break
                with lock:
                    events = bridge.supervise()
                for event in events:
                    self._on_event(event)
            except Exception as exc:  # noqa: BLE001 - the reader must survive anything; counted and logged
                with lock:
                    bridge.counters['internal_errors'] += 1
                self.get_logger().error(f'reader error: {exc!r}', throttle_duration_sec=5.0)
                time.sleep(self._poll_timeout_s)

    def _fast_template(self, msg_type, template_msg, fields: tuple[str, ...]) -> CdrTemplate | None:
        """A checked CDR template (deserialising a filled probe must give the probe back), else None."""
        try:
            template = CdrTemplate(fielddefs_from_rclpy(msg_type), rclpy_msgtype(msg_type),
                                   serialize_message(template_msg), fields)
            if _probe_matches(deserialize_message(template.fill(_PROBE_NS, *_PROBES[msg_type]), msg_type), msg_type):
                return template
        except Exception as exc:  # noqa: BLE001 - any surprise in the layout: publish the ordinary way
            self.get_logger().warning(f'fast {msg_type.__name__} publishing unavailable ({exc!r})')
            return None
        self.get_logger().warning(f'fast {msg_type.__name__} publishing unavailable (CDR layout differs)')
        return None

    def _publish(self, out: object) -> None:
        if isinstance(out, ImuSample):
            w, a = out.angular_velocity_rps, out.linear_acceleration_mps2
            if self._fast_imu is not None:
                self._pub_imu.publish(self._fast_imu.fill(_clamped_ns(out.stamp_s), w.tolist(), a.tolist()))
            else:
                m = self._imu
                m.header.stamp = _stamp(out.stamp_s)
                m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = w.tolist()
                m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = a.tolist()
                self._pub_imu.publish(m)
            self._published['imu/data_raw'] += 1
        elif isinstance(out, PoseSample):
            pos, q = out.position_m.tolist(), out.q_wxyz.tolist()
            xyzw = (q[1], q[2], q[3], q[0])  # numpy [w, x, y, z] -> ROS x, y, z, w fields
            if self._fast_pose is not None:
                self._pub_pose.publish(self._fast_pose.fill(_clamped_ns(out.stamp_s), pos, xyzw))
            else:
                m = self._pose
                m.header.stamp = _stamp(out.stamp_s)
                m.pose.position.x, m.pose.position.y, m.pose.position.z = pos
                o = m.pose.orientation
                o.x, o.y, o.z, o.w = xyzw
                self._pub_pose.publish(m)
            self._published['mocap/pose'] += 1
        elif isinstance(out, MotorSample):
            u = out.commands.tolist()
            if self._fast_motors is not None:
                self._pub_motors.publish(self._fast_motors.fill(_clamped_ns(out.stamp_s), u))
            else:
                m = self._motors
                m.header.stamp = _stamp(out.stamp_s)
                m.commands = u
                self._pub_motors.publish(m)
            self._published['motor_commands'] += 1
        elif isinstance(out, SetpointSample):
            m = self._setpoint
            m.header.stamp = _stamp(out.stamp_s)
            pos = out.position_m
            m.pose.position.x, m.pose.position.y, m.pose.position.z = float(pos[0]), float(pos[1]), float(pos[2])
            half = 0.5 * out.yaw_rad
            o = m.pose.orientation
            o.w, o.x, o.y, o.z = math.cos(half), 0.0, 0.0, math.sin(half)
            self._pub_setpoint.publish(m)
            self._published['setpoint'] += 1
        elif isinstance(out, LinkEvent):
            self._on_event(out)
        elif isinstance(out, AttitudeSample):
            pass  # attitude reaches ROS inside mocap/pose (with the position)

    def _on_event(self, event: LinkEvent) -> None:
        if event.state == LinkState.UP:
            self.get_logger().info(f'link up: {event.message}')
        else:
            self.get_logger().warning(f'link {event.state}: {event.message}')
        self.diagnostics.publish()

    # ------------------------------------------------------------------ executor callbacks
    def _on_mocap(self, msg: PoseStamped) -> None:
        p, o = msg.pose.position, msg.pose.orientation
        stamp_s = header_s(msg.header)
        with self._lock:
            self.bridge.send_mocap(stamp_s, (p.x, p.y, p.z), (o.w, o.x, o.y, o.z))  # ROS x,y,z,w -> [w, x, y, z]

    def _link_status(self) -> Status:
        with self._lock:
            status = self.bridge.status()
        values = {'state': status.state, 'autopilot': status.autopilot,
                  'target': '' if status.target is None else f'{status.target[0]}/{status.target[1]}',
                  'heartbeat_age_s': '' if status.heartbeat_age_s is None else f'{status.heartbeat_age_s:.3f}',
                  'clock_offset_s': '' if status.clock_offset_s is None else f'{status.clock_offset_s:.6f}'}
        values.update({f'published_{k}': str(v) for k, v in self._published.items()})
        values.update({k: str(v) for k, v in sorted(status.counters.items())})
        rejected = status.counters.get('rejected', 0)
        if rejected > self._last_rejected:
            self._last_rejected = rejected
            reasons = {k[len('rejected_'):]: v for k, v in status.counters.items() if k.startswith('rejected_')}
            self.get_logger().warning(f'{rejected} MAVLink messages rejected so far: {reasons}',
                                      throttle_duration_sec=10.0)
        return Status('mavlink_bridge_node: link', _LEVELS.get(status.state, ERROR), status.state, values,
                      status.connection)

    def destroy_node(self) -> None:
        """Stop the reader thread and close the link, then destroy the node."""
        self._running = False
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        with self._lock:
            self.bridge.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Run the node until Ctrl-C; exit status 2 on an invalid configuration (range, connection, motor_map)."""
    return run_node('mavlink_bridge_node', MavlinkBridgeNode, args=args,
                    start_errors=(ValueError, ParameterException), start_exit=2, start_what='invalid configuration',
                    summary=lambda node: f'counters: {dict(node.bridge.counters)}')


if __name__ == '__main__':
    sys.exit(main())
