"""gripper_node: payload handover (paper section 4.4) on a Dynamixel AX-12A, a MAVLink gripper, or none.

Subscribes:
  detection   hdi_detector_msgs/Detection  reliable, depth 50 (a busy executor must not drop steps): a
              confirmed PULL may release
  odom        nav_msgs/Odometry            qos_profile_sensor_data: hover check (only |twist.linear| is used)
  control/override  hdi_detector_msgs/ControllerOverride  an identification run: no release until override_grace_s after it
Publishes (reliable, transient local: late joiners get the last value):
  gripper/state          hdi_detector_msgs/GripperState  on every change and at state_rate_hz
  control/hold_position  std_msgs/Bool                   true from the confirmed pull for hold_time_s (compliance)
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
from pathlib import Path

from nav_msgs.msg import Odometry
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from hdi_detector.health import ERROR, OK, Status
from hdi_detector.nodes.diagnostics import Diagnostics
from hdi_detector.nodes.node_main import run_node
from hdi_detector.nodes.node_guard import declare_parameter_lock
from hdi_detector.gripper.backend import GripperBackend, GripperStatus, NullGripper
from hdi_detector.gripper.handover import Actions, DetectionInput, HandoverParams, HandoverState, HandoverStateMachine
from hdi_detector.gripper.servo_worker import ServoWorker
from hdi_detector.rosio.stamps import time_s
from hdi_detector_msgs.msg import ControllerOverride, Detection, GripperState

_LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)

# name: (default, description, (min, max) or choices)
_PARAMS: dict[str, tuple[object, str, object]] = {
    'backend': ('dynamixel', 'gripper backend: dynamixel | mavlink | none', ('dynamixel', 'mavlink', 'none')),
    'port': ('/dev/ttyUSB0', 'Dynamixel serial device (e.g. /dev/ttyUSB0, or the ax12_sim --link path)', None),
    'baud': (1_000_000, 'Dynamixel baud rate [bps] (AX-12A factory: 1000000)', (9600, 4_000_000)),
    'servo_id': (1, 'Dynamixel ID (AX-12A factory: 1)', (0, 253)),
    'open_position': (620, 'goal position that releases the payload [AX-12A units, 0.293 deg]', (0, 1023)),
    'closed_position': (420, 'goal position that grips the payload [AX-12A units]', (0, 1023)),
    'position_tolerance': (15, 'read-back within this of open_position counts as open [units]', (0, 200)),
    'moving_speed': (0, 'AX-12A Moving Speed: 0 = maximum (no speed control), else x 0.111 rpm', (0, 1023)),
    'torque_limit': (512, 'AX-12A Torque Limit (grip compliance) [0..1023 of max torque]', (1, 1023)),
    'latency_timer_ms': (8.0, 'status packet wait = tx time + 2 x this + 2 ms (USB latency_timer must be <= this)',
                         (0.5, 100.0)),
    'retries': (3, 'tries per servo transaction / MAVLink command', (1, 10)),
    'max_comm_failures': (3, 'servo transactions in a row without a valid answer before FAULT', (1, 100)),
    'mavlink_connection': ('udpout:127.0.0.1:14555', 'pymavlink connection string to the flight controller', None),
    'mavlink_command': ('gripper', 'gripper (MAV_CMD_DO_GRIPPER) | servo (MAV_CMD_DO_SET_SERVO)', ('gripper', 'servo')),
    'mavlink_gripper_instance': (1, 'MAV_CMD_DO_GRIPPER param1', (0, 6)),
    'mavlink_servo_instance': (9, 'MAV_CMD_DO_SET_SERVO param1 (servo output)', (1, 32)),
    'mavlink_open_pwm_us': (1900, 'DO_SET_SERVO PWM that opens [us]', (800, 2200)),
    'mavlink_closed_pwm_us': (1100, 'DO_SET_SERVO PWM that closes [us]', (800, 2200)),
    'mavlink_target_system': (1, 'vehicle system id (0: the first heartbeat)', (0, 255)),
    'mavlink_ack_timeout_s': (0.3, 'COMMAND_ACK wait per try [s]', (0.01, 5.0)),
    'hold_time_s': (2.0, 'hold position this long from the confirmed pull (compliance, section 4.5.1) [s]',
                    (0.0, 30.0)),
    'release_delay_s': (0.0, 'confirmed pull -> open command; 0 = open together with the hold [s]', (0.0, 5.0)),
    'max_detection_age_s': (0.25, 'older detections (node clock - header.stamp) never release [s]', (0.001, 5.0)),
    'open_timeout_s': (1.0, 'open command -> read back open, else FAULT [s, wall clock]', (0.05, 10.0)),
    'close_timeout_s': (3.0, 'close command -> read back closed, else FAULT [s, wall clock]', (0.05, 30.0)),
    'hover_speed_threshold_mps': (0.3, '|odom twist.linear| below this counts as hovering [m/s]', (0.0, 5.0)),
    'hover_grace_s': (1.5, 'hovering at some time within this long before the pull counts [s]', (0.0, 10.0)),
    'max_odom_age_s': (0.5, 'odometry older than this: no hover, no release [s]', (0.01, 10.0)),
    'manual_requires_hover': (True, 'the manual release service also requires hovering', None),
    'override_grace_s': (2.0, 'no release until this long after the last active control/override (an MRFT '
                         'identification run makes the vehicle oscillate) [s]', (0.0, 60.0)),
    'payload_at_start': (True, 'close on the first connection and start CARRYING (else open, EMPTY)', None),
    'max_future_stamp_s': (0.1, 'detections and odometry stamped further after the node clock are refused [s]',
                           (0.001, 1.0)),
    'hover_min_duration_s': (0.1, 'hovering = every odometry sample slow for this long (one sample never '
                             'suffices) [s]', (0.0, 5.0)),
    'confirmation_steps': (0, "the gripper's own n: consecutive pull steps it must receive itself, each "
                           "confirmed by the detector too; 0 = the shipped model's n (the message's n is ignored)",
                           (0, 100000)),
    'accepted_model_id': ('', "model_id a detection must carry; '' = the shipped model's id", None),
    'detector_node': ('/detector_node', 'fully qualified name of the only node trusted to publish detection '
                      "(publisher identity from the ROS graph; '' = any publisher, tests only)", None),
    'estimator_node': ('/estimator_node', "fully qualified name of the only node trusted to publish odom ('' = any)",
                       None),
    'trust_check_period_s': (0.5, 'how often the publishers of detection and odom are looked up (and once more '
                             'before every release) [s]', (0.01, 10.0)),
    'services_locked': (False, 'refuse gripper/release and gripper/reload (true on the vehicle configs: nobody '
                        'on the DDS domain can open the gripper by a service call)', None),
    'poll_rate_hz': (50.0, 'servo read-back rate [Hz]', (1.0, 500.0)),
    'reconnect_period_s': (1.0, 'retry period while the backend is disconnected [s]', (0.05, 60.0)),
    'state_rate_hz': (10.0, 'periodic gripper/state rate (also published on every change) [Hz]', (0.1, 100.0)),
}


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


def _descriptor(default: object, description: str, limits: object) -> ParameterDescriptor:
    d = ParameterDescriptor(description=description, read_only=True)
    if isinstance(limits, tuple) and len(limits) == 2 and not isinstance(limits[0], str):
        if isinstance(default, float):
            d.floating_point_range = [FloatingPointRange(from_value=float(limits[0]), to_value=float(limits[1]))]
        elif isinstance(default, int) and not isinstance(default, bool):
            d.integer_range = [IntegerRange(from_value=int(limits[0]), to_value=int(limits[1]), step=1)]
    elif isinstance(limits, tuple):
        d.additional_constraints = 'one of: ' + ', '.join(limits)
    return d


class GripperNode(Node):
    """Thin ROS wrapper: HandoverStateMachine + a backend in a ServoWorker thread."""

    def __init__(self, **kwargs) -> None:
        """Declare parameters, build the backend and the state machine, start the I/O thread."""
        super().__init__('gripper_node', **kwargs)
        for name, (default, description, limits) in _PARAMS.items():
            self.declare_parameter(name, default, _descriptor(default, description, limits))
        v = {name: self.get_parameter(name).value for name in _PARAMS}
        for name, (_, _, limits) in _PARAMS.items():
            if isinstance(limits, tuple) and isinstance(limits[0], str) and v[name] not in limits:
                raise ValueError(f'parameter {name} must be one of {limits}, got {v[name]!r}')
        self._backend_name = str(v['backend'])
        shipped_id, shipped_n = shipped_model_meta()
        self._accepted_model_id = str(v['accepted_model_id']) or shipped_id
        n = int(v['confirmation_steps']) or shipped_n
        self._sm = HandoverStateMachine(HandoverParams(
            hold_time_s=v['hold_time_s'], release_delay_s=v['release_delay_s'],
            max_detection_age_s=v['max_detection_age_s'], open_timeout_s=v['open_timeout_s'],
            close_timeout_s=v['close_timeout_s'], hover_speed_threshold_mps=v['hover_speed_threshold_mps'],
            hover_grace_s=v['hover_grace_s'], max_odom_age_s=v['max_odom_age_s'],
            manual_requires_hover=bool(v['manual_requires_hover']), payload_at_start=bool(v['payload_at_start']),
            override_grace_s=v['override_grace_s'], max_future_stamp_s=v['max_future_stamp_s'],
            hover_min_duration_s=v['hover_min_duration_s'], confirmation_steps=n,
            accepted_model_id=self._accepted_model_id))
        self._services_locked = bool(v['services_locked'])
        self._trusted = {'detection': str(v['detector_node']), 'odom': str(v['estimator_node'])}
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
        self.create_timer(float(v['trust_check_period_s']), self._refresh_trust)
        self.create_timer(1.0 / float(v['state_rate_hz']), self._on_state_timer)
        self.diagnostics = Diagnostics(self, hardware_id=self._backend_name)
        self.diagnostics.add(self._handover_status)
        self._publish_hold(False)

        # Assigned before the thread starts: its first read-back (connected) can arrive before start() returns,
        # and the close it commands goes through self._worker (seen on a loaded machine: the close was lost, and
        # the gripper faulted 3 s later without ever closing).
        self._worker = ServoWorker(self._make_backend(v), self._on_status,
                                   poll_period_s=1.0 / float(v['poll_rate_hz']),
                                   reconnect_period_s=float(v['reconnect_period_s']),
                                   max_comm_failures=int(v['max_comm_failures']))
        self._worker.start()
        declare_parameter_lock(self)  # every other parameter is read-only already; this also freezes use_sim_time
        self.get_logger().info(f'accepting detections of model {self._accepted_model_id!r} from '
                               f'{self._trusted["detection"] or "any node"}, n={n} (own count); odometry from '
                               f'{self._trusted["odom"] or "any node"}; services '
                               f'{"locked" if self._services_locked else "open"}')
        self.get_logger().info(f'gripper backend {self._backend_name}'
                               + (f' on {v["port"]} (ID {v["servo_id"]}, {v["baud"]} bps)'
                                  if self._backend_name == 'dynamixel' else '')
                               + (f' via {v["mavlink_connection"]}' if self._backend_name == 'mavlink' else ''))

    def _make_backend(self, v: dict) -> GripperBackend:
        if self._backend_name == 'dynamixel':
            from hdi_detector.gripper.dynamixel_gripper import DynamixelConfig, DynamixelGripper
            return DynamixelGripper(DynamixelConfig(
                port=v['port'], baud=v['baud'], servo_id=v['servo_id'], open_position=v['open_position'],
                closed_position=v['closed_position'], position_tolerance=v['position_tolerance'],
                moving_speed=v['moving_speed'], torque_limit=v['torque_limit'],
                latency_timer_ms=v['latency_timer_ms'], retries=v['retries']))
        if self._backend_name == 'mavlink':
            from hdi_detector.gripper.mavlink_gripper import MavlinkGripper, MavlinkGripperConfig
            return MavlinkGripper(MavlinkGripperConfig(
                connection=v['mavlink_connection'], command=v['mavlink_command'],
                gripper_instance=v['mavlink_gripper_instance'], servo_instance=v['mavlink_servo_instance'],
                open_pwm_us=v['mavlink_open_pwm_us'], closed_pwm_us=v['mavlink_closed_pwm_us'],
                target_system=v['mavlink_target_system'], ack_timeout_s=v['mavlink_ack_timeout_s'],
                retries=v['retries']))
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
