"""A simulated Dynamixel AX-12A serving Protocol 1.0 on a pseudo-terminal.

The real driver and the real dynamixel-sdk talk to it through a real serial device path
(``/dev/pts/N``, optionally behind a ``--link`` symlink such as ``/tmp/ttyAX12``). It keeps the AX-12A
control table, answers PING / READ / WRITE / REG_WRITE / ACTION / RESET / SYNC_WRITE with status packets
carrying the error byte, honours the status return level and return delay time, moves toward the goal
position at the set moving speed over (wall-clock) time, and can inject faults: an overload at a position,
a jam, corrupted, short or missing status packets, a wrong baud rate (no answer) and an unplug (the pty is
closed, the device path vanishes).

Bad instruction checksum: reported in a status packet (the e-manual's error bit 4, "checksum of the instruction
packet is incorrect"), or ignored with ``bad_checksum='drop'`` (no status). Either way nothing is executed.

Run as a process: ``ax12_sim --link /tmp/ttyAX12`` prints ``AX12_SIM_PORT <path>`` on stdout;
SIGUSR1 unplugs, SIGUSR2 injects an overload, SIGINT/SIGTERM stop. In-process: ``Ax12PtyServer``.
"""
from __future__ import annotations

import argparse
import os
import select
import signal
import sys
import termios
import threading
import time
import tty
from collections.abc import Callable
from pathlib import Path

from hdi_detector import cli
from hdi_detector.gripper import ax12_protocol as p

_TERMIOS_BAUDS: dict[int, int] = {
    getattr(termios, f'B{b}'): b
    for b in (9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600,
              1000000, 1152000, 2000000, 2500000, 3000000, 3500000, 4000000)
    if hasattr(termios, f'B{b}')
}
_MOVING_LOAD = 200      # Present Load magnitude while moving freely (about 20 % of max torque)
_PARTIAL_PACKET_TIMEOUT_S = 0.01  # an incomplete packet is discarded after this much silence


class Ax12Model:
    """Control table, instruction handling and motion of one AX-12A (no I/O; thread-safe).

    ``clock`` returns seconds (monotonic); motion is integrated lazily on every access.
    """

    def __init__(self, servo_id: int = p.AX12A_DEFAULT_ID, *, initial_position: int = 512,
                 baud_register: int = 1, bad_checksum: str = 'reply', model_number: int = p.AX12A_MODEL_NUMBER,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if bad_checksum not in ('reply', 'drop'):
            raise ValueError(f"bad_checksum must be 'reply' or 'drop', got {bad_checksum!r}")
        if not 0 <= initial_position <= p.POSITION_MAX:
            raise ValueError(f'initial_position must be in 0..1023, got {initial_position}')
        self._lock = threading.RLock()
        self._clock = clock
        self.bad_checksum = bad_checksum
        self._table = bytearray(p.CONTROL_TABLE_SIZE)
        self._factory_reset()
        self._set(p.ADDR_MODEL_NUMBER, 2, model_number)
        self._set(p.ADDR_ID, 1, servo_id)
        self._set(p.ADDR_BAUD_RATE, 1, baud_register)
        self._set(p.ADDR_GOAL_POSITION, 2, initial_position)
        self._position = float(initial_position)
        self._last_t = clock()
        self._registered: tuple[int, bytes] | None = None
        self._hardware_error = 0
        # Fault injection.
        self.overload_at: int | None = None   # position at which an overload trips (one shot)
        self.jam_at: int | None = None        # position the horn cannot pass (stalls, no error)
        self._jam_side = 0                    # -1: the horn is below jam_at, +1 above (set when first met)
        self.holding_load: int = 0            # Present Load magnitude while still (e.g. a gripped cup)
        self.corrupt_status_count = 0         # corrupt the checksum of the next N status packets
        self.drop_status_count = 0            # send nothing for the next N status packets
        self.short_status_count = 0           # answer the next N reads with their first data byte only
        self.silent = False                   # no status packets at all (servo unpowered)
        self.counters: dict[str, int] = {'packets': 0, 'bad_checksum': 0, 'not_for_me': 0, 'status_sent': 0}
        self.goal_written_mono = 0.0  # time.monotonic() when the last goal position write was executed

    # -- control table helpers --
    def _factory_reset(self) -> None:
        for f in p.CONTROL_TABLE:
            self._set(f.address, f.size, f.default)

    def _get(self, address: int, size: int) -> int:
        return self._table[address] | (self._table[address + 1] << 8 if size == 2 else 0)

    def _set(self, address: int, size: int, value: int) -> None:
        self._table[address] = value & 0xFF
        if size == 2:
            self._table[address + 1] = (value >> 8) & 0xFF

    def read(self, name_or_address: str | int) -> int:
        """Current value of a control-table field (by name or address), motion brought up to date."""
        with self._lock:
            self._advance()
            f = (p.FIELDS_BY_ADDRESS[name_or_address] if isinstance(name_or_address, int)
                 else next(x for x in p.CONTROL_TABLE if x.name == name_or_address))
            return self._get(f.address, f.size)

    @property
    def servo_id(self) -> int:
        """The servo's current ID (the ID register)."""
        return self._table[p.ADDR_ID]

    @property
    def baud_bps(self) -> int:
        """The baud rate the servo listens at (from the Baud Rate register)."""
        return p.baud_from_register(self._table[p.ADDR_BAUD_RATE])

    @property
    def hardware_error(self) -> int:
        """Persistent error bits (overload, overheat, voltage) reported in every status packet."""
        return self._hardware_error

    def poke(self, address: int, value: int, size: int = 1) -> None:
        """Set a control-table value directly (test set-up: angle limits, status return level...)."""
        with self._lock:
            self._set(address, size, value)

    def inject_overload(self) -> None:
        """Trip an overload now: error bit 5 set, alarm LED, and (shutdown bit 5 set) torque cut."""
        with self._lock:
            self._advance()
            self._trip_overload()

    # -- motion --
    def _torque_on(self) -> bool:
        return bool(self._table[p.ADDR_TORQUE_ENABLE]) and self._get(p.ADDR_TORQUE_LIMIT, 2) > 0

    def _trip_overload(self) -> None:
        self._hardware_error |= p.ERR_OVERLOAD
        if self._table[p.ADDR_SHUTDOWN] & p.ERR_OVERLOAD:
            # AX-12A alarm shutdown: torque off and Torque Limit set to 0 until rewritten.
            self._table[p.ADDR_TORQUE_ENABLE] = 0
            self._set(p.ADDR_TORQUE_LIMIT, 2, 0)
        if self._table[p.ADDR_ALARM_LED] & p.ERR_OVERLOAD:
            self._table[p.ADDR_LED] = 1

    def _advance(self) -> None:
        now = self._clock()
        dt_s = max(0.0, now - self._last_t)
        self._last_t = now
        goal = self._get(p.ADDR_GOAL_POSITION, 2)
        margin = self._table[p.ADDR_CW_COMPLIANCE_MARGIN]
        moving = False
        load = self.holding_load
        direction_cw = False
        if self._torque_on():
            error = goal - self._position
            if abs(error) > margin:
                direction_cw = error < 0  # decreasing position = clockwise
                step = p.speed_units_per_s(self._get(p.ADDR_MOVING_SPEED, 2)) * dt_s
                target = goal if abs(error) <= step else self._position + (step if error > 0 else -step)
                stop = target
                if self.overload_at is not None and min(self._position, target) <= self.overload_at <= max(
                        self._position, target):
                    stop = float(self.overload_at)
                    self.overload_at = None
                    self._position = stop
                    self._trip_overload()
                elif self.jam_at is not None:
                    # The obstacle stays on one side of the horn: clamp the motion at it.
                    if self._jam_side == 0:
                        self._jam_side = -1 if self._position <= self.jam_at else 1
                    jam = float(self.jam_at)
                    stop = min(target, jam) if self._jam_side < 0 else max(target, jam)
                if self._torque_on():
                    self._position = stop
                    moving = abs(goal - self._position) > margin
                    if self.jam_at is not None and self._position == self.jam_at and moving:
                        load = self._get(p.ADDR_TORQUE_LIMIT, 2)  # stalled against the obstacle
                    elif moving:
                        load = _MOVING_LOAD
        self._set(p.ADDR_PRESENT_POSITION, 2, int(round(self._position)))
        self._table[p.ADDR_MOVING] = int(moving)
        speed = self._get(p.ADDR_MOVING_SPEED, 2) or 1023
        stalled = self.jam_at is not None and self._position == self.jam_at
        self._set(p.ADDR_PRESENT_SPEED, 2, (speed | (0x400 if direction_cw else 0)) if moving and not stalled else 0)
        self._set(p.ADDR_PRESENT_LOAD, 2, min(load, 1023) | (0x400 if direction_cw else 0))

    # -- instructions --
    def handle_packet(self, packet: bytes) -> bytes | None:
        """Execute one framed instruction packet; return the status packet to send (or None)."""
        with self._lock:
            self._advance()
            self.counters['packets'] += 1
            servo_id, length = packet[2], packet[3]
            body = packet[2:-1]
            my_id = self.servo_id
            if servo_id not in (my_id, p.BROADCAST_ID):
                self.counters['not_for_me'] += 1
                return None
            if p.checksum(body) != packet[-1]:
                self.counters['bad_checksum'] += 1
                if self.bad_checksum == 'drop' or servo_id == p.BROADCAST_ID:
                    return None
                return self._status(p.ERR_CHECKSUM, b'')
            instruction = packet[4]
            params = bytes(packet[5:4 + length - 1])
            if instruction == p.INST_SYNC_WRITE:
                self._sync_write(params)
                return None
            error, data = self._execute(instruction, params)
            if servo_id == p.BROADCAST_ID:
                return None
            level = self._table[p.ADDR_STATUS_RETURN_LEVEL]
            wants = (instruction == p.INST_PING or level == 2 or (level == 1 and instruction == p.INST_READ))
            return self._status(error, data) if wants else None

    def _status(self, error: int, data: bytes) -> bytes | None:
        if self.silent:
            return None
        if self.drop_status_count > 0:
            self.drop_status_count -= 1
            return None
        if self.short_status_count > 0 and len(data) > 1:
            self.short_status_count, data = self.short_status_count - 1, data[:1]
        pkt = bytearray(p.status_packet(self.servo_id, error | self._hardware_error, data))
        if self.corrupt_status_count > 0:
            self.corrupt_status_count -= 1
            pkt[-1] ^= 0x5A
        self.counters['status_sent'] += 1
        return bytes(pkt)

    def _execute(self, instruction: int, params: bytes) -> tuple[int, bytes]:
        if instruction == p.INST_PING:
            return 0, b''
        if instruction == p.INST_READ:
            if len(params) != 2:
                return p.ERR_INSTRUCTION, b''
            address, n = params
            if address + n > p.CONTROL_TABLE_SIZE or n == 0:
                # Answer with the length asked for (zeros past the table) so no client misparses.
                padded = bytes(self._table) + bytes(256)
                return p.ERR_RANGE, padded[address:address + n]
            return 0, bytes(self._table[address:address + n])
        if instruction == p.INST_WRITE:
            if len(params) < 2:
                return p.ERR_INSTRUCTION, b''
            return self._write(params[0], params[1:]), b''
        if instruction == p.INST_REG_WRITE:
            if len(params) < 2:
                return p.ERR_INSTRUCTION, b''
            error = self._validate(params[0], params[1:])[0]
            if not error:
                self._registered = (params[0], params[1:])
                self._table[p.ADDR_REGISTERED] = 1
            return error, b''
        if instruction == p.INST_ACTION:
            if self._registered is None:
                return p.ERR_INSTRUCTION, b''
            address, data = self._registered
            self._registered = None
            self._table[p.ADDR_REGISTERED] = 0
            return self._write(address, data), b''
        if instruction == p.INST_RESET:
            self._factory_reset()
            self._hardware_error = 0
            return 0, b''
        return p.ERR_INSTRUCTION, b''

    def _sync_write(self, params: bytes) -> None:
        if len(params) < 2:
            return
        address, n = params[0], params[1]
        records = params[2:]
        for i in range(0, len(records) - n, n + 1):
            if records[i] == self.servo_id:
                self._write(address, records[i + 1:i + 1 + n])

    def _validate(self, address: int, data: bytes) -> tuple[int, bytearray]:
        """Check a write; return (error bits, the table as it would be after it)."""
        if address + len(data) > p.CONTROL_TABLE_SIZE:
            return p.ERR_RANGE, self._table
        new = bytearray(self._table)
        new[address:address + len(data)] = data
        touched = [f for f in p.CONTROL_TABLE if f.address < address + len(data) and address < f.address + f.size]
        covered = set(range(address, address + len(data)))
        if len(covered - {a for f in touched for a in range(f.address, f.address + f.size)}) > 0:
            return p.ERR_RANGE, self._table  # a reserved address
        for f in touched:
            value = new[f.address] | (new[f.address + 1] << 8 if f.size == 2 else 0)
            if not f.writable or not f.minimum <= value <= f.maximum:
                return p.ERR_RANGE, self._table
            if self._table[p.ADDR_LOCK] and f.address < p.ADDR_TORQUE_ENABLE:
                return p.ERR_RANGE, self._table
        if any(f.address == p.ADDR_GOAL_POSITION for f in touched):
            goal = new[p.ADDR_GOAL_POSITION] | (new[p.ADDR_GOAL_POSITION + 1] << 8)
            cw = new[p.ADDR_CW_ANGLE_LIMIT] | (new[p.ADDR_CW_ANGLE_LIMIT + 1] << 8)
            ccw = new[p.ADDR_CCW_ANGLE_LIMIT] | (new[p.ADDR_CCW_ANGLE_LIMIT + 1] << 8)
            if (cw or ccw) and not cw <= goal <= ccw:
                return p.ERR_ANGLE_LIMIT, self._table
        return 0, new

    def _write(self, address: int, data: bytes) -> int:
        error, new = self._validate(address, data)
        if error:
            return error
        rearm = (address <= p.ADDR_TORQUE_LIMIT + 1 and address + len(data) > p.ADDR_TORQUE_LIMIT) or (
            address <= p.ADDR_TORQUE_ENABLE < address + len(data) and new[p.ADDR_TORQUE_ENABLE] == 1)
        goal_written = address <= p.ADDR_GOAL_POSITION + 1 and address + len(data) > p.ADDR_GOAL_POSITION
        self._table[:] = new
        if rearm and self._hardware_error & p.ERR_OVERLOAD:
            # Rewriting Torque Limit / Torque Enable after an alarm shutdown re-arms the servo.
            self._hardware_error &= ~p.ERR_OVERLOAD
            self._table[p.ADDR_LED] = 0
            if self._get(p.ADDR_TORQUE_LIMIT, 2) == 0:
                self._set(p.ADDR_TORQUE_LIMIT, 2, self._get(p.ADDR_MAX_TORQUE, 2))
        if goal_written:
            self.goal_written_mono = time.monotonic()
            if not self._hardware_error & p.ERR_OVERLOAD:
                self._table[p.ADDR_TORQUE_ENABLE] = 1  # a goal position write turns torque on (AX-12A)
        return 0


class _Framer:
    """Splits a byte stream into protocol 1.0 packets as a servo's receiver would."""

    def __init__(self) -> None:
        self.buf = bytearray()

    def feed(self, data: bytes) -> list[bytes]:
        self.buf.extend(data)
        out = []
        while True:
            start = self.buf.find(p.HEADER)
            if start < 0:
                del self.buf[:max(0, len(self.buf) - 1)]
                return out
            del self.buf[:start]
            if len(self.buf) >= 3 and self.buf[2] == 0xFF:
                del self.buf[0]  # 0xFF 0xFF 0xFF: the header is the last two
                continue
            if len(self.buf) < 4:
                return out
            length = self.buf[3]
            if length < 2:
                del self.buf[:2]
                continue
            total = 4 + length
            if len(self.buf) < total:
                return out
            out.append(bytes(self.buf[:total]))
            del self.buf[:total]


class Ax12PtyServer:
    """Serves an ``Ax12Model`` on a pty from a thread. ``path`` is the slave device the driver opens."""

    def __init__(self, model: Ax12Model | None = None, link: str | os.PathLike | None = None,
                 check_baud: bool = True) -> None:
        self.model = model if model is not None else Ax12Model()
        self.link = Path(link) if link is not None else None
        self.check_baud = check_baud
        self._master = -1
        self._slave = -1
        self.path = ''
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.plugged = False
        self.counters: dict[str, int] = {'wrong_baud_bytes': 0}

    def start(self) -> 'Ax12PtyServer':
        """Create the pty (and the link) and start serving; returns self."""
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # raw until the client configures it; no echo, no CR/LF mangling
        self.path = os.ttyname(self._slave)
        if self.link is not None:
            if self.link.is_symlink() or not self.link.exists():
                self.link.unlink(missing_ok=True)
                self.link.symlink_to(self.path)
            else:
                raise FileExistsError(f'--link {self.link} exists and is not a symlink')
        self.plugged = True
        self._stop.clear()
        self._thread = threading.Thread(target=self._serve, name='ax12_sim', daemon=True)
        self._thread.start()
        return self

    @property
    def device(self) -> str:
        """The path to hand to the driver: the link when there is one, else the pty slave."""
        return str(self.link) if self.link is not None else self.path

    def _port_baud(self) -> int | None:
        try:
            return _TERMIOS_BAUDS.get(termios.tcgetattr(self._master)[4])
        except termios.error:
            return None

    def _serve(self) -> None:
        framer = _Framer()
        last_rx = time.monotonic()
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._master], [], [], 0.02)
            except (OSError, ValueError):
                return
            now = time.monotonic()
            if not ready:
                if framer.buf and now - last_rx > _PARTIAL_PACKET_TIMEOUT_S:
                    framer.buf.clear()
                continue
            try:
                data = os.read(self._master, 1024)
            except OSError:
                return  # unplugged under us
            if not data:
                continue
            last_rx = now
            if self.check_baud and self._port_baud() not in (None, self.model.baud_bps):
                self.counters['wrong_baud_bytes'] += len(data)  # framing garbage to the servo: no answer
                continue
            for packet in framer.feed(data):
                reply = self.model.handle_packet(packet)
                if reply is None:
                    continue
                delay_s = self.model.read(p.ADDR_RETURN_DELAY_TIME) * 2e-6
                if delay_s > 0:
                    time.sleep(delay_s)
                try:
                    os.write(self._master, reply)
                except OSError:
                    return

    def unplug(self) -> None:
        """Pull the cable: close the pty (the slave path vanishes; the client gets EIO) and drop the link."""
        self.plugged = False
        self._stop.set()
        for fd in (self._master, self._slave):
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._master = self._slave = -1
        if self.link is not None and self.link.is_symlink():
            self.link.unlink(missing_ok=True)
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)

    stop = unplug

    def __enter__(self) -> 'Ax12PtyServer':
        return self.start() if not self.plugged else self

    def __exit__(self, *exc: object) -> None:
        self.unplug()


def build_parser() -> argparse.ArgumentParser:
    """Command-line options of ``ax12_sim``."""
    ap = cli.ArgumentParser(prog='ax12_sim', description=__doc__.split('\n\n')[0])
    position = cli.int_in(0, p.POSITION_MAX)
    ap.add_argument('--id', type=cli.int_in(0, 253), default=p.AX12A_DEFAULT_ID, help='servo ID')
    ap.add_argument('--baud-register', type=cli.int_in(0, 254), default=1, help='Baud Rate register (1 = 1 Mbps)')
    ap.add_argument('--position', type=position, default=512, help='initial position 0..1023')
    ap.add_argument('--link', default=None, help='also create this symlink to the pty, e.g. /tmp/ttyAX12 (default: none)')
    ap.add_argument('--bad-checksum', choices=('reply', 'drop'), default='reply',
                    help='answer a bad instruction checksum with error bit 4 (reply) or ignore it (drop)')
    ap.add_argument('--overload-at', type=position, default=None,
                    help='trip an overload when passing this position (default: never)')
    ap.add_argument('--jam-at', type=position, default=None, help='the horn cannot pass this position (default: none)')
    ap.add_argument('--holding-load', type=position, default=0, help='Present Load while still (0..1023)')
    ap.add_argument('--unplug-after', type=cli.positive_float, default=None,
                    help='unplug after this many seconds (default: never)')
    return ap


def main(argv: list[str] | None = None) -> int:
    """Console script ``ax12_sim``: serve a simulated AX-12A on a pty until SIGINT/SIGTERM."""
    ap = build_parser()
    args = ap.parse_args(argv)
    model = Ax12Model(args.id, initial_position=args.position, baud_register=args.baud_register,
                      bad_checksum=args.bad_checksum)
    model.overload_at, model.jam_at, model.holding_load = args.overload_at, args.jam_at, args.holding_load
    server = Ax12PtyServer(model, link=args.link).start()
    done = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: done.set())
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    signal.signal(signal.SIGUSR1, lambda *_: server.unplug())
    signal.signal(signal.SIGUSR2, lambda *_: model.inject_overload())
    print(f'AX12_SIM_PORT {server.device}', flush=True)
    print(f'ax12_sim: AX-12A id {args.id} at {model.baud_bps} bps on {server.path}'
          + (f' (link {args.link})' if args.link else '') + '; SIGUSR1 unplugs, SIGUSR2 overloads',
          file=sys.stderr, flush=True)
    deadline = None if args.unplug_after is None else time.monotonic() + args.unplug_after
    while not done.wait(0.05):
        if deadline is not None and time.monotonic() >= deadline and server.plugged:
            server.unplug()
            print('ax12_sim: unplugged', file=sys.stderr, flush=True)
    server.unplug()
    return 0


if __name__ == '__main__':
    sys.exit(main())
