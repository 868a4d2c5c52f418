"""Benchmark of the estimator: per-sample cost of this Madgwick vs ahrs (same run, same input), the whole estimator,
its accuracy table on the simulator (the figures the accuracy tests bound), and the estimator node's throughput with
a 1 kHz IMU published from another process.

Run: ``.venv/bin/python test/bench/bench_estimation.py [--node-seconds 5] [--no-node]``
Prints figures; asserts nothing (timings depend on the machine's load).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

from hdi_detector.estimation import Estimator, madgwick_update_imu, quat_from_accel
from hdi_detector.testing.synthetic_flight import synthetic_flight


def _percentiles(ns: list[int]) -> tuple[float, float, float]:
    """Median, p99 and mean [us] of per-call times [ns]."""
    a = np.asarray(ns, dtype=float) / 1e3
    return float(np.median(a)), float(np.percentile(a, 99)), float(a.mean())


def _row(label: str, ns: list[int]) -> tuple[float, float, float]:
    """Print one timing row; return (median, p99, mean) [us]."""
    med, p99, mean = _percentiles(ns)
    print(f'  {label:<22} median {med:7.2f} us  p99 {p99:7.2f} us  mean {mean:7.2f} us')
    return med, p99, mean


def bench_madgwick(n: int, repeats: int) -> None:
    """Per-call cost of one IMU update: this scalar code vs ahrs.filters.Madgwick.updateIMU, interleaved."""
    from ahrs.filters import Madgwick

    flight = synthetic_flight(np.random.default_rng(0), duration_s=n / 1000.0)
    gyro, accel = flight.gyro_rps, flight.accel_mps2
    gyro_l, accel_l = gyro.tolist(), accel.tolist()
    ref = Madgwick(gain=0.033)
    mine_ns: list[int] = []
    ahrs_ns: list[int] = []
    clock = time.perf_counter_ns
    worst = 0.0
    for _ in range(repeats):
        q_m = quat_from_accel(*accel_l[0])
        q_a = np.array(q_m)
        for i in range(1, n):
            g, a = gyro_l[i], accel_l[i]
            t0 = clock()
            q_m = madgwick_update_imu(q_m, g[0], g[1], g[2], a[0], a[1], a[2], 0.033, 0.001)
            t1 = clock()
            q_a = ref.updateIMU(q_a, gyro[i], accel[i], dt=0.001)
            t2 = clock()
            mine_ns.append(t1 - t0)
            ahrs_ns.append(t2 - t1)
        worst = max(worst, float(np.max(np.abs(np.array(q_m) - q_a))))
    print(f'Madgwick IMU update, {len(mine_ns)} calls each (interleaved, same input); final |dq| {worst:.1e}')
    m_med, m_p99, _ = _row('hdi_detector (scalar)', mine_ns)
    a_med, a_p99, _ = _row('ahrs 0.4.0 updateIMU', ahrs_ns)
    print(f'  ratio ahrs / ours      median {a_med / m_med:5.1f}x  p99 {a_p99 / m_p99:5.1f}x')


def bench_estimator(n: int) -> None:
    """Per-sample cost of Estimator.update_imu (attitude + yaw fusion + position filter + output), mocap 1 in 4."""
    flight = synthetic_flight(np.random.default_rng(1), duration_s=n / 1000.0)
    est = Estimator()
    imu_ns, mocap_ns = [], []
    clock = time.perf_counter_ns
    gyro, accel = flight.gyro_rps.tolist(), flight.accel_mps2.tolist()
    mp, mq = flight.mocap_position_m.tolist(), flight.mocap_q_wxyz.tolist()
    j = 0
    for i, t in enumerate(flight.imu_stamp_s.tolist()):
        if j < len(mp) and flight.mocap_stamp_s[j] <= t:
            t0 = clock()
            est.update_mocap(flight.mocap_stamp_s[j], mp[j], mq[j])
            mocap_ns.append(clock() - t0)
            j += 1
        t0 = clock()
        est.update_imu(t, gyro[i], accel[i])
        imu_ns.append(clock() - t0)
    print(f'Estimator, {len(imu_ns)} IMU samples, {len(mocap_ns)} mocap fixes')
    i_mean = _row('update_imu', imu_ns)[2]
    m_mean = _row('update_mocap', mocap_ns)[2]
    print(f'  per second of 1 kHz IMU + 250 Hz mocap: {(i_mean * 1000 + m_mean * 250) / 1e4:.2f} % of a core')


PUBLISHER = textwrap.dedent('''
    import sys, time, rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Imu
    seconds, rate = float(sys.argv[1]), 1000
    rclpy.init()
    node = rclpy.create_node('bench_imu_publisher')
    pub = node.create_publisher(Imu, 'imu/data_raw', qos_profile_sensor_data)
    pub_m = node.create_publisher(PoseStamped, 'mocap/pose', qos_profile_sensor_data)
    deadline = time.monotonic() + 30.0
    while (pub.get_subscription_count() == 0 or pub_m.get_subscription_count() == 0) and time.monotonic() < deadline:
        time.sleep(0.02)
    time.sleep(0.5)
    imu, pose = Imu(), PoseStamped()
    imu.header.frame_id, pose.header.frame_id = 'base_link', 'world'
    imu.linear_acceleration.z, imu.angular_velocity.x = 9.81, 1e-3
    pose.pose.orientation.w, pose.pose.position.z = 1.0, 1.0
    n = int(seconds * rate)
    start = time.monotonic()
    late = 0
    for k in range(n):
        due = start + k / rate
        now = time.monotonic()
        if due > now:
            time.sleep(due - now)
        elif now - due > 0.002:
            late += 1
        stamp_ns = 1_000_000_000 + k * 1_000_000
        sec, nsec = divmod(stamp_ns, 10**9)
        if k % 4 == 0:
            pose.header.stamp.sec, pose.header.stamp.nanosec = sec, nsec
            pub_m.publish(pose)
        imu.header.stamp.sec, imu.header.stamp.nanosec = sec, nsec
        pub.publish(imu)
    print(f'published {n} IMU in {time.monotonic() - start:.3f} s ({late} sent over 2 ms late)', flush=True)
    time.sleep(1.0)
    node.destroy_node()
    rclpy.try_shutdown()
''')


def _cpu_s(pid: int, main_thread_only: bool = False) -> float:
    """User + system CPU seconds of a process, all threads (DDS's included) or its main (Python) thread only."""
    path = f'/proc/{pid}/task/{pid}/stat' if main_thread_only else f'/proc/{pid}/stat'
    fields = Path(path).read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


# The peer: the same subscriptions (same QoS depth) and the same three outputs per IMU sample with no estimation,
# written the plain way (one executor callback per message, no draining): what this I/O costs in rclpy + Fast DDS.
RELAY = textwrap.dedent('''
    import rclpy
    from geometry_msgs.msg import PoseStamped, Vector3Stamped
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    from sensor_msgs.msg import Imu
    rclpy.init()
    node = rclpy.create_node('bench_relay')
    q_in = QoSProfile(depth=200, reliability=ReliabilityPolicy.BEST_EFFORT)
    p_imu = node.create_publisher(Imu, 'imu/data', qos_profile_sensor_data)
    p_odom = node.create_publisher(Odometry, 'odom', qos_profile_sensor_data)
    p_acc = node.create_publisher(Vector3Stamped, 'state/accel_world', qos_profile_sensor_data)
    odom, acc = Odometry(), Vector3Stamped()
    def on_imu(m):
        odom.header.stamp = acc.header.stamp = m.header.stamp
        p_imu.publish(m); p_odom.publish(odom); p_acc.publish(acc)
    node.create_subscription(Imu, 'imu/data_raw', on_imu, q_in)
    node.create_subscription(PoseStamped, 'mocap/pose', lambda m: None, q_in)
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    rclpy.try_shutdown()
''')


def bench_node(seconds: float, label: str, argv: list[str]) -> float:
    """A node process fed 1 kHz IMU + 250 Hz mocap from a second process; its odom counted in this one.

    Returns the node's CPU per IMU sample [us] (all threads), NaN when it produced nothing.
    """
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from hdi_detector.ros_env import enforce_loopback, loopback_env

    enforce_loopback()
    domain = 10 + os.getpid() % 90
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    env = loopback_env(domain)
    with tempfile.TemporaryFile('w+') as node_log:
        node_proc = subprocess.Popen(argv, env=env, stdout=node_log, stderr=subprocess.STDOUT)
        rclpy.init()
        node = rclpy.create_node('bench_odom_counter')
        stamps: list[int] = []
        node.create_subscription(Odometry, 'odom',
                                 lambda m: stamps.append(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec),
                                 QoSProfile(depth=int(seconds * 1000) + 100,
                                            reliability=ReliabilityPolicy.BEST_EFFORT))
        while node.count_publishers('odom') == 0 and node_proc.poll() is None:
            rclpy.spin_once(node, timeout_sec=0.05)
        cpu_idle0, t_idle0 = _cpu_s(node_proc.pid), time.monotonic()
        time.sleep(1.0)
        idle_pct = 100.0 * (_cpu_s(node_proc.pid) - cpu_idle0) / (time.monotonic() - t_idle0)
        pub_proc = subprocess.Popen([sys.executable, '-c', PUBLISHER, str(seconds)], env=env,
                                    stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        first = last = None  # (monotonic s, node CPU s, main-thread CPU s, outputs) at the first / latest output
        while pub_proc.poll() is None:
            n_before = len(stamps)
            rclpy.spin_once(node, timeout_sec=0.01)
            if len(stamps) // 100 > n_before // 100:  # /proc read every 100 outputs (it costs this process CPU)
                mark = (time.monotonic(), _cpu_s(node_proc.pid), _cpu_s(node_proc.pid, True), len(stamps))
                first = first or mark
                last = mark
        print(pub_proc.communicate()[0].strip())
        node_proc.send_signal(2)
        try:
            node_proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            print('  (the node ignored SIGINT for 10 s; killed)')
            node_proc.kill()
            node_proc.wait(timeout=10)
        node.destroy_node()
        rclpy.try_shutdown()
        node_log.seek(0)
        summary = [line for line in node_log.read().splitlines() if 'IMU samples in' in line]
    n_sent = int(seconds * 1000)
    print(f'{label}, 1 kHz IMU + 250 Hz mocap for {seconds:g} s from another process '
          f'(Fast DDS, loopback)')
    print(f'  odom received {len(stamps)} of {n_sent} ({100.0 * len(stamps) / n_sent:.1f} %), unique stamps '
          f'{len(set(stamps))}')
    if summary:
        print('  node: ' + summary[-1].split(']: ', 1)[-1])
    if first is None or last is None or last[3] <= first[3]:
        return float('nan')
    wall, cpu, cpu_main, n = (b - a for a, b in zip(first, last))
    print(f'  node CPU while streaming: {100.0 * cpu / wall:.1f} % of one core, of which the Python thread '
          f'{100.0 * cpu_main / wall:.1f} % (executor + callbacks) and DDS threads the rest; '
          f'{1e6 * cpu / n:.0f} us CPU per IMU sample in (3 messages out); idle before: {idle_pct:.1f} %')
    return 1e6 * cpu / n


def bench_accuracy(seeds: int) -> None:
    """Attitude/position/velocity RMS on the simulator's issue-4 conditions, mean and worst over seeds."""
    from hdi_detector.testing.estimator_accuracy import ACCURACY_SCENARIOS, flight_accuracy
    from hdi_detector.sim import run_scenario

    print(f'Accuracy on the simulator (RMS after the first second; mean / worst over seeds 1..{seeds})')
    print(f'  {"scenario":<22}{"roll deg":>14}{"pitch deg":>14}{"yaw deg":>14}{"pos mm":>14}{"vel cm/s":>14}')
    for name, scenario in ACCURACY_SCENARIOS.items():
        rows = []
        for seed in range(1, seeds + 1):
            a = flight_accuracy(run_scenario(scenario, seed=seed))
            rows.append([*a.rpy_rms_deg, a.position_rms_m * 1e3, a.velocity_rms_mps * 1e2])
        r = np.array(rows)
        cells = ''.join(f'{m:>7.3f}/{w:<6.3f}' for m, w in zip(r.mean(axis=0), r.max(axis=0)))
        print(f'  {name:<22}{cells}')


def main() -> None:
    """Run the benchmarks and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--samples', type=int, default=5000)
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--node-seconds', type=float, default=5.0)
    parser.add_argument('--no-node', action='store_true', help='skip the node throughput run')
    parser.add_argument('--accuracy-seeds', type=int, default=5,
                        help='simulator seeds for the accuracy table (0: skip)')
    args = parser.parse_args()
    print(f'python {sys.version.split()[0]}, numpy {np.__version__}, load average {os.getloadavg()[0]:.2f} '
          f'on {os.cpu_count()} CPUs')
    bench_madgwick(args.samples, args.repeats)
    bench_estimator(args.samples * 2)
    if args.accuracy_seeds > 0:
        bench_accuracy(args.accuracy_seeds)
    if not args.no_node:
        from hdi_detector.system.processes import executable

        node_exe = executable('estimator_node')
        ours = bench_node(args.node_seconds, 'estimator_node (io_loop waitset, the default)', [node_exe])
        plain = bench_node(args.node_seconds, 'estimator_node -p io_loop:=executor (rclpy.spin)',
                           [node_exe, '--ros-args', '-p', 'io_loop:=executor'])
        relay = bench_node(args.node_seconds, 'peer: plain relay node (same I/O, no estimation, rclpy.spin)',
                           [sys.executable, '-c', RELAY])
        print(f'CPU per IMU sample, same run: waitset / executor loop {ours / plain:.2f}x; waitset estimator_node / '
              f'plain relay {ours / relay:.2f}x; executor estimator_node / plain relay {plain / relay:.2f}x')


if __name__ == '__main__':
    main()
