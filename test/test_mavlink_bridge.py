"""MavlinkBridge core without rclpy: decoding (units, frames, motor map), robustness, supervision, mocap out.

Messages are real pymavlink encodings parsed back (as the bridge receives them); the link supervision runs on
a fake monotonic clock, so the loss/recovery sequence is deterministic.
"""
from __future__ import annotations

import math
import socket
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import all as mavlink2

from hdi_detector.geometry import yaw_of
from hdi_detector.mavlink import frames
from hdi_detector.mavlink.bridge import MavlinkBridge
from hdi_detector.mavlink.samples import (BridgeConfig, ImuSample, LinkEvent, LinkState, MotorSample, PoseSample,
                                          SetpointSample)
from hdi_detector.mavlink.connection import parse_connection
from hdi_detector.mavlink.motors import POSITION_PRESERVING_MAP, MotorMapping
from hdi_detector.testing.autopilot_peer import AutopilotPeer

RX_S = 1000.0


class _Sink:
    """File-like target of a pymavlink MAVLink object: collects what it writes."""

    def __init__(self) -> None:
        self.data = bytearray()

    def write(self, buf: bytes) -> None:
        self.data += buf


def _encoder(system: int = 1, component: int = 1) -> mavlink2.MAVLink:
    return mavlink2.MAVLink(_Sink(), srcSystem=system, srcComponent=component)


def _wire(msg, mav: mavlink2.MAVLink | None = None):
    """Encode then parse back: a message exactly as the bridge receives it."""
    buf = msg.pack(mav or _encoder())
    parsed = mavlink2.MAVLink(None).parse_buffer(buf)
    assert parsed and len(parsed) == 1
    return parsed[0]


class FakeConnection:
    """Stands in for a pymavlink mavfile: queued incoming messages, recorded outgoing ones."""

    opened = 0

    def __init__(self, *_args) -> None:
        FakeConnection.opened += 1
        self.incoming: list = []
        self.out = _Sink()
        self.mav = mavlink2.MAVLink(self.out, srcSystem=1, srcComponent=192)
        self.closed = False

    def recv_msg(self):
        return self.incoming.pop(0) if self.incoming else None

    def select(self, _timeout_s: float) -> bool:
        return bool(self.incoming)

    def close(self) -> None:
        self.closed = True

    def sent(self) -> list:
        return mavlink2.MAVLink(None).parse_buffer(bytes(self.out.data)) or []


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _bridge(**overrides) -> tuple[MavlinkBridge, FakeClock]:
    clock = FakeClock()
    cfg = BridgeConfig(**{'connection': 'udpin:127.0.0.1:14999', 'target_system': 1, **overrides})
    bridge = MavlinkBridge(cfg, now_s=lambda: RX_S, monotonic_s=clock, connection_factory=FakeConnection)
    return bridge, clock


def _heartbeat(autopilot: int = 12, system: int = 1, component: int = 1, mav_type: int = 2):
    return _wire(_encoder(system, component).heartbeat_encode(mav_type, autopilot, 0, 0, 4), _encoder(system, component))


def _attitude(bridge: MavlinkBridge, boot_ms: int = 1000, q=(1.0, 0.0, 0.0, 0.0)):
    return bridge.handle(_wire(_encoder().attitude_quaternion_encode(boot_ms, *q, 0.1, 0.2, 0.3)), RX_S)


# ------------------------------------------------------------------------------------------ decoding
def test_highres_imu_is_converted_to_flu() -> None:
    bridge, _ = _bridge()
    msg = _wire(_encoder().highres_imu_encode(2_000_000, 0.5, -0.25, -9.81, 0.1, 0.2, -0.3,
                                              0, 0, 0, 0, 0, 0, 20, 0x3F))
    (out,) = bridge.handle(msg, RX_S)
    assert isinstance(out, ImuSample) and out.source == 'HIGHRES_IMU'
    np.testing.assert_allclose(out.linear_acceleration_mps2, [0.5, 0.25, 9.81], rtol=1e-6)  # +9.81 up at rest
    np.testing.assert_allclose(out.angular_velocity_rps, [0.1, -0.2, 0.3], rtol=1e-6)
    assert out.stamp_s == pytest.approx(RX_S)  # the first sample defines the offset


def test_scaled_imu_units_mg_and_mrad() -> None:
    bridge, _ = _bridge()
    msg = _wire(_encoder().scaled_imu_encode(3000, 100, -50, -1000, 10, 20, -30, 0, 0, 0))
    (out,) = bridge.handle(msg, RX_S)
    assert out.source == 'SCALED_IMU'
    np.testing.assert_allclose(out.linear_acceleration_mps2, [0.980665, 0.4903325, 9.80665], rtol=1e-9)
    np.testing.assert_allclose(out.angular_velocity_rps, [0.010, -0.020, 0.030], rtol=1e-9)
    # once HIGHRES_IMU arrives, SCALED_IMU is skipped (auto source), never both
    bridge.handle(_wire(_encoder().highres_imu_encode(3_000_000, 0, 0, -9.8, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)), RX_S)
    assert bridge.handle(msg, RX_S) == []
    assert bridge.counters['skipped_imu_not_selected'] == 1


def test_attitude_and_pose_in_enu() -> None:
    bridge, _ = _bridge()
    (att,) = _attitude(bridge, 1000, frames.q_wxyz_from_rpy(0.0, 0.0, 0.0))  # level, facing north
    assert yaw_of(att.q_wxyz) == pytest.approx(math.pi / 2, abs=1e-6)
    np.testing.assert_allclose(att.angular_velocity_rps, [0.1, -0.2, -0.3], rtol=1e-6)
    (pose,) = bridge.handle(_wire(_encoder().local_position_ned_encode(1010, 1.0, 2.0, -3.0, 0.1, 0.2, -0.5)), RX_S)
    assert isinstance(pose, PoseSample)
    np.testing.assert_allclose(pose.position_m, [2.0, 1.0, 3.0])       # 3 m up
    np.testing.assert_allclose(pose.velocity_mps, [0.2, 0.1, 0.5], rtol=1e-6)  # climbing
    np.testing.assert_allclose(pose.q_wxyz, att.q_wxyz)
    # a position far (1 s) from the newest attitude is not paired with it
    assert bridge.handle(_wire(_encoder().local_position_ned_encode(2010, 0, 0, 0, 0, 0, 0)), RX_S) == []
    assert bridge.counters['rejected_pose_stale_attitude'] == 1


def test_pose_needs_an_attitude_first() -> None:
    bridge, _ = _bridge()
    assert bridge.handle(_wire(_encoder().local_position_ned_encode(10, 0, 0, 0, 0, 0, 0)), RX_S) == []
    assert bridge.counters['rejected_pose_no_attitude'] == 1


def test_setpoint_position_and_yaw() -> None:
    bridge, _ = _bridge()
    mask = 0b0000_1001_1111_1000
    msg = _wire(_encoder().position_target_local_ned_encode(500, 1, mask, 4.0, -1.0, -2.0, 0, 0, 0, 0, 0, 0, 0.0, 0))
    (sp,) = bridge.handle(msg, RX_S)
    assert isinstance(sp, SetpointSample)
    np.testing.assert_allclose(sp.position_m, [-1.0, 4.0, 2.0])
    assert sp.yaw_rad == pytest.approx(math.pi / 2)                     # facing north
    # yaw ignored: hold the current heading (from the attitude)
    _attitude(bridge, 500, frames.q_wxyz_from_rpy(0.0, 0.0, math.pi / 2))  # NED east = ENU yaw 0
    msg = _wire(_encoder().position_target_local_ned_encode(510, 1, mask | 1024, 0, 0, -1, 0, 0, 0, 0, 0, 0, 0, 0))
    (sp,) = bridge.handle(msg, RX_S)
    assert sp.yaw_rad == pytest.approx(0.0, abs=1e-6)
    # velocity-only setpoints, NaN positions (PX4 altitude mode) and other frames are rejected, not guessed
    for frame, m, x in ((1, 0b111, 0.0), (1, 0, math.nan), (8, 0, 0.0)):
        bad = _wire(_encoder().position_target_local_ned_encode(520, frame, m, x, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0))
        assert bridge.handle(bad, RX_S) == []
    assert bridge.counters['rejected_setpoint_no_position'] == 2
    assert bridge.counters['rejected_setpoint_frame'] == 1


def test_implausible_values_are_rejected_not_passed_on() -> None:
    """Issue 20: a MAVLink setpoint z of -3e38 is finite and passed on as 3e38; values no vehicle produces
    (setpoints and positions beyond the flight volume, an IMU beyond any sensor range) are rejected, counted."""
    bridge, _ = _bridge()
    mask = 0b0000_1001_1111_1000
    for z, yaw in ((-3e38, 0.0), (5000.0, 0.0), (-2.0, 1e30)):
        msg = _wire(_encoder().position_target_local_ned_encode(500, 1, mask, 0.0, 0.0, z, 0, 0, 0, 0, 0, 0, yaw, 0))
        assert bridge.handle(msg, RX_S) == []
    assert bridge.counters['rejected_setpoint_out_of_range'] == 3
    _attitude(bridge, 600)
    for pos, vel in (((0.0, 0.0, -3e38), (0.0, 0.0, 0.0)), ((0.0, 0.0, -1.0), (1e6, 0.0, 0.0))):
        msg = _wire(_encoder().local_position_ned_encode(600, *pos, *vel))
        assert bridge.handle(msg, RX_S) == []
    assert bridge.counters['rejected_position_out_of_range'] == 2
    imu = _wire(_encoder().highres_imu_encode(1_000_000, 0.0, 0.0, -1e30, 0.0, 0.0, 0.0, 0, 0, 0, 0, 0, 0, 20, 0x3F))
    assert bridge.handle(imu, RX_S) == [] and bridge.counters['rejected_imu_out_of_range'] == 1


def test_default_bind_is_loopback() -> None:
    """The bridge listens on loopback unless told otherwise; 0.0.0.0 is recognised as every interface."""
    from hdi_detector.nodes.mavlink_bridge_node import MavlinkBridgeNodeParams

    assert BridgeConfig().connection == MavlinkBridgeNodeParams().connection == 'udpin:127.0.0.1:14540'
    assert not parse_connection(BridgeConfig().connection).listens_on_every_interface
    assert parse_connection('udpin:0.0.0.0:14540').listens_on_every_interface
    assert parse_connection('tcpin:0.0.0.0:5760').listens_on_every_interface
    assert not parse_connection('udpin:192.168.1.5:14540').listens_on_every_interface
    assert not parse_connection('udpout:0.0.0.0:14540').listens_on_every_interface


def test_motor_outputs_are_mapped_to_our_numbering() -> None:
    bridge, _ = _bridge()
    # PX4 quad-x outputs: 1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW
    pwm = [1100.0, 1200.0, 1300.0, 1400.0] + [900.0] * 28
    (out,) = bridge.handle(_wire(_encoder().actuator_output_status_encode(1_000_000, 4, pwm)), RX_S)
    assert isinstance(out, MotorSample)
    # default spin-preserving map (4, 2, 3, 1): ours 1 (CW) <- 4 (CW), 2 (CCW) <- 2, 3 (CW) <- 3, 4 (CCW) <- 1
    np.testing.assert_allclose(out.commands, [0.4, 0.2, 0.3, 0.1], atol=1e-6)
    cw, ccw = (out.commands[0] + out.commands[2]) / 2, (out.commands[1] + out.commands[3]) / 2
    assert cw == pytest.approx((0.3 + 0.4) / 2) and ccw == pytest.approx((0.1 + 0.2) / 2)  # PX4's CW = outputs 3, 4
    # fewer active outputs than the map needs: rejected
    assert bridge.handle(_wire(_encoder().actuator_output_status_encode(1_000_100, 3, pwm)), RX_S) == []
    assert bridge.counters['rejected_motor_inactive'] == 1


def test_servo_output_raw_with_position_map_and_clipping() -> None:
    bridge, _ = _bridge(motor_map=POSITION_PRESERVING_MAP, pwm_min_us=1100.0, pwm_max_us=1900.0)
    msg = _wire(_encoder().servo_output_raw_encode(1_000_000, 0, 1000, 1500, 1900, 2000, 0, 0, 0, 0))
    (out,) = bridge.handle(msg, RX_S)
    # position map (2, 4, 1, 3): ours 1 rear-left <- 2, 2 rear-right <- 4, 3 front-right <- 1, 4 front-left <- 3
    np.testing.assert_allclose(out.commands, [0.5, 1.0, 0.0, 1.0])  # 1000 and 2000 us clipped to [0, 1]
    assert out.source == 'SERVO_OUTPUT_RAW'
    unused = _wire(_encoder().servo_output_raw_encode(1_000_100, 0, 1500, 1500, 65535, 1500, 0, 0, 0, 0))
    assert bridge.handle(unused, RX_S) == []  # a mapped channel reads UINT16_MAX = not in use
    assert bridge.counters['rejected_motor_channels'] == 1
    stopped = _wire(_encoder().servo_output_raw_encode(1_000_200, 0, 0, 0, 0, 0, 0, 0, 0, 0))
    (out,) = bridge.handle(stopped, RX_S)  # 0 us = no pulse (disarmed): motors stopped
    np.testing.assert_array_equal(out.commands, [0.0, 0.0, 0.0, 0.0])


def test_motor_mapping_round_trip_and_validation() -> None:
    mapping = MotorMapping(1000.0, 2000.0)
    commands = [0.1, 0.2, 0.3, 0.4]
    np.testing.assert_allclose(mapping.commands(mapping.outputs(commands)), commands)
    for bad in ({'pwm_min_us': 2000.0, 'pwm_max_us': 1000.0}, {'motor_map': (1, 1, 2, 3)},
                {'motor_map': (0, 1, 2, 3)}, {'motor_map': (1, 2, 3)}):
        with pytest.raises(ValueError):
            MotorMapping(**bad)


# ---------------------------------------------------------------------------------------- robustness
def test_malformed_foreign_and_unexpected_messages_are_counted_never_fatal() -> None:
    bridge, _ = _bridge()
    good = _encoder().highres_imu_encode(1, 0, 0, -9.8, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0).pack(_encoder())
    corrupted = bytearray(good)
    corrupted[12] ^= 0xFF  # payload byte flipped: CRC fails
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    parsed = parser.parse_buffer(bytes(corrupted) + b'\x00garbage' + good) or []
    outputs = [o for m in parsed for o in bridge.handle(m, RX_S)]
    assert bridge.counters['bad_data'] >= 1
    assert sum(isinstance(o, ImuSample) for o in outputs) == 1  # the good frame after the junk still decodes

    nan_imu = _wire(_encoder().highres_imu_encode(2, math.nan, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0))
    assert bridge.handle(nan_imu, RX_S) == [] and bridge.counters['rejected_imu_nonfinite'] == 1
    zero_q = _wire(_encoder().attitude_quaternion_encode(3, 0, 0, 0, 0, 0, 0, 0))
    assert bridge.handle(zero_q, RX_S) == [] and bridge.counters['rejected_attitude_bad_quaternion'] == 1
    other_system = _wire(_encoder(7, 1).highres_imu_encode(4, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0), _encoder(7, 1))
    assert bridge.handle(other_system, RX_S) == [] and bridge.counters['foreign'] == 1
    unhandled = _wire(_encoder().attitude_encode(5, 0, 0, 0, 0, 0, 0))
    assert bridge.handle(unhandled, RX_S) == [] and bridge.counters['unhandled'] == 1

    class Broken:  # an object that is not a MAVLink message at all
        def get_type(self):
            raise RuntimeError('boom')
    assert bridge.handle(Broken(), RX_S) == [] and bridge.counters['rejected_decode_error'] == 1


def test_connection_strings() -> None:
    assert parse_connection('udpin:0.0.0.0:14540').kind == 'udpin'
    assert parse_connection('udp:0.0.0.0:14540').device == 'udpin:0.0.0.0:14540'
    assert parse_connection('udpout:192.168.1.5:14555').kind == 'udpout'
    assert parse_connection('tcp:127.0.0.1:5760').kind == 'tcp'
    spec = parse_connection('/dev/ttyACM0', 57600)
    assert (spec.kind, spec.device, spec.baud) == ('serial', '/dev/ttyACM0', 57600)
    spec = parse_connection('serial:/dev/ttyUSB0:921600')
    assert (spec.device, spec.baud) == ('/dev/ttyUSB0', 921600)
    assert parse_connection('/dev/ttyUSB1,115200').baud == 115200
    for bad in ('', 'udpin:14540', 'tcp:host:99999', 'http://x', 'udpin:0.0.0.0:port'):
        with pytest.raises(ValueError):
            parse_connection(bad)


def test_unopenable_serial_device_is_retried_not_fatal() -> None:
    clock = FakeClock()
    bridge = MavlinkBridge(BridgeConfig(connection='/dev/ttyDOES_NOT_EXIST', reconnect_period_s=0.5),
                           monotonic_s=clock)
    assert bridge.supervise() == [] and not bridge.connected
    assert bridge.counters['open_failures'] == 1 and bridge.state == LinkState.DISCONNECTED
    bridge.supervise()  # within the retry period: no new attempt
    assert bridge.counters['open_failures'] == 1
    clock.t = 0.6
    bridge.supervise()
    assert bridge.counters['open_failures'] == 2
    assert bridge.poll() == []


# --------------------------------------------------------------------------------------- supervision
def test_link_loss_and_recovery_on_a_fake_clock() -> None:
    bridge, clock = _bridge(heartbeat_timeout_s=1.5, reconnect_period_s=0.5,
                            message_rates_hz={'HIGHRES_IMU': 250.0})
    FakeConnection.opened = 0
    assert bridge.supervise() == [] and bridge.state == LinkState.WAITING
    conn = bridge._conn
    (event,) = bridge.handle(_heartbeat(), RX_S)
    assert isinstance(event, LinkEvent) and event.state == LinkState.UP
    # link up: our heartbeat went out, and the requested stream rate (MAV_CMD_SET_MESSAGE_INTERVAL, 4000 us)
    sent = conn.sent()
    assert [m.get_type() for m in sent].count('HEARTBEAT') == 1
    (cmd,) = [m for m in sent if m.get_type() == 'COMMAND_LONG']
    assert (cmd.command, cmd.param1, cmd.param2) == (511, 105.0, 4000.0)
    clock.t = 1.4
    assert bridge.supervise() == []
    clock.t = 1.6  # 1.6 s without a heartbeat > 1.5 s timeout
    (lost,) = bridge.supervise()
    assert lost.state == LinkState.LOST and bridge.counters['link_losses'] == 1
    clock.t = 2.2
    bridge.supervise()  # reconnect: the connection is reopened
    assert conn.closed and FakeConnection.opened == 2 and bridge.counters['reconnects'] == 1
    (up,) = bridge.handle(_heartbeat(), RX_S)
    assert up.state == LinkState.UP and 'recovered' in up.message and bridge.counters['recoveries'] == 1
    status = bridge.status()
    assert status.state == LinkState.UP and status.target == (1, 1) and status.autopilot == 'PX4'


def test_only_the_target_autopilot_heartbeat_counts() -> None:
    bridge, _ = _bridge(target_system=0)  # lock onto the first autopilot
    assert bridge.handle(_heartbeat(autopilot=8, system=255, component=190, mav_type=6), RX_S) == []  # a GCS
    assert bridge.state != LinkState.UP and bridge.counters['foreign_heartbeats'] == 1
    (up,) = bridge.handle(_heartbeat(autopilot=3, system=2, component=1), RX_S)  # ArduPilot, system 2
    assert bridge.status().target == (2, 1) and bridge.autopilot == 'ArduPilot'
    assert bridge.handle(_heartbeat(system=3), RX_S) == [] and bridge.counters['foreign_heartbeats'] == 2


def test_timesync_request_is_answered_with_ros_time() -> None:
    bridge, _ = _bridge()
    bridge.supervise()
    bridge.handle(_wire(_encoder().timesync_encode(0, 123456789)), RX_S)
    (reply,) = [m for m in bridge._conn.sent() if m.get_type() == 'TIMESYNC']
    assert reply.ts1 == 123456789 and reply.tc1 == int(RX_S * 1e9)
    bridge.handle(_wire(_encoder().timesync_encode(5, 6)), RX_S)  # a reply to someone else: not answered
    assert bridge.counters['timesync_replies'] == 1


def test_mocap_forwarding_as_att_pos_mocap_in_ned() -> None:
    bridge, _ = _bridge()
    bridge.supervise()
    q_enu = frames.q_wxyz_from_yaw(math.pi / 2)  # facing north in ENU = NED yaw 0
    assert bridge.send_mocap(12.5, (1.0, 2.0, 3.0), q_enu)
    (mocap,) = [m for m in bridge._conn.sent() if m.get_type() == 'ATT_POS_MOCAP']
    assert mocap.time_usec == 12_500_000
    np.testing.assert_allclose([mocap.x, mocap.y, mocap.z], [2.0, 1.0, -3.0])
    np.testing.assert_allclose(mocap.q, [1.0, 0.0, 0.0, 0.0], atol=1e-6)
    assert math.isnan(mocap.covariance[0])
    assert not bridge.send_mocap(1.0, (math.nan, 0, 0), q_enu) and not bridge.send_mocap(1.0, (0, 0, 0), (0, 0, 0, 0))
    assert bridge.counters['rejected_mocap_nonfinite'] == 1 and bridge.counters['rejected_mocap_bad_quaternion'] == 1


def test_config_validation() -> None:
    for bad in ({'imu_source': 'gps'}, {'motor_source': 'x'}, {'heartbeat_timeout_s': 0.0},
                {'message_rates_hz': {'NOT_A_MESSAGE': 1.0}}):
        with pytest.raises(ValueError):
            BridgeConfig(**bad)


# ------------------------------------------------------------------------------- real loopback UDP
def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _poll_until(bridge: MavlinkBridge, predicate, timeout_s: float = 5.0) -> list:
    got: list = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        bridge.wait(0.01)
        got += bridge.poll()
        got += bridge.supervise()
        if predicate(got):
            break
    return got


def test_udp_loopback_stream_garbage_loss_and_recovery() -> None:
    port = _free_udp_port()
    bridge = MavlinkBridge(BridgeConfig(connection=f'udpin:127.0.0.1:{port}', heartbeat_timeout_s=0.3,
                                        reconnect_period_s=0.1))
    peer = AutopilotPeer(f'udpout:127.0.0.1:{port}')
    try:
        bridge.open()
        peer.heartbeat()
        peer.conn.port.sendto(b'\xfd\x09not mavlink at all', ('127.0.0.1', port))  # junk datagram
        for k in range(20):
            peer.send_imu(10.0 + k * 1e-3, (0.0, 0.0, 0.1), (0.0, 0.0, 9.81))
        got = _poll_until(bridge, lambda g: sum(isinstance(o, ImuSample) for o in g) >= 20)
        imus = [o for o in got if isinstance(o, ImuSample)]
        assert len(imus) == 20 and bridge.state == LinkState.UP
        np.testing.assert_allclose(imus[0].linear_acceleration_mps2, [0.0, 0.0, 9.81], rtol=1e-6)
        assert bridge.counters['bad_data'] >= 1
        # the bridge heartbeats back to the peer's address
        msgs = []
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline and not any(m.get_type() == 'HEARTBEAT' for m in msgs):
            peer.conn.select(0.05)
            msgs += peer.drain()
        assert any(m.get_type() == 'HEARTBEAT' and m.get_srcComponent() == 192 for m in msgs)
        # the peer goes silent: the link is lost, then recovers when heartbeats resume
        got = _poll_until(bridge, lambda g: any(isinstance(o, LinkEvent) and o.state == LinkState.LOST for o in g))
        assert bridge.state == LinkState.LOST
        _poll_until(bridge, lambda _g: bridge.counters['reconnects'] >= 1)  # the socket is reopened while lost
        assert bridge.counters['reconnects'] >= 1
        got = []
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and bridge.state != LinkState.UP:
            peer.heartbeat()
            got += _poll_until(bridge, lambda g: bool(g), timeout_s=0.05)
        assert bridge.state == LinkState.UP and bridge.counters['recoveries'] == 1
    finally:
        peer.close()
        bridge.close()


def test_serial_device_path_on_a_pty() -> None:
    import os
    import tty
    master, slave = os.openpty()
    tty.setraw(slave)
    bridge = MavlinkBridge(BridgeConfig(connection=os.ttyname(slave), baud=921600, target_system=1))

    class PtyWriter:
        def write(self, buf: bytes) -> None:
            os.write(master, buf)
    mav = mavlink2.MAVLink(PtyWriter(), srcSystem=1, srcComponent=1)
    try:
        assert bridge.open() and bridge.spec.kind == 'serial'
        mav.heartbeat_send(2, 12, 0, 0, 4)
        os.write(master, b'line noise \x00\xff')  # a serial link's junk: the stream parser resynchronises
        for k in range(10):
            mav.highres_imu_send(k * 1000, 0, 0, -9.8, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        got = _poll_until(bridge, lambda g: sum(isinstance(o, ImuSample) for o in g) >= 10, timeout_s=3.0)
        assert sum(isinstance(o, ImuSample) for o in got) == 10
        assert bridge.state == LinkState.UP and bridge.counters['bad_data'] >= 1
    finally:
        bridge.close()
        os.close(master)
        os.close(slave)


def test_tcp_client_connection() -> None:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        port = s.getsockname()[1]
    peer = AutopilotPeer(f'tcpin:127.0.0.1:{port}')  # the autopilot listens (ArduPilot SITL: tcp:5760)
    bridge = MavlinkBridge(BridgeConfig(connection=f'tcp:127.0.0.1:{port}', target_system=1))
    try:
        assert bridge.open()
        got: list = []
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and not any(isinstance(o, ImuSample) for o in got):
            peer.drain()  # accepts the connection
            peer.heartbeat()
            peer.send_imu(1.0, (0.0, 0.0, 0.0), (0.0, 0.0, 9.81))
            got += _poll_until(bridge, lambda g: bool(g), timeout_s=0.05)
        assert any(isinstance(o, ImuSample) for o in got) and bridge.state == LinkState.UP
    finally:
        bridge.close()
        peer.close()


def test_autopilot_reboot_is_reported() -> None:
    bridge, _ = _bridge()
    imu = _encoder()
    bridge.handle(_wire(imu.highres_imu_encode(600_000_000, 0, 0, -9.8, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)), RX_S)
    (out,) = bridge.handle(_wire(imu.highres_imu_encode(2_000_000, 0, 0, -9.8, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)),
                           RX_S + 5.0)  # boot time 600 s -> 2 s: a reboot
    assert bridge.status().counters['autopilot_reboots'] == 1
    assert out.stamp_s == pytest.approx(RX_S + 5.0)


def test_simulated_flight_through_the_bridge_feeds_the_estimator_consistently() -> None:
    """sim truth (ENU/FLU) -> PX4-style MAVLink (NED/FRD) -> bridge -> Estimator: the estimate matches the truth."""
    from hdi_detector.estimation import Estimator, EstimatorParams
    from hdi_detector.testing.autopilot_peer import BufferLink, flight_log_schedule, send_scheduled
    from hdi_detector.sim import load_scenario, run_scenario

    yaw_rad = 0.8
    log = run_scenario(load_scenario({'duration_s': 2.0, 'setpoints': [
        {'t_s': 0.0, 'position_m': [0.5, -0.3, 1.2], 'yaw_rad': yaw_rad}]}), seed=5)
    link = BufferLink()
    peer = AutopilotPeer(link)
    bridge, _ = _bridge()
    estimator = Estimator(EstimatorParams())
    parser = mavlink2.MAVLink(None)
    last = None
    counts = {'imu': 0, 'pose': 0, 'motors': 0, 'setpoint': 0}
    for item in flight_log_schedule(log, boot_start_s=50.0):
        send_scheduled(peer, item)
        for msg in parser.parse_buffer(link.take()) or []:
            rx_s = item.boot_s + 1000.0  # a constant 1000 s clock offset, no latency
            for out in bridge.handle(msg, rx_s):
                if isinstance(out, ImuSample):
                    counts['imu'] += 1
                    last = estimator.update_imu(out.stamp_s, out.angular_velocity_rps, out.linear_acceleration_mps2)
                elif isinstance(out, PoseSample):
                    counts['pose'] += 1
                    estimator.update_mocap(out.stamp_s, out.position_m, out.q_wxyz)
                elif isinstance(out, MotorSample):
                    counts['motors'] += 1
                elif isinstance(out, SetpointSample):
                    counts['setpoint'] += 1
                    assert out.yaw_rad == pytest.approx(yaw_rad, abs=1e-6)
    assert counts == {'imu': log.imu.stamp_s.size, 'pose': log.mocap.stamp_s.size,
                      'motors': log.motors.stamp_s.size, 'setpoint': log.setpoint.stamp_s.size}
    assert bridge.counters['rejected'] == 0
    assert last is not None and last.stamp_s == pytest.approx(50.0 + log.imu.stamp_s[-1] + 1000.0)
    true_q = log.truth.q_wxyz[-1]
    assert yaw_of(last.q_wxyz) == pytest.approx(yaw_of(true_q), abs=0.03)
    np.testing.assert_allclose(last.position_m, log.truth.position_m[-1], atol=0.03)
    tilt = np.degrees(np.arccos(min(1.0, abs(float(np.dot(last.q_wxyz, true_q))))) * 2)
    assert tilt < 2.0  # the whole attitude, not just yaw, agrees with the truth


def test_udpout_bridge_is_answered_after_its_heartbeat() -> None:
    port = _free_udp_port()
    peer = AutopilotPeer(f'udpin:127.0.0.1:{port}')  # the autopilot listens and answers whoever spoke
    bridge = MavlinkBridge(BridgeConfig(connection=f'udpout:127.0.0.1:{port}', target_system=1))
    try:
        bridge.supervise()  # opens, and sends our HEARTBEAT: the peer learns our address from it
        got: list = []
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and not any(isinstance(o, ImuSample) for o in got):
            peer.drain()
            peer.heartbeat()
            peer.send_imu(2.0, (0.0, 0.0, 0.0), (0.0, 0.0, 9.81))
            got += _poll_until(bridge, lambda g: bool(g), timeout_s=0.05)
        assert any(isinstance(o, ImuSample) for o in got) and bridge.state == LinkState.UP
    finally:
        bridge.close()
        peer.close()
