"""Detector speed: per-step inference cost (streaming vs recomputing a window) and end-to-end latency over DDS.

    .venv/bin/python test/bench/bench_detection.py step            # per-step cost, one core
    .venv/bin/python test/bench/bench_detection.py e2e             # imu/data_raw -> detection, 3 node processes
    .venv/bin/python test/bench/bench_detection.py e2e --state-rate --io-loop both --fifo 50   # the README's
    .venv/bin/python test/bench/bench_detection.py features        # features -> detection (detector hop only)
    .venv/bin/python test/bench/bench_detection.py callbacks       # each node's callback CPU per message
    .venv/bin/python test/bench/bench_detection.py rclpy_cost      # CPU per message of an empty rclpy callback
    .venv/bin/python test/bench/bench_detection.py confirmation    # n vs delay / wrong confirmations, sample bags
    .venv/bin/python test/bench/bench_detection.py all

Per step: StreamingDetector.step (z-score, one LSTM step with carried (h, c), softmax, confirmation), with
its numpy step (the default) and its torch step, against WindowedDetector.step (the same model recomputed over the last W steps from the zero state), same process,
same core, same run. Random-weight (seeded) artifacts at 250 Hz with the shipped model's architecture (when
it exists) and the HdiLstm default / the paper's largest search-space size.

End to end: a publisher process sends imu/data_raw at 1 kHz and mocap/pose, setpoint, motor_commands at
250 Hz (hover with noise, stamps on an exact 1 ms grid, the 250 Hz topics before the IMU message of the same
tick); estimator_node, feature_node (250 Hz) and detector_node run as separate processes; this process
subscribes to `detection` (and `features`, for the split) and records CLOCK_MONOTONIC at receipt. The
feature extractor closes the step at boundary b on the first state stamped at or after b, here the state
of the IMU message stamped b itself (the grid is exact): latency = receipt of the Detection stamped b -
publish time of the IMU message stamped b. CLOCK_MONOTONIC is system wide, so the processes' clocks agree.
"""
from __future__ import annotations

import argparse
import bisect
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# One thread for every math library (set before numpy/torch load them): "one core" per step.
for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_var, '1')

import numpy as np  # noqa: E402 - after the thread settings above

RATE_HZ = 250.0
IMU_RATE_HZ = 1000.0
NAMES_SET = 'six_ez'


# ---------------------------------------------------------------------------------------------- helpers
def _pin_one_core(pin: bool) -> str:
    """Optionally pin this process to one CPU (the last one allowed). On a shared machine pinning makes
    preemption by other users' processes worse, so by default only the thread counts are limited."""
    if not pin:
        return 'unpinned, 1 thread'
    try:
        cpus = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpus[-1]})
        return f'cpu {cpus[-1]}'
    except (AttributeError, OSError):
        return 'unpinned'


def cpu_availability(seconds: float = 1.0) -> float:
    """Share of one CPU a busy loop in this process gets (1.0 on an idle machine): context for the figures."""
    w0, c0 = time.monotonic(), time.process_time()
    while time.monotonic() - w0 < seconds:
        pass
    return (time.process_time() - c0) / (time.monotonic() - w0)


def _stats_us(samples_ns) -> dict[str, float]:
    a = np.asarray(samples_ns, dtype=np.float64) / 1e3
    if a.size == 0:
        nan = float('nan')
        return {'n': 0, 'median_us': nan, 'p99_us': nan, 'max_us': nan, 'mean_us': nan}
    return {'n': int(a.size), 'median_us': float(np.median(a)), 'p99_us': float(np.percentile(a, 99)),
            'max_us': float(a.max()), 'mean_us': float(a.mean())}


def _fmt(s: dict[str, float], unit: str = 'us') -> str:
    k = 1.0 if unit == 'us' else 1e-3
    return (f"median {s['median_us'] * k:8.3f} {unit}  p99 {s['p99_us'] * k:8.3f} {unit}  "
            f"max {s['max_us'] * k:8.3f} {unit}  (n={s['n']})")


def _architectures() -> list[tuple[str, dict]]:
    """(label, HdiLstm size) to benchmark: the shipped model's, HdiLstm's default, the paper's largest."""
    from hdi_detector.artifact.meta import DEFAULT_ARTIFACT_PATH, ArtifactError
    from hdi_detector.artifact.pt import load_artifact

    archs = []
    try:
        default = load_artifact(DEFAULT_ARTIFACT_PATH).model.architecture()
        archs.append(('shipped default.pt size', {k: default[k] for k in ('layers', 'units', 'dense_units')}))
    except ArtifactError as exc:
        print(f'(shipped model not available: {exc})')
    for label, arch in (('HdiLstm default 1x100', {'layers': 1, 'units': 100, 'dense_units': 64}),
                        ('paper largest 3x250', {'layers': 3, 'units': 250, 'dense_units': 64})):
        if all(a != arch for _, a in archs):
            archs.append((label, arch))
    return archs


def _bench_artifact(path: Path, arch: dict, seed: int = 0):
    from hdi_detector.testing.random_model import random_artifact
    from hdi_detector.artifact.pt import load_artifact

    return load_artifact(random_artifact(path, np.random.default_rng(seed), feature_set=NAMES_SET,
                                         feature_rate_hz=RATE_HZ, model_id=f'bench-{arch["layers"]}x{arch["units"]}',
                                         **arch))


# ---------------------------------------------------------------------------------------------- per step
def _timed(fn, n_items, items) -> tuple[dict, dict]:
    """Wall (perf_counter) and this thread's CPU time per call: CPU time excludes preemption by other
    processes, so it is the step's own cost on a loaded machine; wall time is what a caller waits."""
    wall, cpu = [], []
    for v in items[:n_items]:
        c0 = time.thread_time_ns()
        t0 = time.perf_counter_ns()
        fn(v)
        wall.append(time.perf_counter_ns() - t0)
        cpu.append(time.thread_time_ns() - c0)
    return _stats_us(wall), _stats_us(cpu)


def bench_step(steps: int, window_steps: int, window_runs: int, pin: bool = False) -> dict:
    """Per-step cost of streaming vs recomputing the window, one core, one thread."""
    import torch

    from hdi_detector.detection import StreamingDetector
    from hdi_detector.testing.windowed_detector import WindowedDetector

    where = _pin_one_core(pin)
    torch.set_num_threads(1)
    print(f'== per-step inference, one core ({where}), torch threads {torch.get_num_threads()}, '
          f'feature rate {RATE_HZ:g} Hz, window {window_steps} steps ({window_steps / RATE_HZ:.2f} s)')
    rng = np.random.default_rng(5)
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, arch in _architectures():
            art = _bench_artifact(Path(tmp) / f'{label.split()[0]}.pt', arch)
            names = list(art.feature_names)
            values = rng.normal(0.0, 1.0, (steps + window_steps + 200, len(names))).cumsum(axis=0) * 0.05
            stream, stream_cpu = {}, {}
            for backend in ('numpy', 'torch'):
                det = StreamingDetector(art, confirmation_steps=25, max_gap_s=0.1, backend=backend)
                clock = iter(np.arange(len(values)) / RATE_HZ)
                for v in values[:200]:  # warm-up (allocator, first-call paths)
                    det.step(next(clock), names, v)
                stream[backend], stream_cpu[backend] = _timed(lambda v: det.step(next(clock), names, v),
                                                              steps, values[200:])
            win = WindowedDetector(art, window_steps)
            for v in values[:window_steps]:  # fill the window first: time only full-window steps
                win.step(v)
            w, w_cpu = _timed(win.step, window_runs, values[window_steps:])
            s = stream['numpy']
            print(f'-- {label} ({arch["layers"]} x {arch["units"]} LSTM, dense {arch["dense_units"]}), wall | CPU')
            for text, wall_s, cpu_s in (('streaming, numpy step (shipped)', s, stream_cpu['numpy']),
                                        ('streaming, torch nn.LSTM step', stream['torch'], stream_cpu['torch']),
                                        (f'recompute {window_steps}-step window', w, w_cpu)):
                print(f'   {text:33s} wall {_fmt(wall_s)}')
                print(f'   {"":33s} CPU  {_fmt(cpu_s)}')
            print(f'   window / streaming (wall): median x{w["median_us"] / s["median_us"]:.1f}, '
                  f'p99 x{w["p99_us"] / s["p99_us"]:.1f}; torch step / numpy step: median '
                  f'x{stream["torch"]["median_us"] / s["median_us"]:.1f}; streaming p99 < 1000 us: '
                  f'wall {"met" if s["p99_us"] < 1000 else "NOT met"}, '
                  f'CPU {"met" if stream_cpu["numpy"]["p99_us"] < 1000 else "NOT met"}')
            results[label] = {'arch': arch, 'streaming': s, 'streaming_cpu': stream_cpu['numpy'],
                              'streaming_torch': stream['torch'], 'streaming_torch_cpu': stream_cpu['torch'],
                              'windowed': w, 'windowed_cpu': w_cpu}
    return results


# ---------------------------------------------------------------------------------------------- publisher
def publisher_main(out_path: str, duration_s: float, mode: str, seed: int, imu_rate_hz: float = IMU_RATE_HZ) -> None:
    """Child process: publish the sensor topics (or Features) on a real-time 1 ms grid; save publish times."""
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Imu

    from hdi_detector.features.definitions import FEATURE_SETS
    from hdi_detector_msgs.msg import Features, MotorCommands

    rng = np.random.default_rng(seed)
    rclpy.init()
    node = rclpy.create_node('bench_sensor_publisher')
    t0_ns = 1_000_000_000_000  # stamps: an exact IMU-period grid from 1000 s, on the 4 ms feature grid
    if mode == 'features':
        pub_f = node.create_publisher(Features, 'features', qos_profile_sensor_data)
        names = list(FEATURE_SETS[NAMES_SET])
        fmsg = Features(feature_set=NAMES_SET, names=names, normalisation_g=1.0, feature_rate_hz=RATE_HZ)
        period_ns = int(1e9 / RATE_HZ)
        wait_for = [pub_f]
    else:
        pub_imu = node.create_publisher(Imu, 'imu/data_raw', qos_profile_sensor_data)
        pub_mocap = node.create_publisher(PoseStamped, 'mocap/pose', qos_profile_sensor_data)
        pub_sp = node.create_publisher(PoseStamped, 'setpoint', qos_profile_sensor_data)
        pub_mot = node.create_publisher(MotorCommands, 'motor_commands', qos_profile_sensor_data)
        imu = Imu()
        imu.header.frame_id = 'base_link'
        imu.orientation_covariance[0] = -1.0
        mocap = PoseStamped()
        mocap.header.frame_id = 'world'
        sp = PoseStamped()
        sp.header.frame_id = 'world'
        sp.pose.position.z = 1.0
        sp.pose.orientation.w = 1.0
        mot = MotorCommands()
        period_ns = int(1e9 / imu_rate_hz)
        wait_for = [pub_imu, pub_mocap, pub_mot, pub_sp]
    deadline = time.monotonic() + 60.0
    while any(p.get_subscription_count() == 0 for p in wait_for) and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)  # let the other side's matching finish too
    n = int(duration_s * 1e9 / period_ns)
    stamps = np.zeros(n, dtype=np.int64)
    pub_times = np.zeros(n, dtype=np.int64)
    start = time.monotonic_ns() + 10_000_000
    per_tick = int(round(1e9 / RATE_HZ)) // period_ns  # IMU ticks per 250 Hz tick
    for k in range(n):
        target = start + k * period_ns
        now = time.monotonic_ns()
        if now < target:  # sleep, not spin: on a 2-CPU machine a spinning publisher starves the nodes
            time.sleep((target - now) * 1e-9)
        stamp_ns = t0_ns + k * period_ns
        sec, nsec = divmod(stamp_ns, 1_000_000_000)
        if mode == 'features':
            fmsg.header.stamp.sec, fmsg.header.stamp.nanosec = sec, nsec
            fmsg.values = (rng.normal(0.0, 0.1, len(names))).tolist()
            pub_times[k] = time.monotonic_ns()
            pub_f.publish(fmsg)
        else:
            if k % per_tick == 0:  # the 250 Hz topics first, so the IMU message is the last input of a tick
                for m in (mocap, sp, mot):
                    m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
                p = rng.normal(0.0, 0.002, 3)
                mocap.pose.position.x, mocap.pose.position.y, mocap.pose.position.z = p[0], p[1], 1.0 + p[2]
                mocap.pose.orientation.w = 1.0
                pub_mocap.publish(mocap)
                pub_sp.publish(sp)
                mot.commands = (0.5 + rng.normal(0.0, 0.01, 4)).astype(np.float32)
                pub_mot.publish(mot)
            imu.header.stamp.sec, imu.header.stamp.nanosec = sec, nsec
            g = rng.normal(0.0, 0.01, 3)
            a = rng.normal(0.0, 0.05, 3)
            imu.angular_velocity.x, imu.angular_velocity.y, imu.angular_velocity.z = g
            imu.linear_acceleration.x, imu.linear_acceleration.y = a[0], a[1]
            imu.linear_acceleration.z = 9.81 + a[2]
            pub_times[k] = time.monotonic_ns()
            pub_imu.publish(imu)
        stamps[k] = stamp_ns
    lateness_ns = pub_times - (start + np.arange(n) * period_ns)
    np.savez(out_path, stamps=stamps, pub_times=pub_times, lateness_ns=lateness_ns)
    time.sleep(0.5)
    node.destroy_node()
    rclpy.try_shutdown()


# ---------------------------------------------------------------------------------------------- e2e
def _cpu_s(pid: int) -> float:
    """User + system CPU seconds a process has used so far (Linux /proc)."""
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')
    except (OSError, IndexError, ValueError):
        return math.nan


def bench_e2e(mode: str, duration_s: float, warmup_s: float, artifact_path: str | None, keep_logs: bool,
              split: bool = False, imu_rate_hz: float = IMU_RATE_HZ, feature_queue_depth: int = 0,
              state_rate_hz: float = 0.0, fifo_priority: int = 0, io_loop: str = 'waitset') -> dict:
    """Run the nodes + publisher as separate processes; measure publish -> Detection receipt latency.

    ``fifo_priority`` > 0 runs every process of the measurement (nodes, publisher, this listener) under
    SCHED_FIFO at that priority (``chrt -f``, needs root or CAP_SYS_NICE), as a real-time deployment would
    run the detection chain; 0 = the normal scheduler."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import qos_profile_sensor_data

    from hdi_detector.artifact.pt import load_artifact
    from hdi_detector.ros_env import enforce_loopback, loopback_env
    from hdi_detector.system.processes import NodeSpec, ProcessGroup, wait_for
    from hdi_detector_msgs.msg import Detection, Features

    enforce_loopback()
    domain = 40 + os.getpid() % 50
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    tmp = Path(tempfile.mkdtemp(prefix='bench_detection_'))
    if artifact_path is None:
        arch = _architectures()[0][1]
        art = _bench_artifact(tmp / 'bench250.pt', arch)
        artifact_path = str(art.path)
    else:
        art = load_artifact(artifact_path)
    if not math.isclose(art.feature_rate_hz, RATE_HZ):
        raise SystemExit(f'{artifact_path} is at {art.feature_rate_hz:g} Hz; this benchmark needs {RATE_HZ:g} Hz')
    a = art.model.architecture()
    sched = f'SCHED_FIFO {fifo_priority}' if fifo_priority > 0 else 'normal scheduler'
    print(f'== end to end ({mode}{f", IMU at {imu_rate_hz:g} Hz, estimator state_rate_hz {state_rate_hz:g}" if mode == "e2e" else ""}, io_loop {io_loop}, {sched}), {duration_s:g} s, model {a["layers"]}x{a["units"]} at {RATE_HZ:g} Hz, '
          f'feature set {art.feature_set}, ROS_DOMAIN_ID {domain}, load average {os.getloadavg()}')

    prefix = ['chrt', '-f', str(fifo_priority)] if fifo_priority > 0 else []
    if fifo_priority > 0:
        # This listener too, before rclpy.init so the DDS threads it starts inherit the policy.
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(fifo_priority))
    specs = []
    if mode == 'e2e':
        specs.append(NodeSpec('estimator_node', 'estimator_node', params={
            'state_rate_hz': float(state_rate_hz), 'io_loop': io_loop}, prefix=prefix))
        if feature_queue_depth:
            # Diagnosis only: the same feature node with a shallower input queue (drops instead of queueing).
            code = ('import sys, hdi_detector.nodes.feature_node as f; '
                    f'f.INPUT_QOS.depth = {int(feature_queue_depth)}; sys.exit(f.main())')
            specs.append(NodeSpec('feature_node', 'python', params={'model_path': artifact_path, 'io_loop': io_loop},
                                  extra_args=['-c', code], prefix=prefix))
        else:
            specs.append(NodeSpec('feature_node', 'feature_node', params={
                'model_path': artifact_path, 'io_loop': io_loop}, prefix=prefix))
    specs.append(NodeSpec('detector_node', 'detector_node', params={'model_path': artifact_path, 'io_loop': io_loop},
                          prefix=prefix))

    rclpy.init()
    node = rclpy.create_node('bench_detection_listener')
    det_rx: list[tuple[int, int]] = []
    feat_rx: list[tuple[int, int]] = []

    def on_det(msg: Detection) -> None:
        det_rx.append((msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec, time.monotonic_ns()))

    def on_feat(msg: Features) -> None:
        feat_rx.append((msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec, time.monotonic_ns()))

    est_rx: list[tuple[int, int]] = []

    def on_est(msg) -> None:
        est_rx.append((msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec, time.monotonic_ns()))

    node.create_subscription(Detection, 'detection', on_det, 100)
    if mode == 'e2e' and split:
        from geometry_msgs.msg import Vector3Stamped

        node.create_subscription(Features, 'features', on_feat, qos_profile_sensor_data)
        node.create_subscription(Vector3Stamped, 'state/accel_world', on_est, qos_profile_sensor_data)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    out_npz = tmp / 'publisher.npz'
    result: dict = {'mode': mode}
    with ProcessGroup(tmp / 'logs', domain_id=domain) as group:
        for s in specs:
            group.start(s)
        ok = wait_for(lambda: node.count_publishers('detection') > 0, 60.0)
        if not ok or group.dead():
            raise SystemExit(f'nodes did not come up: {group.dead()}\n' +
                             '\n'.join(group.log_text(s.name)[-2000:] for s in specs))
        pub = subprocess.Popen([*prefix, sys.executable, __file__, '_publisher', '--out', str(out_npz),
                                '--duration', str(duration_s), '--pub-mode', mode, '--imu-rate', str(imu_rate_hz)],
                               env=loopback_env(domain), stdout=sys.stdout, stderr=sys.stderr)
        cpu0 = {s.name: _cpu_s(group.procs[s.name].pid) for s in specs}
        t_cpu0 = time.monotonic()
        try:
            while pub.poll() is None:
                ex.spin_once(timeout_sec=0.01)
            cpu_share = {name: (_cpu_s(group.procs[name].pid) - c0) / (time.monotonic() - t_cpu0)
                         for name, c0 in cpu0.items()}
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.01)
        finally:
            if pub.poll() is None:
                pub.kill()
        dead = group.dead()
        logs = {s.name: group.log_text(s.name) for s in specs}
    ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    if pub.returncode != 0 or dead:
        raise SystemExit(f'publisher rc {pub.returncode}, dead nodes {dead}; logs in {tmp / "logs"}')

    d = np.load(out_npz)
    stamps, pub_times, late = d['stamps'], d['pub_times'], d['lateness_ns']
    stamp_list = stamps.tolist()
    t_first = stamps[0] + int(warmup_s * 1e9)

    def latencies(rx: list[tuple[int, int]], trigger_after: bool) -> np.ndarray:
        lat = []
        for stamp_ns, rx_ns in rx:
            if stamp_ns < t_first:
                continue
            # e2e: triggered by the first IMU message stamped at or after the step's boundary (on the grid:
            # the one stamped b); features mode: by the Features message with that stamp.
            i = bisect.bisect_left(stamp_list, stamp_ns)
            if i < len(stamp_list) and (trigger_after or stamp_list[i] == stamp_ns):
                lat.append(rx_ns - pub_times[i])
        return np.asarray(lat)

    expected = int((stamps[-1] - t_first) * RATE_HZ / 1e9)
    det_lat = latencies(det_rx, trigger_after=(mode == 'e2e'))
    s = _stats_us(det_lat)
    head = 'raw IMU published -> Detection received' if mode == 'e2e' else 'Features published -> Detection received'
    print(f'   {head}: {_fmt(s, "ms")}')
    print(f'   detections after warm-up: {s["n"]} of ~{expected} feature steps '
          f'({100.0 * s["n"] / max(expected, 1):.1f} %); publisher lateness vs its time grid: '
          f'median {np.median(late) / 1e3:.0f} us, p99 {np.percentile(late, 99) / 1e3:.0f} us')
    result['detection'] = s
    result['cpu_share'] = cpu_share
    print('   CPU used per node process (share of one core over the run, incl. discovery wait): ' +
          ', '.join(f'{k} {100 * v:.0f} %' for k, v in cpu_share.items()))
    if mode == 'e2e' and split:
        e = _stats_us(latencies(est_rx, trigger_after=False))
        print(f'   raw IMU published -> state/accel_world received (estimator hop, every IMU sample): {_fmt(e, "ms")}')
        result['estimator'] = e
        f = _stats_us(latencies(feat_rx, trigger_after=True))
        print(f'   raw IMU published -> Features received (estimator + feature node): {_fmt(f, "ms")}')
        result['features'] = f
    if mode == 'e2e':
        print(f'   p99 target < 5 ms: {"met" if s["p99_us"] < 5000 else "NOT met"}')
    for name, text in logs.items():
        for line in text.splitlines():
            if 'WARN' in line or 'ERROR' in line or 'reset' in line:
                print(f'   [{name}] {line[:200]}')
                break
    if not keep_logs:
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)
    else:
        print(f'   logs: {tmp / "logs"}')
    return result


def bench_callbacks(n: int, artifact_path: str | None) -> dict:
    """CPU cost of each node's callbacks per message, in-process (no DDS delivery, no executor): where the
    per-IMU-sample budget of the three-process pipeline goes."""
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.context import Context
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import Imu

    from hdi_detector.nodes.detector_node import DetectorNode
    from hdi_detector.nodes.estimator_node import EstimatorNode
    from hdi_detector.nodes.feature_node import FeatureNode
    from hdi_detector.ros_env import enforce_loopback
    from hdi_detector_msgs.msg import Features, MotorCommands

    enforce_loopback()
    os.environ['ROS_DOMAIN_ID'] = str(40 + os.getpid() % 50)
    tmp = Path(tempfile.mkdtemp(prefix='bench_detection_cb_'))
    if artifact_path is None:
        artifact_path = str(_bench_artifact(tmp / 'bench250.pt', _architectures()[0][1]).path)
    ctx = Context()
    rclpy.init(context=ctx)
    over = [Parameter('model_path', value=artifact_path)]
    est = EstimatorNode(context=ctx)
    feat = FeatureNode(context=ctx, parameter_overrides=over)
    det = DetectorNode(context=ctx, parameter_overrides=over)
    rng = np.random.default_rng(2)
    imu, mocap, sp, mot = Imu(), PoseStamped(), PoseStamped(), MotorCommands()
    mocap.pose.orientation.w = sp.pose.orientation.w = 1.0
    mocap.pose.position.z = sp.pose.position.z = 1.0
    costs: dict[str, list[int]] = {'estimator_node imu/data_raw (1 kHz)': [], 'feature_node odom+accel (1 kHz)': [],
                                   'detector_node features (250 Hz)': []}
    keys = list(costs)
    sent = []
    orig_publish = feat._pub.publish

    def capture(msg):  # the feature node's output is fed to the detector's callback, timed separately
        orig_publish(msg)
        sent.append(Features(header=msg.header, feature_set=msg.feature_set, names=list(msg.names),
                             values=list(msg.values), normalisation_g=msg.normalisation_g,
                             feature_rate_hz=msg.feature_rate_hz))

    feat._pub.publish = capture
    odom_msgs, accel_msgs = [], []
    est._pub_odom.publish = lambda m: odom_msgs.append(m)
    est._pub_accel.publish = lambda m: accel_msgs.append(m)
    for k in range(n):
        sec, nsec = divmod(1_000_000_000_000 + k * 1_000_000, 1_000_000_000)
        if k % 4 == 0:
            for m in (mocap, sp, mot):
                m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
            mot.commands = (0.5 + rng.normal(0.0, 0.01, 4)).astype(np.float32)
            est._on_mocap(mocap)
            feat._on_setpoint(sp)
            feat._on_motors(mot)
        imu.header.stamp.sec, imu.header.stamp.nanosec = sec, nsec
        a = rng.normal(0.0, 0.05, 3)
        imu.linear_acceleration.x, imu.linear_acceleration.y, imu.linear_acceleration.z = a[0], a[1], 9.81 + a[2]
        odom_msgs.clear()
        accel_msgs.clear()
        c0 = time.thread_time_ns()
        est._on_imu(imu)
        c1 = time.thread_time_ns()
        for m in odom_msgs:
            feat._on_odom(m)
        for m in accel_msgs:
            feat._on_accel(m)
        c2 = time.thread_time_ns()
        costs[keys[0]].append(c1 - c0)
        costs[keys[1]].append(c2 - c1)
        while sent:
            c3 = time.thread_time_ns()
            det._on_features(sent.pop(0))
            costs[keys[2]].append(time.thread_time_ns() - c3)
    print(f'== callback CPU cost per message, in-process, {n} IMU samples (excludes DDS delivery and the '
          'rclpy executor, which add their own per-message cost)')
    out = {}
    for key, v in costs.items():
        st = _stats_us(v[200:])
        rate = 250.0 if '250' in key else 1000.0
        print(f'   {key:38s} {_fmt(st)}  -> {st["mean_us"] * rate / 1e4:.1f} % of a core')
        out[key] = st
    for node in (det, feat, est):
        node.destroy_node()
    ctx.try_shutdown()
    return out


def bench_confirmation(bags: list[str], ns: list[int]) -> dict:
    """Confirmation n against delay and wrong confirmations, shipped model, on the sample bags (figures for the
    choice of n; the bags are simulated flights and may share data with the model's training set)."""
    from hdi_detector.detection import class_interactions, confirmed_events
    from hdi_detector.artifact.pt import load_artifact
    from hdi_detector.pipeline import features_from_bag

    art = load_artifact(None)
    cls_map = np.array([int(c) for c in class_interactions(art.class_names)])
    data = {}
    for bag in bags:
        tab = features_from_bag(bag, art.feature_set, art.feature_rate_hz)
        data[Path(bag).name] = (tab, cls_map[art.predict_proba(tab.values).argmax(axis=1)])
    print(f'== confirmation n, model {art.model_id!r} at {art.feature_rate_hz:g} Hz (recorded n '
          f'{art.meta.confirmation_steps}); delay = labelled onset -> confirmation of that class')
    out = {}
    for n in ns:
        row = {}
        for name, (tab, cls) in data.items():
            events = confirmed_events(cls, n)
            changes = np.flatnonzero(np.diff(tab.labels) != 0) + 1
            delays = []
            for i in changes:
                if tab.labels[i] == 0:
                    continue
                hits = [tab.t_s[k] - tab.t_s[i] for k, c in events if c == tab.labels[i] and tab.t_s[k] >= tab.t_s[i]]
                delays.append(round(float(min(hits)), 2) if hits else None)
            wrong = [int(c) for k, c in events if c != tab.labels[k]]
            row[name] = {'events': len(events), 'wrong_class': len(wrong),
                         'false_pull': sum(1 for c in wrong if c == 1), 'delays_s': delays}
        out[n] = row
        print(f'   n={n:3d} ({n / art.feature_rate_hz:.2f} s): ' + ' | '.join(
            f'{k}: delays {v["delays_s"]}, wrong {v["wrong_class"]} (pull {v["false_pull"]})' for k, v in row.items()))
    return out


def bench_rclpy_cost(duration_s: float) -> dict:
    """CPU per received message of a trivial rclpy subscriber (empty callback) at 1 kHz: the floor cost of any
    Python node's input here, for comparison with the callbacks' own cost."""
    import rclpy
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.qos import qos_profile_sensor_data

    from hdi_detector.ros_env import enforce_loopback, loopback_env

    enforce_loopback()
    domain = 40 + os.getpid() % 50
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    sub = subprocess.Popen([sys.executable, __file__, '_pub1k', '--duration', str(duration_s)],
                           env=loopback_env(domain))
    rclpy.init()
    node = rclpy.create_node('bench_rclpy_cost_sub')
    count = [0]
    node.create_subscription(Vector3Stamped, 'bench_cost', lambda m: count.__setitem__(0, count[0] + 1),
                             qos_profile_sensor_data)
    c0 = k0 = None
    while sub.poll() is None:
        rclpy.spin_once(node, timeout_sec=0.1)
        if count[0] and c0 is None:
            c0, k0 = time.process_time(), count[0]
    cpu_us = 1e6 * (time.process_time() - (c0 or 0.0)) / max(count[0] - (k0 or 0), 1)
    node.destroy_node()
    rclpy.try_shutdown()
    print(f'== rclpy floor: {count[0]} messages received at 1 kHz, CPU per message {cpu_us:.0f} us '
          '(SingleThreadedExecutor, empty callback)')
    return {'messages': count[0], 'cpu_per_message_us': cpu_us}


def _pub1k_main(duration_s: float) -> None:
    import rclpy
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.qos import qos_profile_sensor_data

    rclpy.init()
    node = rclpy.create_node('bench_rclpy_cost_pub')
    pub = node.create_publisher(Vector3Stamped, 'bench_cost', qos_profile_sensor_data)
    deadline = time.monotonic() + 60.0
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)
    msg = Vector3Stamped()
    t0 = time.monotonic()
    for k in range(int(duration_s * 1000)):
        wait = t0 + k * 1e-3 - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        pub.publish(msg)
    time.sleep(0.3)
    node.destroy_node()
    rclpy.try_shutdown()


def main() -> None:
    """Command line (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('what', choices=['step', 'callbacks', 'e2e', 'features', 'confirmation', 'rclpy_cost', 'all',
                                     '_publisher', '_pub1k'])
    ap.add_argument('--steps', type=int, default=3000, help='timed streaming steps per model')
    ap.add_argument('--window', type=int, default=250, help='window of the recompute peer [steps] (1 s at 250 Hz)')
    ap.add_argument('--window-runs', type=int, default=300, help='timed window recomputations per model')
    ap.add_argument('--duration', type=float, default=20.0, help='end-to-end publish duration [s]')
    ap.add_argument('--warmup', type=float, default=2.0, help='end-to-end seconds discarded at the start')
    ap.add_argument('--artifact', default=None, help='a 250 Hz artifact for end to end (default: random weights)')
    ap.add_argument('--keep-logs', action='store_true')
    ap.add_argument('--state-rate', action='store_true',
                    help='e2e: also run with estimator_node state_rate_hz = the feature rate (same run)')
    ap.add_argument('--split', action='store_true',
                    help='also receive state/accel_world (1 kHz) and features for a per-hop split (loads this '
                         'listener process: the end-to-end figure is taken without it)')
    ap.add_argument('--pin', action='store_true', help='pin the per-step benchmark to one CPU')
    ap.add_argument('--nice', type=int, default=0,
                    help='niceness increment for this run and its child processes (negative needs root): on a '
                         'shared machine, -10 gives the pipeline the priority it has on a vehicle')
    ap.add_argument('--fifo', type=int, default=0, metavar='PRIORITY',
                    help='e2e: run the nodes, the publisher and the listener under SCHED_FIFO at this priority '
                         '(chrt -f; needs root), as on a real-time vehicle; 0 = normal scheduler')
    ap.add_argument('--io-loop', choices=['waitset', 'executor', 'both'], default='waitset',
                    help="e2e: the nodes' receive loop (hdi_detector.nodes.sensor_loop); both = each, same run")
    ap.add_argument('--json', default=None, help='write the figures to this file')
    ap.add_argument('--imu-rate', type=float, default=IMU_RATE_HZ,
                    help='imu/data_raw rate [Hz] for e2e (a multiple of 250; the target is stated at 1000)')
    ap.add_argument('--feature-queue-depth', type=int, default=0,
                    help="diagnosis: run feature_node with this input queue depth instead of its own")
    ap.add_argument('--out', help=argparse.SUPPRESS)
    ap.add_argument('--pub-mode', default='e2e', help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.what == '_pub1k':
        _pub1k_main(args.duration)
        return
    if args.what == '_publisher':
        publisher_main(args.out, args.duration, args.pub_mode, seed=1, imu_rate_hz=args.imu_rate)
        return
    if args.nice:
        os.nice(args.nice)  # inherited by every node and the publisher started below
    print(f'niceness {os.nice(0)}, load average {os.getloadavg()}, {os.cpu_count()} CPUs; a busy loop here gets '
          f'{100 * cpu_availability():.0f} % of one CPU (100 % on an idle machine)')
    results = {}
    if args.what in ('step', 'all'):
        results['step'] = bench_step(args.steps, args.window, args.window_runs, args.pin)
    if args.what == 'confirmation':
        root = Path(__file__).resolve().parents[2] / 'bags'
        results['confirmation'] = bench_confirmation(
            [str(root / b) for b in ('pull', 'twist', 'wind', 'payload_handover') if (root / b).exists()],
            [1, 8, 16, 25, 40, 60])
    if args.what == 'rclpy_cost':
        results['rclpy_cost'] = bench_rclpy_cost(min(args.duration, 10.0))
    if args.what in ('callbacks', 'all'):
        results['callbacks'] = bench_callbacks(4000, args.artifact)
    loops = ['executor', 'waitset'] if args.io_loop == 'both' else [args.io_loop]
    for mode in ('features', 'e2e'):
        if args.what not in (mode, 'all'):
            continue
        # The same graph with the estimator's state decimated to the feature rate, and/or with the other
        # receive loop, in the same run.
        rates = [0.0, RATE_HZ] if mode == 'e2e' and args.state_rate else [0.0]
        for loop in loops:
            for rate in rates:
                key = mode + ('_state_rate' if rate else '') + (f'_{loop}' if len(loops) > 1 else '')
                results[key] = bench_e2e(mode, args.duration, args.warmup, args.artifact, args.keep_logs, args.split,
                                         args.imu_rate, args.feature_queue_depth, state_rate_hz=rate,
                                         fifo_priority=args.fifo, io_loop=loop)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + '\n')


if __name__ == '__main__':
    main()
