"""Gripper path timings: confirmed pull -> open command -> servo read back open, and time to FAULT.

    .venv/bin/python test/bench/bench_gripper.py direct   # SM + ServoWorker + DynamixelGripper, ax12_sim process
    .venv/bin/python test/bench/bench_gripper.py node     # through gripper_node over DDS (+ ax12_sim process)
    .venv/bin/python test/bench/bench_gripper.py faults   # time until a fault is declared, per fault kind
    .venv/bin/python test/bench/bench_gripper.py cpu      # SDK stock PortHandler vs this driver's (CPU per poll)
    .venv/bin/python test/bench/bench_gripper.py all

direct: the simulated AX-12A runs as its own process on a pty (as in the demo); this process runs what
gripper_node runs minus ROS: HandoverStateMachine.on_detection (a confirmed pull) -> ServoWorker ->
DynamixelGripper (real dynamixel-sdk) -> goal position written and acknowledged (command latency) -> polls
until the read-back is within tolerance of the open position (open latency = command + the horn's travel).
Travel 420 -> 620 (200 units = 59 deg) at the AX-12A's maximum speed (moving_speed 0: 59 rpm, ~1210 units/s).
node: a Detection published here -> control/hold_position true received, -> the simulated servo (a thread
of this process on the pty the node opened) executes the open goal write, and -> gripper/state RELEASED
received; reload service between cycles.
All times CLOCK_MONOTONIC (system wide).
"""
from __future__ import annotations

import argparse
import os
import select
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from hdi_detector.gripper.ax12_sim import Ax12Model, Ax12PtyServer
from hdi_detector.gripper.backend import GripperStatus
from hdi_detector.gripper.config import DynamixelConfig
from hdi_detector.gripper.dynamixel_gripper import DynamixelGripper
from hdi_detector.gripper.handover import DetectionInput, HandoverParams, HandoverState, HandoverStateMachine
from hdi_detector.gripper.servo_worker import ServoWorker
from hdi_detector.interactions import Interaction

CLOSED, OPEN = 420, 620


def summary(name: str, xs_s: list[float]) -> None:
    xs = sorted(1e3 * x for x in xs_s)
    p90 = xs[min(len(xs) - 1, int(round(0.9 * (len(xs) - 1))))]
    print(f'  {name:<46} n={len(xs):<3} median {statistics.median(xs):7.1f} ms  p90 {p90:7.1f}  '
          f'min {xs[0]:7.1f}  max {xs[-1]:7.1f}')


def start_sim(link: Path, *extra: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, '-m', 'hdi_detector.gripper.ax12_sim', '--link', str(link),
                             '--position', str(CLOSED), *extra], stdout=subprocess.PIPE, text=True)
    ready, _, _ = select.select([proc.stdout], [], [], 30.0)
    if not ready:
        raise RuntimeError('ax12_sim did not start')
    proc.stdout.readline()
    return proc


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()


class Harness:
    """gripper_node's logic without ROS: state machine + I/O thread, statuses fed back under a lock."""

    def __init__(self, backend, params: HandoverParams) -> None:
        self.sm = HandoverStateMachine(params)
        self.lock = threading.Lock()
        self.events: dict[str, float] = {}
        self.worker = ServoWorker(backend, self.on_status, poll_period_s=0.02, reconnect_period_s=0.2)

    def on_status(self, status: GripperStatus) -> None:
        with self.lock:
            before = self.sm.state
            actions = self.sm.on_servo_status(status, time.monotonic())
            for c in actions.servo:
                self.worker.request(c)
            if self.sm.state != before:
                self.events.setdefault(self.sm.state.label, time.monotonic())
            if status.fault:
                self.events.setdefault('fault_status', time.monotonic())

    def wait(self, cond, timeout_s: float = 10.0) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            with self.lock:
                self.sm.tick(time.monotonic())
                if cond():
                    return True
            time.sleep(0.001)
        return False

    def hover(self) -> None:
        with self.lock:
            now = time.monotonic()
            for k in range(11):  # a hover is a slow run of hover_min_duration_s (0.1 s), not one sample
                t = now - 0.2 + 0.02 * k
                self.sm.on_odom(t, (0.0, 0.0, 0.0), now)


def bench_direct(n: int, moving_speed: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        link = Path(tmp) / 'ttyAX12'
        sim = start_sim(link)
        try:
            g = DynamixelGripper(DynamixelConfig(port=str(link), open_position=OPEN, closed_position=CLOSED,
                                                 moving_speed=moving_speed))
            h = Harness(g, HandoverParams(hold_time_s=0.0))
            h.worker.start()
            assert h.wait(lambda: h.sm.state == HandoverState.CARRYING), h.sm.last_event
            cmd, opened = [], []
            for _ in range(n):
                h.hover()
                with h.lock:
                    t0 = time.monotonic()
                    actions = h.sm.on_detection(DetectionInput(t0, Interaction.PULL, True, 5, 5), t0, t0)
                    for c in actions.servo:
                        h.worker.request(c)
                assert h.wait(lambda: h.sm.state == HandoverState.RELEASED), h.sm.last_event
                cmd.append(g.last_command_ack_mono - t0)
                opened.append(h.sm.release_latencies_s[-1])
                with h.lock:
                    h.sm.on_detection(DetectionInput(time.monotonic(), 0, False), time.monotonic())
                    for c in h.sm.request_reload(time.monotonic(), time.monotonic()).servo:
                        h.worker.request(c)
                assert h.wait(lambda: h.sm.state == HandoverState.CARRYING), h.sm.last_event
            h.worker.stop()
            print(f'direct path, moving_speed {moving_speed} ({"max" if moving_speed == 0 else moving_speed}):')
            summary('confirmed pull -> goal write acknowledged', cmd)
            summary('confirmed pull -> servo read back open', opened)
        finally:
            stop(sim)


def bench_node(n: int) -> None:
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

    from hdi_detector.ros_env import enforce_loopback, loopback_env
    from hdi_detector_msgs.msg import Detection, GripperState
    from nav_msgs.msg import Odometry
    from std_msgs.msg import Bool
    from std_srvs.srv import Trigger

    enforce_loopback()
    domain = 60 + os.getpid() % 40
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    with tempfile.TemporaryDirectory() as tmp:
        link = Path(tmp) / 'ttyAX12'
        # In-process servo thread (same pty path for the node): the bench reads when the goal write arrived.
        sim = Ax12PtyServer(Ax12Model(initial_position=CLOSED), link=link).start()
        node = subprocess.Popen([sys.executable, '-m', 'hdi_detector.nodes.gripper_node', '--ros-args',
                                 '-p', f'port:={link}', '-p', f'open_position:={OPEN}',
                                 '-p', f'closed_position:={CLOSED}', '-p', 'hold_time_s:=0.2',
                                 # This process is the trusted chain; n = 1: the latency of one confirmed step.
                                 '-p', 'detector_node:=/bench_gripper_peer', '-p', 'estimator_node:=/bench_gripper_peer',
                                 '-p', 'accepted_model_id:=bench', '-p', 'confirmation_steps:=1'],
                                env=loopback_env(domain), stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
        ctx = Context()
        rclpy.init(context=ctx)
        try:
            peer = rclpy.create_node('bench_gripper_peer', context=ctx)
            ex = SingleThreadedExecutor(context=ctx)
            ex.add_node(peer)
            pub = peer.create_publisher(Detection, 'detection', 10)
            odom = peer.create_publisher(Odometry, 'odom', qos_profile_sensor_data)
            rec: dict[str, list[float]] = {'hold': [], 'released': [], 'carrying': []}
            last_state = ['']

            def on_state(m: GripperState) -> None:
                if m.state_name != last_state[0]:
                    last_state[0] = m.state_name
                    if m.state_name in rec:
                        rec[m.state_name].append(time.monotonic())

            peer.create_subscription(GripperState, 'gripper/state', on_state, 100)
            latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
            peer.create_subscription(Bool, 'control/hold_position',
                                     lambda m: rec['hold'].append(time.monotonic()) if m.data else None, latched)
            reload = peer.create_client(Trigger, 'gripper/reload')
            last_odom = [0.0]

            def spin_until(cond, timeout_s=30.0) -> bool:
                end = time.monotonic() + timeout_s
                while time.monotonic() < end and not cond():
                    if time.monotonic() - last_odom[0] > 0.05:
                        o = Odometry()
                        o.header.stamp = peer.get_clock().now().to_msg()
                        odom.publish(o)
                        last_odom[0] = time.monotonic()
                    ex.spin_once(timeout_sec=0.002)
                return cond()

            assert spin_until(lambda: last_state[0] == 'carrying' and pub.get_subscription_count() > 0), \
                'node never reached carrying'
            spin_until(lambda: False, 0.5)
            cmd, goal, opened = [], [], []
            for _ in range(n):
                holds, rels = len(rec['hold']), len(rec['released'])
                d = Detection()
                d.header.stamp = peer.get_clock().now().to_msg()
                d.interaction, d.confirmed, d.consecutive_steps, d.confirmation_steps = 1, True, 5, 5
                d.model_id = 'bench'
                t0 = time.monotonic()
                pub.publish(d)
                assert spin_until(lambda: len(rec['released']) > rels and len(rec['hold']) > holds)
                cmd.append(rec['hold'][-1] - t0)
                goal.append(sim.model.goal_written_mono - t0)
                opened.append(rec['released'][-1] - t0)
                d.interaction, d.confirmed = 0, False
                pub.publish(d)
                carrying = len(rec['carrying'])
                fut = reload.call_async(Trigger.Request())
                assert spin_until(lambda: fut.done() and len(rec['carrying']) > carrying)
                spin_until(lambda: False, 0.3)  # the hold ends (hold_time_s 0.2) before the next pull
            print('through gripper_node over DDS (default parameters, moving_speed max):')
            summary('Detection published -> hold_position true recv', cmd)
            summary('Detection published -> servo executes goal write', goal)
            summary('Detection published -> GripperState RELEASED recv', opened)
        finally:
            node.terminate()
            node.wait(timeout=10)
            ctx.try_shutdown()
            sim.unplug()


def bench_faults(n: int) -> None:
    print('time until a fault is declared (driver defaults: latency_timer_ms 8, retries 3, max_comm_failures 3; poll 50 Hz):')
    for kind in ('unplug', 'silent', 'overload'):
        xs = []
        for _ in range(n):
            server = Ax12PtyServer(Ax12Model(initial_position=CLOSED)).start()
            g = DynamixelGripper(DynamixelConfig(port=server.path, open_position=OPEN, closed_position=CLOSED))
            h = Harness(g, HandoverParams())
            h.worker.start()
            assert h.wait(lambda: h.sm.state == HandoverState.CARRYING)
            time.sleep(0.013)  # some phase within the poll period
            t0 = time.monotonic()
            if kind == 'unplug':
                server.unplug()
            elif kind == 'silent':
                server.model.silent = True
            else:
                server.model.inject_overload()
            assert h.wait(lambda: h.sm.state == HandoverState.FAULT), h.sm.last_event
            xs.append(h.events['fault'] - t0)
            h.worker.stop()
            server.unplug()
        summary({'unplug': 'pty closed (cable pulled) -> FAULT',
                 'silent': 'servo stops answering -> FAULT',
                 'overload': 'overload error bit -> FAULT'}[kind], xs)
    for kind in ('missing', 'wrong_id'):
        xs = []
        for _ in range(n):
            server = Ax12PtyServer(Ax12Model(servo_id=3)).start()
            port = '/dev/hdi_no_such_port' if kind == 'missing' else server.path
            g = DynamixelGripper(DynamixelConfig(port=port))
            t0 = time.monotonic()
            status = g.connect()
            xs.append(time.monotonic() - t0)
            assert status.fault
            server.unplug()
        summary({'missing': 'connect(): port missing -> fault',
                 'wrong_id': 'connect(): wrong ID -> fault'}[kind], xs)
    # Jammed horn: the open never reads back; FAULT after open_timeout_s.
    server = Ax12PtyServer(Ax12Model(initial_position=CLOSED)).start()
    server.model.jam_at = 500
    g = DynamixelGripper(DynamixelConfig(port=server.path, open_position=OPEN, closed_position=CLOSED))
    h = Harness(g, HandoverParams(open_timeout_s=1.0))
    h.worker.start()
    assert h.wait(lambda: h.sm.state == HandoverState.CARRYING)
    h.hover()
    with h.lock:
        t0 = time.monotonic()
        for c in h.sm.on_detection(DetectionInput(t0, 1, True, 5, 5), t0, t0).servo:
            h.worker.request(c)
    assert h.wait(lambda: h.sm.state == HandoverState.FAULT)
    summary('jammed (never reads back open) -> FAULT', [time.monotonic() - t0])
    h.worker.stop()
    server.unplug()
    bench_mavlink_faults(n)


def bench_mavlink_faults(n: int) -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from test_gripper_mavlink import VehiclePeer  # the loopback peer of the tests

    from hdi_detector.gripper.config import MavlinkGripperConfig
    from hdi_detector.gripper.mavlink_gripper import MavlinkGripper
    print('MAVLink backend on loopback UDP (ack_timeout_s 0.3, retries 3):')
    for mode, label in (('ack', 'DO_GRIPPER release -> COMMAND_ACK accepted'), ('nack', 'NACK (DENIED) -> fault'),
                        ('silent', 'no COMMAND_ACK -> fault')):
        xs = []
        with VehiclePeer(mode) as peer:
            g = MavlinkGripper(MavlinkGripperConfig(connection=f'udpout:127.0.0.1:{peer.port}'))
            assert not g.connect().fault
            for _ in range(n if mode != 'silent' else 2):
                t0 = time.monotonic()
                g.command_open()
                xs.append(time.monotonic() - t0)
            g.disconnect()
        summary(label, xs)


def bench_cpu(n: int) -> None:
    from dynamixel_sdk import PacketHandler, PortHandler

    from hdi_detector.gripper import ax12_protocol as p
    from hdi_detector.gripper.dynamixel_gripper import _FastPortHandler
    print(f'one 23-byte status read (the poll), {n} times, ax12_sim in-process thread:')
    rows = []
    with Ax12PtyServer(Ax12Model()) as server:
        for name, port in (('SDK PortHandler (busy poll, 16 ms latency term)', PortHandler(server.path)),
                           ('driver _FastPortHandler (select 0.5 ms, 8 ms)', _FastPortHandler(server.path, 8.0))):
            port.openPort()
            ph = PacketHandler(1.0)
            w0, c0 = time.perf_counter(), time.process_time()
            for _ in range(n):
                _, comm, _ = ph.readTxRx(port, 1, p.ADDR_TORQUE_ENABLE, 23)
                assert comm == 0
            wall, cpu = (time.perf_counter() - w0) / n, (time.process_time() - c0) / n
            rows.append((name, wall, cpu))
            port.closePort()
    for name, wall, cpu in rows:
        print(f'  {name:<50} wall {1e3 * wall:6.2f} ms  CPU {1e3 * cpu:6.2f} ms per read')
    print(f'  CPU ratio stock / driver: {rows[0][2] / max(rows[1][2], 1e-9):.1f}x')


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('what', choices=('direct', 'node', 'faults', 'cpu', 'all'), nargs='?', default='all')
    ap.add_argument('-n', type=int, default=20)
    args = ap.parse_args()
    if args.what in ('direct', 'all'):
        bench_direct(args.n, 0)
        bench_direct(max(5, args.n // 4), 300)
    if args.what in ('node', 'all'):
        bench_node(args.n)
    if args.what in ('faults', 'all'):
        bench_faults(max(5, args.n // 2))
    if args.what in ('cpu', 'all'):
        bench_cpu(200)


if __name__ == '__main__':
    main()
