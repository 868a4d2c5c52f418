"""ServoWorker: commands wake the I/O thread, failed commands are re-sent, repeated misses become a fault."""
from __future__ import annotations

import threading
import time

import pytest

from hdi_detector.gripper.backend import GripperStatus, NullGripper, ServoCommand
from hdi_detector.gripper.servo_worker import ServoWorker


class ScriptedBackend:
    """Answers commands and polls from a script of comm errors; records the calls."""

    name = 'scripted'

    def __init__(self, misses: int, miss_on: tuple[str, ...] = ('open', 'close', 'poll')) -> None:
        self.misses = misses
        self.miss_on = miss_on
        self.calls: list[str] = []

    def _status(self, call: str) -> GripperStatus:
        self.calls.append(call)
        if call in self.miss_on and self.misses > 0:
            self.misses -= 1
            return GripperStatus(connected=True, comm_error='no valid answer', stamp_s=time.monotonic())
        return GripperStatus(connected=True, is_open=call == 'open', stamp_s=time.monotonic())

    def connect(self):
        return self._status('connect')

    def command_open(self):
        return self._status('open')

    def command_close(self):
        return self._status('close')

    def poll(self):
        return self._status('poll')

    def disconnect(self):
        pass


def run(backend, commands, until, max_comm_failures=3):
    seen: list[GripperStatus] = []
    done = threading.Event()

    def on_status(s):
        seen.append(s)
        if until(seen):
            done.set()

    worker = ServoWorker(backend, on_status, poll_period_s=0.01, max_comm_failures=max_comm_failures).start()
    for c in commands:
        worker.request(c)
    assert done.wait(10.0), seen
    worker.stop()
    return seen


def test_a_failed_open_is_resent_and_misses_below_the_limit_are_not_reported():
    backend = ScriptedBackend(misses=2, miss_on=('open',))  # polls may interleave on a loaded machine
    seen = run(backend, [ServoCommand.OPEN], lambda s: any(x.is_open for x in s))
    assert backend.calls[0] == 'connect' and backend.calls.count('open') == 3
    assert not any(s.fault or s.comm_error for s in seen)


def test_misses_in_a_row_become_a_fault():
    backend = ScriptedBackend(misses=100)
    seen = run(backend, [], lambda s: any(x.fault for x in s), max_comm_failures=3)
    fault = next(s for s in seen if s.fault)
    assert '3 transactions in a row' in fault.fault
    assert backend.calls.count('poll') >= 3


def test_null_backend_opens_at_once():
    seen = run(NullGripper(), [ServoCommand.OPEN], lambda s: any(x.is_open for x in s))
    assert seen[-1].is_open and not seen[-1].fault


def test_worker_validates_its_arguments():
    with pytest.raises(ValueError):
        ServoWorker(NullGripper(), lambda s: None, poll_period_s=0.0)


def test_an_open_that_never_got_through_is_dropped_with_the_fault():
    backend = ScriptedBackend(misses=3, miss_on=('open',))  # the open and both re-sends get no answer
    seen = run(backend, [ServoCommand.OPEN], lambda s: any(x.fault for x in s) and backend.calls[-3:] == ['poll'] * 3)
    assert backend.calls.count('open') == 3  # not sent again after the fault
    assert not any(s.is_open for s in seen)


def test_a_backend_exception_is_a_fault_not_a_dead_thread():
    """A driver bug (an exception from the backend) leaves the worker alive and reporting a FAULT."""
    import threading
    import time as _time

    from hdi_detector.gripper.backend import GripperStatus
    from hdi_detector.gripper.servo_worker import ServoWorker

    class Exploding:
        name = 'exploding'
        calls = 0

        def connect(self):
            Exploding.calls += 1
            raise IndexError('list index out of range')

        def disconnect(self):
            pass

        def poll(self):
            return GripperStatus(connected=False, fault='not connected')

        command_open = command_close = poll

    seen: list[GripperStatus] = []
    got = threading.Event()

    def on_status(status):
        seen.append(status)
        got.set()

    worker = ServoWorker(Exploding(), on_status, poll_period_s=0.01, reconnect_period_s=0.02).start()
    try:
        assert got.wait(2.0)
        deadline = _time.monotonic() + 2.0
        while Exploding.calls < 3 and _time.monotonic() < deadline:
            _time.sleep(0.01)
    finally:
        worker.stop()
    assert Exploding.calls >= 3, 'the worker kept retrying the connection'
    assert 'internal error IndexError' in seen[0].fault and not seen[0].connected
    assert worker.internal_errors >= 3


def test_a_status_handler_that_raises_is_counted_and_printed(capfd):
    calls = []

    def on_status(s):
        calls.append(s)
        if len(calls) == 1:
            raise AttributeError('no _worker yet')

    worker = ServoWorker(NullGripper(), on_status, poll_period_s=0.01).start()
    deadline = time.monotonic() + 10.0
    while len(calls) < 3 and time.monotonic() < deadline:
        time.sleep(0.01)
    worker.stop()
    assert len(calls) >= 3, 'the thread kept reporting after the handler failed'
    assert worker.consumer_errors == 1 and 'no _worker yet' in worker.last_consumer_error
    assert 'status handler failed' in capfd.readouterr().err


def test_gripper_node_first_read_back_before_start_returns(rclpy_context, monkeypatch):
    """The I/O thread's first read-back (connected) may arrive before ServoWorker.start() returns; the close it
    commands must still reach the servo (it was lost, and the gripper faulted 3 s later, on a loaded machine)."""
    from rclpy.parameter import Parameter

    from hdi_detector.gripper.handover import HandoverState
    from hdi_detector.nodes.gripper_node import GripperNode

    real_start = ServoWorker.start

    def start_and_wait_for_the_first_status(self):
        real_start(self)
        deadline = time.monotonic() + 5.0
        while self.last.fault == 'not connected' and time.monotonic() < deadline:
            time.sleep(0.001)   # the worst scheduling: the caller resumes only after the thread has reported
        time.sleep(0.05)
        return self

    monkeypatch.setattr(ServoWorker, 'start', start_and_wait_for_the_first_status)
    node = GripperNode(context=rclpy_context, parameter_overrides=[Parameter('backend', value='none')])
    try:
        deadline = time.monotonic() + 5.0
        while node.state_machine.state != HandoverState.CARRYING and time.monotonic() < deadline:
            time.sleep(0.01)
        assert node.state_machine.state == HandoverState.CARRYING, node.state_machine.last_event
        assert node._worker.consumer_errors == 0
    finally:
        node._worker.stop()
        node.destroy_node()
