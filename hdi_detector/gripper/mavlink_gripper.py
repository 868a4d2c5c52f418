"""Gripper on a PX4/ArduPilot flight controller: MAV_CMD_DO_GRIPPER or MAV_CMD_DO_SET_SERVO via pymavlink.

Each command is a COMMAND_LONG answered by COMMAND_ACK (MAVLink command protocol): up to ``retries``
sends, ``ack_timeout_s`` each, ``confirmation`` counting the re-sends; MAV_RESULT_IN_PROGRESS extends the
wait by one timeout, TEMPORARILY_REJECTED is retried, DENIED / UNSUPPORTED / FAILED / CANCELLED are faults.
There is no position feedback: ``is_open`` means the release was acknowledged. The link is a fault when no
HEARTBEAT came from the target system for ``heartbeat_timeout_s``. The connection string is pymavlink's
(``udpout:127.0.0.1:14555``, ``udpin:0.0.0.0:14550``, ``/dev/ttyACM0,921600``, ...).
"""
from __future__ import annotations

import os
import time
from collections import Counter

os.environ.setdefault('MAVLINK20', '1')  # COMMAND_ACK's extension fields; PX4 speaks MAVLink 2
from pymavlink import mavutil  # after the protocol choice

from hdi_detector.gripper.backend import GripperStatus
from hdi_detector.gripper.config import MavlinkGripperConfig

_ML = mavutil.mavlink
_RESULT_NAMES = {v: k for k, v in vars(_ML).items() if k.startswith('MAV_RESULT_') and isinstance(v, int)}


class MavlinkGripper:
    """Blocking, bounded-time backend; owned by one I/O thread (``ServoWorker``)."""

    name = 'mavlink'

    def __init__(self, config: MavlinkGripperConfig) -> None:
        self.config = config
        self._conn = None
        self._target = config.target_system
        self._last_heartbeat = -1.0
        self._last_own_heartbeat = 0.0
        self._open: bool | None = None
        self.counters: Counter[str] = Counter()
        self.last = GripperStatus(connected=False, fault='not connected')

    def _status(self, fault: str = '', connected: bool = True) -> GripperStatus:
        self.last = GripperStatus(connected=connected, is_open=self._open is True and not fault,
                                  is_closed=self._open is False and not fault,
                                  goal_position=-1 if self._open is None else int(self._open),
                                  fault=fault, stamp_s=time.monotonic())
        return self.last

    def _send_heartbeat(self) -> None:
        self._conn.mav.heartbeat_send(_ML.MAV_TYPE_ONBOARD_CONTROLLER, _ML.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        self._last_own_heartbeat = time.monotonic()

    def _handle(self, msg) -> None:
        if msg.get_type() == 'HEARTBEAT' and msg.get_srcComponent() != self.config.source_component:
            if self._target == 0:
                self._target = msg.get_srcSystem()
            if msg.get_srcSystem() == self._target:
                self._last_heartbeat = time.monotonic()

    def _drain(self) -> None:
        while True:
            msg = self._conn.recv_match(blocking=False)
            if msg is None:
                return
            self._handle(msg)

    def connect(self) -> GripperStatus:
        """Open the link, send a heartbeat, wait up to heartbeat_timeout_s for the vehicle's."""
        self.disconnect()
        cfg = self.config
        try:
            self._conn = mavutil.mavlink_connection(cfg.connection, source_system=cfg.source_system,
                                                    source_component=cfg.source_component, autoreconnect=False)
        except Exception as exc:  # noqa: BLE001 (pymavlink raises many kinds for a bad link string/device)
            self._conn = None
            return self._status(f'cannot open MAVLink connection {cfg.connection!r}: {exc}', connected=False)
        deadline = time.monotonic() + cfg.heartbeat_timeout_s
        try:
            while time.monotonic() < deadline:
                if time.monotonic() - self._last_own_heartbeat > 0.5:
                    self._send_heartbeat()
                msg = self._conn.recv_match(blocking=True, timeout=0.05)
                if msg is not None:
                    self._handle(msg)
                if self._last_heartbeat > 0:
                    return self._status()
        except Exception as exc:  # noqa: BLE001 - pymavlink raises many kinds for a dead link; reported as a status
            self.disconnect()
            return self._status(f'MAVLink link {cfg.connection!r} failed: {exc}', connected=False)
        self.disconnect()
        return self._status(f'no HEARTBEAT from system {cfg.target_system or "any"} on {cfg.connection!r} '
                            f'within {cfg.heartbeat_timeout_s:g} s', connected=False)

    def _command(self, opening: bool) -> GripperStatus:
        cfg = self.config
        if self._conn is None:
            return self._status('not connected', connected=False)
        if cfg.command == 'gripper':
            command = _ML.MAV_CMD_DO_GRIPPER
            params = [float(cfg.gripper_instance),
                      float(_ML.GRIPPER_ACTION_RELEASE if opening else _ML.GRIPPER_ACTION_GRAB), 0, 0, 0, 0, 0]
        else:
            command = _ML.MAV_CMD_DO_SET_SERVO
            params = [float(cfg.servo_instance), float(cfg.open_pwm_us if opening else cfg.closed_pwm_us), 0, 0, 0, 0, 0]
        last = 'no COMMAND_ACK'
        try:
            for confirmation in range(cfg.retries):
                self._conn.mav.command_long_send(self._target, cfg.target_component, command, confirmation, *params)
                self.counters['command_sent'] += 1
                deadline = time.monotonic() + cfg.ack_timeout_s
                while True:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        break
                    msg = self._conn.recv_match(blocking=True, timeout=left)
                    if msg is None:
                        continue
                    self._handle(msg)
                    if msg.get_type() != 'COMMAND_ACK' or msg.command != command:
                        continue
                    if msg.get_srcSystem() != self._target:
                        continue
                    result = msg.result
                    name = _RESULT_NAMES.get(result, str(result))
                    self.counters[name] += 1
                    if result == _ML.MAV_RESULT_ACCEPTED:
                        self._open = opening
                        return self._status()
                    if result == _ML.MAV_RESULT_IN_PROGRESS:
                        deadline = time.monotonic() + cfg.ack_timeout_s
                        continue
                    last = name
                    if result == _ML.MAV_RESULT_TEMPORARILY_REJECTED:
                        break
                    return self._status(f'vehicle refused {"release" if opening else "grab"} '
                                        f'({_ML.enums["MAV_CMD"][command].name}): {name}')
                if last == 'no COMMAND_ACK':
                    self.counters['ack_timeout'] += 1
        except Exception as exc:  # noqa: BLE001 (socket/serial failure)
            self.disconnect()
            return self._status(f'MAVLink link failed: {exc}', connected=False)
        return self._status(f'{"release" if opening else "grab"}: {last} after {cfg.retries} tries '
                            f'of {cfg.ack_timeout_s:g} s')

    def command_open(self) -> GripperStatus:
        """Release (DO_GRIPPER action 0, or the open PWM)."""
        return self._command(True)

    def command_close(self) -> GripperStatus:
        """Grab (DO_GRIPPER action 1, or the closed PWM)."""
        return self._command(False)

    def poll(self) -> GripperStatus:
        """Drain incoming messages, send our heartbeat at 1 Hz, check the vehicle's heartbeat age."""
        if self._conn is None:
            return self._status('not connected', connected=False)
        try:
            self._drain()
            if time.monotonic() - self._last_own_heartbeat > 1.0:
                self._send_heartbeat()
        except Exception as exc:  # noqa: BLE001 - socket or serial failure; reported as a status
            self.disconnect()
            return self._status(f'MAVLink link failed: {exc}', connected=False)
        age = time.monotonic() - self._last_heartbeat
        if age > self.config.heartbeat_timeout_s:
            return self._status(f'no HEARTBEAT from the vehicle for {age:.1f} s')
        return self._status()

    def disconnect(self) -> None:
        """Close the link."""
        if self._conn is not None:
            try:
                self._conn.close()
            except Exception:  # noqa: BLE001 - pymavlink may fail to close a dead link; dropped anyway
                pass
        self._conn = None
        self._last_heartbeat = -1.0
