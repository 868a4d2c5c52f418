"""DynamixelGripper (real dynamixel-sdk, real pty device) against the simulated AX-12A."""
from __future__ import annotations

import time

import pytest

from hdi_detector.gripper import ax12_protocol as p
from hdi_detector.gripper.ax12_sim import Ax12Model, Ax12PtyServer
from hdi_detector.gripper.config import DynamixelConfig
from hdi_detector.gripper.dynamixel_gripper import DynamixelGripper

CLOSED, OPEN = 420, 620


@pytest.fixture
def servo():
    server = Ax12PtyServer(Ax12Model(initial_position=CLOSED)).start()
    yield server
    server.unplug()


def make(server: Ax12PtyServer, **kw) -> DynamixelGripper:
    # A generous latency term: the sim thread shares two loaded cores with the tests.
    cfg = dict(port=server.device, open_position=OPEN, closed_position=CLOSED, latency_timer_ms=10.0)
    cfg.update(kw)
    return DynamixelGripper(DynamixelConfig(**cfg))


def poll_until(g: DynamixelGripper, pred, max_polls: int = 400):
    status = g.poll()
    for _ in range(max_polls):
        if pred(status):
            return status
        time.sleep(0.005)
        status = g.poll()
    return status


def test_connect_configures_the_servo_and_open_is_read_back(servo):
    g = make(servo, moving_speed=300, torque_limit=400)
    status = g.connect()
    assert status.connected and not status.fault, status
    assert servo.model.read('torque_enable') == 1 and servo.model.read('torque_limit') == 400
    assert servo.model.read('moving_speed') == 300
    assert status.present_position == CLOSED
    status = g.command_open()
    assert not status.fault and status.goal_position == OPEN
    status = poll_until(g, lambda s: s.is_open)
    assert status.is_open and abs(status.present_position - OPEN) <= g.config.position_tolerance
    assert status.servo_error == 0
    closing = g.command_close()
    assert closing.goal_position == CLOSED and not closing.is_closed
    moving = poll_until(g, lambda s: s.moving)
    assert moving.present_load < 0  # closing = clockwise = negative load direction
    assert poll_until(g, lambda s: s.is_closed).is_closed


@pytest.mark.parametrize('corrupt,recovers', [(1, True), (2, True), (3, False)])
def test_corrupted_status_checksum_is_retried(servo, corrupt, recovers):
    g = make(servo)
    assert not g.connect().fault
    servo.model.corrupt_status_count = corrupt
    status = g.poll()
    if recovers:
        assert not status.fault and g.counters['recovered_by_retry'] == 1
    else:
        assert 'rx corrupt' in status.comm_error and not status.fault and status.connected
    assert g.counters['rx corrupt (bad status packet)'] == corrupt


@pytest.mark.parametrize('mode,counter', [('reply', 'servo_checksum_error'), ('drop', 'rx timeout (no status packet)')])
def test_corrupted_instruction_checksum_is_resent(mode, counter):
    with Ax12PtyServer(Ax12Model(initial_position=CLOSED, bad_checksum=mode)) as server:
        g = make(server)
        assert not g.connect().fault
        port = g._port
        original = port.writePort
        sent = []

        def corrupt_first(packet):
            packet = list(packet)
            if not sent:
                packet[-1] ^= 0x01
            sent.append(packet)
            return original(packet)

        port.writePort = corrupt_first
        status = g.command_open()
        assert not status.fault and status.goal_position == OPEN
        assert g.counters[counter] == 1 and server.model.counters['bad_checksum'] == 1


def test_unplugged_port_is_a_fault_at_once_and_reconnect_reports_it(servo):
    g = make(servo)
    assert not g.connect().fault
    servo.unplug()
    t0 = time.monotonic()
    status = g.poll()
    lost_s = time.monotonic() - t0
    assert not status.connected and 'failed' in status.fault
    assert lost_s < 1.0  # bounded (the figure itself is in bench_gripper.py)
    again = g.connect()
    assert not again.connected and 'cannot open serial port' in again.fault
    assert 'not connected' in g.command_open().fault


def test_missing_port():
    g = DynamixelGripper(DynamixelConfig(port='/dev/hdi_no_such_port'))
    status = g.connect()
    assert not status.connected and 'cannot open serial port /dev/hdi_no_such_port' in status.fault


def test_wrong_id_and_wrong_baud_are_clear_faults(servo):
    wrong_id = make(servo, servo_id=7, retries=2)
    status = wrong_id.connect()
    assert not status.connected and 'servo ID 7' in status.fault and 'wrong ID' in status.fault
    wrong_baud = make(servo, baud=57600, retries=2)
    status = wrong_baud.connect()
    assert not status.connected and 'rx timeout' in status.fault
    assert servo.counters['wrong_baud_bytes'] > 0


def test_wrong_model_and_bad_configuration_are_refused():
    with Ax12PtyServer(Ax12Model(model_number=18)) as server:
        status = make(server).connect()
        assert not status.connected and 'model 18' in status.fault
    with Ax12PtyServer(Ax12Model()) as server:
        server.model.poke(p.ADDR_STATUS_RETURN_LEVEL, 1)
        assert 'status return level is 1' in make(server).connect().fault
    with Ax12PtyServer(Ax12Model()) as server:
        server.model.poke(p.ADDR_CCW_ANGLE_LIMIT, 600, size=2)
        assert 'outside the servo angle limits 0..600' in make(server).connect().fault
    with Ax12PtyServer(Ax12Model()) as server:
        server.model.poke(p.ADDR_CCW_ANGLE_LIMIT, 0, size=2)
        assert 'wheel mode' in make(server).connect().fault


def test_angle_limit_error_byte_on_a_command(servo):
    g = make(servo)
    assert not g.connect().fault
    servo.model.poke(p.ADDR_CCW_ANGLE_LIMIT, 600, size=2)  # somebody changed it behind our back
    status = g.command_open()
    assert 'rejected' in status.fault and 'angle limit' in status.fault
    assert status.servo_error == p.ERR_ANGLE_LIMIT


def test_overload_error_byte_is_a_fault_and_reconnect_rearms(servo):
    servo.model.overload_at = 500
    g = make(servo)
    assert not g.connect().fault
    g.command_open()
    status = poll_until(g, lambda s: bool(s.fault))
    assert 'overload' in status.fault and status.servo_error & p.ERR_OVERLOAD
    assert not status.is_open and status.present_position == 500
    rearmed = g.connect()  # rewrites the torque limit: the AX-12A's way out of an alarm shutdown
    assert not rearmed.fault and servo.model.read('torque_enable') == 1


def test_short_status_packet_is_a_communication_error_not_a_fault(servo):
    # A partial answer is a timing miss on the line (a loaded host reads early): reported as a comm error,
    # which ServoWorker escalates only when it repeats; the next poll reads the servo as before.
    g = make(servo, retries=1)
    assert not g.connect().fault
    servo.model.short_status_count = 1
    status = g.poll()
    assert 'short read' in status.comm_error and not status.fault and status.connected
    assert g.counters['short_read'] == 1
    again = g.poll()
    assert not again.comm_error and not again.fault and again.present_position == status.present_position
    # With retries the read is asked again after the line settles: one short packet costs nothing.
    g2 = make(servo, retries=3)
    assert not g2.connect().fault
    servo.model.short_status_count = 1
    ok = g2.poll()
    assert not ok.comm_error and not ok.fault and g2.counters['short_read'] == 1


def test_silent_servo_times_out_within_bounded_time(servo):
    g = make(servo, retries=3)   # the generous latency term: a loaded machine must not fail the connect
    assert not g.connect().fault
    servo.model.silent = True
    status = g.poll()
    assert 'no valid answer' in status.comm_error and status.connected and not status.fault
    servo.model.silent = False
    assert not g.poll().comm_error


def test_jammed_gripper_never_reads_back_open(servo):
    servo.model.jam_at = 520
    g = make(servo)
    g.connect()
    g.command_open()
    status = poll_until(g, lambda s: s.present_position == 520 and s.present_load > 0.3)
    assert status.present_position == 520 and not status.is_open and status.moving and not status.fault


def test_config_validation():
    with pytest.raises(ValueError):
        DynamixelConfig(open_position=1024)
    with pytest.raises(ValueError):
        DynamixelConfig(open_position=500, closed_position=510)
    with pytest.raises(ValueError):
        DynamixelConfig(torque_limit=0)


def test_goal_written_by_someone_else_is_a_fault(servo):
    """Issue 20: a forged goal-position write on the serial line opened the servo while the node said
    'carrying'. The read-back goal is compared with the last goal this driver wrote: any other is a fault."""
    g = make(servo)
    assert not g.connect().fault
    assert not g.command_close().fault
    assert not poll_until(g, lambda s: s.is_closed).fault
    servo.model.poke(p.ADDR_GOAL_POSITION, OPEN, size=2)  # the forged write
    status = g.poll()
    assert 'written by someone else' in status.fault and not status.is_open and not status.is_closed
    assert g.counters['goal_mismatch'] == 1
    # A reconnect forgets the commanded goal; the next command sets it again.
    assert not g.connect().fault
    assert not g.command_close().fault
