"""A pymavlink "autopilot" that sends ENU/FLU truth as PX4-style NED/FRD MAVLink telemetry.

Used by the tests and the benchmark (loopback UDP), and to try the bridge without a vehicle:
``AutopilotPeer('udpout:127.0.0.1:14540')`` talks to a bridge listening on ``udpin:127.0.0.1:14540``.
Its conversions are the inverses of the bridge's (``frames``), so a round trip checks both directions.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hdi_detector.geometry import STANDARD_GRAVITY_MPS2
from hdi_detector.mavlink import frames
from hdi_detector.mavlink.connection import open_connection, parse_connection
from hdi_detector.mavlink.motors import MotorMapping

MAV_TYPE_QUADROTOR = 2
MAV_AUTOPILOT_PX4 = 12
MAV_STATE_ACTIVE = 4


@dataclass(frozen=True)
class TelemetryFrame:
    """One instant of vehicle truth in ROS conventions (ENU world, FLU body, q_wxyz [w, x, y, z] FLU -> ENU)."""

    boot_s: float
    position_m: NDArray[np.float64]
    velocity_mps: NDArray[np.float64]
    q_wxyz: NDArray[np.float64]
    angular_velocity_rps: NDArray[np.float64]
    accel_mps2: NDArray[np.float64]        # specific force, FLU (+9.81 on z at rest)
    commands: NDArray[np.float64]          # u1..u4 in our numbering
    setpoint_position_m: NDArray[np.float64]
    setpoint_yaw_rad: float


class BufferLink:
    """An in-memory link for AutopilotPeer: what it sends collects in ``data`` (tests, offline conversion)."""

    def __init__(self, system: int = 1, component: int = 1) -> None:
        from pymavlink.dialects.v20 import all as mavlink2
        self.data = bytearray()
        self.mav = mavlink2.MAVLink(self, srcSystem=system, srcComponent=component)

    def write(self, buf: bytes) -> None:
        """pymavlink's file interface."""
        self.data += buf

    def take(self) -> bytes:
        """Everything written since the last take()."""
        out, self.data = bytes(self.data), bytearray()
        return out

    def recv_msg(self) -> None:
        """Nothing ever arrives on a buffer."""
        return None

    def close(self) -> None:
        """Nothing to close."""


class AutopilotPeer:
    """Sends MAVLink like a PX4 autopilot (system 1, component 1) over any pymavlink connection string."""

    def __init__(self, connection: str | Any, system: int = 1, component: int = 1,
                 mapping: MotorMapping | None = None, autopilot: int = MAV_AUTOPILOT_PX4) -> None:
        # A connection string, or an already open link object with .mav / .close() (e.g. a BufferLink).
        self.conn: Any = (open_connection(parse_connection(connection), system, component)
                          if isinstance(connection, str) else connection)
        self.mapping = mapping or MotorMapping()
        self.autopilot = autopilot
        self.sent = 0

    @property
    def mav(self) -> Any:
        """The pymavlink MAVLink object (send any message with ``peer.mav.<name>_send``)."""
        return self.conn.mav

    def close(self) -> None:
        """Close the socket."""
        self.conn.close()

    def heartbeat(self) -> None:
        """One HEARTBEAT (quadrotor, this peer's autopilot type, active)."""
        self.mav.heartbeat_send(MAV_TYPE_QUADROTOR, self.autopilot, 0, 0, MAV_STATE_ACTIVE)
        self.sent += 1

    def send_imu(self, boot_s: float, gyro_flu_rps: Sequence[float], accel_flu_mps2: Sequence[float],
                 scaled: bool = False) -> None:
        """HIGHRES_IMU (or SCALED_IMU in mG / mrad/s) with FLU -> FRD body vectors."""
        g = frames.flu_to_frd(gyro_flu_rps)
        a = frames.flu_to_frd(accel_flu_mps2)
        if scaled:
            ai = [int(round(v / STANDARD_GRAVITY_MPS2 * 1e3)) for v in a]
            gi = [int(round(v * 1e3)) for v in g]
            self.mav.scaled_imu_send(int(round(boot_s * 1e3)), *ai, *gi, 0, 0, 0, 2500)
        else:
            self.mav.highres_imu_send(int(round(boot_s * 1e6)), *(float(v) for v in a), *(float(v) for v in g),
                                      0.2, 0.0, 0.4, 1013.0, 0.0, 10.0, 25.0, 0x1FFF, 0)
        self.sent += 1

    def send_attitude(self, boot_s: float, q_wxyz: Sequence[float], angular_velocity_flu_rps: Sequence[float]) -> None:
        """ATTITUDE_QUATERNION (FRD -> NED, w x y z) with FRD body rates."""
        q = frames.q_enu_flu_to_ned_frd(q_wxyz)
        r = frames.flu_to_frd(angular_velocity_flu_rps)
        self.mav.attitude_quaternion_send(int(round(boot_s * 1e3)), *(float(c) for c in q), *(float(v) for v in r))
        self.sent += 1

    def send_position(self, boot_s: float, position_m: Sequence[float], velocity_mps: Sequence[float]) -> None:
        """LOCAL_POSITION_NED from ENU position/velocity."""
        p = frames.enu_to_ned(position_m)
        v = frames.enu_to_ned(velocity_mps)
        self.mav.local_position_ned_send(int(round(boot_s * 1e3)), *(float(c) for c in p), *(float(c) for c in v))
        self.sent += 1

    def send_motors(self, boot_s: float, commands: Sequence[float], servo_raw: bool = False) -> None:
        """ACTUATOR_OUTPUT_STATUS (PWM values as floats) or SERVO_OUTPUT_RAW (uint16 us) from u1..u4."""
        outputs = self.mapping.outputs(commands, 8)
        if servo_raw:
            pwm = [int(round(v)) for v in outputs[:8]]
            self.mav.servo_output_raw_send(int(round(boot_s * 1e6)) & 0xFFFFFFFF, 0, *pwm)
        else:
            self.mav.actuator_output_status_send(int(round(boot_s * 1e6)), len(outputs),
                                                 [float(v) for v in outputs] + [0.0] * (32 - len(outputs)))
        self.sent += 1

    def send_setpoint(self, boot_s: float, position_m: Sequence[float], yaw_rad: float) -> None:
        """POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED, position + yaw used) from an ENU setpoint."""
        p = frames.enu_to_ned(position_m)
        mask = 0b0000_1001_1111_1000  # ignore velocity, acceleration and yaw rate; use position and yaw
        self.mav.position_target_local_ned_send(int(round(boot_s * 1e3)), 1, mask, *(float(c) for c in p),
                                                0, 0, 0, 0, 0, 0, frames.yaw_enu_to_ned(yaw_rad), 0)
        self.sent += 1

    def send_frame(self, frame: TelemetryFrame, imu: bool = True, attitude: bool = True, position: bool = True,
                   motors: bool = True, setpoint: bool = True) -> None:
        """Send the chosen messages of one TelemetryFrame."""
        if imu:
            self.send_imu(frame.boot_s, frame.angular_velocity_rps, frame.accel_mps2)
        if attitude:
            self.send_attitude(frame.boot_s, frame.q_wxyz, frame.angular_velocity_rps)
        if position:
            self.send_position(frame.boot_s, frame.position_m, frame.velocity_mps)
        if motors:
            self.send_motors(frame.boot_s, frame.commands)
        if setpoint:
            self.send_setpoint(frame.boot_s, frame.setpoint_position_m, frame.setpoint_yaw_rad)

    def drain(self, max_messages: int = 1000) -> list[Any]:
        """Messages received so far (non-blocking): the bridge's heartbeats, TIMESYNC, ATT_POS_MOCAP, commands."""
        out = []
        for _ in range(max_messages):
            msg = self.conn.recv_msg()
            if msg is None:
                break
            out.append(msg)
        return out


@dataclass(frozen=True)
class ScheduledMessage:
    """One message of a recorded/generated stream: send ``kind`` with ``values`` at autopilot time boot_s."""

    boot_s: float
    kind: str  # 'imu' | 'attitude' | 'position' | 'motors' | 'setpoint'
    values: tuple[Any, ...]


def _interp_rows(t_s: NDArray[np.float64], stamps_s: NDArray[np.float64], rows: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.stack([np.interp(t_s, stamps_s, rows[:, i]) for i in range(rows.shape[1])], axis=-1)


def flight_log_schedule(log: Any, boot_start_s: float = 100.0, t_end_s: float | None = None) -> list[ScheduledMessage]:
    """The simulator's FlightLog (ENU/FLU truth and sensors) as the MAVLink stream a PX4 would send, in time order.

    IMU -> HIGHRES_IMU, mocap pose -> ATTITUDE_QUATERNION (rates: truth, interpolated) + LOCAL_POSITION_NED
    (velocity: truth, interpolated), motors -> ACTUATOR_OUTPUT_STATUS, setpoint -> POSITION_TARGET_LOCAL_NED.
    Autopilot boot time = simulation time + boot_start_s.
    """
    end = math.inf if t_end_s is None else t_end_s
    out: list[ScheduledMessage] = []
    imu = log.imu
    for t, g, a in zip(imu.stamp_s, imu.gyro_rps, imu.accel_mps2):
        if t <= end:
            out.append(ScheduledMessage(boot_start_s + float(t), 'imu', (g, a)))
    mocap, truth = log.mocap, log.truth
    rates = _interp_rows(mocap.stamp_s, truth.stamp_s, truth.angular_velocity_rps)
    velocity = _interp_rows(mocap.stamp_s, truth.stamp_s, truth.velocity_mps)
    for t, p, q, w, v in zip(mocap.stamp_s, mocap.position_m, mocap.q_wxyz, rates, velocity):
        if t <= end:
            out.append(ScheduledMessage(boot_start_s + float(t), 'attitude', (q, w)))
            out.append(ScheduledMessage(boot_start_s + float(t), 'position', (p, v)))
    for t, u in zip(log.motors.stamp_s, log.motors.commands):
        if t <= end:
            out.append(ScheduledMessage(boot_start_s + float(t), 'motors', (u,)))
    sp = log.setpoint
    for t, p, yaw in zip(sp.stamp_s, sp.position_m, sp.yaw_rad):
        if t <= end:
            out.append(ScheduledMessage(boot_start_s + float(t), 'setpoint', (p, float(yaw))))
    out.sort(key=lambda m: m.boot_s)  # stable: attitude stays before its position
    return out


def send_scheduled(peer: AutopilotPeer, msg: ScheduledMessage) -> None:
    """Send one ScheduledMessage through the peer."""
    sender = {'imu': peer.send_imu, 'attitude': peer.send_attitude, 'position': peer.send_position,
              'motors': peer.send_motors, 'setpoint': peer.send_setpoint}[msg.kind]
    sender(msg.boot_s, *msg.values)
