"""Benchmark (issue 20 item 5): the detection chain under 1x, 2x and 5x its nominal input rate.

    python test/bench/bench_overload.py [--rates 1,2,5] [--seconds 20] [--profile vehicle|imu] [--json OUT]

The real ``feature_node`` and ``detector_node`` run as processes (DDS on loopback, a domain of this run's own).
A feeder process publishes ``odom``, ``state/accel_world``, ``motor_commands`` and ``setpoint`` as the estimator
and the autopilot would, stamped with the wall clock (the nodes' ROS clock) on each stream's grid, k times
denser than nominal: at 5x the nodes receive five times as many messages per second of flight, for the same
100 Hz of feature steps. Nominal (``--profile vehicle``, config/qdrone.yaml): odom and accel 100 Hz (the
estimator's ``state_rate_hz``), motor commands 250 Hz, setpoint 250 Hz; ``--profile imu``: odom and accel at
the 1 kHz IMU rate and motor commands at 1 kHz (the nodes' defaults, ``state_rate_hz`` 0).

Printed per rate: feature steps and detections delivered (received by an observer, against the boundaries the
flight's time holds), the drops each node counted by reason (its exit summary), the latency of a feature step
and of a detection (arrival at the observer minus the step's stamp: p50, p99, max), each node's RSS at the start
and the end of the feed and its CPU use, the feeder's own lag, and whether the detector was consistent: every
detection equal (class, confirmation) to an offline StreamingDetector fed the feature steps the observer saw.

Targets: at 5x at least 80 % of feature steps delivered (or every drop counted and the detector consistent), p99
latency under 20 ms, memory flat. The load average is printed: on a shared 2-core machine the figures include
the other jobs' CPU use.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / 'test'))
sys.path.insert(0, str(REPO / 'test' / 'bench'))
from bench_load import _node_dict  # noqa: E402  (a node's exit-summary dict)
from onboard_probe import _cpu_s, _status_mb  # noqa: E402  (/proc readings)

PROFILES = {   # stream -> nominal rate [Hz]
    'vehicle': {'odom': 100.0, 'motors': 250.0, 'setpoint': 250.0},
    'imu': {'odom': 1000.0, 'motors': 1000.0, 'setpoint': 250.0},
}
WARMUP_S = 2.0      # feed before the measured window (discovery, first steps)
TAIL_S = 0.5        # steps this close to the end of the feed are not counted (still in flight)
FEATURE_RATE_HZ = 100.0


# ------------------------------------------------------------------ the feeder (a child process)
class _Template:
    """One message serialised once; each publish patches its header stamp and a few values in the bytes (a
    Python publisher serialising every message could not feed 5x the IMU-rate profile on a loaded 2-core
    machine: the feeder, not the nodes, would then be what lags)."""

    def __init__(self, msg, fields: dict[str, tuple[str, object]]) -> None:
        """``fields``: name -> (struct format, setter(msg, sentinel)) of each value patched per publish."""
        import struct

        from rclpy.serialization import serialize_message
        self.offsets: dict[str, tuple[int, str]] = {}
        for k, (fmt, setter) in fields.items():
            sentinel = 1234.5678 + len(self.offsets)
            setter(msg, sentinel)
            data = serialize_message(msg)
            self.offsets[k] = (data.index(struct.pack(fmt, sentinel)), fmt)
            setter(msg, 0.0)
        self.data = bytearray(serialize_message(msg))
        self._pack = struct.pack_into

    def stamped(self, t_ns: int, **values: float) -> bytes:
        """The message stamped ``t_ns`` (the Header is the first field: sec, nanosec after the 4-byte CDR
        encapsulation) with ``values`` written in."""
        self._pack('<iI', self.data, 4, t_ns // 1_000_000_000, t_ns % 1_000_000_000)
        for k, v in values.items():
            off, fmt = self.offsets[k]
            self._pack(fmt, self.data, off, v)
        return bytes(self.data)


def _setter(path: str):
    def set_(msg, v):
        *head, last = path.split('.')
        obj = msg
        for name in head:
            obj = getattr(obj, name)
        if last.startswith('commands'):
            c = list(obj.commands)
            c[int(last[-1])] = v
            obj.commands = c
        else:
            setattr(obj, last, v)
    return set_


def feed(rate_factor: float, seconds: float, profile: str, seed: int = 0) -> dict:
    """Publish the four input streams for ``seconds`` of wall time at ``rate_factor`` x the profile's rates."""
    import rclpy
    from geometry_msgs.msg import PoseStamped, Vector3Stamped
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from hdi_detector_msgs.msg import MotorCommands

    rclpy.init()
    node = rclpy.create_node('overload_feeder')
    qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)  # what the estimator publishes
    pubs = {'odom': node.create_publisher(Odometry, 'odom', qos),
            'accel': node.create_publisher(Vector3Stamped, 'state/accel_world', qos),
            'motors': node.create_publisher(MotorCommands, 'motor_commands', qos),
            'setpoint': node.create_publisher(PoseStamped, 'setpoint', 10)}
    odom, accel, motors, sp = Odometry(), Vector3Stamped(), MotorCommands(), PoseStamped()
    odom.header.frame_id = accel.header.frame_id = sp.header.frame_id = 'odom'
    odom.pose.pose.position.z = sp.pose.position.z = 1.0
    odom.pose.pose.orientation.w = sp.pose.orientation.w = 1.0
    motors.commands = [0.59] * 4
    t_odom = _Template(odom, {'z': ('<d', _setter('pose.pose.position.z'))})
    t_accel = _Template(accel, {k: ('<d', _setter(f'vector.{k}')) for k in 'xyz'})
    t_motors = _Template(motors, {f'u{i}': ('<f', _setter(f'commands{i}')) for i in range(4)})
    t_sp = _Template(sp, {})
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal((4096, 4)).tolist()   # cycled: the hovering vehicle's small wobble
    # Wait until both nodes subscribe to every stream (discovery), so the window starts with a matched graph.
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline and min(p.get_subscription_count() for p in pubs.values()) < 1:
        time.sleep(0.05)
    rates = {k: v * rate_factor for k, v in PROFILES[profile].items()}
    periods_ns = {k: int(round(1e9 / r)) for k, r in rates.items()}
    t0_ns = (time.time_ns() // 1_000_000_000 + 1) * 1_000_000_000   # a whole second: every grid starts on it
    nxt = dict.fromkeys(periods_ns, t0_ns)
    end_ns = t0_ns + int(seconds * 1e9)
    order = ('motors', 'setpoint', 'odom')   # held inputs before the state of the same stamp (as sim_node)
    counts = dict.fromkeys(order, 0)
    lags_ns: list[int] = []
    state_pub_ns: list[tuple[int, int]] = []   # (stamp, publish time) of each state: the chain's own latency
    j = 0
    while True:
        t_ns = min(nxt.values())
        if t_ns >= end_ns:
            break
        delay_s = (t_ns - time.time_ns()) * 1e-9
        if delay_s > 0:
            time.sleep(delay_s)
        lags_ns.append(time.time_ns() - t_ns)
        for k in order:
            if nxt[k] != t_ns:
                continue
            nxt[k] += periods_ns[k]
            counts[k] += 1
            j = (j + 1) % len(noise)
            n = noise[j]
            if k == 'motors':
                pubs['motors'].publish(t_motors.stamped(t_ns, u0=0.59 + 0.005 * n[0], u1=0.59 + 0.005 * n[1],
                                                        u2=0.59 + 0.005 * n[2], u3=0.59 + 0.005 * n[3]))
            elif k == 'setpoint':
                pubs['setpoint'].publish(t_sp.stamped(t_ns))
            else:
                pubs['odom'].publish(t_odom.stamped(t_ns, z=1.0 + 0.002 * n[0]))
                pubs['accel'].publish(t_accel.stamped(t_ns, x=0.05 * n[1], y=0.05 * n[2], z=0.05 * n[3]))
                state_pub_ns.append((t_ns, time.time_ns()))
    time.sleep(1.0)   # let the last messages be delivered before the endpoints go
    node.destroy_node()
    rclpy.shutdown()
    lag = np.array(lags_ns) * 1e-6
    return {'t0_s': t0_ns * 1e-9, 'end_s': end_ns * 1e-9, 'published': counts, 'rates_hz': rates,
            'lag_p99_ms': float(np.percentile(lag, 99)), 'lag_max_ms': float(lag.max()), 'state_pub_ns': state_pub_ns}


# ------------------------------------------------------------------ the observer (this process)
class Observer:
    """Records every feature step and detection with its arrival time (wall clock, as the stamps)."""

    def __init__(self, domain_id: int) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        from hdi_detector_msgs.msg import Detection, Features

        self.features: list[tuple[float, float, tuple]] = []     # (arrival_s, stamp_s, values)
        self.detections: list[tuple[float, float, int, bool]] = []   # (arrival_s, stamp_s, class, confirmed)
        self.names: list[str] = []
        self._ctx = rclpy.context.Context()
        rclpy.init(context=self._ctx, domain_id=domain_id)
        self.node = rclpy.create_node('overload_observer', context=self._ctx)
        qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(Features, 'features', self._on_features, qos)
        self.node.create_subscription(Detection, 'detection', self._on_detection, qos)
        self._executor = SingleThreadedExecutor(context=self._ctx)
        self._executor.add_node(self.node)
        self._run = True
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while self._run and self._ctx.ok():
            self._executor.spin_once(timeout_sec=0.05)

    def _on_features(self, m) -> None:
        now = time.time()
        if not self.names:
            self.names = list(m.names)
        self.features.append((now, m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, tuple(m.values)))

    def _on_detection(self, m) -> None:
        now = time.time()
        self.detections.append((now, m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, int(m.interaction),
                                bool(m.confirmed)))

    def close(self) -> None:
        self._run = False
        self._thread.join(timeout=2.0)
        self._executor.shutdown()
        self.node.destroy_node()
        self._ctx.try_shutdown()


def _published(log: str) -> int | None:
    """The count a node's exit summary starts with ('published N ...')."""
    import re
    found = re.findall(r': published (\d+) (?:feature steps|detections);', log)
    return int(found[-1]) if found else None


def _missing(log: str) -> int | None:
    lines = [ln for ln in log.splitlines() if 'missing steps: ' in ln]
    return int(lines[-1].rsplit('missing steps: ', 1)[1].split()[0]) if lines else None


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else math.nan


def consistency(obs: Observer, window: tuple[float, float]) -> tuple[int, int]:
    """(detections in the window that differ from an offline StreamingDetector fed the observed feature steps,
    detections compared)."""
    from hdi_detector.artifact import load_numpy_artifact
    from hdi_detector.detection.streaming import StreamingDetector, default_confirmation_steps
    art = load_numpy_artifact()
    det = StreamingDetector(art, default_confirmation_steps(art), 0.1, release_rule='auto')
    offline = {}
    for _, stamp, values in sorted(obs.features, key=lambda f: f[1]):
        r = det.step(stamp, obs.names, np.array(values))
        if r is not None:
            offline[round(stamp, 4)] = (int(r.interaction), bool(r.confirmed))
    live = [(round(s, 4), (c, conf)) for _, s, c, conf in obs.detections if window[0] <= s < window[1]]
    differ = sum(1 for s, v in live if offline.get(s) != v)
    return differ, len(live)


def run_rate(rate_factor: float, seconds: float, profile: str, domain_id: int, log_dir: Path,
             fifo_priority: int = 0) -> dict:
    """One rate: start the nodes, the observer and the feeder; the figures."""
    from hdi_detector.system.bringup import fifo_prefix
    from hdi_detector.system.processes import NodeSpec, ProcessGroup, wait_for

    group = ProcessGroup(log_dir, domain_id)
    obs = Observer(domain_id)
    try:
        prefix = fifo_prefix(fifo_priority)   # the feeder stands for the estimator: the same priority
        procs = {n: group.start(NodeSpec(n, n, prefix=prefix)) for n in ('feature_node', 'detector_node')}
        code = ('import json,sys; sys.path.insert(0, %r); from bench_overload import feed; '
                'print("FEED_JSON " + json.dumps(feed(%r, %r, %r)))') % (
                    str(Path(__file__).parent), rate_factor, seconds + WARMUP_S, profile)
        feeder = subprocess.Popen([*prefix, sys.executable, '-c', code], env=group.env, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True)
        wait_for(lambda: obs.detections or feeder.poll() is not None, 60.0)
        time.sleep(WARMUP_S)
        start = {n: (_status_mb(p.pid, 'VmRSS'), _cpu_s(p.pid), time.monotonic()) for n, p in procs.items()}
        out, err = feeder.communicate(timeout=seconds + 120.0)
        end = {n: (_status_mb(p.pid, 'VmRSS'), _cpu_s(p.pid), time.monotonic()) for n, p in procs.items()}
        fed = next((json.loads(ln[len('FEED_JSON '):]) for ln in out.splitlines() if ln.startswith('FEED_JSON ')),
                   None)
        if fed is None:
            raise RuntimeError(f'feeder failed: {err[-2000:]}')
        time.sleep(0.5)
    finally:
        group.stop_all()
        obs.close()
    window = (fed['t0_s'] + WARMUP_S, fed['end_s'] - TAIL_S)
    expected = int(round((window[1] - window[0]) * FEATURE_RATE_HZ))
    feats = [(a, s) for a, s, _ in obs.features if window[0] <= s < window[1]]
    dets = [(a, s) for a, s, _, _ in obs.detections if window[0] <= s < window[1]]
    differ, compared = consistency(obs, window)
    pub = np.array(fed.pop('state_pub_ns'), dtype=np.int64).reshape(-1, 2)

    def chain_ms(rows: list[tuple[float, float]]) -> list[float]:
        """Arrival minus the publication of the state that closed the step (the first stamped >= it): the
        nodes' and DDS's latency, without the feeder's own lag."""
        if not rows or not len(pub):
            return [math.nan] * 3
        a, st = np.array(rows).T
        k = np.minimum(np.searchsorted(pub[:, 0], np.round(st * 1e9).astype(np.int64)), len(pub) - 1)
        lat = [1e3 * x for x in a - pub[k, 1] * 1e-9]
        return [_pct(lat, q) for q in (50, 99, 100)]
    logs = {n: group.log_text(n) for n in procs}
    grid = np.round(np.arange(int(np.ceil(window[0] * FEATURE_RATE_HZ)), int(np.ceil(window[1] * FEATURE_RATE_HZ)))
                    / FEATURE_RATE_HZ, 4)
    seen = {round(s, 4) for _, s in feats}
    missing = [float(t) for t in grid if t not in seen]
    return {
        'rate_factor': rate_factor, 'expected_steps': expected,
        'features_delivered_pct': 100.0 * len(feats) / expected, 'detections_delivered_pct': 100.0 * len(dets) / expected,
        'feature_latency_ms': [_pct([1e3 * (a - s) for a, s in feats], q) for q in (50, 99, 100)],
        'detection_latency_ms': [_pct([1e3 * (a - s) for a, s in dets], q) for q in (50, 99, 100)],
        'feature_chain_ms': chain_ms(feats), 'detection_chain_ms': chain_ms(dets),
        'rss_mb': {n: (start[n][0], end[n][0]) for n in procs},
        'cpu_pct': {n: 100.0 * (end[n][1] - start[n][1]) / (end[n][2] - start[n][2]) for n in procs},
        'feature_node': {k: _node_dict(logs['feature_node'], k) for k in ('dropped steps: ', 'rejections: ',
                                                                             'input rejections: ')},
        'detector_node': {k: _node_dict(logs['detector_node'], k) for k in ('rejections: ', 'input rejections: ',
                                                                               'resets: ')}
        | {'missing steps': _missing(logs['detector_node'])},
        'missing_feature_stamps': missing[:20], 'missing_features': len(missing),
        'published': {n: _published(logs[n]) for n in procs},
        'detector_inconsistent': differ, 'detections_compared': compared, 'feeder': fed,
        'load': Path('/proc/loadavg').read_text().split()[:3],
    }


def _print(r: dict) -> None:
    fl, dl = r['feature_latency_ms'], r['detection_latency_ms']
    print(f"\n{r['rate_factor']:g}x (feeder published {r['feeder']['published']}, its lag p99 "
          f"{r['feeder']['lag_p99_ms']:.1f} ms, max {r['feeder']['lag_max_ms']:.1f} ms; load {' '.join(r['load'])})")
    print(f"  feature steps delivered {r['features_delivered_pct']:.1f} % of {r['expected_steps']}, detections "
          f"{r['detections_delivered_pct']:.1f} % (received by the observer; the nodes published "
          f"{r['published']['feature_node']} feature steps and {r['published']['detector_node']} detections in all, "
          f"warm-up and tail included); steps missing at the observer: {r['missing_features']} "
          f"{r['missing_feature_stamps'][:5]}")
    print(f'  latency from the stamp: feature p50 {fl[0]:.1f} / p99 {fl[1]:.1f} / max {fl[2]:.1f} ms; detection p50 '
          f'{dl[0]:.1f} / p99 {dl[1]:.1f} / max {dl[2]:.1f} ms')
    fc, dc = r['feature_chain_ms'], r['detection_chain_ms']
    print(f'  latency from the closing input\'s publication (without the feeder\'s lag): feature p50 {fc[0]:.1f} / '
          f'p99 {fc[1]:.1f} / max {fc[2]:.1f} ms; detection p50 {dc[0]:.1f} / p99 {dc[1]:.1f} / max {dc[2]:.1f} ms')
    for n in ('feature_node', 'detector_node'):
        counts = {k.rstrip(': '): v for k, v in r[n].items() if v}
        rss = r['rss_mb'][n]
        print(f"  {n}: counted {counts or 'nothing'}; RSS {rss[0]:.1f} -> {rss[1]:.1f} MB; CPU {r['cpu_pct'][n]:.0f} %")
    print(f"  detector consistent with offline on the observed steps: {r['detections_compared'] - r['detector_inconsistent']}"
          f" of {r['detections_compared']} detections")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--rates', default='1,2,5', help='input rate factors, comma separated')
    parser.add_argument('--seconds', type=float, default=20.0, help='measured feed per rate [s]')
    parser.add_argument('--profile', choices=sorted(PROFILES), default='vehicle')
    parser.add_argument('--json', type=Path, default=None)
    parser.add_argument('--fifo-priority', type=int, default=0,
                        help='run the nodes and the feeder under SCHED_FIFO at this priority, as a real-time vehicle '
                        'runs the detection chain (root or an rtprio limit; 0 = the normal scheduler)')
    args = parser.parse_args(argv)
    from onboard_probe import bench_domain
    domain = bench_domain()
    print(f'profile {args.profile} {PROFILES[args.profile]} Hz nominal; SCHED_FIFO {args.fifo_priority or "off"}; '
          'load average at start '
          f"{' '.join(Path('/proc/loadavg').read_text().split()[:3])} ({os.cpu_count()} cores)", flush=True)
    if args.fifo_priority:   # the observer too: it timestamps the arrivals the latencies are measured at
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.fifo_priority))
    results = []
    with tempfile.TemporaryDirectory(prefix='bench_overload_') as tmp:
        for k in (float(x) for x in args.rates.split(',')):
            results.append(run_rate(k, args.seconds, args.profile, domain, Path(tmp) / f'{k:g}x', args.fifo_priority))
            _print(results[-1])
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
