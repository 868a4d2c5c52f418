"""MavlinkBridge: the rclpy-free core of mavlink_bridge_node.

Its configuration and outputs are in :mod:`hdi_detector.mavlink.samples`. It owns one pymavlink connection and turns the autopilot's NED/FRD telemetry into typed ENU/FLU
samples (REP-103/REP-145, quaternions [w, x, y, z] rotating body FLU -> world ENU), stamped in ROS time
(``time_sync.AutopilotClock``). It supervises the link by the autopilot's HEARTBEAT, sends its own
heartbeat, answers TIMESYNC requests, requests stream rates, forwards mocap (ATT_POS_MOCAP) and never
raises on bad input: malformed, foreign or unexpected messages are counted by reason.

Not thread-safe: call it from one thread (the node holds a lock around it).

Messages decoded (autopilot -> ROS):
* HIGHRES_IMU (m/s^2, rad/s, FRD, time_usec) or SCALED_IMU (mG, mrad/s, FRD, time_boot_ms) -> ImuSample
  (FLU; accelerometer specific force, +9.81 on z at rest);
* ATTITUDE_QUATERNION (q1..q4 = w, x, y, z, FRD -> NED; body rates FRD) -> AttitudeSample;
* LOCAL_POSITION_NED (+ the latest attitude) -> PoseSample (ENU);
* ACTUATOR_OUTPUT_STATUS (float outputs) or SERVO_OUTPUT_RAW (PWM us) -> MotorSample via MotorMapping;
* POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED) -> SetpointSample (ENU position, ENU yaw);
* HEARTBEAT -> link supervision; TIMESYNC (tc1 == 0) -> answered; SYSTEM_TIME -> clock sample.
"""
from __future__ import annotations

import logging
import math
import time
from collections import Counter
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import all as mavlink2

from hdi_detector.geometry import STANDARD_GRAVITY_MPS2, yaw_of
from hdi_detector.mavlink import frames
from hdi_detector.mavlink.connection import ConnectionSpec, open_connection, parse_connection
from hdi_detector.input_checks import Limits, check_vector
from hdi_detector.mavlink.motors import MotorMapping
from hdi_detector.mavlink.samples import (MESSAGE_IDS, AttitudeSample, BridgeConfig, BridgeOutput, BridgeStatus,
                                          ImuSample, LinkEvent, LinkState, MotorSample, PoseSample, SetpointSample)
from hdi_detector.mavlink.time_sync import AutopilotClock, MonotonicStamps

_LOG = logging.getLogger(__name__)

MAV_TYPE_GCS = 6
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4
MAV_FRAME_LOCAL_NED = 1
MAV_CMD_SET_MESSAGE_INTERVAL = 511
# Heartbeats of these MAV_TYPEs are not an autopilot's (GCS, onboard computer, gimbal, ADS-B, camera, ...).
_NON_VEHICLE_TYPES = frozenset({MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER, 26, 27, 30, 31})
_POSITION_IGNORE_MASK = 0b111  # POSITION_TARGET_TYPEMASK_{X,Y,Z}_IGNORE
_YAW_IGNORE = 1 << 10
_U16_UNUSED = 65535  # SERVO_OUTPUT_RAW's "not used" value on some autopilots

class MavlinkBridge:
    """See the module doc. ``now_s`` gives ROS time (stamps); ``monotonic_s`` drives supervision."""

    def __init__(self, config: BridgeConfig, now_s: Callable[[], float] = time.time,
                 monotonic_s: Callable[[], float] = time.monotonic,
                 connection_factory: Callable[[ConnectionSpec, int, int], Any] = open_connection) -> None:
        self.config = config
        self.spec = parse_connection(config.connection, config.baud)
        self.motors = MotorMapping(config.pwm_min_us, config.pwm_max_us, tuple(config.motor_map))
        self.clock = AutopilotClock(config.time_window_s, config.reboot_backstep_s)
        self.counters: Counter[str] = Counter()
        # What a vehicle can produce (issue 20: a setpoint z of -3e38 was finite, so it passed as 3e38).
        self.limits = Limits()
        self._now = now_s
        self._mono = monotonic_s
        self._factory = connection_factory
        self._conn: Any = None
        self.state = LinkState.DISCONNECTED
        self._target: tuple[int, int] | None = None
        if config.target_system:
            self._target = (config.target_system, config.target_component)
        self._last_heartbeat_mono: float | None = None
        self._next_open_mono = -math.inf
        self._next_own_heartbeat_mono = -math.inf
        self._highres_seen = False
        self._actuator_status_seen = False
        self._attitude: tuple[float, NDArray[np.float64]] | None = None  # (autopilot boot s, q_wxyz)
        self.autopilot = 'unknown'
        self._last_seq: dict[tuple[int, int], int] = {}
        self._monotonic: dict[str, MonotonicStamps] = {}
        self._handlers: dict[str, Callable[[Any, float], list[BridgeOutput]]] = {
            'HIGHRES_IMU': self._on_highres_imu,
            'SCALED_IMU': self._on_scaled_imu,
            'ATTITUDE_QUATERNION': self._on_attitude_quaternion,
            'LOCAL_POSITION_NED': self._on_local_position_ned,
            'ACTUATOR_OUTPUT_STATUS': self._on_actuator_output_status,
            'SERVO_OUTPUT_RAW': self._on_servo_output_raw,
            'POSITION_TARGET_LOCAL_NED': self._on_position_target_local_ned,
            'TIMESYNC': self._on_timesync,
            'SYSTEM_TIME': self._on_system_time,
        }

    # ----------------------------------------------------------------------------------------- I/O
    @property
    def connected(self) -> bool:
        """True while a connection is open."""
        return self._conn is not None

    def open(self) -> bool:
        """Open the connection (no-op when open). Returns False (counted, logged) when it cannot."""
        if self._conn is not None:
            return True
        try:
            self._conn = self._factory(self.spec, self.config.source_system, self.config.source_component)
        except Exception as exc:  # noqa: BLE001 - any failure to open (missing device, refused) must be survivable
            self.counters['open_failures'] += 1
            self._next_open_mono = self._mono() + self.config.reconnect_period_s
            failures = self.counters['open_failures']
            if failures == 1 or failures % 30 == 0:  # throttled: a missing device is retried every period
                _LOG.warning('cannot open %s (attempt %d, retrying every %.1f s): %s', self.spec.describe(),
                             failures, self.config.reconnect_period_s, exc)
            return False
        self.counters['opens'] += 1
        if self.state == LinkState.DISCONNECTED:
            self.state = LinkState.WAITING
        return True

    def close(self) -> None:
        """Close the connection (idempotent)."""
        if self._conn is not None:
            try:
                self._conn.close()
            except Exception:  # noqa: BLE001 - closing a broken transport may fail; it is gone either way
                pass
            self._conn = None

    def wait(self, timeout_s: float) -> bool:
        """Wait up to timeout_s for incoming bytes (select on the connection); True when some may be ready."""
        if self._conn is None:
            time.sleep(timeout_s)
            return False
        try:
            return bool(self._conn.select(timeout_s))
        except Exception:  # noqa: BLE001 - a closed fd: the next poll reports the I/O error
            return True

    def poll(self, max_messages: int = 512) -> list[BridgeOutput]:
        """Read and decode up to max_messages already-received messages (non-blocking)."""
        out: list[BridgeOutput] = []
        conn = self._conn
        if conn is None:
            return out
        try:
            if self.spec.kind in ('udpin', 'udpout'):
                self._drain_datagrams(conn, max_messages, out)
            else:
                for _ in range(max_messages):
                    msg = conn.recv_msg()  # byte streams (serial, TCP): pymavlink resynchronises after junk
                    if msg is None:
                        break
                    out.extend(self.handle(msg, self._now()))
        except Exception as exc:  # noqa: BLE001 - socket reset, serial unplugged, parser bug: reopen
            self.counters['io_errors'] += 1
            _LOG.warning('read error on %s: %s; reopening', self.spec.describe(), exc)
            self.close()
            self._next_open_mono = self._mono() + self.config.reconnect_period_s
        return out

    def _drain_datagrams(self, conn: Any, max_messages: int, out: list[BridgeOutput]) -> None:
        """UDP: parse datagram by datagram. MAVLink frames never span datagrams, so an incomplete frame left
        at a datagram's end is junk and is dropped (in pymavlink's stream parser it would swallow the start
        of the next, good datagram)."""
        mav = conn.mav
        n = 0
        while n < max_messages:
            data = conn.recv()  # mavudp.recv also records the sender, where replies go
            if not data:
                return
            msgs = mav.parse_buffer(data) or []
            if mav.buf_len() > 0:
                self.counters['bad_data'] += 1
                self.counters['udp_partial_frames'] += 1
                # the parser's four state fields, as MAVLink.__init__ sets them
                mav.buf = bytearray()
                mav.buf_index = 0
                mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
                mav.have_prefix_error = False
            rx_s = self._now()
            for msg in msgs:
                out.extend(self.handle(msg, rx_s))
            n += len(msgs)

    def _send(self, encode: Callable[[Any], Any]) -> bool:
        conn = self._conn
        if conn is None:
            return False
        try:
            conn.mav.send(encode(conn.mav))
        except Exception as exc:  # noqa: BLE001 - a send failure is counted, the link supervisor reopens
            self.counters['send_errors'] += 1
            _LOG.debug('send failed: %s', exc)
            return False
        return True

    # -------------------------------------------------------------------------------- supervision
    def supervise(self) -> list[LinkEvent]:
        """Heartbeat out, heartbeat-timeout check and reconnection. Call often (>= 10 Hz)."""
        events: list[LinkEvent] = []
        t = self._mono()
        if self._conn is None and t >= self._next_open_mono:
            self.open()
        if self._conn is not None and t >= self._next_own_heartbeat_mono:
            self._next_own_heartbeat_mono = t + self.config.heartbeat_period_s
            if self._send(lambda mav: mav.heartbeat_encode(MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID,
                                                           0, 0, MAV_STATE_ACTIVE)):
                self.counters['heartbeats_sent'] += 1
        if self.state == LinkState.UP and self._last_heartbeat_mono is not None \
                and t - self._last_heartbeat_mono > self.config.heartbeat_timeout_s:
            self.state = LinkState.LOST
            self.counters['link_losses'] += 1
            self._next_open_mono = t + self.config.reconnect_period_s
            events.append(LinkEvent(t, LinkState.LOST, f'no heartbeat from {self._target} for '
                                    f'{t - self._last_heartbeat_mono:.2f} s (timeout '
                                    f'{self.config.heartbeat_timeout_s:.2f} s); reconnecting'))
        elif self.state == LinkState.LOST and t >= self._next_open_mono:
            # udpin replies go to the addresses heard from; keep them across the reopen so heartbeats and
            # mocap still reach the autopilot before it speaks again.
            clients = set(getattr(self._conn, 'clients', ()) or ())
            self.close()
            self._next_open_mono = t + self.config.reconnect_period_s
            if self.open():
                self.counters['reconnects'] += 1
                if clients and isinstance(getattr(self._conn, 'clients', None), set):
                    self._conn.clients.update(clients)
        return events

    def _on_heartbeat(self, msg: Any, src: tuple[int, int]) -> list[BridgeOutput]:
        if src == (self.config.source_system, self.config.source_component):
            self.counters['own_echo'] += 1
            return []
        if msg.type in _NON_VEHICLE_TYPES or msg.autopilot == MAV_AUTOPILOT_INVALID:
            self.counters['foreign_heartbeats'] += 1
            return []
        if self._target is None:
            self._target = (src[0], src[1] if self.config.target_component else 0)
        if not self._from_target(src):
            self.counters['foreign_heartbeats'] += 1
            return []
        self.counters['heartbeats'] += 1
        self.autopilot = {3: 'ArduPilot', 12: 'PX4'}.get(int(msg.autopilot), f'autopilot {msg.autopilot}')
        t = self._mono()
        self._last_heartbeat_mono = t
        if self.state == LinkState.UP:
            return []
        previous = self.state
        self.state = LinkState.UP
        self._request_rates()
        if previous == LinkState.LOST:
            self.counters['recoveries'] += 1
        return [LinkEvent(t, LinkState.UP, f'heartbeat from {self.autopilot} {src} '
                          f'({"recovered" if previous == LinkState.LOST else "connected"})')]

    def _request_rates(self) -> None:
        target = self._target or (1, 1)
        for name, rate_hz in self.config.message_rates_hz.items():
            interval_us = 1e6 / rate_hz if rate_hz > 0 else -1.0  # -1: stop the stream
            msg_id = MESSAGE_IDS[name]
            if self._send(lambda mav, m=msg_id, i=interval_us: mav.command_long_encode(
                    target[0], target[1] or 1, MAV_CMD_SET_MESSAGE_INTERVAL, 0, float(m), i, 0, 0, 0, 0, 0)):
                self.counters['rate_requests'] += 1

    # ----------------------------------------------------------------------------------- decoding
    def _from_target(self, src: tuple[int, int]) -> bool:
        target = self._target
        if target is None:
            return False
        return src[0] == target[0] and (target[1] == 0 or src[1] == target[1])

    def _stream_stamp(self, stream: str, ap_s: float, stamp_s: float) -> float:
        guard = self._monotonic.get(stream)
        if guard is None:
            guard = self._monotonic[stream] = MonotonicStamps()
        return guard(ap_s, stamp_s)

    def _track_sequence(self, src: tuple[int, int], seq: int) -> None:
        # MAVLink's 8-bit sequence per sender: gaps count frames lost on the link (the diagnostics' loss figure).
        last = self._last_seq.get(src)
        if last is not None:
            gap = (seq - last - 1) % 256
            if gap < 128:  # larger "gaps" are reordering or a restarted sender, not loss
                self.counters['seq_lost'] += gap
        self._last_seq[src] = seq

    def _reject(self, reason: str) -> list[BridgeOutput]:
        self.counters['rejected'] += 1
        self.counters['rejected_' + reason] += 1
        return []

    def handle(self, msg: Any, rx_s: float) -> list[BridgeOutput]:
        """Decode one pymavlink message received at ROS time rx_s; never raises on bad content."""
        self.counters['rx'] += 1
        try:
            mtype = msg.get_type()
            if mtype == 'BAD_DATA':
                self.counters['bad_data'] += 1
                return []
            if mtype.startswith('UNKNOWN_'):
                self.counters['unknown_id'] += 1
                return []
            src = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
            if mtype == 'HEARTBEAT':
                outputs = self._on_heartbeat(msg, src)
                if self._from_target(src):
                    self._track_sequence(src, int(msg.get_seq()))
                return outputs
            if not self._from_target(src):
                self.counters['foreign'] += 1
                return []
            self._track_sequence(src, int(msg.get_seq()))
            handler = self._handlers.get(mtype)
            if handler is None:
                self.counters['unhandled'] += 1
                return []
            return handler(msg, rx_s)
        except Exception as exc:  # noqa: BLE001 - a malformed message must never stop the bridge
            _LOG.debug('decode error: %r', exc)
            return self._reject('decode_error')

    def _on_highres_imu(self, msg: Any, rx_s: float) -> list[BridgeOutput]:
        if self.config.imu_source == 'scaled':
            return self._skip('imu_not_selected')
        if int(getattr(msg, 'id', 0)) != self.config.imu_instance:
            return self._skip('imu_other_instance')
        self._highres_seen = True
        accel_frd = (msg.xacc, msg.yacc, msg.zacc)
        gyro_frd = (msg.xgyro, msg.ygyro, msg.zgyro)
        if not math.isfinite(sum(accel_frd) + sum(gyro_frd)):  # NaN/inf anywhere propagates into the sum
            return self._reject('imu_nonfinite')
        if self._imu_implausible(accel_frd, gyro_frd):
            return self._reject('imu_out_of_range')
        stamp = self._stream_stamp('imu', msg.time_usec * 1e-6, self.clock.stamp_us(int(msg.time_usec), rx_s))
        return [ImuSample(stamp, frames.frd_to_flu(gyro_frd), frames.frd_to_flu(accel_frd), 'HIGHRES_IMU')]

    def _on_scaled_imu(self, msg: Any, rx_s: float) -> list[BridgeOutput]:
        if self.config.imu_source == 'highres' or (self.config.imu_source == 'auto' and self._highres_seen):
            return self._skip('imu_not_selected')
        # SCALED_IMU units: acceleration in mG (milli standard gravity), angular rate in mrad/s.
        accel_frd = np.array([msg.xacc, msg.yacc, msg.zacc], dtype=float) * (STANDARD_GRAVITY_MPS2 * 1e-3)
        gyro_frd = np.array([msg.xgyro, msg.ygyro, msg.zgyro], dtype=float) * 1e-3
        if self._imu_implausible(accel_frd.tolist(), gyro_frd.tolist()):
            return self._reject('imu_out_of_range')
        stamp = self._stream_stamp('imu', msg.time_boot_ms * 1e-3, self.clock.stamp_ms(int(msg.time_boot_ms), rx_s))
        return [ImuSample(stamp, frames.frd_to_flu(gyro_frd), frames.frd_to_flu(accel_frd), 'SCALED_IMU')]

    def _on_attitude_quaternion(self, msg: Any, rx_s: float) -> list[BridgeOutput]:
        rates_frd = (msg.rollspeed, msg.pitchspeed, msg.yawspeed)
        if not math.isfinite(sum(rates_frd)):
            return self._reject('attitude_nonfinite')
        try:
            q_wxyz = frames.q_ned_frd_to_enu_flu((msg.q1, msg.q2, msg.q3, msg.q4))
        except ValueError:
            return self._reject('attitude_bad_quaternion')
        boot_s = int(msg.time_boot_ms) * 1e-3
        stamp = self._stream_stamp('attitude', boot_s, self.clock.stamp_boot_s(boot_s, rx_s))
        self._attitude = (boot_s, q_wxyz)
        return [AttitudeSample(stamp, q_wxyz, frames.frd_to_flu(rates_frd))]

    def _on_local_position_ned(self, msg: Any, rx_s: float) -> list[BridgeOutput]:
        values = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
        if not math.isfinite(sum(values)):
            return self._reject('position_nonfinite')
        if check_vector(values[:3], self.limits.position_abs_m) or check_vector(values[3:], self.limits.velocity_abs_mps):
            return self._reject('position_out_of_range')
        boot_s = int(msg.time_boot_ms) * 1e-3
        stamp = self._stream_stamp('pose', boot_s, self.clock.stamp_boot_s(boot_s, rx_s))
        if self._attitude is None:
            return self._reject('pose_no_attitude')
        attitude_boot_s, q_wxyz = self._attitude
        if abs(boot_s - attitude_boot_s) > self.config.attitude_max_age_s:
            return self._reject('pose_stale_attitude')
        return [PoseSample(stamp, frames.ned_to_enu(values[:3]), frames.ned_to_enu(values[3:]), q_wxyz)]

    def _motor_sample(self, outputs: list[float], stamp_s: float, source: str) -> list[BridgeOutput]:
        commands = self.motors.commands(outputs)
        if commands is None:
            return self._reject('motor_channels')
        return [MotorSample(stamp_s, commands, source)]

    def _on_actuator_output_status(self, msg: Any, rx_s: float) -> list[BridgeOutput]:
        if self.config.motor_source == 'servo_output_raw':
            return self._skip('motor_not_selected')
        self._actuator_status_seen = True
        # PX4 fills `active` with the number of outputs in use (a bitmask elsewhere): both are >= the
        # highest mapped channel when that channel is live.
        if int(msg.active) < self.motors.max_channel:
            return self._reject('motor_inactive')
        outputs = list(msg.actuator)
        stamp = self._stream_stamp('motors', msg.time_usec * 1e-6, self.clock.stamp_us(int(msg.time_usec), rx_s))
        return self._motor_sample(outputs, stamp, 'ACTUATOR_OUTPUT_STATUS')

    def _on_servo_output_raw(self, msg: Any, rx_s: float) -> list[BridgeOutput]:
        if self.config.motor_source == 'actuator_output_status' or (
                self.config.motor_source == 'auto' and self._actuator_status_seen):
            return self._skip('motor_not_selected')
        if int(msg.port) != 0:
            return self._skip('servo_other_port')  # port 1 carries outputs 9..16 in MAVLink 1 mode
        outputs = [float(getattr(msg, f'servo{i}_raw', 0)) for i in range(1, 17)]
        # 65535 (UINT16_MAX) marks an unused output; 0 us is "no pulse", i.e. a stopped ESC: command 0 by clipping.
        outputs = [math.nan if v == float(_U16_UNUSED) else v for v in outputs]
        raw = self.clock.stamp_us32(int(msg.time_usec), rx_s)
        stamp = self._stream_stamp('motors', raw - (self.clock.boot.offset_s or 0.0), raw)  # unwrapped boot time
        return self._motor_sample(outputs, stamp, 'SERVO_OUTPUT_RAW')

    def _on_position_target_local_ned(self, msg: Any, rx_s: float) -> list[BridgeOutput]:
        if int(msg.coordinate_frame) != MAV_FRAME_LOCAL_NED:
            return self._reject('setpoint_frame')
        mask = int(msg.type_mask)
        position_ned = (msg.x, msg.y, msg.z)
        if mask & _POSITION_IGNORE_MASK or not all(math.isfinite(v) for v in position_ned):
            return self._reject('setpoint_no_position')
        if check_vector(position_ned, self.limits.position_abs_m):
            return self._reject('setpoint_out_of_range')
        if not mask & _YAW_IGNORE and math.isfinite(msg.yaw) and abs(msg.yaw) > 4.0 * math.pi:
            return self._reject('setpoint_out_of_range')  # a heading, not a turn count
        if mask & _YAW_IGNORE or not math.isfinite(msg.yaw):
            if self._attitude is None:
                return self._reject('setpoint_no_yaw')
            yaw_enu = yaw_of(self._attitude[1])  # hold the current heading
        else:
            yaw_enu = frames.yaw_ned_to_enu(float(msg.yaw))
        stamp = self._stream_stamp('setpoint', msg.time_boot_ms * 1e-3,
                                   self.clock.stamp_ms(int(msg.time_boot_ms), rx_s))
        return [SetpointSample(stamp, frames.ned_to_enu(position_ned), yaw_enu)]

    def _on_timesync(self, msg: Any, rx_s: float) -> list[BridgeOutput]:
        if int(msg.tc1) == 0 and self.config.answer_timesync:
            now_ns = int(self._now() * 1e9)
            ts1 = int(msg.ts1)
            if self._send(lambda mav: mav.timesync_encode(now_ns, ts1)):
                self.counters['timesync_replies'] += 1
        return []

    def _on_system_time(self, msg: Any, rx_s: float) -> list[BridgeOutput]:
        if int(msg.time_boot_ms) > 0:
            self.clock.stamp_ms(int(msg.time_boot_ms), rx_s)
        return []

    def _imu_implausible(self, accel: Sequence[float], gyro: Sequence[float]) -> bool:
        return bool(check_vector(accel, self.limits.accel_abs_mps2) or check_vector(gyro, self.limits.gyro_abs_rps))

    def _skip(self, reason: str) -> list[BridgeOutput]:
        self.counters['skipped_' + reason] += 1
        return []

    # ------------------------------------------------------------------------------------ outgoing
    def send_mocap(self, stamp_s: float, position_m: NDArray[np.float64] | tuple[float, float, float],
                   q_wxyz: NDArray[np.float64] | tuple[float, float, float, float]) -> bool:
        """Forward an external mocap pose (ENU position, [w, x, y, z] FLU -> ENU) as ATT_POS_MOCAP.

        As MAVROS's mocap plugin: time_usec is our ROS stamp in microseconds (PX4 maps it through its
        TIMESYNC with us), q is the FRD -> NED attitude (w, x, y, z), x/y/z the NED position; the pose
        covariance is sent as unknown (NaN first element).
        """
        position_ned = frames.enu_to_ned(np.asarray(position_m, dtype=float))
        try:
            q_ned_frd = frames.q_enu_flu_to_ned_frd(q_wxyz)
        except ValueError:
            self._reject('mocap_bad_quaternion')
            return False
        if not np.all(np.isfinite(position_ned)) or not math.isfinite(stamp_s) or stamp_s < 0:
            self._reject('mocap_nonfinite')
            return False
        covariance = [math.nan] + [0.0] * 20
        sent = self._send(lambda mav: mav.att_pos_mocap_encode(
            int(stamp_s * 1e6), [float(c) for c in q_ned_frd], float(position_ned[0]), float(position_ned[1]),
            float(position_ned[2]), covariance))
        if sent:
            self.counters['mocap_sent'] += 1
        return sent

    def status(self) -> BridgeStatus:
        """Snapshot of the link state and counters."""
        age = None if self._last_heartbeat_mono is None else self._mono() - self._last_heartbeat_mono
        counters = dict(self.counters)
        counters['autopilot_reboots'] = self.clock.reboots  # boot time went backwards (clock offset re-estimated)
        counters['stamps_held'] = sum(g.held for g in self._monotonic.values())
        return BridgeStatus(self.state, self.spec.describe(), self._target, age, self.clock.boot.offset_s,
                            counters, self.autopilot)
