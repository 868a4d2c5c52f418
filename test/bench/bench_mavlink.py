"""Benchmark of the MAVLink bridge: messages per second it sustains (core and node) and its added latency.

    .venv/bin/python test/bench/bench_mavlink.py [--quick]

1. decode: pre-encoded PX4-like stream (HIGHRES_IMU 1000 : ATTITUDE_QUATERNION 250 : LOCAL_POSITION_NED 250 :
   ACTUATOR_OUTPUT_STATUS 250 : POSITION_TARGET_LOCAL_NED 250) parsed by pymavlink alone (the peer) and parsed +
   decoded + converted by MavlinkBridge.handle; messages/s of both and the ratio.
2. core over loopback UDP: a sender process offers HIGHRES_IMU at fixed rates; the core polls; received/sent and
   latency (sender CLOCK_MONOTONIC in time_usec -> ImuSample out) median / p99.
3. node: mavlink_bridge_node process; the sender (this process) offers HIGHRES_IMU at fixed rates; published and
   received counts, and latency peer send -> imu/data_raw callback in this process, median / p99.
All on loopback; DDS discovery on localhost only (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST).
"""
from __future__ import annotations

import argparse
import math
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from hdi_detector.ros_env import enforce_loopback

enforce_loopback()
os.environ.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 90))


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _encoded_stream(n: int) -> bytes:
    from pymavlink.dialects.v20 import all as mavlink2

    class Sink:
        def write(self, _b: bytes) -> None:
            pass
    mav = mavlink2.MAVLink(Sink(), srcSystem=1, srcComponent=1)
    out = bytearray(mav.heartbeat_encode(2, 12, 0, 0, 4).pack(mav))
    for k in range(n):
        t_us = 1_000_000 + k * 1000
        out += mav.highres_imu_encode(t_us, 0.1, 0.2, -9.8, 0.01, 0.02, 0.03, 0, 0, 0, 0, 0, 0, 25, 0x3F).pack(mav)
        if k % 4 == 0:
            ms = t_us // 1000
            out += mav.attitude_quaternion_encode(ms, 0.99, 0.01, 0.02, 0.1, 0.01, 0.02, 0.03).pack(mav)
            out += mav.local_position_ned_encode(ms, 1.0, 2.0, -1.0, 0.1, 0.0, 0.0).pack(mav)
            out += mav.actuator_output_status_encode(t_us, 4, [1500.0] * 4 + [0.0] * 28).pack(mav)
            out += mav.position_target_local_ned_encode(ms, 1, 0x9F8, 1, 2, -1, 0, 0, 0, 0, 0, 0, 0.5, 0).pack(mav)
    return bytes(out)


def bench_decode(n_imu: int) -> None:
    from pymavlink.dialects.v20 import all as mavlink2

    from hdi_detector.mavlink import BridgeConfig, MavlinkBridge
    data = _encoded_stream(n_imu)
    t0 = time.perf_counter()
    msgs = mavlink2.MAVLink(None).parse_buffer(data)
    t_parse = time.perf_counter() - t0
    bridge = MavlinkBridge(BridgeConfig(connection='udpin:127.0.0.1:1', target_system=1), now_s=time.time,
                           connection_factory=lambda *_: None)
    t0 = time.perf_counter()
    msgs = mavlink2.MAVLink(None).parse_buffer(data)
    outs = 0
    for m in msgs:
        outs += len(bridge.handle(m, time.time()))
    t_full = time.perf_counter() - t0
    n = len(msgs)
    print(f'[decode] {n} messages ({len(data) / n:.0f} B each on average), {outs} outputs, rejected '
          f'{bridge.counters["rejected"]}')
    print(f'[decode] pymavlink parse only (peer): {n / t_parse:9.0f} msg/s  ({t_parse / n * 1e6:.1f} us/msg)')
    print(f'[decode] parse + MavlinkBridge.handle: {n / t_full:9.0f} msg/s  ({t_full / n * 1e6:.1f} us/msg); '
          f'bridge/peer throughput ratio {t_parse / t_full:.2f}')


def _wait_until(target_s: float) -> None:
    """Sleep, then spin for the last 0.2 ms: the rate holds to a few microseconds without burning a core
    (the senders share the two CPUs with the process measured)."""
    while True:
        now = time.monotonic()
        if now >= target_s:
            return
        if target_s - now > 0.0004:
            time.sleep(target_s - now - 0.0002)


def sender_main(port: int, rate_hz: float, n: int, start_delay_s: float, first_seq: int = 0,
                times_path: str = '') -> None:
    """Child process: HIGHRES_IMU at rate_hz, time_usec = CLOCK_MONOTONIC (us, system-wide on Linux),
    xacc = sequence number; heartbeats at 10 Hz. Writes the send times to times_path (.npy) when given."""
    from hdi_detector.testing.autopilot_peer import AutopilotPeer
    peer = AutopilotPeer(f'udpout:127.0.0.1:{port}')
    peer.heartbeat()
    time.sleep(start_delay_s)
    mav = peer.mav
    sent = np.zeros(n)
    hb_every = max(int(rate_hz // 10), 1)
    t0 = time.monotonic()
    for k in range(n):
        _wait_until(t0 + k / rate_hz)
        if k % hb_every == 0:
            peer.heartbeat()
        sent[k] = time.monotonic()
        mav.highres_imu_send(int(sent[k] * 1e6), float(first_seq + k), 0.0, -9.8, 0.0, 0.0, 0.0,
                             0, 0, 0, 0, 0, 0, 25, 0x3F, 0)
    elapsed = time.monotonic() - t0
    peer.close()
    if times_path:
        np.save(times_path, sent)
    print(f'{n / elapsed:.0f}', flush=True)


def dds_sender_main(rate_hz: float, n: int, first_seq: int, times_path: str) -> None:
    """Child process, the peer of the node measurement: publishes sensor_msgs/Imu (qos_profile_sensor_data) on
    imu/data_raw directly at rate_hz, linear_acceleration.x = sequence number. Same subscriber, no MAVLink."""
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Imu
    rclpy.init()
    node = rclpy.create_node('bench_dds_sender')
    pub = node.create_publisher(Imu, 'imu/data_raw', qos_profile_sensor_data)
    msg = Imu()
    msg.header.frame_id = 'base_link'
    msg.orientation_covariance[0] = -1.0
    deadline = time.monotonic() + 10.0
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)
    sent = np.zeros(n)
    t0 = time.monotonic()
    for k in range(n):
        _wait_until(t0 + k / rate_hz)
        sent[k] = time.monotonic()
        msg.header.stamp = node.get_clock().now().to_msg()
        msg.linear_acceleration.x = float(first_seq + k)
        pub.publish(msg)
    elapsed = time.monotonic() - t0
    np.save(times_path, sent)
    print(f'{n / elapsed:.0f}', flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


def _sender(port: int, rate_hz: float, n: int, first_seq: int = 0, times_path: str = '') -> subprocess.Popen:
    return subprocess.Popen([sys.executable, __file__, '--sender', str(port), str(rate_hz), str(n), '0.2',
                             str(first_seq), times_path], stdout=subprocess.PIPE, text=True)


def bench_core_udp(rates_hz: list[float], duration_s: float) -> None:
    from hdi_detector.mavlink import BridgeConfig, ImuSample, MavlinkBridge
    for rate in rates_hz:
        port = _free_udp_port()
        bridge = MavlinkBridge(BridgeConfig(connection=f'udpin:127.0.0.1:{port}', target_system=1))
        bridge.open()
        n = int(rate * duration_s)
        child = _sender(port, rate, n)
        received = 0
        deadline = time.monotonic() + duration_s + 3.0
        cpu0 = time.process_time()
        while time.monotonic() < deadline and received < n:
            bridge.wait(0.01)
            received += sum(isinstance(out, ImuSample) for out in bridge.poll(4096))
            bridge.supervise()
        cpu = time.process_time() - cpu0
        achieved = float(child.communicate(timeout=30)[0].strip() or 'nan')
        bridge.close()
        print(f'[core udp] offered {rate:6.0f} msg/s ({achieved:6.0f} achieved by the sender) for {duration_s:.0f} s: '
              f'received {received}/{n} ({100.0 * received / n:.1f} %), bridge CPU '
              f'{cpu / duration_s * 100:.0f} % of a core')


def bench_core_latency(rate_hz: float, n: int) -> None:
    """Latency send -> ImuSample out: poll in a tight loop; the sender's time_usec is its CLOCK_MONOTONIC."""
    from hdi_detector.mavlink import BridgeConfig, MavlinkBridge
    port = _free_udp_port()
    seen: list[float] = []
    bridge = MavlinkBridge(BridgeConfig(connection=f'udpin:127.0.0.1:{port}', target_system=1))
    bridge.open()
    conn = bridge._conn
    # Hook: record the raw time_usec of each decoded HIGHRES_IMU with its output time.
    orig = bridge._on_highres_imu

    def hooked(msg, rx_s):
        out = orig(msg, rx_s)
        seen.append(time.monotonic() - msg.time_usec * 1e-6)
        return out
    bridge._handlers['HIGHRES_IMU'] = hooked
    child = _sender(port, rate_hz, n)
    deadline = time.monotonic() + n / rate_hz + 3.0
    while time.monotonic() < deadline and len(seen) < n:
        if conn.select(0.01):
            bridge.poll(4096)
        bridge.supervise()
    child.communicate(timeout=30)
    bridge.close()
    lat = np.array(seen) * 1e3
    print(f'[core latency] {rate_hz:.0f} msg/s, {len(lat)}/{n} samples: sender send -> ImuSample median '
          f'{np.median(lat):.3f} ms, p99 {np.percentile(lat, 99):.3f} ms (includes the 1 us time_usec rounding)')


def bench_node(rates_hz: list[float], duration_s: float, repeats: int) -> None:
    """Interleaved, so both see the same machine load: 'node' = MAVLink sender -> mavlink_bridge_node ->
    subscriber here; 'dds peer' = sensor_msgs/Imu publisher -> the same subscriber (no MAVLink, no bridge)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu

    from hdi_detector.testing.autopilot_peer import AutopilotPeer
    from hdi_detector.system.processes import NodeSpec, ProcessGroup

    port = _free_udp_port()
    rclpy.init()
    node = rclpy.create_node('bench_mavlink_driver')
    recv: dict[int, float] = {}
    diag: list[dict[str, str]] = []

    def on_imu(msg: Imu) -> None:
        recv[int(msg.linear_acceleration.x)] = time.monotonic()
    node.create_subscription(Imu, 'imu/data_raw', on_imu,
                             QoSProfile(depth=20000, reliability=ReliabilityPolicy.BEST_EFFORT))
    node.create_subscription(DiagnosticArray, 'diagnostics',
                             lambda m: diag.append({kv.key: kv.value for kv in m.status[0].values}), 10)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinning = threading.Event()
    spinning.set()

    def spin_loop() -> None:
        while spinning.is_set():
            executor.spin_once(timeout_sec=0.05)
    spin = threading.Thread(target=spin_loop, daemon=True)
    spin.start()
    results: dict[tuple[str, float], list[tuple[float, float, float, float]]] = {}
    with tempfile.TemporaryDirectory() as tmp, ProcessGroup(Path(tmp), int(os.environ['ROS_DOMAIN_ID'])) as group:
        group.start(NodeSpec('mavlink_bridge_node', 'mavlink_bridge_node', {
            'connection': f'udpin:127.0.0.1:{port}', 'target_system': 1, 'diagnostics_period_s': 0.25}))
        peer = AutopilotPeer(f'udpout:127.0.0.1:{port}')
        seq = 0
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and not recv:  # discovery + link up
            peer.heartbeat()
            peer.mav.highres_imu_send(int(time.monotonic() * 1e6), float(seq), 0, -9.8, 0, 0, 0, 0, 0, 0, 0, 0, 0,
                                      25, 63, 0)
            seq += 1
            time.sleep(0.1)
        peer.close()
        for rate in rates_hz:
            for rep in range(repeats if rate <= 2000.0 else 1):  # 5 kHz: once (the subscriber saturates)
                for source in ('node', 'dds peer'):
                    time.sleep(0.5)
                    pub0 = int(diag[-1].get('published_imu/data_raw', 0)) if diag else 0
                    n = int(rate * duration_s)
                    first = seq
                    times_path = str(Path(tmp) / f'sent_{rate:.0f}_{rep}_{source[0]}.npy')
                    if source == 'dds peer':
                        child = subprocess.Popen([sys.executable, __file__, '--dds-sender', str(rate), str(n),
                                                  str(first), times_path], stdout=subprocess.PIPE, text=True)
                    else:
                        child = _sender(port, rate, n, first, times_path)
                    achieved = float(child.communicate(timeout=120)[0].strip() or 'nan')
                    seq += n
                    time.sleep(1.0)
                    pub1 = int(diag[-1].get('published_imu/data_raw', 0)) if diag else 0
                    sent = np.load(times_path)
                    got = [k for k in range(first, seq) if k in recv]
                    lat = np.array([recv[k] - sent[k - first] for k in got]) * 1e3
                    if lat.size == 0:  # the subscriber here fell too far behind to see any of this run
                        lat = np.array([math.inf])
                    published = f'published {pub1 - pub0}/{n}, ' if source == 'node' else ''
                    print(f'[{source:8s}] {rate:5.0f} msg/s (sender {achieved:5.0f}) run {rep + 1}: {published}'
                          f'received {len(got)}/{n} ({100.0 * len(got) / n:.1f} %); send -> imu/data_raw callback '
                          f'median {np.median(lat):8.3f} ms, p99 {np.percentile(lat, 99):8.3f} ms', flush=True)
                    results.setdefault((source, rate), []).append(
                        (float(np.median(lat)), float(np.percentile(lat, 99)), len(got) / n, os.getloadavg()[0]))
    spinning.clear()
    spin.join(timeout=5.0)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    print('[summary] rate: node median (p99) | dds peer median (p99), ms; best of the interleaved runs, and the '
          'median run')
    for rate in rates_hz:
        row = []
        for source in ('node', 'dds peer'):
            runs = sorted(results[(source, rate)])
            best, mid = runs[0], runs[len(runs) // 2]
            row.append(f'{best[0]:.2f} ({best[1]:.1f}) / median run {mid[0]:.2f} ({mid[1]:.1f})')
        print(f'[summary] {rate:5.0f} msg/s: node {row[0]} | dds peer {row[1]}')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--quick', action='store_true', help='shorter runs')
    parser.add_argument('--sender', nargs='+', help=argparse.SUPPRESS)
    parser.add_argument('--dds-sender', nargs=4, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.dds_sender:
        rate, n, first, path = args.dds_sender
        dds_sender_main(float(rate), int(n), int(first), path)
        return
    if args.sender:
        port, rate, n, delay, *rest = args.sender
        sender_main(int(port), float(rate), int(n), float(delay), int(rest[0]) if rest else 0,
                    rest[1] if len(rest) > 1 else '')
        return
    duration = 1.0 if args.quick else 2.0
    print(f'python {sys.version.split()[0]}, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}')
    bench_decode(5000 if args.quick else 20000)
    bench_core_udp([1000.0, 5000.0, 10000.0, 20000.0], duration)
    bench_core_latency(1000.0, 1000 if args.quick else 3000)
    bench_node([250.0, 1000.0, 2000.0, 5000.0], duration, 1 if args.quick else 3)


if __name__ == '__main__':
    main()
