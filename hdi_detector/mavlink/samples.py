"""The MAVLink bridge's data: its configuration, the typed samples it turns telemetry into, its link states.

ENU/FLU throughout (REP-103/REP-145), quaternions [w, x, y, z] rotating body FLU -> world ENU, stamps in
ROS time [s]. rclpy-free and pymavlink-free: the node and the tests build and read these without a link.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hdi_detector.mavlink.motors import PX4_QUAD_X_SPIN_MAP

#: MAVLink message ids for the stream-rate request (MAV_CMD_SET_MESSAGE_INTERVAL).
MESSAGE_IDS: dict[str, int] = {
    'HIGHRES_IMU': 105, 'SCALED_IMU': 26, 'ATTITUDE_QUATERNION': 31, 'LOCAL_POSITION_NED': 32,
    'POSITION_TARGET_LOCAL_NED': 85, 'ACTUATOR_OUTPUT_STATUS': 375, 'SERVO_OUTPUT_RAW': 36,
}


class LinkState:
    """Link states reported in diagnostics."""

    DISCONNECTED = 'disconnected'  # no open connection (opening failed, retrying)
    WAITING = 'waiting'            # connection open, no autopilot heartbeat yet
    UP = 'up'                      # heartbeats arriving within heartbeat_timeout_s
    LOST = 'lost'                  # heartbeats stopped; reconnecting every reconnect_period_s


@dataclass(frozen=True, slots=True)
class ImuSample:
    """Raw IMU in FLU: specific force (+9.81 on z at rest) and angular velocity."""

    stamp_s: float
    angular_velocity_rps: NDArray[np.float64]
    linear_acceleration_mps2: NDArray[np.float64]
    source: str


@dataclass(frozen=True, slots=True)
class AttitudeSample:
    """Attitude q_wxyz ([w, x, y, z], FLU -> ENU) and body angular velocity (FLU)."""

    stamp_s: float
    q_wxyz: NDArray[np.float64]
    angular_velocity_rps: NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class PoseSample:
    """Position/velocity (ENU, from LOCAL_POSITION_NED) with the latest attitude q_wxyz ([w, x, y, z], FLU -> ENU)."""

    stamp_s: float
    position_m: NDArray[np.float64]
    velocity_mps: NDArray[np.float64]
    q_wxyz: NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class MotorSample:
    """Normalised motor commands u1..u4 in [0, 1] in our numbering (MotorCommands.msg)."""

    stamp_s: float
    commands: NDArray[np.float64]
    source: str


@dataclass(frozen=True, slots=True)
class SetpointSample:
    """Position setpoint (ENU) and yaw setpoint (ENU, rad)."""

    stamp_s: float
    position_m: NDArray[np.float64]
    yaw_rad: float


@dataclass(frozen=True, slots=True)
class LinkEvent:
    """A link state change (for the log and the diagnostics)."""

    monotonic_s: float
    state: str
    message: str


BridgeOutput = ImuSample | AttitudeSample | PoseSample | MotorSample | SetpointSample | LinkEvent


@dataclass
class BridgeConfig:
    """Parameters of MavlinkBridge (the node exposes each as a ROS parameter)."""

    connection: str = 'udpin:127.0.0.1:14540'  # listen on loopback only (doc/security.md)
    baud: int = 921600
    source_system: int = 1          # our MAVLink ids: the vehicle's system, onboard-computer component
    source_component: int = 192     # MAV_COMP_ID_ONBOARD_COMPUTER2 (the MAVLink gripper backend uses 191)
    target_system: int = 0          # 0: lock onto the first autopilot heartbeat
    target_component: int = 1       # MAV_COMP_ID_AUTOPILOT1; 0: any component of the target system
    heartbeat_timeout_s: float = 3.0
    heartbeat_period_s: float = 1.0
    reconnect_period_s: float = 1.0
    time_window_s: float = 10.0
    reboot_backstep_s: float = 1.0
    pwm_min_us: float = 1000.0
    pwm_max_us: float = 2000.0
    motor_map: tuple[int, int, int, int] = PX4_QUAD_X_SPIN_MAP
    imu_source: str = 'auto'        # 'auto' (HIGHRES_IMU once seen, else SCALED_IMU) | 'highres' | 'scaled'
    imu_instance: int = 0           # HIGHRES_IMU.id to use
    motor_source: str = 'auto'      # 'auto' | 'actuator_output_status' | 'servo_output_raw'
    attitude_max_age_s: float = 0.1  # newest attitude may be this much older/newer than a position
    answer_timesync: bool = True
    message_rates_hz: Mapping[str, float] = field(default_factory=dict)  # requested on every link up

    def __post_init__(self) -> None:
        if self.imu_source not in ('auto', 'highres', 'scaled'):
            raise ValueError(f"imu_source must be 'auto', 'highres' or 'scaled', got {self.imu_source!r}")
        if self.motor_source not in ('auto', 'actuator_output_status', 'servo_output_raw'):
            raise ValueError(f'bad motor_source {self.motor_source!r}')
        for name in ('heartbeat_timeout_s', 'heartbeat_period_s', 'reconnect_period_s', 'attitude_max_age_s'):
            if not getattr(self, name) > 0.0:
                raise ValueError(f'{name} must be > 0, got {getattr(self, name)}')
        unknown = set(self.message_rates_hz) - set(MESSAGE_IDS)
        if unknown:
            raise ValueError(f'message_rates_hz: unknown messages {sorted(unknown)}; known: {sorted(MESSAGE_IDS)}')


@dataclass(frozen=True)
class BridgeStatus:
    """Snapshot for diagnostics."""

    state: str
    connection: str
    target: tuple[int, int] | None
    heartbeat_age_s: float | None
    clock_offset_s: float | None
    counters: dict[str, int]
    autopilot: str
