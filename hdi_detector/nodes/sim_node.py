"""sim_node: the pure-Python QDrone simulator as a live ROS 2 node and the graph's clock source.

Publishes (relative names)
    /clock                    rosgraph_msgs/Clock (sim time; every tick, ``clock_period_s`` of wall time)
    imu/data_raw              sensor_msgs/Imu, qos_profile_sensor_data, base_link, 1 kHz, no orientation
                              (orientation_covariance[0] = -1)
    mocap/pose                geometry_msgs/PoseStamped, sensor QoS, world ENU, 250 Hz; header = capture time,
                              published when it arrives (after the mocap latency); dropouts are not published
    motor_commands            hdi_detector_msgs/MotorCommands, sensor QoS, at the physics rate
    setpoint                  geometry_msgs/PoseStamped (reliable, depth 10), position + yaw, truth rate
    ground_truth/odom         nav_msgs/Odometry, sensor QoS, pose in world, twist in base_link, truth rate
    ground_truth/interaction  hdi_detector_msgs/InteractionLabel (reliable, depth 10), truth rate
Subscribes
    control/hold_position (std_msgs/Bool)       compliance: hold the current position while true
    control/override (hdi_detector_msgs/ControllerOverride)  replace the z / roll / pitch controller output;
                              MODE_MRFT: run the MRFT relay here on each mocap sample as it arrives (z only),
                              ended when not re-requested within 1 s or beyond mrft_max_error
Also publishes control/override_applied (ControllerOverride, reliable depth 50): every change of the output
    applied, stamped with the sim time from which it is in force (the identification's input record).
    gripper/state (hdi_detector_msgs/GripperState)  drop the payload when is_open goes true; hang a new one on
                              when, after a release, the gripper reports closed and carrying again (reload)
Parameters (hdi_detector.nodes.sim_params: each with its description and range; ``--help`` lists them)
    scenario, platform, seed, real_time_factor, stop_at_end, motor_rate_hz, imu_outage_s / mocap_outage_s
    (fault injection: [start, end] sim-time windows), kp_z / kd_z (settable at run time: the altitude PD gains
    flown; default the profile's), and the pacing, start and lock-step parameters below.

Real-time mode (default; the demo, latency benchmarks): physics is stepped on a steady wall-clock timer (this
node *is* the clock, so it cannot use sim time): each tick runs the steps that bring sim time to
``real_time_factor`` x the elapsed wall time, then publishes /clock. If it falls behind by more than ``max_lag_s``
it drops the backlog (counted, logged) rather than spiralling. Statistics (achieved real-time factor, CPU %) are
logged every 10 s.

Lock-step mode (``lockstep:=true``; the closed-loop tests): sim time advances one feature step
(``lockstep_step_s``, 10 physics steps at 1 kHz) at a time: the sensors of those steps are published as a batch,
then /clock, and the next batch only once the onboard nodes started with ``lockstep:=true`` have consumed this
one and sim_node has what they sent back (:mod:`hdi_detector.nodes.lockstep`). The outcome of a flight then does
not depend on the machine's load: a busy machine flies slower, not differently. ``real_time_factor`` is the
fastest it may go. Sim time starts once ``lockstep_participants`` have announced themselves; ``pause_at_s`` holds
sim time at those instants (announced on ``/lockstep/paused`` once the step before is consumed) until
``/lockstep/resume`` (std_msgs/Float64) carries a time at or after the pause (the test harness acts on the graph
there: stops a node, restarts one). A batch not consumed within
``lockstep_timeout_s`` of wall time ends the node with exit status 3, naming who has not consumed what.
"""
from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Imu
from std_msgs.msg import Bool

from hdi_detector.interactions import Interaction
from hdi_detector.nodes.lockstep import publish_serialised
from hdi_detector.nodes.node_main import run_node
from hdi_detector.nodes.parameters import declare_parameters
from hdi_detector.nodes.sim_lockstep import LockstepStepping
from hdi_detector.nodes.sim_params import SimGainParams, SimNodeParams, outage_window, subscriber_counts
from hdi_detector.rosio.stamps import msg_stamp_ns, set_stamp, stamp_ns
from hdi_detector.sim import messages as sm
from hdi_detector.sim.config import ConfigError
from hdi_detector.sim.scenario import load_scenario
from hdi_detector.sim.simulator import Simulator
from hdi_detector.sysid.mrft import MrftConfig
from hdi_detector.sim.vehicle_relay import VehicleRelay
from hdi_detector_msgs.msg import ControllerOverride, GripperState, InteractionLabel, MotorCommands

NODE_NAME = 'sim_node'
EXIT_BAD_CONFIG = 1
STATS_PERIOD_S = 10.0
LOG_THROTTLE_S = 2.0
CLOCK_EVERY_STEPS = 10  # /clock at least every 10 physics steps (10 ms of sim time) within a tick
LOCKSTEP_TICK_S = 0.01  # lock-step: the wall period of the timer (start, pace, resend, timeout checks)




class SimNode(LockstepStepping, Node):
    """Thin wrapper: a :class:`Simulator` (record=False) stepped on a wall timer or in lock-step, its outputs
    published."""

    is_lockstep_clock = True   # node_main's lock-step participant: count publications, send no acks
    parameter_types = (SimNodeParams, SimGainParams)

    def __init__(self, **kwargs: Any) -> None:
        """Declare parameters and build the simulator; raises ConfigError/ValueError on a bad scenario/platform."""
        super().__init__(NODE_NAME, **kwargs)
        params = declare_parameters(self, SimNodeParams)
        self.rtf, self.clock_period_s, self.max_lag_s = params.real_time_factor, params.clock_period_s, params.max_lag_s
        self.stop_at_end, self.wait_settle_s = params.stop_at_end, params.wait_settle_s
        self.wait_timeout_s = params.wait_timeout_s
        self._wait_for = subscriber_counts(params.wait_for_subscribers)
        self.imu_outage_s = outage_window('imu_outage_s', params.imu_outage_s)
        self.mocap_outage_s = outage_window('mocap_outage_s', params.mocap_outage_s)
        self._motor_period_ns = int(round(1e9 / params.motor_rate_hz))
        self._motor_k = -1
        self._lockstep_from(params)
        self._bag_path = params.bag

        sc = load_scenario(params.scenario)
        self.sim = Simulator(params.platform or None, sc, np.random.default_rng(params.seed), record=False)
        self.get_logger().info(
            f'scenario {sc.name!r} ({sc.duration_s:g} s, {len(sc.events)} events), platform '
            f'{self.sim.platform.name!r} (mass {self.sim.mass_kg:.3f} kg), physics {sc.physics_rate_hz:g} Hz, '
            f'real_time_factor {self.rtf:g}, seed {params.seed}')

        sensor = qos_profile_sensor_data
        self._pub_clock = self.create_publisher(ClockMsg, '/clock', 10)
        self._pub_imu = self.create_publisher(Imu, 'imu/data_raw', sensor)
        self._pub_mocap = self.create_publisher(PoseStamped, 'mocap/pose', sensor)
        self._pub_motors = self.create_publisher(MotorCommands, 'motor_commands', sensor)
        self._pub_setpoint = self.create_publisher(PoseStamped, 'setpoint', 10)
        self._pub_odom = self.create_publisher(Odometry, 'ground_truth/odom', sensor)
        self._pub_label = self.create_publisher(InteractionLabel, 'ground_truth/interaction', 10)
        # Lock-step: transient local, as gripper_node latches control/hold_position before sim_node starts (the
        # barrier waits for a topic from its first message on; a volatile publisher does not match then).
        hold_qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.TRANSIENT_LOCAL) if self.lockstep else 10
        inputs = [self.create_subscription(Bool, 'control/hold_position', self._on_hold, hold_qos),
                  self.create_subscription(ControllerOverride, 'control/override', self._on_override, 10)]
        self._pub_applied = self.create_publisher(ControllerOverride, 'control/override_applied', 50)
        self._vrelay = VehicleRelay()
        self._vrelay_sp_z: float | None = None
        inputs.append(self.create_subscription(GripperState, 'gripper/state', self._on_gripper, 10))
        kp0, kd0 = self.sim.z_gains[:2]   # settable at run time: sysid_node hands the MRFT-tuned ones over
        declare_parameters(self, SimGainParams, defaults={'kp_z': kp0, 'kd_z': kd0})
        self.add_on_set_parameters_callback(self._on_set_z_gains)
        self._init_lockstep(inputs)

        self._bag = self._record_publications(self._bag_path)

        # Messages reused every step: constant fields set once (sim.messages: the mapping sim.bag writes too).
        gyro_var, accel_var = self.sim.platform.imu.variances()   # per axis: noise + vibration (the profile's)
        self._imu = sm.set_constants(Imu(), sm.imu_constants(gyro_var, accel_var))
        self._motors = sm.set_constants(MotorCommands(), sm.motors_constants())
        self._fill = {m.topic: sm.MessageFiller(m.fields) for m in sm.MAPS}
        self._pose_constants = sm.ConstantFields(sm.pose_constants())
        self._odom_constants = sm.ConstantFields(sm.odom_constants())
        self._label_constants = {int(c): sm.ConstantFields(sm.label_constants(c)) for c in Interaction}
        self._clock_msg = ClockMsg()   # not self._clock: rclpy.Node keeps its clock there (parameter events)
        self.rejected: dict[str, int] = {}
        self.steps_dropped = 0
        self._was_open = False
        self._ended = False

        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._t0_wall = time.monotonic()
        self._wait_started = self._t0_wall
        self._matched_at: float | None = None
        self._wait_pubs = self._wait_publishers()   # refuses unknown topic names at start-up
        self._k0 = 0
        self._stats_wall = self._t0_wall
        self._stats_cpu = time.process_time()
        self._stats_sim = 0.0
        # Lock-step steps on the participants' acks; the timer only starts, paces, resends and times out (each
        # tick an executor turn judging the barrier: at the 2 ms clock period they cost more than the physics).
        period_s = max(self.clock_period_s, LOCKSTEP_TICK_S) if self.lockstep else self.clock_period_s
        self._timer = self.create_timer(period_s, self._tick_lockstep if self.lockstep else self._tick,
                                        clock=self._wall)

    # ----------------------------------------------------------------- inputs
    def _reject(self, reason: str, detail: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        self.get_logger().warning(f'rejected {reason} ({detail}); rejections so far: {self.rejected}',
                                  throttle_duration_sec=LOG_THROTTLE_S)

    def _on_hold(self, msg: Bool) -> None:
        if bool(msg.data) != self.sim.holding_position:
            self.sim.set_hold_position(bool(msg.data))
            self.get_logger().info(f'hold position {"on" if msg.data else "off"} at t={self.sim.t_s:.3f} s')

    def _on_override(self, msg: ControllerOverride) -> None:
        if msg.mode == ControllerOverride.MODE_MRFT:
            self._on_mrft_request(msg)
            return
        try:
            self.sim.set_override(int(msg.channel), bool(msg.active), float(msg.command))
        except ValueError as exc:
            self._reject('override', str(exc))
            return
        self._publish_applied(int(msg.channel), bool(msg.active), float(msg.command), msg.mode)

    def _on_mrft_request(self, msg: ControllerOverride) -> None:
        try:
            if msg.channel != ControllerOverride.CHANNEL_Z:
                raise ValueError(f'MODE_MRFT runs on channel z only, got {msg.channel}')
            cfg = MrftConfig(h=msg.command, beta=msg.mrft_beta, noise_band=msg.mrft_noise_band,
                             min_switch_interval_s=msg.mrft_min_switch_interval_s) if msg.active else None
            event = self._vrelay.request(self.sim.t_s, bool(msg.active), cfg, float(msg.mrft_max_error))
        except ValueError as exc:
            self._reject('override', str(exc))
            return
        if event == 'started':
            self._vrelay_sp_z = None
            self.get_logger().info(f'MRFT relay on the vehicle started at t={self.sim.t_s:.3f} s ({cfg})')
        elif event == 'stopped':
            self._end_vehicle_relay('stopped by request')

    def _vehicle_relay_step(self) -> None:
        """After a physics step: feed the mocap samples that arrived to the relay, apply its output."""
        sim = self.sim
        if sim.setpoint_out is not None:
            self._vrelay_sp_z = sim.setpoint_out[3]
        reason = self._vrelay.step_on_sim(sim, self._vrelay_sp_z, self._on_relay_command)
        if reason is not None:
            self._end_vehicle_relay(reason)

    def _on_relay_command(self, command: float) -> None:
        self._publish_applied(ControllerOverride.CHANNEL_Z, True, command, ControllerOverride.MODE_MRFT)

    def _end_vehicle_relay(self, reason: str) -> None:
        self._vrelay.request(self.sim.t_s, False)
        self.sim.set_override(ControllerOverride.CHANNEL_Z, False)
        self._publish_applied(ControllerOverride.CHANNEL_Z, False, 0.0, ControllerOverride.MODE_MRFT)
        self.get_logger().info(f'MRFT relay on the vehicle ended at t={self.sim.t_s:.3f} s: {reason}')

    def _publish_applied(self, channel: int, active: bool, command: float, mode: int) -> None:
        m = ControllerOverride()
        set_stamp(m.header.stamp, self.sim.t_s)   # in force from the next physics step, which starts at t_s
        m.channel, m.active, m.command, m.mode = channel, active, command, mode
        cfg = self._vrelay.config
        if mode == ControllerOverride.MODE_MRFT and cfg is not None:   # which relay produced it (a run may change beta)
            m.mrft_beta, m.mrft_noise_band = cfg.beta, cfg.noise_band
            m.mrft_min_switch_interval_s = cfg.min_switch_interval_s
        self._pub_applied.publish(m)

    def _on_set_z_gains(self, params: list) -> SetParametersResult:
        """kp_z / kd_z set at run time: applied to the simulator's altitude controller from the next step."""
        kp, kd = self.sim.z_gains[:2]
        for p in params:
            if p.name == 'kp_z':
                kp = float(p.value)
            elif p.name == 'kd_z':
                kd = float(p.value)
        try:
            self.sim.set_z_gains(kp, kd)
        except (TypeError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.get_logger().info(f'altitude gains kp_z {kp:g}, kd_z {kd:g} from t={self.sim.t_s:.3f} s')
        return SetParametersResult(successful=True)

    def _on_gripper(self, msg: GripperState) -> None:
        is_open = bool(msg.is_open)
        if is_open and not self._was_open:
            if self.sim.release_payload():
                self.get_logger().info(f'gripper open: payload released at t={self.sim.t_s:.3f} s '
                                       f'(mass now {self.sim.mass_kg:.3f} kg)')
            else:
                self.get_logger().info('gripper open, but no payload is attached')
        elif (not is_open and msg.payload_attached and not self.sim.payload_attached
              and self.sim.payload_release_s is not None and self.sim.attach_payload()):
            # Reloaded after a handover (gripper closed and carrying again): hang a new payload on.
            self.get_logger().info(f'gripper reloaded: payload attached at t={self.sim.t_s:.3f} s '
                                   f'(mass now {self.sim.mass_kg:.3f} kg)')
        self._was_open = is_open

    # ----------------------------------------------------------------- stepping
    def _wait_publishers(self) -> dict[str, Any]:
        """The publishers of wait_for_subscribers; ValueError on a topic the simulator does not publish."""
        pubs = {'imu/data_raw': self._pub_imu, 'mocap/pose': self._pub_mocap, 'motor_commands': self._pub_motors,
                'setpoint': self._pub_setpoint, 'ground_truth/odom': self._pub_odom,
                'ground_truth/interaction': self._pub_label, 'clock': self._pub_clock}
        unknown = [t for t in self._wait_for if t not in pubs]
        if unknown:
            raise ValueError(f'wait_for_subscribers names topics the simulator does not publish: {unknown}')
        return {t: pubs[t] for t in self._wait_for}

    def _unmatched(self) -> list[str]:
        pubs = self._wait_pubs
        return [f'{t} ({pubs[t].get_subscription_count()}/{n})' for t, n in self._wait_for.items()
                if pubs[t].get_subscription_count() < n]

    def _waiting(self, now: float) -> bool:
        """True while sim time is held for wait_for_subscribers; the wall origin moves with the wait."""
        missing = self._unmatched()
        waited_s = now - self._wait_started
        if missing and waited_s < self.wait_timeout_s:
            self._matched_at = None
            self._t0_wall = now
            return True
        if not missing:
            if self._matched_at is None:
                self._matched_at = now
            if now - self._matched_at < self.wait_settle_s:
                self._t0_wall = now
                return True
        if missing:
            self.get_logger().warning(f'starting after {waited_s:.1f} s without subscribers on {missing}')
        else:
            self.get_logger().info(f'subscribers matched after {waited_s:.2f} s: starting sim time')
        self._wait_for = {}
        self._t0_wall = now
        # The real-time factor statistics start with sim time, not with the wait.
        self._stats_wall, self._stats_cpu, self._stats_sim = now, time.process_time(), self.sim.t_s
        return False

    def _tick(self) -> None:
        sim = self.sim
        now = time.monotonic()
        if self._wait_for and self._waiting(now):
            return
        target = self._k0 + int(((now - self._t0_wall) * self.rtf) / sim.dt_s)
        backlog = target - sim.k
        max_steps = int(self.max_lag_s * self.rtf / sim.dt_s)
        if backlog > max_steps:
            # Too far behind to catch up: drop the backlog (sim time then runs slower than requested).
            self.steps_dropped += backlog - max_steps
            self._k0 -= backlog - max_steps
            target = sim.k + max_steps
            self.get_logger().warning(f'cannot keep up with real_time_factor {self.rtf:g}: dropped '
                                      f'{self.steps_dropped} steps so far', throttle_duration_sec=LOG_THROTTLE_S)
        try:
            self._run_to(target)
        except Exception:
            if self.context.ok():
                raise
            return   # shutting down (Ctrl-C) while publishing: nothing to report
        self._stats(now)
        if self.stop_at_end and sim.t_s >= sim.scenario.duration_s:
            self._end(now)

    def _run_to(self, target_k: int) -> None:
        """Step the physics to step ``target_k``, publishing each step's outputs, then /clock."""
        sim = self.sim
        step, publish, vrelay = sim.step, self._publish_step, self._vrelay
        clock_due_k = sim.k + CLOCK_EVERY_STEPS
        while sim.k < target_k:
            step()
            publish()
            if vrelay.running:
                self._vehicle_relay_step()
            if sim.k >= clock_due_k and sim.k < target_k:
                # A catch-up tick runs many steps: /clock within it too, or the data would lead the
                # consumers' clock by the whole tick and their stamp checks (issue 20) reject it as future.
                clock_due_k = sim.k + CLOCK_EVERY_STEPS
                self._publish_clock()
        if self._batch_out is not None:
            self._flush_batch()
        self._publish_clock()

    def _stats(self, now: float) -> None:
        if now - self._stats_wall < STATS_PERIOD_S:
            return
        sim = self.sim
        cpu = time.process_time()
        wall = now - self._stats_wall
        text = (f't={sim.t_s:.1f} s: real-time factor {(sim.t_s - self._stats_sim) / wall:.2f} '
                f'(asked {self.rtf:g}), CPU {100.0 * (cpu - self._stats_cpu) / wall:.0f} % of one core, ')
        if self.lockstep:
            text += (f'lock-step: {100.0 * (self.lockstep_wait_s - self._ls_stats_wait) / wall:.0f} % of the wall '
                     'time waiting for the participants')
            self._ls_stats_wait = self.lockstep_wait_s
        else:
            text += f'dropped steps {self.steps_dropped}'
        self.get_logger().info(text)
        self._stats_wall, self._stats_cpu, self._stats_sim = now, cpu, sim.t_s

    def _end(self, now: float) -> None:
        if not self._ended:
            self._ended = True
            self.get_logger().info(f'scenario ended at t={self.sim.t_s:.3f} s; shutting down')
        raise SystemExit(0)

    def _record_publications(self, path: str):
        """Wrap the data publishers' publish: every message into a bag of this node's own (``path``; returns its
        BagWriter, None without a path) and, in lock-step, the best-effort samples of the batch into the resender."""
        from rclpy.serialization import serialize_message

        writer = None
        if path:
            from hdi_detector.rosio.bag import BagWriter
            writer = BagWriter(path)
            writer.open()
        resender = self._resender if self.lockstep else None
        for pub in list(self.publishers):
            topic = pub.topic_name
            if topic in ('/rosout', '/parameter_events', '/clock') or topic.startswith('/lockstep/'):
                continue
            keep = resender.keep if resender is not None and topic in resender.topics else None
            if writer is None and keep is None:
                continue
            cls = pub.msg_type
            msgtype = f'{cls.__module__.split(".")[0]}/msg/{cls.__name__}'
            if writer is not None:
                writer.add_topic(topic, msgtype)
            write = writer.write if writer is not None else None

            def recorded(msg, pub=pub, write=write, keep=keep, topic=topic, msgtype=msgtype, sim=self.sim) -> None:
                data = serialize_message(msg)   # once for all: DDS (published raw), the bag, the resender
                if write is not None:
                    write(topic, msgtype, data, stamp_ns(sim.t_s))
                if keep is not None:
                    keep(topic, msg_stamp_ns(msg), data)
                if self._batch_out is not None:
                    self._batch_out.append((pub, msg, data))   # lock-step: the batch goes out after its physics
                else:
                    publish_serialised(pub, msg, data)
            pub.publish = recorded
        return writer

    def destroy_node(self) -> None:
        """Close the bag (if any), then destroy the node."""
        if self._bag is not None:
            self._bag.close()
            self._bag = None
        super().destroy_node()

    def _publish_clock(self) -> None:
        set_stamp(self._clock_msg.clock, self.sim.t_s)
        self._pub_clock.publish(self._clock_msg)

    @staticmethod
    def _in(window: tuple[float, float] | None, t_s: float) -> bool:
        return window is not None and window[0] <= t_s < window[1]

    def _publish_step(self) -> None:
        # Order within a tick: motor commands, setpoint and mocap before the IMU sample of the same stamp, so
        # the feature node has every input stamped <= b when the IMU sample at b (via the estimator) closes
        # feature step b (the order the offline path merges equal stamps in).
        sim, fill = self.sim, self._fill
        mo = sim.motor_out
        k = stamp_ns(mo[0]) // self._motor_period_ns
        if k != self._motor_k:  # the first physics step of each motor publishing period
            self._motor_k = k
            self._pub_motors.publish(fill[sm.MOTORS.topic](self._motors, mo))
        if sim.truth_out is not None:
            spm = self._pose_constants(PoseStamped())
            self._pub_setpoint.publish(fill[sm.SETPOINT.topic](spm, sm.setpoint_values(*sim.setpoint_out)))
        for sample in sim.mocap_out:
            if self._in(self.mocap_outage_s, sample[0]):
                continue
            msg = self._pose_constants(PoseStamped())
            self._pub_mocap.publish(fill[sm.MOCAP.topic](msg, sample[:8]))
        imu = sim.imu_out
        if imu[0] == mo[0] and not self._in(self.imu_outage_s, imu[0]):
            self._pub_imu.publish(fill[sm.IMU.topic](self._imu, imu))
        if sim.truth_out is not None:
            self._publish_truth(sim.truth_out, sim.label_out)

    def _publish_truth(self, tr: tuple, lb: tuple) -> None:
        fill = self._fill
        odom = self._odom_constants(Odometry())
        self._pub_odom.publish(fill[sm.ODOM.topic](odom, sm.odom_values(*tr)))
        lab = self._label_constants[int(lb[1])](InteractionLabel())
        # rclpy's typed fields: the class as int, the payload state as bool
        self._pub_label.publish(fill[sm.LABEL.topic](lab, (lb[0], int(lb[1]), *lb[2:11], bool(lb[11]))))

def main(args: list[str] | None = None) -> int:
    """Run the node; exit status 1 on a bad scenario or platform, 3 when a lock-step batch is not consumed."""
    return run_node(NODE_NAME, SimNode, args=args, start_errors=(ConfigError, ValueError), start_exit=EXIT_BAD_CONFIG,
                    summary=SimNode.summary)


if __name__ == '__main__':
    sys.exit(main())
