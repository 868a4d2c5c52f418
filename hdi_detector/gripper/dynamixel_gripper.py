"""Dynamixel AX-12A gripper driver on the real dynamixel-sdk (Protocol 1.0, PortHandler/PacketHandler).

Bounded time on every failure: each transaction waits at most
``tx_time + 2 * latency_timer_ms + 2`` ms for the status packet (the SDK's own formula, with the latency
term configurable instead of the SDK's fixed 16 ms) and is tried ``retries`` times; a vanished port
raises at once inside pyserial and is reported without retrying. The SDK busy-polls a zero-timeout
serial port; ``readPort`` here waits up to 0.5 ms on the descriptor when nothing is buffered, so the
poll loop yields the CPU without adding latency.

On a USB adapter (FTDI/U2D2) the kernel's latency timer (default 16 ms) must not exceed
``latency_timer_ms``: ``echo 1 > /sys/bus/usb-serial/devices/ttyUSB0/latency_timer``. ``connect()`` warns
in ``detail`` when it can read a larger value.
"""
from __future__ import annotations

import select
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path

import serial
from dynamixel_sdk import COMM_PORT_BUSY, COMM_SUCCESS, PacketHandler, PortHandler

from hdi_detector.gripper import ax12_protocol as p
from hdi_detector.gripper.backend import GripperStatus
from hdi_detector.gripper.config import DynamixelConfig

_COMM_NAMES = {0: 'success', -1000: 'port busy', -1001: 'tx failed', -1002: 'rx failed', -2000: 'tx error',
               -3000: 'rx waiting', -3001: 'rx timeout (no status packet)', -3002: 'rx corrupt (bad status packet)',
               -9000: 'not available'}
# Block read of Torque Enable (24) .. Moving (46): one transaction per poll.
_POLL_START = p.ADDR_TORQUE_ENABLE
_POLL_LEN = p.ADDR_MOVING - p.ADDR_TORQUE_ENABLE + 1


class _PortGone(Exception):
    """The serial device failed (unplugged, closed, vanished)."""


_RESYNC_S = 0.02   # longer than a status packet's return delay and transfer: a late reply has arrived by then


class _NoAnswer(Exception):
    """No valid status packet after all retries."""


class _FastPortHandler(PortHandler):
    """PortHandler with a configurable latency term and a CPU-friendly read (see the module docstring)."""

    def __init__(self, port_name: str, latency_timer_ms: float) -> None:
        super().__init__(port_name)
        self.latency_timer_ms = latency_timer_ms

    def setPacketTimeout(self, packet_length: int) -> None:  # SDK name
        self.packet_start_time = self.getCurrentTime()
        self.packet_timeout = self.tx_time_per_byte * packet_length + 2.0 * self.latency_timer_ms + 2.0

    def readPort(self, length: int) -> bytes:  # SDK name
        if self.ser.in_waiting == 0:
            select.select([self.ser.fileno()], [], [], 0.0005)
        return self.ser.read(length)


class DynamixelGripper:
    """An iris gripper on one AX-12A. Not thread-safe: one I/O thread owns it (``ServoWorker``)."""

    name = 'dynamixel'

    def __init__(self, config: DynamixelConfig) -> None:
        self.config = config
        self._packet = PacketHandler(1.0)
        self._port: _FastPortHandler | None = None
        self._goal = -1
        self._commanded_goal: int | None = None  # our last acknowledged goal write (None: none since connect)
        self.counters: Counter[str] = Counter()
        self.last_command_ack_mono = 0.0  # when the last goal-position write was acknowledged
        self.last: GripperStatus = GripperStatus(connected=False, fault='not connected')

    # -- low level --
    def _txrx(self, what: str, call, *args):
        """Run one SDK transaction with retries; return (value, error byte)."""
        assert self._port is not None
        last = 'no attempt'
        for attempt in range(self.config.retries):
            try:
                out = call(self._port, self.config.servo_id, *args)
            except IndexError as exc:  # a short status packet the SDK indexes past
                self._port.is_using = False
                self.counters['short_packet'] += 1
                last = f'short status packet ({exc})'
                continue
            except Exception as exc:  # pyserial raises SerialException, OSError, termios.error
                self._port.is_using = False  # the SDK leaves it set when an exception escapes
                raise _PortGone(f'{what}: port {self.config.port} failed: {type(exc).__name__}: {exc}') from exc
            *value, comm, error = out
            if comm == COMM_SUCCESS:
                if error & p.ERR_CHECKSUM:
                    # The servo received a corrupted instruction and did not execute it: resend.
                    self.counters['servo_checksum_error'] += 1
                    last = 'servo reported an instruction checksum error'
                    continue
                if attempt:
                    self.counters['recovered_by_retry'] += 1
                return (value[0] if value else None), error
            if comm == COMM_PORT_BUSY:
                self._port.is_using = False
            self.counters[_COMM_NAMES.get(comm, str(comm))] += 1
            last = _COMM_NAMES.get(comm, f'comm result {comm}')
        raise _NoAnswer(f'{what}: no valid answer from servo ID {self.config.servo_id} on {self.config.port} '
                        f'after {self.config.retries} tries ({last})')

    def _write2(self, what: str, address: int, value: int) -> int:
        _, error = self._txrx(what, self._packet.write2ByteTxRx, address, value)
        return error

    def _write1(self, what: str, address: int, value: int) -> int:
        _, error = self._txrx(what, self._packet.write1ByteTxRx, address, value)
        return error

    def _fail(self, fault: str, error: int = 0) -> GripperStatus:
        """A fault status keeping the last read-back values; connected while the port is open."""
        base = self.last
        self.last = GripperStatus(connected=self._port is not None, present_position=base.present_position,
                                  goal_position=self._goal, present_load=base.present_load, moving=base.moving,
                                  servo_error=error, fault=fault, stamp_s=time.monotonic())
        return self.last

    def _soft(self, error: str) -> GripperStatus:
        """No valid answer this time: the last read-back, marked with the communication error."""
        self.counters['no_answer'] += 1
        self.last = replace(self.last, fault='', comm_error=error, stamp_s=time.monotonic())
        return self.last

    def _refuse(self, fault: str, error: int = 0) -> GripperStatus:
        """A configuration/identity fault found while connecting: close the port, report not connected."""
        self._close_port()
        return self._fail(fault, error)

    def _lost(self, exc: Exception) -> GripperStatus:
        self.counters['port_lost'] += 1
        self._close_port()
        self.last = GripperStatus(connected=False, present_position=self.last.present_position,
                                  goal_position=self._goal, fault=str(exc), stamp_s=time.monotonic())
        return self.last

    def _close_port(self) -> None:
        if self._port is not None:
            try:
                self._port.closePort()
            except Exception:  # noqa: BLE001 (closing a dead port may fail any way; it is gone either way)
                pass
        self._port = None

    def _check_error(self, what: str, error: int) -> str:
        if error & p.HARDWARE_ERROR_MASK:
            return f'servo error during {what}: {p.describe_error(error & p.HARDWARE_ERROR_MASK)} (error byte 0x{error:02x})'
        if error & p.COMMAND_ERROR_MASK:
            return f'servo rejected {what}: {p.describe_error(error & p.COMMAND_ERROR_MASK)} (error byte 0x{error:02x})'
        return ''

    # -- public --
    def connect(self) -> GripperStatus:
        """Open the port, ping, check model / status return level / angle limits, set speed, torque limit, torque on."""
        cfg = self.config
        self._close_port()
        self._commanded_goal = None
        detail = _latency_warning(cfg.port, cfg.latency_timer_ms)
        port = _FastPortHandler(cfg.port, cfg.latency_timer_ms)
        if port.getCFlagBaud(cfg.baud) <= 0:
            return self._fail(f'baud rate {cfg.baud} is not supported by the SDK')
        port.baudrate = cfg.baud
        try:
            port.openPort()
        except (serial.SerialException, OSError) as exc:
            self.counters['open_failed'] += 1
            self.last = GripperStatus(connected=False, fault=f'cannot open serial port {cfg.port}: {exc}',
                                      stamp_s=time.monotonic())
            return self.last
        self._port = port
        try:
            model, error = self._txrx('ping', self._packet.ping)
            if cfg.expected_model and model != cfg.expected_model:
                return self._refuse(f'servo ID {cfg.servo_id} is model {model}, expected {cfg.expected_model} (AX-12A)',
                                  error)
            level, error = self._txrx('read status return level', self._packet.read1ByteTxRx,
                                      p.ADDR_STATUS_RETURN_LEVEL)
            if level != 2:
                return self._refuse(f'servo status return level is {level}; set it to 2 (answer every instruction)',
                                  error)
            limits, error = self._txrx('read angle limits', self._packet.readTxRx, p.ADDR_CW_ANGLE_LIMIT, 4)
            if limits is None or len(limits) < 4:  # seen on a loaded machine: a short but valid status packet
                self.counters['short_packet'] += 1
                raise _NoAnswer(f'read angle limits: short answer ({0 if limits is None else len(limits)} of 4 bytes) '
                                f'from servo ID {cfg.servo_id} on {cfg.port}')
            cw, ccw = limits[0] | limits[1] << 8, limits[2] | limits[3] << 8
            if cw == 0 and ccw == 0:
                return self._refuse('servo is in wheel mode (both angle limits 0)', error)
            for name in ('open_position', 'closed_position'):
                if not cw <= getattr(cfg, name) <= ccw:
                    return self._refuse(f'{name} {getattr(cfg, name)} outside the servo angle limits {cw}..{ccw}',
                                      error)
            # Torque Limit first: after an alarm shutdown rewriting it re-arms the servo.
            for what, address, value, size in (('torque limit', p.ADDR_TORQUE_LIMIT, cfg.torque_limit, 2),
                                               ('moving speed', p.ADDR_MOVING_SPEED, cfg.moving_speed, 2),
                                               ('torque enable', p.ADDR_TORQUE_ENABLE, 1, 1)):
                error = (self._write2 if size == 2 else self._write1)(f'write {what}', address, value)
                fault = self._check_error(f'write {what}', error & ~p.HARDWARE_ERROR_MASK)
                if fault:
                    return self._refuse(fault, error)
        except _PortGone as exc:
            return self._lost(exc)
        except _NoAnswer as exc:
            self._close_port()
            self.last = GripperStatus(connected=False, fault=f'{exc} (wrong ID or baud rate, or servo unpowered?)',
                                      stamp_s=time.monotonic())
            return self.last
        status = self.poll()
        if detail and not status.fault:
            status = replace(status, detail=detail)
            self.last = status
        return status

    def _command(self, what: str, goal: int) -> GripperStatus:
        if self._port is None:
            return self._fail(f'{what}: not connected')
        try:
            error = self._write2(what, p.ADDR_GOAL_POSITION, goal)
        except _PortGone as exc:
            return self._lost(exc)
        except _NoAnswer as exc:
            return self._soft(str(exc))
        self.last_command_ack_mono = time.monotonic()
        fault = self._check_error(what, error)
        if fault:
            return self._fail(fault, error)
        self._goal = self._commanded_goal = goal
        return self.poll()

    def command_open(self) -> GripperStatus:
        """Write the open goal position (the release)."""
        return self._command('open (goal position)', self.config.open_position)

    def command_close(self) -> GripperStatus:
        """Write the closed goal position (grip)."""
        return self._command('close (goal position)', self.config.closed_position)

    def poll(self) -> GripperStatus:
        """One block read: torque enable, goal, speed, torque limit, present position/speed/load, moving."""
        if self._port is None:
            return self._fail('not connected')
        for _ in range(self.config.retries):
            try:
                data, error = self._txrx('read status', self._packet.readTxRx, _POLL_START, _POLL_LEN)
            except _PortGone as exc:
                return self._lost(exc)
            except _NoAnswer as exc:
                return self._soft(str(exc))
            if len(data) == _POLL_LEN:
                break
            # A status packet of another length answers an earlier request: a servo (or host) slowed past the
            # packet timeout leaves the line one reply behind, and every later read would take its
            # predecessor's answer. Let the late reply arrive, drop it, ask again.
            self.counters['short_read'] += 1
            time.sleep(_RESYNC_S)
            self._port.clearPort()
        else:
            # Not the servo's fault: a communication error, which ServoWorker escalates when it repeats.
            return self._soft(f'short read of the control table ({len(data)} of {_POLL_LEN} bytes)')

        def word(address: int) -> int:
            i = address - _POLL_START
            return data[i] | data[i + 1] << 8

        torque = data[p.ADDR_TORQUE_ENABLE - _POLL_START]
        position = word(p.ADDR_PRESENT_POSITION)
        goal = word(p.ADDR_GOAL_POSITION)
        speed = word(p.ADDR_PRESENT_SPEED) & 0x3FF
        moving = bool(data[p.ADDR_MOVING - _POLL_START])
        load = p.load_fraction(word(p.ADDR_PRESENT_LOAD))
        cfg = self.config
        self._goal = goal
        near_open = abs(position - cfg.open_position) <= cfg.position_tolerance
        near_closed = abs(position - cfg.closed_position) <= cfg.position_tolerance
        # Closed: at the closed position, or stopped on the way there against the payload (the iris grips it).
        is_closed = goal == cfg.closed_position and not near_open and (near_closed or speed == 0)
        fault = self._check_error('status read', error)
        if not fault and not torque:
            fault = 'servo torque is off (alarm shutdown or disabled)'
        if not fault and self._commanded_goal is not None and goal != self._commanded_goal:
            # Nobody but this driver writes the goal: another write on the line (or a corrupted table) is a fault,
            # whatever it moved the servo to (issue 20: a forged write opened the servo while 'carrying').
            self.counters['goal_mismatch'] += 1
            fault = (f'goal position read back {goal}, commanded {self._commanded_goal}: written by someone else '
                     'on the servo line')
        self.last = GripperStatus(connected=True, is_open=near_open and not fault, is_closed=is_closed and not fault,
                                  present_position=position, goal_position=goal, present_load=load, moving=moving,
                                  servo_error=error, fault=fault, stamp_s=time.monotonic())
        return self.last

    def disconnect(self) -> None:
        """Close the port; torque stays on so a carried payload stays gripped."""
        self._close_port()
        self.last = GripperStatus(connected=False, fault='disconnected', goal_position=self._goal,
                                  stamp_s=time.monotonic())




def _latency_warning(port: str, latency_timer_ms: float) -> str:
    """Warn when a USB-serial adapter's latency timer exceeds the driver's budget ('' if fine/unknown)."""
    try:
        name = Path(port).resolve().name
        value = int((Path('/sys/bus/usb-serial/devices') / name / 'latency_timer').read_text().strip())
    except (OSError, ValueError):
        return ''
    if value > latency_timer_ms:
        return (f'{port}: USB latency_timer is {value} ms > latency_timer_ms {latency_timer_ms:g}; '
                f'replies may time out (echo 1 > /sys/bus/usb-serial/devices/{name}/latency_timer)')
    return ''
