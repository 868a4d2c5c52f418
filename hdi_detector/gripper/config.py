"""The gripper backends' configuration (rclpy-free, and without pyserial, dynamixel_sdk or pymavlink: gripper_node
takes its parameter defaults from here without loading a driver it may not use)."""
from __future__ import annotations

from dataclasses import dataclass

from hdi_detector.gripper import ax12_protocol as p

MAV_COMP_ID_ONBOARD_COMPUTER = 191   # pymavlink's value (test_gripper_mavlink checks it); not imported: 0.15 s


@dataclass(frozen=True)
class DynamixelConfig:
    """Driver parameters. Defaults follow the AX-12A factory settings (1 Mbps, ID 1)."""

    port: str = '/dev/ttyUSB0'
    baud: int = p.AX12A_DEFAULT_BAUD
    servo_id: int = p.AX12A_DEFAULT_ID
    open_position: int = 620      # AX-12A units 0..1023 (0.293 deg/unit)
    closed_position: int = 420
    position_tolerance: int = 15  # |present - open| <= this counts as open
    moving_speed: int = 0         # 0 = the motor's maximum (no speed control), else x 0.111 rpm
    torque_limit: int = 512       # 0..1023 of max torque: the grip's compliance
    latency_timer_ms: float = 8.0  # status-packet wait = tx time + 2 x this + 2 ms
    retries: int = 3
    expected_model: int = p.AX12A_MODEL_NUMBER  # 0 accepts any model

    def __post_init__(self) -> None:
        for name in ('open_position', 'closed_position'):
            if not 0 <= getattr(self, name) <= p.POSITION_MAX:
                raise ValueError(f'{name} must be in 0..1023, got {getattr(self, name)}')
        for name, hi in (('moving_speed', 1023), ('torque_limit', 1023), ('position_tolerance', 1023)):
            if not 0 <= getattr(self, name) <= hi:
                raise ValueError(f'{name} must be in 0..{hi}, got {getattr(self, name)}')
        if abs(self.open_position - self.closed_position) <= 2 * self.position_tolerance:
            raise ValueError('open_position and closed_position must differ by more than 2 x position_tolerance')
        if not 0 <= self.servo_id <= 253:
            raise ValueError(f'servo_id must be in 0..253, got {self.servo_id}')
        if self.retries < 1 or self.latency_timer_ms <= 0:
            raise ValueError('retries must be >= 1 and latency_timer_ms > 0')
        if self.torque_limit == 0:
            raise ValueError('torque_limit 0 leaves the gripper without torque')


@dataclass(frozen=True)
class MavlinkGripperConfig:
    """Connection and command parameters."""

    connection: str = 'udpout:127.0.0.1:14555'
    command: str = 'gripper'          # 'gripper' (MAV_CMD_DO_GRIPPER) or 'servo' (MAV_CMD_DO_SET_SERVO)
    gripper_instance: int = 1         # DO_GRIPPER param1
    servo_instance: int = 9           # DO_SET_SERVO param1 (output channel)
    open_pwm_us: int = 1900
    closed_pwm_us: int = 1100
    target_system: int = 1            # 0: take the first heartbeat's system
    target_component: int = 1
    source_system: int = 1
    source_component: int = MAV_COMP_ID_ONBOARD_COMPUTER
    ack_timeout_s: float = 0.3
    retries: int = 3
    heartbeat_timeout_s: float = 3.0

    def __post_init__(self) -> None:
        if self.command not in ('gripper', 'servo'):
            raise ValueError(f"command must be 'gripper' or 'servo', got {self.command!r}")
        if self.ack_timeout_s <= 0 or self.retries < 1 or self.heartbeat_timeout_s <= 0:
            raise ValueError('ack_timeout_s and heartbeat_timeout_s must be > 0, retries >= 1')
