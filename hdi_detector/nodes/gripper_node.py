"""gripper_node: payload handover (paper section 4.4) on a Dynamixel AX-12A, a MAVLink gripper, or none.

Subscribes:
  detection   hdi_detector_msgs/Detection  reliable, depth 50 (a busy executor must not drop steps): a
              confirmed PULL may release
  odom        nav_msgs/Odometry            qos_profile_sensor_data: hover check (only |twist.linear| is used)
  control/override  hdi_detector_msgs/ControllerOverride  an identification run: no release until override_grace_s after it
Publishes:
  gripper/state          hdi_detector_msgs/GripperState  reliable, volatile, depth 10: on every change and at
                         state_rate_hz (the periodic state serves late joiners)
  control/hold_position  std_msgs/Bool                   reliable, transient local, depth 1 (a late joiner
                         gets the last value): true from the confirmed pull for hold_time_s (compliance)
  /diagnostics           diagnostic_msgs/DiagnosticArray 1 Hz (reliable, depth 10): state, fault, refusals by
                         reason, release latencies, driver counters (retries, timeouts, port losses)
Services (std_srvs/Trigger):
  gripper/release  manual release: refused unless carrying, no fault, not already released, hovering
                   (manual_requires_hover), no release in progress
  gripper/reload   a new payload is in: reconnect after a fault, close, CARRYING once read back closed
  Both are refused (counted as services_locked) while the parameter services_locked is true (vehicle configs).

Trust (issue 20, doc/security.md): a detection releases only if it carries accepted_model_id, passes the
gripper's own n (its own count of consecutive pull steps, never the message's), is stamped within
max_detection_age_s / max_future_stamp_s of the node clock, and the ROS graph shows no publisher on detection
other than detector_node (checked every trust_check_period_s and again before a release); odometry from a
graph with another publisher on odom than estimator_node is dropped (counted), so no release (no_odom).

Servo/MAVLink I/O runs in its own thread (ServoWorker); callbacks only queue commands, so the executor never
waits on the serial line. The open command is queued in the very callback that sees the confirmed pull and the
I/O thread wakes at once. Handover logic: hdi_detector.gripper.handover (see its docstring for hold-vs-release).
All parameters are read at start-up (read-only).
"""
from __future__ import annotations

import json
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from hdi_detector.health import ERROR, OK, Status
from hdi_detector.nodes.diagnostics import Diagnostics
from hdi_detector.nodes.node_main import run_node
from hdi_detector.nodes.node_guard import ParameterLockParams, lock_parameters
from hdi_detector.nodes.parameters import config_from, declare_parameters, param
from hdi_detector.gripper.backend import GripperBackend, GripperStatus, NullGripper
from hdi_detector.gripper.config import DynamixelConfig, MavlinkGripperConfig
from hdi_detector.gripper.handover import Actions, DetectionInput, HandoverParams, HandoverState, HandoverStateMachine
from hdi_detector.gripper.servo_worker import ServoWorker
from hdi_detector.rosio.stamps import time_s
from hdi_detector_msgs.msg import ControllerOverride, Detection, GripperState

_LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)

_H, _D, _M = HandoverParams, DynamixelConfig, MavlinkGripperConfig   # the defaults are theirs


@dataclass(frozen=True)
class GripperNodeParams(ParameterLockParams):
    """gripper_node's parameters, all read at start-up (read-only). Where HandoverParams, DynamixelConfig or
    MavlinkGripperConfig (mavlink_ + its name) has the field, the default is theirs."""

    backend: str = param('dynamixel', 'gripper backend: dynamixel | mavlink | none', read_only=True,
                         choices=('dynamixel', 'mavlink', 'none'))
    port: str = param(_D.port, 'Dynamixel serial device (e.g. /dev/ttyUSB0, or the ax12_sim --link path)',
                      read_only=True)
    baud: int = param(_D.baud, 'Dynamixel baud rate [bps] (AX-12A factory: 1000000)', (9600, 4_000_000), read_only=True)
    servo_id: int = param(_D.servo_id, 'Dynamixel ID (AX-12A factory: 1)', (0, 253), read_only=True)
    open_position: int = param(_D.open_position, 'goal position that releases the payload [AX-12A units, 0.293 deg]',
                               (0, 1023), read_only=True)
    closed_position: int = param(_D.closed_position, 'goal position that grips the payload [AX-12A units]',
                                 (0, 1023), read_only=True)
    position_tolerance: int = param(_D.position_tolerance, 'read-back within this of open_position counts as open '
                                    '[units]', (0, 200), read_only=True)
    moving_speed: int = param(_D.moving_speed, 'AX-12A Moving Speed: 0 = maximum (no speed control), else x 0.111 '
                              'rpm', (0, 1023), read_only=True)
    torque_limit: int = param(_D.torque_limit, 'AX-12A Torque Limit (grip compliance) [0..1023 of max torque]',
                              (1, 1023), read_only=True)
    latency_timer_ms: float = param(_D.latency_timer_ms, 'status packet wait = tx time + 2 x this + 2 ms (USB '
                                    'latency_timer must be <= this)', (0.5, 100.0), read_only=True)
    retries: int = param(_D.retries, 'tries per servo transaction / MAVLink command', (1, 10), read_only=True)
    max_comm_failures: int = param(3, 'servo transactions in a row without a valid answer before FAULT', (1, 100),
                                   read_only=True)
    mavlink_connection: str = param(_M.connection, 'pymavlink connection string to the flight controller',
                                    read_only=True)
    mavlink_command: str = param(_M.command, 'gripper (MAV_CMD_DO_GRIPPER) | servo (MAV_CMD_DO_SET_SERVO)',
                                 read_only=True, choices=('gripper', 'servo'))
    mavlink_gripper_instance: int = param(_M.gripper_instance, 'MAV_CMD_DO_GRIPPER param1', (0, 6), read_only=True)
    mavlink_servo_instance: int = param(_M.servo_instance, 'MAV_CMD_DO_SET_SERVO param1 (servo output)', (1, 32),
                                        read_only=True)
    mavlink_open_pwm_us: int = param(_M.open_pwm_us, 'DO_SET_SERVO PWM that opens [us]', (800, 2200), read_only=True)
    mavlink_closed_pwm_us: int = param(_M.closed_pwm_us, 'DO_SET_SERVO PWM that closes [us]', (800, 2200),
                                       read_only=True)
    mavlink_target_system: int = param(_M.target_system, 'vehicle system id (0: the first heartbeat)', (0, 255),
                                       read_only=True)
    mavlink_ack_timeout_s: float = param(_M.ack_timeout_s, 'COMMAND_ACK wait per try [s]', (0.01, 5.0),
                                         read_only=True)
    hold_time_s: float = param(_H.hold_time_s, 'hold position this long from the confirmed pull (compliance, '
                               'section 4.5.1) [s]', (0.0, 30.0), read_only=True)
    release_delay_s: float = param(_H.release_delay_s, 'confirmed pull -> open command; 0 = open together with the '
                                   'hold [s]', (0.0, 5.0), read_only=True)
    max_detection_age_s: float = param(_H.max_detection_age_s, 'older detections (node clock - header.stamp) never '
                                       'release [s]', (0.001, 5.0), read_only=True)
    open_timeout_s: float = param(_H.open_timeout_s, 'open command -> read back open, else FAULT [s, wall clock]',
                                  (0.05, 10.0), read_only=True)
    close_timeout_s: float = param(_H.close_timeout_s, 'close command -> read back closed, else FAULT [s, wall '
                                   'clock]', (0.05, 30.0), read_only=True)
    hover_speed_threshold_mps: float = param(_H.hover_speed_threshold_mps, '|odom twist.linear| below this counts '
                                             'as hovering [m/s]', (0.0, 5.0), read_only=True)
    hover_grace_s: float = param(_H.hover_grace_s, 'hovering at some time within this long before the pull counts '
                                 '[s]', (0.0, 10.0), read_only=True)
    max_odom_age_s: float = param(_H.max_odom_age_s, 'odometry older than this: no hover, no release [s]',
                                  (0.01, 10.0), read_only=True)
    manual_requires_hover: bool = param(_H.manual_requires_hover, 'the manual release service also requires '
                                        'hovering', read_only=True)
    override_grace_s: float = param(_H.override_grace_s, 'no release until this long after the last active '
                                    'control/override (an MRFT identification run makes the vehicle oscillate) [s]',
                                    (0.0, 60.0), read_only=True)
    payload_at_start: bool = param(_H.payload_at_start, 'close on the first connection and start CARRYING (else '
                                   'open, EMPTY)', read_only=True)
    max_future_stamp_s: float = param(_H.max_future_stamp_s, 'detections and odometry stamped further after the '
                                      'node clock are refused [s]', (0.001, 1.0), read_only=True)
    hover_min_duration_s: float = param(_H.hover_min_duration_s, 'hovering = every odometry sample slow for this '
                                        'long (one sample never suffices) [s]', (0.0, 5.0), read_only=True)
    # Not HandoverParams' defaults (1, and '' = any model): 0 and '' here mean the shipped model's n and id.
    confirmation_steps: int = param(0, "the gripper's own n: consecutive pull steps it must receive itself, each "
                                    "confirmed by the detector too; 0 = the shipped model's n (the message's n is "
                                    'ignored)', (0, 100000), read_only=True)
    accepted_model_id: str = param('', "model_id a detection must carry; '' = the shipped model's id",
                                   read_only=True)
    detector_node: str = param('/detector_node', 'fully qualified name of the only node trusted to publish '
                               "detection (publisher identity from the ROS graph; '' = any publisher, tests only)",
                               read_only=True)
    estimator_node: str = param('/estimator_node', "fully qualified name of the only node trusted to publish odom "
                                "('' = any)", read_only=True)
    trust_check_period_s: float = param(0.5, 'how often the publishers of detection and odom are looked up (and '
                                        'once more before every release) [s]', (0.01, 10.0), read_only=True)
    services_locked: bool = param(False, 'refuse gripper/release and gripper/reload (true on the vehicle configs: '
                                  'nobody on the DDS domain can open the gripper by a service call)', read_only=True)
    poll_rate_hz: float = param(50.0, 'servo read-back rate [Hz]', (1.0, 500.0), read_only=True)
    reconnect_period_s: float = param(1.0, 'retry period while the backend is disconnected [s]', (0.05, 60.0),
                                      read_only=True)
    state_rate_hz: float = param(10.0, 'periodic gripper/state rate (also published on every change) [Hz]',
                                 (0.1, 100.0), read_only=True)


def shipped_model_meta() -> tuple[str, int]:
    """(model_id, confirmation_steps) of the model shipped in the package (its JSON metadata; no torch)."""
    meta = json.loads((Path(__file__).resolve().parent.parent / 'models' / 'default.json').read_text())['meta']
    return str(meta['model_id']), max(1, int(meta.get('confirmation_steps', 1)))


def untrusted_publishers(infos, trusted: str, topic: str) -> str:
    """'' when every publisher in ``infos`` (TopicEndpointInfo) is the one node ``trusted`` (fully
    qualified), and it has one endpoint there; else why the topic is not trusted. ``trusted`` '' trusts any."""
    if not trusted:
        return ''
    names = [f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos]
    others = sorted({n for n in names if n != trusted})
    if others:
        return f'publisher(s) {others} on {topic}: only {trusted} is trusted'
    if len(names) > 1:
        return f'{len(names)} publishers named {trusted} on {topic} (an impostor shares its name)'
    return ''


class GripperNode(Node):
    """Thin ROS wrapper: HandoverStateMachine + a backend in a ServoWorker thread."""

    parameter_types = (GripperNodeParams,)

    def __init__(self, **kwargs) -> None:
        """Declare parameters, build the backend and the state machine, start the I/O thread."""
        super().__init__('gripper_node', **kwargs)
        p = declare_parameters(self, GripperNodeParams)
        self._backend_name = p.backend
        shipped_id, shipped_n = shipped_model_meta()
        self._accepted_model_id = p.accepted_model_id or shipped_id
        n = p.confirmation_steps or shipped_n
        self._sm = HandoverStateMachine(config_from(HandoverParams, p, confirmation_steps=n,
                                                    accepted_model_id=self._accepted_model_id))
        self._services_locked = p.services_locked
        self._trusted = {'detection': p.detector_node, 'odom': p.estimator_node}
        self._untrusted = {'detection': '', 'odom': ''}
        self.untrusted_odom = 0
        self._sm.trust_check = self._check_publishers  # once more, synchronously, before any release
        self._lock = threading.Lock()  # serialises the state machine between the executor and the I/O thread
        self._last_published: tuple | None = None
        self._last_detail = ''
        self._hold = False

        self._pub_state = self.create_publisher(GripperState, 'gripper/state', 10)
        self._pub_hold = self.create_publisher(Bool, 'control/hold_position', _LATCHED)
        self.create_subscription(Detection, 'detection', self._on_detection, 50)
        self.create_subscription(Odometry, 'odom', self._on_odom, qos_profile_sensor_data)
        self.create_subscription(ControllerOverride, 'control/override', self._on_override, 10)
        self.create_service(Trigger, 'gripper/release', self._on_release)
        self.create_service(Trigger, 'gripper/reload', self._on_reload)
        self.create_timer(0.02, self._on_tick)
        self.create_timer(p.trust_check_period_s, self._refresh_trust)
        self.create_timer(1.0 / p.state_rate_hz, self._on_state_timer)
        self.diagnostics = Diagnostics(self, hardware_id=self._backend_name)
        self.diagnostics.add(self._handover_status)
        self._publish_hold(False)

        # Assigned before the thread starts: its first read-back (connected) can arrive before start() returns,
        # and the close it commands goes through self._worker (seen on a loaded machine: the close was lost, and
        # the gripper faulted 3 s later without ever closing).
        self._worker = ServoWorker(self._make_backend(p), self._on_status, poll_period_s=1.0 / p.poll_rate_hz,
                                   reconnect_period_s=p.reconnect_period_s, max_comm_failures=p.max_comm_failures)
        self._worker.start()
        # Every other parameter is read-only already; this also freezes use_sim_time.
        lock_parameters(self, p.parameters_locked)
        self.get_logger().info(f'accepting detections of model {self._accepted_model_id!r} from '
                               f'{self._trusted["detection"] or "any node"}, n={n} (own count); odometry from '
                               f'{self._trusted["odom"] or "any node"}; services '
                               f'{"locked" if self._services_locked else "open"}')
        self.get_logger().info(f'gripper backend {self._backend_name}'
                               + (f' on {p.port} (ID {p.servo_id}, {p.baud} bps)'
                                  if self._backend_name == 'dynamixel' else '')
                               + (f' via {p.mavlink_connection}' if self._backend_name == 'mavlink' else ''))

    def _make_backend(self, p: GripperNodeParams) -> GripperBackend:
        if self._backend_name == 'dynamixel':
            from hdi_detector.gripper.dynamixel_gripper import DynamixelGripper
            return DynamixelGripper(config_from(DynamixelConfig, p))
        if self._backend_name == 'mavlink':
            from hdi_detector.gripper.mavlink_gripper import MavlinkGripper
            return MavlinkGripper(config_from(MavlinkGripperConfig, p, 'mavlink_', retries=p.retries))
        return NullGripper()

    # ------------------------------------------------------------------ helpers
    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _apply(self, actions: Actions) -> None:
        """Execute the state machine's actions (called with the lock held): hold first, then the servo."""
        if actions.hold_position is not None and actions.hold_position != self._hold:
            self._publish_hold(actions.hold_position)
        for command in actions.servo:
            self._worker.request(command)
        if actions.state_changed:
            self.get_logger().info(f'{self._sm.state.label}: {self._sm.last_event}')
        self._publish_state()

    def _publish_hold(self, hold: bool) -> None:
        self._hold = hold
        self._pub_hold.publish(Bool(data=hold))

    def _publish_state(self) -> None:
        sm = self._sm
        s = sm.servo
        msg = GripperState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.state = int(sm.state)
        msg.state_name = sm.state.label
        msg.payload_attached = sm.payload_attached
        msg.is_open = sm.is_open
        msg.backend = self._backend_name
        msg.present_position = int(s.present_position)
        msg.goal_position = int(s.goal_position)
        msg.present_load = float(s.present_load)
        msg.servo_error = int(s.servo_error) & 0xFF
        msg.fault = sm.fault if sm.state == HandoverState.FAULT else ''
        msg.release_count = sm.release_count
        msg.refused_count = sm.refused_count
        msg.last_event = sm.last_event
        self._pub_state.publish(msg)

    # ------------------------------------------------------------------ publisher trust
    def _check_publishers(self) -> str:
        """Look the publishers of detection and odom up in the ROS graph now; '' when both are trusted.

        rclpy here gives no publisher id with a message, so a topic is trusted only while the graph shows no
        publisher on it other than the configured node: an outsider's mere presence refuses every release.
        """
        for topic, trusted in self._trusted.items():
            infos = self.get_publishers_info_by_topic(self.resolve_topic_name(topic)) if trusted else []
            self._untrusted[topic] = untrusted_publishers(infos, trusted, topic)
        self._sm.untrusted_reason = self._untrusted['detection']
        return self._untrusted['detection'] or self._untrusted['odom']

    def _refresh_trust(self) -> None:
        with self._lock:
            before = dict(self._untrusted)
            self._check_publishers()
        for topic, why in self._untrusted.items():
            if why and why != before[topic]:
                self.get_logger().warning(f'not trusting {topic}: {why}')

    # ------------------------------------------------------------------ callbacks
    def _on_detection(self, msg: Detection) -> None:
        mono = time.monotonic()  # the latency clock starts when the detection is received
        stamp = msg.header.stamp
        det = DetectionInput(stamp_s=time_s(stamp), interaction=int(msg.interaction),
                             confirmed=bool(msg.confirmed), consecutive_steps=int(msg.consecutive_steps),
                             confirmation_steps=int(msg.confirmation_steps), model_id=str(msg.model_id))
        with self._lock:
            refused = self._sm.refused_count
            actions = self._sm.on_detection(det, self._now_s(), mono)
            if actions.servo or actions.state_changed or actions.hold_position is not None:
                self._apply(actions)
            elif self._sm.refused_count != refused:
                self.get_logger().warning(self._sm.last_event, throttle_duration_sec=1.0)
                self._publish_state()

    def _on_override(self, msg: ControllerOverride) -> None:
        with self._lock:
            self._sm.on_controller_override(bool(msg.active), self._now_s())

    def _on_odom(self, msg: Odometry) -> None:
        stamp = msg.header.stamp
        v = msg.twist.twist.linear
        with self._lock:
            if self._untrusted['odom']:
                # Not believed while another node publishes on odom: no fresh odometry, so no release (no_odom).
                self.untrusted_odom += 1
                return
            if not self._sm.on_odom(time_s(stamp), (v.x, v.y, v.z), self._now_s()):
                self.get_logger().warning(f'rejected odometry: {dict(self._sm.hover.rejections)} so far',
                                          throttle_duration_sec=2.0)

    def _on_status(self, status: GripperStatus) -> None:
        """From the I/O thread: every read-back."""
        if status.detail and status.detail != self._last_detail:
            self._last_detail = status.detail
            self.get_logger().warning(status.detail)
        with self._lock:
            actions = self._sm.on_servo_status(status, self._now_s())
            key = (self._sm.state, status.fault, status.is_open, status.is_closed)
            if actions.servo or actions.state_changed or key != self._last_published:
                self._last_published = key
                self._apply(actions)

    def _on_tick(self) -> None:
        with self._lock:
            actions = self._sm.tick(self._now_s(), time.monotonic())
            if actions.servo or actions.state_changed or actions.hold_position is not None:
                self._apply(actions)

    def _handover_status(self) -> Status:
        with self._lock:
            sm = self._sm
            level = ERROR if sm.state == HandoverState.FAULT else OK
            message = sm.fault if sm.state == HandoverState.FAULT else sm.state.label
            values = {'state': sm.state.label, 'payload_attached': sm.payload_attached,
                      'release_count': sm.release_count, 'refused_count': sm.refused_count,
                      'last_event': sm.last_event, 'hold_active': sm.hold_active,
                      'comm_failures_in_a_row': self._worker.comm_failures,
                      'status_handler_errors': self._worker.consumer_errors,
                      'release_latencies_ms': ' '.join(f'{1e3 * x:.0f}' for x in sm.release_latencies_s[-10:]),
                      'untrusted_detection': self._untrusted['detection'], 'untrusted_odom': self._untrusted['odom'],
                      'untrusted_odom_dropped': self.untrusted_odom, 'services_locked': self._services_locked}
            values.update({f'odom_rejected.{k}': n for k, n in sorted(sm.hover.rejections.items())})
            values.update({f'refused.{k}': n for k, n in sorted(sm.refusals.items())})
            counters = getattr(self._worker.backend, 'counters', {})
            values.update({f'driver.{k}': n for k, n in sorted(counters.items())})
        return Status('gripper_node: handover', level, message, {k: str(x) for k, x in values.items()},
                      self._backend_name)

    def _on_state_timer(self) -> None:
        with self._lock:
            self._publish_state()

    def _trigger(self, request_fn, response: Trigger.Response) -> Trigger.Response:
        with self._lock:
            actions = request_fn(self._now_s(), time.monotonic())
            self._apply(actions)
            response.success = actions.accepted
            response.message = actions.message or self._sm.last_event
        return response

    def _locked(self, what: str, response: Trigger.Response) -> Trigger.Response:
        with self._lock:
            self._sm.refusals['services_locked'] += 1
            self._sm.last_event = f'refused (services_locked): {what}'
            self._publish_state()
        self.get_logger().warning(f'{what} refused: services_locked is true')
        response.success = False
        response.message = f'{what} refused: services are locked (parameter services_locked)'
        return response

    def _on_release(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self._services_locked:
            return self._locked('manual release', response)
        return self._trigger(self._sm.request_manual_release, response)

    def _on_reload(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self._services_locked:
            return self._locked('reload', response)
        return self._trigger(self._sm.request_reload, response)

    @property
    def state_machine(self) -> HandoverStateMachine:
        """The handover logic (tests and diagnostics read its counters)."""
        return self._sm

    def destroy_node(self) -> None:
        """Stop the I/O thread (the servo keeps its torque: a carried payload stays gripped)."""
        self._worker.stop()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Run the node until Ctrl-C; exit status 2 on bad parameters (backend name, positions, ranges)."""
    def summary(node: GripperNode) -> str:
        sm = node.state_machine
        lat = ', '.join(f'{1e3 * x:.0f}' for x in sm.release_latencies_s)
        return (f'{sm.state.label}; releases {sm.release_count} (pull -> open read back [ms]: {lat or "-"}); '
                f'refusals {dict(sm.refusals)}')

    return run_node('gripper_node', GripperNode, args=args, start_errors=ValueError, start_exit=2,
                    start_what='bad parameters', summary=summary)


if __name__ == '__main__':
    sys.exit(main())
