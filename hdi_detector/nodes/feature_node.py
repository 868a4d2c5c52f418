"""feature_node: the force-signature features of the paper's section 4.2 (+ e_z), live (thin ROS wrapper).

Subscribes (best effort, sensor-data QoS with a deeper queue so a 1 kHz burst is not dropped):
  odom               nav_msgs/Odometry                 estimator pose (world ENU, quaternion x,y,z,w in the msg)
  state/accel_world  geometry_msgs/Vector3Stamped      estimator acceleration, ENU, gravity removed [m/s^2]
  setpoint           geometry_msgs/PoseStamped         position + yaw setpoint, ENU
  motor_commands     hdi_detector_msgs/MotorCommands   u1..u4 in [0, 1]
Publishes:
  features           hdi_detector_msgs/Features        one message per fixed-rate step (reliable, depth 50)
  /diagnostics       diagnostic_msgs/DiagnosticArray   1 Hz: input and output rates, staleness, rejections

odom and state/accel_world are paired by header stamp (the estimator stamps both with the IMU sample's
time) and fed with the setpoint and motor commands to ``hdi_detector.features.FeatureExtractor``, the same
object the offline bag path uses, so the node and ``hdi_detector.pipeline.features_from_bag`` give identical
values for the same messages.

Parameters:
  model_path (string, '' = the shipped default): artifact whose feature_set and feature_rate_hz are used (read
    from its JSON side-car or .npz header: no weights, no torch).
  feature_set (string, '' = from the model) and feature_rate_hz (double, 0.0 = from the model): overrides.
  normalisation_g (double, > 0, default 1.0): G of eq 23 multiplying z_error_m; settable at run time
  motor_scale (double, > 0, default 1.0): factor on the motor commands (hover-relative motor features, set by
      sysid_node when the model expects them); settable at run time
    (sysid_node sets it through /feature_node/set_parameters); a value <= 0 or non-finite is refused.
  max_state_age_s, max_motor_age_s (double): steps without fresh enough inputs are skipped and counted.
  log_throttle_s (double): minimum interval between two rejection warnings (wall time).
  io_loop (string, 'waitset' | 'executor'): how the inputs are received (hdi_detector.nodes.sensor_loop).
  frame_id (string, default 'odom'): header.frame_id of features (the estimator's world frame).
  max_future_stamp_s, max_stamp_age_s (double): an input stamped beyond them of this node's clock (sim time
    under use_sim_time) is rejected and counted (``input_rejections``, '<input>.<reason>'), as is one outside
    hdi_detector.input_checks.Limits (motor commands outside [0, 1], positions beyond the flight volume,
    accelerations beyond any IMU's range, NaN/Inf, a non-unit odometry quaternion).
"""
from __future__ import annotations

import math
import sys
import time
from collections import Counter
from dataclasses import dataclass

from geometry_msgs.msg import PoseStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

from hdi_detector.artifact.meta import read_header
from hdi_detector.frames import ODOM_FRAME
from hdi_detector.geometry import yaw_of
from hdi_detector.health import RateCheck
from hdi_detector.nodes.diagnostics import Diagnostics
from hdi_detector.nodes.node_main import run_node
from hdi_detector.features.definitions import FEATURE_SETS
from hdi_detector.features.extractor import MAX_MOTOR_AGE_S, MAX_STATE_AGE_S, FeatureExtractor, FeatureStep
from hdi_detector.features.state_pairing import StatePairer
from hdi_detector.input_checks import CheckedInput, Limits, check_motors, check_quaternion, check_vector
from hdi_detector.nodes.node_guard import NodeClock, ParameterLockParams, StampGuardParams, lock_parameters, stamp_guard
from hdi_detector.nodes.parameters import LogThrottleParams, declare_parameters, param
from hdi_detector.nodes.raw_inputs import RawReader
from hdi_detector.nodes.sensor_loop import IoLoopParams, check_io_loop, drain, spin_node
from hdi_detector.rosio.stamps import set_stamp
from hdi_detector_msgs.msg import Features, MotorCommands

INPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=200, reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=qos_profile_sensor_data.durability)
OUTPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50, reliability=ReliabilityPolicy.RELIABLE)
DRAIN_LIMIT = 200
ODOM_FIELDS = tuple(f'pose.pose.{k}' for k in ('position.x', 'position.y', 'position.z', 'orientation.x',
                                               'orientation.y', 'orientation.z', 'orientation.w'))
ACCEL_FIELDS = ('vector.x', 'vector.y', 'vector.z')
SETPOINT_FIELDS = tuple(f'pose.{k}' for k in ('position.x', 'position.y', 'position.z', 'orientation.x',
                                               'orientation.y', 'orientation.z', 'orientation.w'))
UNDECODABLE = 'undecodable'
STEP_DROPS = ('stale_state', 'no_setpoint', 'no_motors', 'stale_motors')   # FeatureExtractor's skipped steps


@dataclass(frozen=True)
class FeatureNodeParams(IoLoopParams, StampGuardParams, LogThrottleParams, ParameterLockParams):
    """feature_node's parameters (normalisation_g, motor_scale and log_throttle_s are settable at run time)."""

    model_path: str = param('', "model artifact (.npz, .json side-car, or a .pt with either beside it) giving "
                            "feature_set and feature_rate_hz ('' = shipped default)", read_only=True)
    feature_set: str = param('', f"feature set override ('' = the model's); one of {', '.join(FEATURE_SETS)}",
                             read_only=True)
    feature_rate_hz: float = param(0.0, 'feature rate override [Hz] (0.0 = the model\'s)', (0.0, 2000.0))
    normalisation_g: float = param(1.0, 'normalising factor G (eq 23) applied to z_error_m; 1.0 on the platform '
                                   'the model was trained on', (1e-3, 1e3))
    motor_scale: float = param(1.0, 'factor on the motor commands (trained / flown hover command); 1.0 on the '
                               'trained platform', (1e-3, 1e3))
    max_state_age_s: float = param(MAX_STATE_AGE_S, 'a step is skipped (counted) when the newest estimator state '
                                   'is older than this [s]', (1e-3, 10.0))
    max_motor_age_s: float = param(MAX_MOTOR_AGE_S, 'a step is skipped (counted) when the newest motor command is '
                                   'older than this [s]', (1e-3, 10.0))
    frame_id: str = param(ODOM_FRAME, "frame_id of features (the world frame its quantities are in: "
                          "estimator_node's world_frame_id)", read_only=True)


class FeatureNode(Node):
    """Estimator state + setpoint + motor commands in, fixed-rate Features out."""

    parameter_types = (FeatureNodeParams,)

    def __init__(self, **kwargs) -> None:
        super().__init__('feature_node', **kwargs)
        p = declare_parameters(self, FeatureNodeParams)
        feature_set, rate_hz, g = p.feature_set, p.feature_rate_hz, p.normalisation_g
        self._throttle_s = p.log_throttle_s
        if not feature_set or rate_hz <= 0.0:
            # The metadata only (JSON side-car or the .npz's header), without torch; ArtifactError names the file.
            header = read_header(p.model_path or None)
            feature_set = feature_set or header.meta.feature_set
            rate_hz = rate_hz if rate_hz > 0.0 else header.meta.feature_rate_hz
            self.get_logger().info(f'model {header.meta.model_id} ({header.path}): feature set '
                                   f'{header.meta.feature_set}, {header.meta.feature_rate_hz:g} Hz')
        self._extractor = FeatureExtractor(feature_set, rate_hz, g, max_state_age_s=p.max_state_age_s,
                                           max_motor_age_s=p.max_motor_age_s)
        self._extractor.motor_scale = p.motor_scale
        self._pairer = StatePairer()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._msg = Features()
        self._msg.header.frame_id = p.frame_id
        self._msg.feature_set = feature_set
        self._msg.names = list(self._extractor.names)
        self._msg.feature_rate_hz = float(rate_hz)
        self._pub = self.create_publisher(Features, 'features', OUTPUT_QOS)
        # Setpoint and motors first: the executor serves ready subscriptions in creation order (and drain
        # takes them first), so inputs stamped b that arrive with the state stamped b are in before it closes
        # step b.
        self.received = {'odom': 0, 'accel': 0, 'motors': 0, 'setpoint': 0}   # messages in (diagnostics)
        # Taken raw and read with struct (raw_inputs): building each message object cost more CPU than all the
        # node's own work, and a node short of CPU loses input (issue 20 item 5).
        self._held_subs = (self._raw_sub(PoseStamped, 'setpoint', self._on_setpoint),
                           self._raw_sub(MotorCommands, 'motor_commands', self._on_motors))
        self._state_subs = (self._raw_sub(Odometry, 'odom', self._on_odom),
                            self._raw_sub(Vector3Stamped, 'state/accel_world', self._on_accel))
        self._readers = {'odom': RawReader(Odometry, ODOM_FIELDS), 'accel': RawReader(Vector3Stamped, ACCEL_FIELDS),
                         'setpoint': RawReader(PoseStamped, SETPOINT_FIELDS),
                         'motors': RawReader(MotorCommands, ('commands',))}
        self.io_loop = check_io_loop(p)
        # Every input is judged against this node's own clock and against what the vehicle can produce first
        # (issue 20): one message stamped in the future, or carrying 1e30, must not reach the extractor.
        guard = stamp_guard(p)
        self._node_clock = NodeClock(self)
        self._limits = Limits()
        self.input_rejections: Counter[str] = Counter()
        self._checks = {name: CheckedInput(name, guard, self.input_rejections)
                        for name in ('odom', 'accel', 'setpoint', 'motors')}
        self._next_warning_s = -math.inf
        self._reported = 0
        self.published = 0
        self.diagnostics = Diagnostics(self)
        self.diagnostics.add_rates('inputs', [
            RateCheck('odom', lambda: self.received['odom'], expected_hz=rate_hz, stale_s=0.5),
            RateCheck('state/accel_world', lambda: self.received['accel'], expected_hz=rate_hz, stale_s=0.5),
            RateCheck('motor_commands', lambda: self.received['motors'], stale_s=0.5),
            RateCheck('setpoint', lambda: self.received['setpoint'], stale_s=5.0),
            RateCheck('features', lambda: self.published, expected_hz=rate_hz, stale_s=0.5)],
            extra=lambda: {f'rejected.{k}': v for k, v in self._extractor.rejections.items()}
            | {f'dropped_steps.{k}': v for k, v in self.dropped_steps.items()}
            | {'unpaired_state_dropped': self._pairer.dropped})
        self.get_logger().info(f'features {feature_set} {list(self._extractor.names)} at {rate_hz:g} Hz, G {g:g}')
        # normalisation_g too: sysid then cannot set it
        self.parameters_locked = lock_parameters(self, p.parameters_locked)

    @property
    def dropped_steps(self) -> dict[str, int]:
        """Feature steps not published, by reason (an input missing or too old for the step), and the pairs of
        state halves given up on: every step is either published whole or counted here."""
        return {k: v for k, v in self._extractor.rejections.items() if k in STEP_DROPS} | (
            {'unpaired_state': self._pairer.dropped} if self._pairer.dropped else {})

    @property
    def extractor(self) -> FeatureExtractor:
        """The extractor (tests and diagnostics read its counters)."""
        return self._extractor

    def _on_set_parameters(self, params) -> SetParametersResult:
        for p in params:
            if p.name in ('normalisation_g', 'motor_scale'):
                try:
                    value = float(p.value)
                except (TypeError, ValueError):
                    return SetParametersResult(successful=False, reason=f'{p.name} must be a float')
                if not (math.isfinite(value) and value > 0.0):
                    return SetParametersResult(successful=False, reason=f'{p.name} must be > 0, got {value}')
            elif p.name == 'log_throttle_s':
                self._throttle_s = float(p.value)
        for p in params:
            if p.name in ('normalisation_g', 'motor_scale'):
                setattr(self._extractor, p.name, float(p.value))
                self.get_logger().info(f'{p.name} set to {float(p.value):g}')
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ callbacks
    def _accept(self, name: str, stamp_s: float, problem: str) -> bool:
        """Stamp (against the node clock) and plausibility ``problem`` ('' = none) of one input; counted."""
        check = self._checks[name]
        if self.io_loop != 'waitset':
            self._node_clock.refresh()  # rclpy.spin calls back per message; the wait-set loop reads it per batch
        if self._node_clock.accept(check, stamp_s) and (not problem or check.reject(problem)):
            return True
        self._warn()
        return False

    def _raw_sub(self, msg_type: type, topic: str, callback):
        return self.create_subscription(msg_type, topic, callback, INPUT_QOS, raw=True)

    def _read(self, name: str, data: bytes) -> tuple[float, tuple[float, ...]] | None:
        """``(stamp_s, values)`` of one raw message; None (counted '<input>.undecodable') if it is not CDR of
        the topic's type."""
        self.received[name] += 1
        got = self._readers[name].read(data)
        if got is None:
            self._checks[name].reject(UNDECODABLE)
            self._warn()
        return got

    def _on_odom(self, data: bytes) -> None:
        got = self._read('odom', data)
        if got is None:
            return
        stamp_s, (px, py, pz, qx, qy, qz, qw) = got
        position, q_wxyz = (px, py, pz), (qw, qx, qy, qz)  # ROS x, y, z, w -> [w, x, y, z]
        if self._accept('odom', stamp_s, check_vector(position, self._limits.position_abs_m)
                        or check_quaternion(q_wxyz, self._limits)):
            self._state(self._pairer.add_odom(stamp_s, position, q_wxyz))

    def _on_accel(self, data: bytes) -> None:
        got = self._read('accel', data)
        if got is None:
            return
        stamp_s, v = got
        if self._accept('accel', stamp_s, check_vector(v, self._limits.accel_abs_mps2)):
            self._state(self._pairer.add_accel(stamp_s, v))

    def _on_setpoint(self, data: bytes) -> None:
        got = self._read('setpoint', data)
        if got is None:
            return
        stamp_s, (px, py, pz, qx, qy, qz, qw) = got
        if not self._accept('setpoint', stamp_s, check_vector((px, py, pz), self._limits.position_abs_m)
                            or check_vector((qx, qy, qz, qw), 2.0)):
            return
        if not self._extractor.update_setpoint(stamp_s, (px, py, pz), yaw_of((qw, qx, qy, qz))):
            self._warn()

    def _on_motors(self, data: bytes) -> None:
        got = self._read('motors', data)
        if got is None:
            return
        stamp_s, commands = got
        if not self._accept('motors', stamp_s, check_motors(commands, self._limits, count=4)):
            return
        if not self._extractor.update_motors(stamp_s, commands):
            self._warn()

    @property
    def stream_subscriptions(self) -> tuple:
        """The four input subscriptions (what the wait-set loop waits on)."""
        return self._held_subs + self._state_subs

    def drain(self) -> None:
        """Handle what has arrived, setpoints and motor commands before each pair of state messages."""
        self._node_clock.refresh()  # one clock reading per batch: the inputs are judged against it
        for _ in range(DRAIN_LIMIT):
            got = 0
            for sub in self._held_subs:
                got += drain(sub, DRAIN_LIMIT)
            for sub in self._state_subs:
                got += drain(sub, 1)
            if not got:
                return

    def _state(self, states) -> None:
        for state in states:
            for step in self._extractor.update_state(state):
                self._publish(step)
        if sum(self._extractor.rejections.values()) != self._reported:
            self._warn()

    def _publish(self, step: FeatureStep) -> None:
        m = self._msg
        set_stamp(m.header.stamp, step.stamp_s)
        m.values = step.values.tolist()
        m.normalisation_g = self._extractor.normalisation_g
        self._pub.publish(m)
        self.published += 1

    def _warn(self) -> None:
        now = time.monotonic()
        self._reported = sum(self._extractor.rejections.values())
        if now < self._next_warning_s:
            return
        self._next_warning_s = now + self._throttle_s
        counts = ', '.join(f'{k} {v}' for k, v in sorted((self._extractor.rejections + self.input_rejections).items()))
        self.get_logger().warning(f'inputs rejected or steps skipped so far: {counts}; '
                                  f'unpaired state halves dropped: {self._pairer.dropped}')


def main(args: list[str] | None = None) -> int:
    """Run the node until Ctrl-C; exit status 1 on a bad artifact or parameter."""
    return run_node('feature_node', FeatureNode, args=args, spin=spin_node, start_errors=Exception,
                    summary=lambda node: (f'published {node.published} feature steps; '
                                          f'dropped steps: {node.dropped_steps}; '
                                          f'rejections: {dict(node.extractor.rejections)}; '
                                          f'input rejections: {dict(node.input_rejections)}'))


if __name__ == '__main__':
    sys.exit(main())
