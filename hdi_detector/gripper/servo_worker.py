"""The I/O thread that owns a gripper backend, so serial/MAVLink I/O never blocks a ROS executor.

Commands (open/close/reconnect) wake the thread at once: the open command goes out within one
transaction of the request, not at the next poll. Between commands it polls at ``poll_period_s`` and,
while disconnected, retries ``connect()`` every ``reconnect_period_s``. Every read-back goes to
``on_status`` (called from this thread). A transaction without a valid answer (``comm_error``, after the
backend's own retries) is not reported: a failed command is re-sent at once, and only ``max_comm_failures``
such transactions in a row become a fault, so one scheduling hiccup of a loaded machine is not a FAULT.
"""
from __future__ import annotations

import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable

from hdi_detector.gripper.backend import GripperBackend, GripperStatus, ServoCommand


class ServoWorker:
    """Runs ``backend`` in a daemon thread; thread-safe ``request()``; ``stop()`` joins it."""

    def __init__(self, backend: GripperBackend, on_status: Callable[[GripperStatus], None], *,
                 poll_period_s: float = 0.02, reconnect_period_s: float = 1.0, max_comm_failures: int = 3) -> None:
        if poll_period_s <= 0 or reconnect_period_s <= 0 or max_comm_failures < 1:
            raise ValueError('poll_period_s and reconnect_period_s must be > 0, max_comm_failures >= 1')
        self.max_comm_failures = max_comm_failures
        self.comm_failures = 0  # transactions in a row without a valid answer
        self.internal_errors = 0  # backend calls that raised (reported as a FAULT, thread kept alive)
        self.backend = backend
        self.on_status = on_status
        self.poll_period_s = poll_period_s
        self.reconnect_period_s = reconnect_period_s
        self._queue: deque[ServoCommand] = deque()
        self._cv = threading.Condition()
        self._running = False
        self._thread: threading.Thread | None = None
        self.connected = False
        self.last: GripperStatus = GripperStatus(connected=False, fault='not connected')
        self.command_sent_mono: dict[ServoCommand, float] = {}  # when each command's write returned
        self.consumer_errors = 0          # on_status calls that raised (printed to stderr, thread kept alive)
        self.last_consumer_error = ''

    def start(self) -> 'ServoWorker':
        """Start the thread (it connects first)."""
        self._running = True
        self._thread = threading.Thread(target=self._run, name=f'gripper_{self.backend.name}', daemon=True)
        self._thread.start()
        return self

    def request(self, command: ServoCommand) -> None:
        """Queue a command and wake the thread."""
        with self._cv:
            self._queue.append(command)
            self._cv.notify()

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the thread and disconnect the backend."""
        with self._cv:
            self._running = False
            self._cv.notify()
        if self._thread is not None:
            self._thread.join(timeout=timeout_s)
        try:
            self.backend.disconnect()
        except Exception:  # noqa: BLE001 (shutting down: nothing more to report to)
            pass

    def _emit(self, status: GripperStatus) -> None:
        self.last = status
        self.connected = status.connected
        try:
            self.on_status(status)
        except Exception:  # noqa: BLE001 (a consumer bug must not kill the I/O thread)
            # Counted and printed, never silent: a status the handler dropped may have carried a command.
            self.consumer_errors += 1
            self.last_consumer_error = traceback.format_exc(limit=4)
            print(f'gripper I/O thread: status handler failed ({self.consumer_errors} so far):\n'
                  f'{self.last_consumer_error}', file=sys.stderr, flush=True)

    def _call(self, method, what: str) -> GripperStatus:
        """A backend call that cannot kill the I/O thread: an unexpected error is a fault, never a release."""
        try:
            return method()
        except Exception as exc:  # noqa: BLE001 (a driver bug must leave a clear FAULT, not a dead thread)
            self.internal_errors += 1
            try:
                self.backend.disconnect()
            except Exception:  # noqa: BLE001 - the fault above is what matters; a failing disconnect adds nothing
                pass
            return GripperStatus(connected=False, fault=f'{what}: internal error {type(exc).__name__}: {exc}',
                                 stamp_s=time.monotonic())

    def _run(self) -> None:
        # Connect before taking any command, so a command queued at start-up meets a configured servo.
        self._emit(self._call(self.backend.connect, 'connect'))
        next_connect = time.monotonic() + self.reconnect_period_s
        next_poll = time.monotonic() + self.poll_period_s
        while True:
            with self._cv:
                while self._running and not self._queue:
                    now = time.monotonic()
                    due = next_poll if self.connected else next_connect
                    if now >= due:
                        break
                    self._cv.wait(timeout=due - now)
                if not self._running:
                    return
                command = self._queue.popleft() if self._queue else None
            now = time.monotonic()
            if command == ServoCommand.RECONNECT or (command is None and not self.connected):
                self._call(self.backend.disconnect, 'disconnect')
                status = self._call(self.backend.connect, 'connect')
                next_connect = time.monotonic() + self.reconnect_period_s
            elif command == ServoCommand.OPEN:
                status = self._call(self.backend.command_open, 'open')
                self.command_sent_mono[command] = time.monotonic()
            elif command == ServoCommand.CLOSE:
                status = self._call(self.backend.command_close, 'close')
                self.command_sent_mono[command] = time.monotonic()
            else:
                status = self._call(self.backend.poll, 'poll')
            next_poll = now + self.poll_period_s
            if status.comm_error and not status.fault:
                self.comm_failures += 1
                if self.comm_failures < self.max_comm_failures:
                    if command in (ServoCommand.OPEN, ServoCommand.CLOSE):
                        with self._cv:
                            self._queue.appendleft(command)  # re-send: the servo may not have executed it
                    continue
                # Give up on the command: once the fault is declared nothing may open later by itself.
                status = status.with_fault(f'{status.comm_error} ({self.comm_failures} transactions in a row)')
            else:
                self.comm_failures = 0
            self._emit(status)
