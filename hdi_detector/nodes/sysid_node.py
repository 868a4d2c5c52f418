"""sysid_node: MRFT / DNN-MRFT identification of the altitude channel at hover, and G for the feature node.

Service
    sysid/start (std_srvs/Trigger): starts one run; refused (success false, reason in message) unless
    the vehicle hovers (fresh odom, speed and z error within limits) and no run is in progress. The
    reply comes at once; the result is published when the run ends.
Topics
    odom (nav_msgs/Odometry, subscribed best effort depth 100): hover check, and the z measurement when
        measurement = 'odom'
    mocap/pose (geometry_msgs/PoseStamped, subscribed best effort depth 100): the z measurement when
        measurement = 'mocap'
    setpoint (geometry_msgs/PoseStamped, subscribed, sensor QoS): z setpoint
    motor_commands (hdi_detector_msgs/MotorCommands, subscribed, sensor QoS): the hover motor level
        (mean command over the last second before a run), reported in the result's message with the
        motor-feature scale trained_hover_motor / level (see hdi_detector/sysid/hover_level.py)
    control/override (hdi_detector_msgs/ControllerOverride, published reliable depth 10): channel Z.
        relay_on_vehicle (default): MODE_MRFT, the request that the vehicle run the relay itself (h, beta,
        noise band, minimum switch interval, max error = max_excursion_m), re-sent during a run every
        50 ms of measurement time and on the 20 ms timer. Otherwise MODE_COMMAND with the node's relay command at every measurement (the DDS round
        trip is then inside the loop: it only converges on a fast, unloaded link). Active false
        (several times) when the run ends or aborts, which hands z back to the altitude controller
    control/override_applied (hdi_detector_msgs/ControllerOverride, subscribed reliable depth 50): the
        vehicle's report of the output it applied and from when: the identification's input record
    sysid/result (hdi_detector_msgs/SystemIdentification, published reliable depth 10, transient local)
Parameters (all with descriptors and ranges)
    h (relay amplitude, z command units), beta, beta2 and h2_ratio (the second experiment, the run's second
    half; h2_ratio 0 = none), noise_band_m, min_switch_interval_s, max_duration_s,
    max_excursion_m, measurement_timeout_s, hover_max_speed_mps, hover_max_z_error_m, hover_max_age_s, measurement,
    dnn_model_path ('' = shipped; .npz, run in numpy), detector_model_path ('' = hdi_detector/models/default.npz:
    its platform_params give P_T, its normalisation which factor is computed; only its metadata is read), trained_k_eq / trained_kp /
    trained_kd / trained_t_s / trained_mass_kg (> 0 override the artifact), normalisation ('' = the artifact's;
    'none', 'eq23' (the paper's G) or 'force' (force-equivalent, sysid/tuning.py)), platform_kp / platform_kd
    (the gains this vehicle flies when they are not handed over; 0 = unknown: no factor then),
    platform_mass_kg (this vehicle's flying mass, for 'force'), vehicle_gains ('none', 'sim': set the
    MRFT-tuned kp_z / kd_z on <vehicle_node> and compute the factor with them once accepted; 'px4' /
    'ardupilot': refused, the equivalent autopilot parameters are logged, see sysid/vehicle_gains.py),
    vehicle_node ('/sim_node'), trained_hover_motor (0 = the artifact's platform_params['hover_motor'] if
    any), set_feature_g (bool), feature_node ('/feature_node').
The factor is set as normalisation_g on <feature_node>/set_parameters (rcl_interfaces/SetParameters)
asynchronously; the identification itself runs in a worker thread so that no callback blocks.
"""
from __future__ import annotations

import sys

import math
import os
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import numpy as np  # noqa: E402
from rclpy.exceptions import ParameterException  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, ParameterType  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from hdi_detector.artifact.meta import ArtifactError, read_meta  # noqa: E402
from hdi_detector.health import RateCheck  # noqa: E402
from hdi_detector.nodes.diagnostics import Diagnostics  # noqa: E402
from hdi_detector.stamps import ros_time  # noqa: E402 - not bag_io: it loads the bag library (~10 MB)
from hdi_detector.nodes.node_main import run_node  # noqa: E402
from hdi_detector.sysid.dnn_mrft import DEFAULT_MODEL, DnnMrftModel  # noqa: E402
from hdi_detector.nodes.param_setter import GainHandover, ParamSetter  # noqa: E402
from hdi_detector.nodes.node_guard import declare_parameter_lock  # noqa: E402
from hdi_detector.sysid.hover_level import HoverMotorLevel  # noqa: E402
from hdi_detector.sysid.identify import IdentificationResult  # noqa: E402
from hdi_detector.sysid.mrft import MrftConfig  # noqa: E402
from hdi_detector.sysid.session import SessionLimits, SysidSession  # noqa: E402
from hdi_detector.sysid.tuning import (MODEL_NORMALISATIONS, PlatformParams, normalisation_factor,  # noqa: E402
                                       split_normalisation)
from hdi_detector_msgs.msg import ControllerOverride, MotorCommands, SystemIdentification  # noqa: E402

NODE_NAME = 'sysid_node'
RELEASE_REPEATS = 3
COMMAND_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
# The measurement stream: best effort like qos_profile_sensor_data, but deep enough (0.4 s of 250 Hz mocap) that
# a node running late on a loaded computer catches up instead of losing samples from the record.
MEASUREMENT_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
# How often the MODE_MRFT request is re-sent, in measurement time as well as on the timer (a node whose clock
# lags still keeps the vehicle's relay alive while it processes measurements).
REQUEST_PERIOD_S = 0.05
RESULT_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
# How long the vehicle (feature node) may take to accept the gains (G) [s, wall]; the result waits for the vehicle.
GAINS_TIMEOUT_S = 5.0


def _stamp_s(header) -> float:
    return header.stamp.sec + 1e-9 * header.stamp.nanosec


def _float_desc(description: str, lo: float, hi: float) -> ParameterDescriptor:
    return ParameterDescriptor(description=description, type=ParameterType.PARAMETER_DOUBLE,
                               floating_point_range=[FloatingPointRange(from_value=lo, to_value=hi, step=0.0)])


def _str_desc(description: str) -> ParameterDescriptor:
    return ParameterDescriptor(description=description, type=ParameterType.PARAMETER_STRING)


def trained_platform_from_artifact(path: str) -> tuple[PlatformParams | None, float, str]:
    """(P_T, hover motor level, normalisation) from the detector artifact's platform_params (keys k_eq, kp,
    kd, t_s or t1_s, optional mass_kg and hover_motor) and normalisation; (None, nan, 'eq23') where absent."""
    try:  # the metadata only (JSON side-car or .npz header), without torch
        meta = read_meta(path or None)
    except ArtifactError:  # missing or unreadable artifact: the caller reports G as unavailable
        return None, math.nan, 'eq23'
    pp = meta.platform_params
    try:
        params = PlatformParams.from_mapping(pp)
    except (KeyError, TypeError, ValueError):
        params = None
    return params, float(pp.get('hover_motor', math.nan)), str(getattr(meta, 'normalisation', 'eq23'))


class SysidNode(Node):
    """Thin wrapper around :class:`SysidSession`."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        dp = self.declare_parameter
        h = dp('h', 7.0, _float_desc('MRFT relay amplitude h [z command units, added to the hover feed-forward; '
                                     '7: T1 scatter ~3 % against the calibrated input disturbances, ~6 % at 5]',
                                     1e-3, 100.0)).value
        beta = dp('beta', -0.5, _float_desc('MRFT beta (phase of the oscillation: arg G = -pi + asin(beta)); '
                                            'the shipped DNN-MRFT model is trained at -0.5', -0.95, 0.95)).value
        band = dp('noise_band_m', 0.0015, _float_desc('noise band of the relay [m]: 3-5 sigma of the z noise',
                                                      0.0, 0.1)).value
        msi = dp('min_switch_interval_s', 0.05, _float_desc('minimum time between relay switches [s]',
                                                            0.0, 1.0)).value
        beta2 = dp('beta2', -0.8, _float_desc('beta of the second experiment (the run\'s second half: a higher '
                                              'frequency, where T_prop and tau separate)', -0.95, 0.95)).value
        h2_ratio = dp('h2_ratio', 1.4, _float_desc(
            'relay amplitude of the second experiment / h (an oscillation about 3/4 of the first one; at 2 h the '
            "simulator's thrust nonlinearity biased the fit); 0 = one experiment over the whole run",
            0.0, 10.0)).value
        self._on_vehicle = dp('relay_on_vehicle', True, ParameterDescriptor(
            description='run the MRFT relay on the vehicle (ControllerOverride MODE_MRFT, transport delay out '
                        'of the loop); false: run it here and send each command (MODE_COMMAND)',
            type=ParameterType.PARAMETER_BOOL)).value
        limits = SessionLimits(
            max_duration_s=dp('max_duration_s', 10.0, _float_desc('relay run duration [s]', 1.0, 60.0)).value,
            max_excursion_m=dp('max_excursion_m', 0.25, _float_desc('|z error| that aborts the run [m]',
                                                                     0.01, 2.0)).value,
            measurement_timeout_s=dp('measurement_timeout_s', 0.0, _float_desc(
                'a gap in the z measurement longer than this aborts [s]; 0 = 1.5 s with the relay on the vehicle '
                '(whose own guards bound the run: max_excursion_m, 1 s without a request; a loaded onboard '
                'computer stalls for up to a second) and 0.25 s with the relay here', 0.0, 5.0)).value
            or (1.5 if self._on_vehicle else 0.25),
            hover_max_speed_mps=dp('hover_max_speed_mps', 0.2, _float_desc(
                'start condition: speed below this [m/s]', 0.001, 5.0)).value,
            hover_max_z_error_m=dp('hover_max_z_error_m', 0.1, _float_desc(
                'start condition: |z setpoint - z| below this [m]', 0.001, 5.0)).value,
            hover_max_age_s=dp('hover_max_age_s', 0.5, _float_desc(
                'start condition: the last odom is at most this old on the node clock [s] (a loaded onboard '
                'computer runs the estimator a few hundred ms behind)', 0.001, 5.0)).value)
        self._measurement = dp('measurement', 'mocap', _str_desc(
            "z measurement for the relay: 'mocap' (mocap/pose) or 'odom'")).value
        if self._measurement not in ('mocap', 'odom'):
            raise ValueError(f"measurement must be 'mocap' or 'odom', got {self._measurement!r}")
        self._dnn_path = dp('dnn_model_path', '', _str_desc(
            "DNN-MRFT model: .npz (numpy, no torch; '' = the shipped one); a .pt is read from the .npz beside it")).value
        det_path = dp('detector_model_path', '', _str_desc(
            "detector artifact (.npz, .json side-car or a .pt with either beside it) whose platform_params give P_T; "
            "'' = the shipped default")).value
        trained = [dp(n, 0.0, _float_desc(f'P_T {n[8:]} (> 0 overrides the artifact)', 0.0, 1e6)).value
                   for n in ('trained_k_eq', 'trained_kp', 'trained_kd', 'trained_t_s', 'trained_mass_kg')]
        self._platform_gains = [dp(n, 0.0, _float_desc(
            f'{n[9:]} this vehicle flies when the tuned gains are not handed over (0 = unknown)', 0.0, 1e6)).value
            for n in ('platform_kp', 'platform_kd')]
        self._platform_mass = dp('platform_mass_kg', 0.0, _float_desc(
            "this vehicle's flying mass [kg] (the 'force' normalisation needs it; 0 = unknown)", 0.0, 1e3)).value
        vehicle_gains = dp('vehicle_gains', 'none', _str_desc(
            "hand the MRFT-tuned altitude gains to the vehicle: 'none', 'sim' (sim_node's kp_z / kd_z), "
            "'px4' / 'ardupilot' (refused: the equivalent parameters are logged)")).value
        vehicle_node = dp('vehicle_node', '/sim_node', _str_desc(
            "node whose kp_z / kd_z parameters are set with vehicle_gains 'sim'")).value
        normalisation = dp('normalisation', '', _str_desc(
            "normalisation computed after identification: '' = the artifact's; z error 'none', 'eq23' (the "
            "paper's G) or 'force' (force-equivalent), optionally '+hover' (motor_scale on the feature node)")).value
        if normalisation not in ('', *MODEL_NORMALISATIONS):
            raise ValueError(f"normalisation must be '' or one of {MODEL_NORMALISATIONS}, got {normalisation!r}")
        self._set_g = dp('set_feature_g', True, ParameterDescriptor(
            description='set normalisation_g on the feature node after a successful run',
            type=ParameterType.PARAMETER_BOOL)).value
        feature_node = dp('feature_node', '/feature_node', _str_desc('feature node whose normalisation_g is set')).value
        hover_ref = dp('trained_hover_motor', 0.0, _float_desc(
            "hover motor command of the trained platform (0 = the artifact's platform_params['hover_motor'])",
            0.0, 1.0)).value

        art_params, art_hover, art_norm = trained_platform_from_artifact(det_path)
        self._normalisation = normalisation or art_norm
        if all(v > 0 for v in trained[:4]):
            self._trained = PlatformParams(*trained[:4], mass_kg=trained[4] if trained[4] > 0 else math.nan)
        else:
            self._trained = art_params
        self._hover_ref = hover_ref if hover_ref > 0 else art_hover
        self._hover = HoverMotorLevel(1.0)
        self._hover_at_start = math.nan
        if self._trained is None:
            self.get_logger().warn('no trained platform parameters (artifact platform_params or trained_*): '
                                   'G will not be computed')
        second = (MrftConfig(h=h * h2_ratio, beta=beta2, noise_band=band, min_switch_interval_s=msi)
                  if h2_ratio > 0 else None)
        self._session = SysidSession(MrftConfig(h=h, beta=beta, noise_band=band, min_switch_interval_s=msi), limits,
                                     relay_on_vehicle=self._on_vehicle, second_config=second)
        self._lock = threading.Lock()
        # Loaded here, in numpy (no torch): a missing or corrupt model stops the node at start (exit 2, the file
        # named) instead of failing the first identification after a flight.
        dnn = Path(self._dnn_path or DEFAULT_MODEL)
        self._model = DnnMrftModel.load(dnn.with_suffix('.npz'))
        self._worker = ThreadPoolExecutor(max_workers=1)
        self._pending: Future | None = None
        self._release_left = 0
        self._odom: tuple[float, float, float] | None = None   # (stamp, z, speed)
        self._sp_z: float | None = None
        self._ov_pub = self.create_publisher(ControllerOverride, 'control/override', COMMAND_QOS)
        self._res_pub = self.create_publisher(SystemIdentification, 'sysid/result', RESULT_QOS)
        self.create_subscription(Odometry, 'odom', self._on_odom, MEASUREMENT_QOS)
        self.create_subscription(PoseStamped, 'mocap/pose', self._on_mocap, MEASUREMENT_QOS)
        self.create_subscription(PoseStamped, 'setpoint', self._on_setpoint, qos_profile_sensor_data)
        self._motor_sub = None
        self._idle_subscriptions(True)
        self.create_subscription(ControllerOverride, 'control/override_applied', self._on_applied,
                                 QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))
        self.create_service(Trigger, 'sysid/start', self._on_start)
        self._feature = ParamSetter(self, feature_node, GAINS_TIMEOUT_S)
        self._g_sent: dict[str, float] = {}
        self._handover = GainHandover(self, vehicle_gains, vehicle_node, tuple(self._platform_gains), GAINS_TIMEOUT_S,
                                      self._publish_result)
        self.create_timer(0.02, self._on_timer)
        self.results_published = 0
        self._last_request_stamp_s = -math.inf
        self.received = {'odom': 0, 'mocap': 0}   # messages in (diagnostics)
        self.diagnostics = Diagnostics(self)
        self.diagnostics.add_rates('measurements', [
            RateCheck('odom', lambda: self.received['odom'], stale_s=1.0),
            RateCheck('mocap/pose', lambda: self.received['mocap'], stale_s=1.0)],
            extra=lambda: {'measurement': self._measurement, 'phase': self._session.phase.name.lower(),
                           'results_published': self.results_published})
        self.get_logger().info(f'sysid ready: h {h:g}, beta {beta:g}, {limits.max_duration_s:g} s, '
                               f'excursion {limits.max_excursion_m:g} m, z from {self._measurement}')
        # Issue 20: anyone on the domain could start an identification (the vehicle oscillates) or retune it.
        self._services_locked = bool(self.declare_parameter('services_locked', False, ParameterDescriptor(
            read_only=True, description='refuse sysid/start (true on the vehicle configs: an identification '
            'flight is a maintenance operation, started with it false)')).value)
        declare_parameter_lock(self)

    @property
    def session(self) -> SysidSession:
        """The session (tests read its phase)."""
        return self._session

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # ------------------------------------------------------------------ callbacks
    def _idle_subscriptions(self, on: bool) -> None:
        """motor_commands (hover level) is only needed between runs: dropped during one, it leaves a loaded
        onboard computer the CPU for the measurement stream."""
        if on and self._motor_sub is None:
            self._motor_sub = self.create_subscription(MotorCommands, 'motor_commands', self._on_motors,
                                                       qos_profile_sensor_data)
        elif not on and self._motor_sub is not None:
            self.destroy_subscription(self._motor_sub)
            self._motor_sub = None

    def _on_setpoint(self, msg: PoseStamped) -> None:
        self._sp_z = float(msg.pose.position.z)

    def _on_motors(self, msg: MotorCommands) -> None:
        if not self._session.running:   # the relay's own commands are not the hover level
            self._hover.add(_stamp_s(msg.header), msg.commands)

    def _on_odom(self, msg: Odometry) -> None:
        self.received['odom'] += 1
        v = msg.twist.twist.linear
        stamp = _stamp_s(msg.header)
        self._odom = (stamp, float(msg.pose.pose.position.z), math.sqrt(v.x * v.x + v.y * v.y + v.z * v.z))
        if self._measurement == 'odom':
            self._measure(stamp, float(msg.pose.pose.position.z))

    def _on_mocap(self, msg: PoseStamped) -> None:
        self.received['mocap'] += 1
        if self._measurement == 'mocap':
            self._measure(_stamp_s(msg.header), float(msg.pose.position.z))

    def _on_applied(self, msg: ControllerOverride) -> None:
        if msg.channel != ControllerOverride.CHANNEL_Z:
            return
        with self._lock:
            beta = float(msg.mrft_beta) if msg.mode == ControllerOverride.MODE_MRFT else math.nan
            out = self._session.applied(_stamp_s(msg.header), bool(msg.active), float(msg.command), beta)
        if out is not None:
            self._apply(out)

    def _measure(self, stamp_s: float, z_m: float) -> None:
        with self._lock:
            if not self._session.running or self._sp_z is None:
                return
            out = self._session.update(stamp_s, self._sp_z - z_m, self._now_s())
        self._apply(out, stamp_s)
        if self._on_vehicle and out.active and stamp_s - self._last_request_stamp_s >= REQUEST_PERIOD_S:
            self._last_request_stamp_s = stamp_s
            self._publish_override(True, self._session.current_config.h)

    def _on_start(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        if self._services_locked:
            resp.success, resp.message = False, 'sysid/start refused: services are locked (parameter services_locked)'
            self.get_logger().warning(resp.message)
            return resp
        with self._lock:
            if self._session.running or self._pending is not None:
                resp.success, resp.message = False, 'an identification run is already in progress'
                return resp
            now = self._now_s()
            if self._sp_z is None:
                ok, why = False, 'no setpoint received yet'
            elif self._odom is None:
                ok, why = SysidSession.check_hover(self._session.limits, now, None, math.nan, math.nan)
            else:
                ok, why = SysidSession.check_hover(self._session.limits, now, self._odom[0], self._odom[2],
                                                   self._sp_z - self._odom[1])
            if not ok:
                resp.success, resp.message = False, f'refused: {why}'
                self.get_logger().warn(resp.message)
                return resp
            self._hover_at_start = self._hover.level
            self._session.start(now)
        self._idle_subscriptions(False)
        if self._on_vehicle:
            self._publish_override(True, self._session.current_config.h)
        resp.success, resp.message = True, (f'MRFT started: {self._session.limits.max_duration_s:g} s, '
                                            'result on sysid/result')
        self.get_logger().info(resp.message)
        return resp

    def _on_timer(self) -> None:
        with self._lock:
            out = self._session.tick(self._now_s())
        if out is not None:
            self._apply(out)
        elif self._on_vehicle and self._session.running:
            self._publish_override(True, self._session.current_config.h)   # keeps the vehicle's relay alive
        if self._release_left > 0:
            self._publish_override(False, 0.0)
            self._release_left -= 1
        if self._pending is not None and self._pending.done():
            fut, self._pending = self._pending, None
            try:
                res = fut.result()
            except Exception as exc:  # noqa: BLE001 - a failed identification is a result, not a crash
                res = IdentificationResult(False, f'identification error: {exc}')
            self._handover.begin(res)
        self._handover.poll()
        self._check_g()

    # ------------------------------------------------------------------ outputs
    def _apply(self, out, stamp_s: float | None = None) -> None:
        if out.active:
            if not self._on_vehicle:   # on the vehicle the relay runs there; the timer re-sends the request
                self._publish_override(True, out.command, stamp_s)
            return
        if out.ended:
            # Hand the controller back now and a few more times (a lost message must not leave the relay on).
            self._publish_override(False, 0.0)
            self._release_left = RELEASE_REPEATS
            self._idle_subscriptions(True)
            if out.abort_reason:
                self.get_logger().error(f'MRFT aborted: {out.abort_reason}')
            self._pending = self._worker.submit(self._identify)

    def _identify(self) -> IdentificationResult:
        return self._session.finish(self._model)

    def _publish_override(self, active: bool, command: float, stamp_s: float | None = None) -> None:
        m = ControllerOverride()
        if stamp_s is None:
            m.header.stamp = self.get_clock().now().to_msg()
        else:   # the stamp of the measurement the relay acted on (the vehicle can measure the loop delay)
            m.header.stamp.sec, m.header.stamp.nanosec = ros_time(stamp_s)
        m.channel = ControllerOverride.CHANNEL_Z
        m.active = bool(active)
        m.command = float(command)
        if self._on_vehicle:
            cfg = self._session.current_config
            m.mode = ControllerOverride.MODE_MRFT
            m.mrft_beta, m.mrft_noise_band = float(cfg.beta), float(cfg.noise_band)
            m.mrft_min_switch_interval_s = float(cfg.min_switch_interval_s)
            m.mrft_max_error = float(self._session.limits.max_excursion_m)
        self._ov_pub.publish(m)

    def _publish_result(self, res: IdentificationResult, flown: tuple[float, float] | None, note: str) -> None:
        m = SystemIdentification()
        m.header.stamp = self.get_clock().now().to_msg()
        m.header.frame_id = 'map'
        m.channel = SystemIdentification.CHANNEL_Z
        m.success = bool(res.success)
        m.message = res.message
        cfg = self._session.relay_config
        m.relay_amplitude_h = float(cfg.h)
        m.beta = float(cfg.beta)
        m.normalisation_g = math.nan
        steady = [x for x in res.experiments if x.oscillation.converged]
        if steady:   # the first experiment that reached a steady oscillation (h and beta are its own)
            osc = steady[0].oscillation
            m.relay_amplitude_h, m.beta = float(steady[0].h), float(steady[0].beta)
            m.oscillation_amplitude_a0 = float(osc.a0)
            m.oscillation_frequency_rad_s = float(osc.omega0_rad_s)
            m.oscillation_duration_s = float(osc.t_end_s - osc.t_start_s)
            m.periods_used = int(osc.periods_used)
        if res.success and res.params is not None:
            p = res.params
            m.k_eq, m.t_prop_s, m.t1_s, m.tau_s = p.k_eq, p.t_prop_s, p.t1_s, p.tau_s
            if res.pd is not None:
                m.kp, m.td_s, m.kd = res.pd.kp, res.pd.td_s, res.pd.kd
            m.message += note
            g = self._compute_g(res, flown)
            if g is not None:
                m.normalisation_g = g
                m.message += f'; {self._normalisation} normalisation G = {g:.4f} (gains flown {flown[0]:.3f}, ' \
                             f'{flown[1]:.3f})'
                values = {'normalisation_g': g}
                if split_normalisation(self._normalisation)[1]:   # hover-relative motor features too
                    scale = self._hover_ref / self._hover_at_start
                    if math.isfinite(scale) and scale > 0:
                        values['motor_scale'] = scale
                        m.message += f', motor_scale {scale:.4f}'
                    else:
                        self.get_logger().error('motor_scale not computed: the trained or the flown hover motor '
                                                'command is unknown (trained_hover_motor, motor_commands)')
                if self._set_g:
                    self._send_g(values)
        m.message += (f'; relay on the {"vehicle" if self._on_vehicle else "node"}, '
                      f'{self._session.vehicle_reports} vehicle reports')
        delays = self._session.loop_delay_s()
        if delays.size:
            m.message += (f'; loop delay (measurement to applied) median {1e3 * float(np.median(delays)):.1f} ms, '
                          f'max {1e3 * float(delays.max()):.1f} ms over {delays.size} switches')
        if math.isfinite(self._hover_at_start):
            m.message += f'; hover motor command {self._hover_at_start:.4f}'
            if math.isfinite(self._hover_ref):
                m.message += (f' (trained {self._hover_ref:.4f}: motor-feature scale '
                              f'{self._hover_ref / self._hover_at_start:.4f})')
        self._res_pub.publish(m)
        self.results_published += 1
        log = self.get_logger().info if m.success else self.get_logger().error
        log(f'sysid result: {m.message}')

    def _compute_g(self, res: IdentificationResult, flown: tuple[float, float] | None) -> float | None:
        """The artifact's normalisation from the identified plant and the gains flown (None, logged, if it cannot)."""
        if self._trained is None:
            return None
        if flown is None:
            self.get_logger().error('normalisation not computed: the gains this vehicle flies are unknown (set '
                                    "platform_kp / platform_kd, or vehicle_gains 'sim')")
            return None
        mass = self._platform_mass if self._platform_mass > 0 else math.nan
        platform = PlatformParams(res.params.k_eq, flown[0], flown[1], res.params.t1_s, mass_kg=mass)
        try:
            return normalisation_factor(split_normalisation(self._normalisation)[0], self._trained, platform)
        except ValueError as exc:
            self.get_logger().error(f'normalisation {self._normalisation!r} not computed: {exc}')
            return None

    def _send_g(self, values: dict[str, float]) -> None:
        if not self._feature.send(values):
            self.get_logger().warn(f'{self._feature.service_name} not available: {list(values)} not set')
        self._g_sent = values

    def _check_g(self) -> None:
        reply = self._feature.poll()
        if reply is not None:
            if reply[0]:
                self.get_logger().info(f'feature node: {self._g_sent}')
            else:
                self.get_logger().error(f'feature node refused {self._g_sent}: {reply[1]}')

    def destroy_node(self) -> None:
        """Hand z back if a run is in progress, then stop the worker."""
        try:
            if self._session.running:
                self._session.abort('node shutting down')
                self._publish_override(False, 0.0)
        finally:
            self._worker.shutdown(wait=False, cancel_futures=True)
            super().destroy_node()


def start_action(replies: list) -> Any:
    """A ``run_flight`` action (``fn(group, node)``) that calls sysid/start once from the monitor node; the
    replies are appended to ``replies`` (the flight tests and the benchmark retry it at a few times)."""
    def start_identification(group, node) -> str:
        if any(r.success for r in replies):
            return 'already running'
        client = node.create_client(Trigger, 'sysid/start')
        client.wait_for_service(timeout_sec=5.0)
        client.call_async(Trigger.Request()).add_done_callback(lambda f: replies.append(f.result()))
        return 'sysid/start called'
    return start_identification


def main(args: list[str] | None = None) -> int:
    """Run the node until Ctrl-C; exit status 2 on bad parameters."""
    return run_node('sysid_node', SysidNode, args=args, start_errors=(ValueError, ParameterException),
                    start_exit=2, start_what='bad parameters')


if __name__ == '__main__':
    sys.exit(main())
