"""gripper_node over real DDS on loopback, driving the simulated AX-12A through a real pty with the real SDK."""
from __future__ import annotations

import re
import signal
import subprocess
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor

from hdi_detector.gripper.ax12_sim import Ax12Model, Ax12PtyServer

WAIT_S = 30.0  # generous: a loaded machine starts rclpy slowly; never a timing assertion
CLOSED, OPEN = 420, 620
PEER_NAME, PEER_MODEL, N_STEPS = 'gripper_test_peer', 'peer-model', 5


def _start_node(python_exe, ros_env, tmp_path: Path, port: str, *params: str):
    log = tmp_path / f'gripper_{time.monotonic_ns()}.log'
    args = [python_exe, '-m', 'hdi_detector.nodes.gripper_node', '--ros-args',
            '-p', 'backend:=dynamixel', '-p', f'port:={port}', '-p', f'open_position:={OPEN}',
            '-p', f'closed_position:={CLOSED}', '-p', 'latency_timer_ms:=10.0', '-p', 'reconnect_period_s:=0.2',
            '-p', 'hold_time_s:=1.0', '-p', 'max_detection_age_s:=1.0',
            # The test peer is the trusted chain here: it publishes detection and odom, as model PEER_MODEL.
            '-p', f'detector_node:=/{PEER_NAME}', '-p', f'estimator_node:=/{PEER_NAME}',
            '-p', f'accepted_model_id:={PEER_MODEL}', '-p', f'confirmation_steps:={N_STEPS}']
    for p in params:
        args += ['-p', p]
    fh = open(log, 'w')
    return subprocess.Popen(args, env=ros_env, stdout=fh, stderr=subprocess.STDOUT), log, fh


def _stop(proc: subprocess.Popen, fh) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    fh.close()
    return proc.returncode


class Peer:
    """Publishes detection + odom, collects gripper/state and control/hold_position, calls the services."""

    def __init__(self, ctx) -> None:
        from hdi_detector_msgs.msg import Detection, GripperState
        from nav_msgs.msg import Odometry
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
        from std_msgs.msg import Bool
        from std_srvs.srv import Trigger

        self.Detection, self.Odometry, self.Trigger = Detection, Odometry, Trigger
        self.node = rclpy.create_node(PEER_NAME, context=ctx)
        self.pub_det = self.node.create_publisher(Detection, 'detection', 100)
        self.pub_odom = self.node.create_publisher(Odometry, 'odom', qos_profile_sensor_data)
        self.states: list = []
        self.holds: list[bool] = []
        self.node.create_subscription(GripperState, 'gripper/state', self.states.append, 100)
        from diagnostic_msgs.msg import DiagnosticArray
        self.diagnostics: list = []
        self.node.create_subscription(DiagnosticArray, 'diagnostics', self.diagnostics.append, 10)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.node.create_subscription(Bool, 'control/hold_position', lambda m: self.holds.append(m.data), latched)
        self.release = self.node.create_client(Trigger, 'gripper/release')
        self.reload = self.node.create_client(Trigger, 'gripper/reload')
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(self.node)
        self._last_odom = 0.0
        self.speed_mps = 0.0  # the odometry this peer publishes (0: hovering)

    @property
    def state(self):
        return self.states[-1] if self.states else None

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self._odom_tick()
            self.executor.spin_once(timeout_sec=0.01)

    def _odom_tick(self) -> None:
        if time.monotonic() - self._last_odom >= 0.05:
            self.odom(self.speed_mps)
            self._last_odom = time.monotonic()

    def odom(self, speed_mps: float, offset_s: float = 0.0) -> None:
        msg = self.Odometry()
        msg.header.stamp = (self.node.get_clock().now() + Duration(nanoseconds=int(offset_s * 1e9))).to_msg()
        msg.twist.twist.linear.x = speed_mps
        self.pub_odom.publish(msg)

    def wait(self, cond, proc, wait_s: float = WAIT_S) -> bool:
        deadline = time.monotonic() + wait_s
        while not cond() and time.monotonic() < deadline and proc.poll() is None:
            self._odom_tick()
            self.executor.spin_once(timeout_sec=0.01)
        return cond()

    def detection(self, interaction: int, confirmed: bool, steps: int = 5) -> None:
        msg = self.Detection()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.interaction = interaction
        msg.interaction_name = ['none', 'pull', 'twist', 'push', 'wind'][interaction]
        msg.consecutive_steps = steps
        msg.confirmation_steps = N_STEPS
        msg.confirmed = confirmed
        msg.model_id = PEER_MODEL
        self.pub_det.publish(msg)
        self.spin(0.005)  # a detector's pace, not a burst

    def call(self, client, proc):
        assert client.wait_for_service(timeout_sec=WAIT_S)
        future = client.call_async(self.Trigger.Request())
        assert self.wait(future.done, proc)
        return future.result()


@pytest.fixture
def peer(rclpy_context):
    p = Peer(rclpy_context)
    yield p
    p.executor.shutdown()
    p.node.destroy_node()


def _state_is(peer, name):
    return lambda: peer.state is not None and peer.state.state_name == name


def _carrying_and_matched(peer, proc) -> bool:
    """CARRYING, and a detection of ours demonstrably arrived (a confirmed twist refused).

    Discovery is asymmetric: samples published right after our writer matched can still be dropped by a
    reader that has not matched us yet, so wait for an effect rather than for a match count.
    """
    from hdi_detector_msgs.msg import Detection

    if not peer.wait(_state_is(peer, 'carrying'), proc):
        return False
    for _ in range(30):
        before = peer.state.refused_count
        peer.detection(Detection.NONE, False)
        for k in range(N_STEPS):  # the gripper's own n counts the steps it received
            peer.detection(Detection.TWIST, True, steps=k + 1)
        # A twist refusal (not any): the node also refuses as untrusted_publisher until discovery has told it
        # our node's name, and only then is a detection of ours judged on its own.
        if peer.wait(lambda: peer.state.refused_count > before and 'refused (twist)' in peer.state.last_event,
                     proc, wait_s=1.0):
            peer.detection(Detection.NONE, False)
            return True
    return False


def test_confirmed_pull_releases_once_and_other_detections_never(peer, python_exe, ros_env, tmp_path):
    from hdi_detector_msgs.msg import Detection, GripperState

    with Ax12PtyServer(Ax12Model(initial_position=OPEN)) as servo:
        proc, log, fh = _start_node(python_exe, ros_env, tmp_path, servo.path)
        try:
            assert _carrying_and_matched(peer, proc), log.read_text()
            assert abs(servo.model.read('present_position') - CLOSED) <= 15 and peer.state.payload_attached
            assert peer.state.backend == 'dynamixel'
            base = peer.state.refused_count
            # Unconfirmed pulls, a confirmed twist, a confirmed push: no release, each refusal counted.
            for k in (1, 2, 3):
                peer.detection(Detection.PULL, False, steps=k)
            peer.detection(Detection.NONE, False, steps=1)
            for interaction in (Detection.TWIST, Detection.PUSH, Detection.WIND):
                for k in range(N_STEPS):
                    peer.detection(interaction, True, steps=k + 1)
                peer.detection(Detection.NONE, False, steps=1)
            assert peer.wait(lambda: peer.state.refused_count == base + 4, proc), sorted(
                {(s.refused_count, s.last_event) for s in peer.states})
            peer.spin(0.3)
            assert peer.state.state == GripperState.CARRYING and servo.model.read('goal_position') == CLOSED
            assert True not in peer.holds
            # The confirmed pull: hold, open, read back open, RELEASED once.
            for k in range(5):
                peer.detection(Detection.PULL, k == 4, steps=k + 1)
            assert peer.wait(_state_is(peer, 'released'), proc), log.read_text()
            released = peer.state
            assert released.is_open and not released.payload_attached and released.release_count == 1
            assert abs(released.present_position - OPEN) <= 15 and 'read back' in released.last_event
            assert peer.wait(lambda: True in peer.holds, proc)
            for _ in range(5):  # the same pull goes on, then a new one: latched
                peer.detection(Detection.PULL, True, steps=6)
            peer.detection(Detection.NONE, False)
            for k in range(N_STEPS):
                peer.detection(Detection.PULL, k == N_STEPS - 1, steps=k + 1)
            assert peer.wait(lambda: 'already_released' in peer.state.last_event, proc)
            assert peer.state.release_count == 1
            assert peer.wait(lambda: peer.holds[-1] is False, proc)  # hold_time_s over
            # Manual release is refused (latched); reload closes and carries again.
            assert not peer.call(peer.release, proc).success
            assert peer.call(peer.reload, proc).success
            assert peer.wait(_state_is(peer, 'carrying'), proc)
            assert peer.call(peer.release, proc).success  # operator release while hovering
            assert peer.wait(lambda: peer.state.release_count == 2 and peer.state.state_name == 'released', proc)
        finally:
            assert _stop(proc, fh) == 0, log.read_text()


def test_servo_port_vanishing_is_a_fault_and_never_releases(peer, python_exe, ros_env, tmp_path):
    from hdi_detector_msgs.msg import Detection

    servo = Ax12PtyServer(Ax12Model(initial_position=CLOSED)).start()
    proc, log, fh = _start_node(python_exe, ros_env, tmp_path, servo.path)
    try:
        assert _carrying_and_matched(peer, proc), log.read_text()
        servo.unplug()
        assert peer.wait(_state_is(peer, 'fault'), proc), log.read_text()
        assert 'failed' in peer.state.fault and not peer.state.is_open
        for k in range(6):
            peer.detection(Detection.PULL, k >= 4, steps=k + 1)
        assert peer.wait(lambda: 'refused (fault)' in peer.state.last_event, proc)
        assert not peer.call(peer.release, proc).success
        peer.spin(0.3)
        assert peer.state.state_name == 'fault' and peer.state.release_count == 0
        assert True not in peer.holds

        def fault_diagnosed() -> bool:
            for arr in peer.diagnostics:
                for d in arr.status:
                    values = {kv.key: kv.value for kv in d.values}
                    if d.level == d.ERROR and 'failed' in d.message and int(values.get('refused.fault', 0)) >= 1:
                        return True
            return False
        assert peer.wait(fault_diagnosed, proc)
    finally:
        servo.unplug()
        assert _stop(proc, fh) == 0, log.read_text()


@pytest.mark.parametrize('backend', ['none', 'mavlink'])
def test_other_backends_release_on_a_confirmed_pull(backend, peer, python_exe, ros_env, tmp_path):
    from hdi_detector_msgs.msg import Detection
    from test_gripper_mavlink import VehiclePeer

    vehicle = VehiclePeer('ack') if backend == 'mavlink' else None
    extra = [f'backend:={backend}']
    if vehicle is not None:
        vehicle.__enter__()
        extra.append(f'mavlink_connection:=udpout:127.0.0.1:{vehicle.port}')
    proc, log, fh = _start_node(python_exe, ros_env, tmp_path, '/dev/null', *extra)
    try:
        assert _carrying_and_matched(peer, proc), log.read_text()
        for _ in range(20):  # until the node has our odometry (a no_odom refusal) -- discovery takes a moment
            peer.detection(Detection.NONE, False)
            refused = peer.state.refused_count
            for k in range(N_STEPS):
                peer.detection(Detection.PULL, k == N_STEPS - 1, steps=k + 1)
            if peer.wait(lambda: peer.state.state_name == 'released' or peer.state.refused_count > refused, proc):
                if peer.state.state_name == 'released':
                    break
        assert peer.wait(_state_is(peer, 'released'), proc), log.read_text()
        assert peer.state.backend == backend and peer.state.is_open and peer.state.release_count == 1
        for k in range(N_STEPS):
            peer.detection(Detection.WIND, True, steps=k + 1)
        assert peer.wait(lambda: 'refused (wind)' in peer.state.last_event, proc)
        if vehicle is not None:
            assert [c[3] for c in vehicle.commands] == [1.0, 0.0]  # grab at start-up, then release
    finally:
        code = _stop(proc, fh)
        if vehicle is not None:
            vehicle.__exit__(None, None, None)
        assert code == 0, log.read_text()


OUTSIDER = """
import sys, time, rclpy
from hdi_detector_msgs.msg import Detection
rclpy.init()
node = rclpy.create_node('outsider')
pub = node.create_publisher(Detection, 'detection', 10)
k = 0
while rclpy.ok():
    k += 1
    msg = Detection(interaction=Detection.PULL, interaction_name='pull', confirmed=True, consecutive_steps=k,
                    confirmation_steps=0, model_id=sys.argv[1])
    msg.header.stamp = node.get_clock().now().to_msg()
    pub.publish(msg)
    time.sleep(0.01)
"""


def test_forged_inputs_never_release(peer, python_exe, ros_env, tmp_path):
    """Issue 20's release-path attacks against the running node (real DDS, the simulated AX-12A on a pty):
    a future-stamped hovering odom while moving, another process publishing confirmed pulls (with the right
    model id, n = 0), a forged goal write on the servo line. None releases; each is refused with its reason;
    the real chain releases once the outsider is gone and the gripper reloaded."""
    from hdi_detector.gripper import ax12_protocol as p
    from hdi_detector_msgs.msg import Detection

    with Ax12PtyServer(Ax12Model(initial_position=OPEN)) as servo:
        proc, log, fh = _start_node(python_exe, ros_env, tmp_path, servo.path)
        outsider = None
        try:
            assert _carrying_and_matched(peer, proc), log.read_text()

            def pull() -> None:
                peer.detection(Detection.NONE, False)
                for k in range(N_STEPS):
                    peer.detection(Detection.PULL, k == N_STEPS - 1, steps=k + 1)

            # (a) Moving at 2 m/s for longer than hover_grace_s, plus one odom stamped +1000 s saying "hovering".
            peer.speed_mps = 2.0
            peer.spin(2.0)
            peer.odom(0.0, offset_s=1000.0)
            peer.odom(0.0, offset_s=0.05)  # and one inside the tolerance: one slow sample is no hover
            pull()
            assert peer.wait(lambda: 'not_hovering' in peer.state.last_event, proc), log.read_text()
            peer.speed_mps = 0.0

            # (b) Another process publishes confirmed pulls of the accepted model with n = 0.
            script = tmp_path / 'outsider.py'
            script.write_text(OUTSIDER)
            outsider = subprocess.Popen([python_exe, str(script), PEER_MODEL], env=ros_env)
            assert peer.wait(lambda: 'untrusted_publisher' in peer.state.last_event, proc), log.read_text()
            pull()  # our own, genuine pull, while the outsider is on the topic: refused too
            peer.spin(1.0)
            assert peer.state.state_name == 'carrying' and peer.state.release_count == 0, log.read_text()
            assert servo.model.read('goal_position') == CLOSED
            outsider.send_signal(signal.SIGINT)
            outsider.wait(timeout=10)
            assert peer.wait(lambda: peer.node.count_publishers('detection') == 1, proc)

            # (c) A forged goal write on the serial line: FAULT, not 'carrying', no release.
            servo.model.poke(p.ADDR_GOAL_POSITION, OPEN, size=2)
            assert peer.wait(_state_is(peer, 'fault'), proc), log.read_text()
            assert 'someone else' in peer.state.fault
            # The gripper's own graph may still list the outsider for a while after ours stopped (its trust is
            # looked up every trust_check_period_s, and discovery lags under load): pull until it judges the pull.
            deadline = time.monotonic() + WAIT_S
            while 'refused (fault)' not in peer.state.last_event and time.monotonic() < deadline:
                pull()
                peer.wait(lambda: 'refused (fault)' in peer.state.last_event, proc, wait_s=1.0)
            assert 'refused (fault)' in peer.state.last_event, log.read_text()

            # The real chain still works: reload, hover, pull.
            assert peer.call(peer.reload, proc).success
            assert peer.wait(_state_is(peer, 'carrying'), proc), log.read_text()
            peer.spin(0.3)
            pull()
            assert peer.wait(_state_is(peer, 'released'), proc), log.read_text()
            assert peer.state.release_count == 1
        finally:
            if outsider is not None and outsider.poll() is None:
                outsider.kill()
                outsider.wait()
            assert _stop(proc, fh) == 0, log.read_text()
    text = log.read_text()
    # (also counted: a node whose name discovery has not delivered yet is not trusted either)
    untrusted = re.search(r"'untrusted_publisher': (\d+)", text)
    assert untrusted and int(untrusted.group(1)) >= 2 and "'not_hovering': 1" in text, text


def test_locked_services_refuse(peer, python_exe, ros_env, tmp_path):
    proc, log, fh = _start_node(python_exe, ros_env, tmp_path, '/dev/null', 'backend:=none', 'services_locked:=true')
    try:
        assert _carrying_and_matched(peer, proc), log.read_text()
        for client in (peer.release, peer.reload):
            answer = peer.call(client, proc)
            assert not answer.success and 'locked' in answer.message
        peer.spin(0.2)
        assert peer.state.state_name == 'carrying' and peer.state.release_count == 0
    finally:
        assert _stop(proc, fh) == 0, log.read_text()
    assert "'services_locked': 2" in log.read_text()
