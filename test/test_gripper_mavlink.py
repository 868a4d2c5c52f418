"""MavlinkGripper against a pymavlink peer (a stand-in flight controller) on loopback UDP (127.0.0.1 only)."""
from __future__ import annotations

import threading
import time

import pytest

from hdi_detector.gripper.config import MavlinkGripperConfig
from hdi_detector.gripper.mavlink_gripper import MavlinkGripper
from pymavlink import mavutil  # after mavlink_gripper chose MAVLink 2

ML = mavutil.mavlink


class VehiclePeer:
    """Answers COMMAND_LONG like an autopilot; ``mode``: ack, nack, silent, in_progress, drop_first, busy_first."""

    def __init__(self, mode: str = 'ack', heartbeat: bool = True) -> None:
        self.mode = mode
        self.heartbeat = heartbeat
        self.conn = mavutil.mavlink_connection('udpin:127.0.0.1:0', source_system=1, source_component=1)
        self.port = self.conn.port.getsockname()[1]
        self.commands: list[tuple[int, int, float, float]] = []  # command, confirmation, param1, param2
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> 'VehiclePeer':
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.conn.close()

    def _run(self) -> None:
        last_hb = 0.0
        while not self._stop.is_set():
            if self.heartbeat and time.monotonic() - last_hb > 0.1:
                self.conn.mav.heartbeat_send(ML.MAV_TYPE_QUADROTOR, ML.MAV_AUTOPILOT_PX4, 0, 0, ML.MAV_STATE_ACTIVE)
                last_hb = time.monotonic()
            msg = self.conn.recv_match(type='COMMAND_LONG', blocking=True, timeout=0.02)
            if msg is None:
                continue
            self.commands.append((msg.command, msg.confirmation, msg.param1, msg.param2))
            n = len(self.commands)
            if self.mode == 'silent' or (self.mode == 'drop_first' and n == 1):
                continue
            if self.mode == 'nack':
                self.conn.mav.command_ack_send(msg.command, ML.MAV_RESULT_DENIED)
            elif self.mode == 'busy_first' and n == 1:
                self.conn.mav.command_ack_send(msg.command, ML.MAV_RESULT_TEMPORARILY_REJECTED)
            elif self.mode == 'in_progress':
                self.conn.mav.command_ack_send(msg.command, ML.MAV_RESULT_IN_PROGRESS)
                time.sleep(0.05)
                self.conn.mav.command_ack_send(msg.command, ML.MAV_RESULT_ACCEPTED)
            else:
                self.conn.mav.command_ack_send(msg.command, ML.MAV_RESULT_ACCEPTED)


def gripper(peer: VehiclePeer, **kw) -> MavlinkGripper:
    cfg = dict(connection=f'udpout:127.0.0.1:{peer.port}', ack_timeout_s=0.15, retries=3, heartbeat_timeout_s=2.0)
    cfg.update(kw)
    return MavlinkGripper(MavlinkGripperConfig(**cfg))


def test_do_gripper_release_and_grab_are_acknowledged():
    with VehiclePeer('ack') as peer:
        g = gripper(peer)
        assert not g.connect().fault
        status = g.command_open()
        assert not status.fault and status.is_open
        assert peer.commands[-1] == (ML.MAV_CMD_DO_GRIPPER, 0, 1.0, float(ML.GRIPPER_ACTION_RELEASE))
        status = g.command_close()
        assert status.is_closed and peer.commands[-1][3] == float(ML.GRIPPER_ACTION_GRAB)
        assert not g.poll().fault
        g.disconnect()


def test_do_set_servo_sends_the_open_pwm():
    with VehiclePeer('ack') as peer:
        g = gripper(peer, command='servo', servo_instance=10, open_pwm_us=1950)
        g.connect()
        assert g.command_open().is_open
        assert peer.commands[-1] == (ML.MAV_CMD_DO_SET_SERVO, 0, 10.0, 1950.0)


def test_nack_is_a_fault_without_retrying():
    with VehiclePeer('nack') as peer:
        g = gripper(peer)
        g.connect()
        status = g.command_open()
        assert not status.is_open and 'DENIED' in status.fault
        assert len(peer.commands) == 1


def test_no_answer_is_retried_with_confirmation_then_a_fault():
    with VehiclePeer('silent') as peer:
        g = gripper(peer, retries=3)
        g.connect()
        status = g.command_open()
        assert not status.is_open and 'no COMMAND_ACK after 3 tries' in status.fault
        assert [c[1] for c in peer.commands] == [0, 1, 2]


@pytest.mark.parametrize('mode', ['drop_first', 'busy_first', 'in_progress'])
def test_lost_first_ack_temporarily_rejected_and_in_progress_end_accepted(mode):
    with VehiclePeer(mode) as peer:
        g = gripper(peer)
        g.connect()
        assert g.command_open().is_open


def test_no_heartbeat_is_a_connect_fault_and_a_lost_link_a_poll_fault():
    with VehiclePeer('ack', heartbeat=False) as peer:
        status = gripper(peer, heartbeat_timeout_s=0.3).connect()
        assert not status.connected and 'no HEARTBEAT' in status.fault
    with VehiclePeer('ack') as peer:
        g = gripper(peer, heartbeat_timeout_s=0.3)
        assert not g.connect().fault
        peer.heartbeat = False
        status = g.poll()
        for _ in range(100):
            if status.fault:
                break
            time.sleep(0.01)
            status = g.poll()
        assert 'no HEARTBEAT from the vehicle' in status.fault


def test_bad_connection_string_is_a_fault():
    status = MavlinkGripper(MavlinkGripperConfig(connection='/dev/hdi_no_such_tty,57600')).connect()
    assert not status.connected and 'cannot open MAVLink connection' in status.fault


def test_config_source_component_is_pymavlinks_onboard_computer():
    """gripper/config.py states MAV_COMP_ID_ONBOARD_COMPUTER without importing pymavlink: it must be the value."""
    from hdi_detector.gripper.config import MAV_COMP_ID_ONBOARD_COMPUTER

    assert MAV_COMP_ID_ONBOARD_COMPUTER == ML.MAV_COMP_ID_ONBOARD_COMPUTER == MavlinkGripperConfig().source_component
