"""Benchmark of the simulator: single-flight core, batch, bag writing, the generator, and RotorPy side by side.

Run from the repository root with the project venv::

    .venv/bin/python test/bench/bench_sim.py [--quick] [--rotorpy-python /work/scratch/rotorpy-venv/bin/python]

Figures (each printed; "real-time factor" = simulated s / s):
- core: one Simulator at 1 kHz physics with every sensor (IMU 1 kHz, mocap 250 Hz, motors, truth/labels),
  hover in 3 m/s wind with Dryden gusts, 20 s; wall and CPU (process_time) of this process, which runs on
  one core. On a shared machine the CPU figure is the one that measures the code; wall shows the load.
- batch: BatchSimulator, 64 flights of 10 s stepped together (one core).
- bags: write_flight_bag of a 24 s flight (encode + zstd MCAP).
- generator: generate_flights' aggregate real-time factor (2 workers, bags written), wall and per-core CPU.
- node: sim_node at real_time_factor 1.0 with a peer subscribed to every topic; CPU % from the node's
  own statistics line (process_time over wall time, 10 s windows).
- RotorPy 3.0.0 (a throwaway venv; not a project dependency; its Dryden wind needs torch, borrowed from
  the project venv by path): its Environment with the Hummingbird
  parameters, SE3 controller, hover trajectory, DrydenGust 3 m/s, IMU + mocap, sim_rate 1000 Hz, 20 s,
  timed in the same run; the ratio is ours / theirs on CPU time.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from hdi_detector.sim import Simulator
from hdi_detector.sim.bag import write_flight_bag
from hdi_detector.sim.generate import generate, random_flight
from hdi_detector.sim.simulator import BatchSimulator

WIND_HOVER = {'name': 'bench_hover_wind', 'duration_s': 20.0, 'wind': {'mean_mps': [3.0, 0.0, 0.0], 'ramp_s': 0.0},
              'setpoints': [{'t_s': 0.0, 'position_m': [0.0, 0.0, 1.0]}]}

ROTORPY_SCRIPT = r'''
import json, sys, time
# RotorPy's Dryden wind imports torch at module level; borrow the project venv's torch (same CPython 3.12.1,
# same numpy) by appending its site-packages after RotorPy's own, so nothing RotorPy has is shadowed.
sys.path.append(sys.argv[2])
import numpy as np
from rotorpy.environments import Environment
from rotorpy.vehicles.multirotor import Multirotor
from rotorpy.vehicles.hummingbird_params import quad_params
from rotorpy.controllers.quadrotor_control import SE3Control
from rotorpy.trajectories.hover_traj import HoverTraj
from rotorpy.wind.dryden_winds import DrydenGust
from rotorpy.sensors.imu import Imu
t_final = float(sys.argv[1])
rate = 1000
x0 = {'x': np.array([0, 0, 1.0]), 'v': np.zeros(3), 'q': np.array([0, 0, 0, 1]), 'w': np.zeros(3),
      'wind': np.zeros(3), 'rotor_speeds': np.ones(4) * 1788.53}
env = Environment(vehicle=Multirotor(quad_params, initial_state=x0), controller=SE3Control(quad_params),
                  trajectory=HoverTraj(x0=np.array([0, 0, 1.0])),
                  wind_profile=DrydenGust(dt=1 / rate, avg_wind=np.array([3.0, 0, 0]),
                                          sig_wind=np.array([0.6, 0.6, 0.3])),
                  imu=Imu(sampling_rate=rate), sim_rate=rate)
w0, c0 = time.perf_counter(), time.process_time()
res = env.run(t_final=t_final, use_mocap=True, plot=False, animate_bool=False, verbose=False)
w1, c1 = time.perf_counter(), time.process_time()
pos = res['state']['x']
print(json.dumps({'sim_s': float(res['time'][-1]), 'wall_s': w1 - w0, 'cpu_s': c1 - c0, 'steps': len(res['time']),
                  'max_xy_err_m': float(np.max(np.linalg.norm(pos[len(pos)//2:, :2], axis=1)))}))
'''


def _timed(fn) -> tuple[float, float]:
    w0, c0 = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - w0, time.process_time() - c0


def bench_core(duration_s: float, repeats: int) -> dict[str, float]:
    """One flight at 1 kHz with all sensors; best of ``repeats`` (least disturbed by other load)."""
    best = None
    for r in range(repeats):
        sim = Simulator(None, {**WIND_HOVER, 'duration_s': duration_s}, np.random.default_rng(r))
        wall, cpu = _timed(sim.run)
        log = sim.flight_log()
        rec = {'wall_s': wall, 'cpu_s': cpu, 'steps': sim.k,
               'max_xy_err_m': float(np.max(np.linalg.norm(log.truth.position_m[len(log.t_s) // 2:, :2], axis=1)))}
        if best is None or cpu < best['cpu_s']:
            best = rec
    best['rtf_wall'] = duration_s / best['wall_s']
    best['rtf_cpu'] = duration_s / best['cpu_s']
    best['steps_per_s_cpu'] = best['steps'] / best['cpu_s']
    return best


def bench_batch(flights: int, duration_s: float) -> dict[str, float]:
    """``flights`` qdrone flights of ``duration_s`` stepped together."""
    drawn = []
    i = 0
    while len(drawn) < flights:
        p, s = random_flight(1, i, duration_s=(duration_s, duration_s))
        if p.name == 'qdrone':
            drawn.append((p, s))
        i += 1
    sim = BatchSimulator([p for p, _ in drawn], [s for _, s in drawn],
                         [np.random.default_rng([1, j]) for j in range(flights)])
    wall, cpu = _timed(sim.run)
    lw, lc = _timed(sim.flight_logs)
    total = flights * duration_s
    return {'flights': flights, 'rtf_wall': total / wall, 'rtf_cpu': total / cpu,
            'rtf_cpu_with_logs': total / (cpu + lc)}


def bench_bags(duration_s: float) -> dict[str, float]:
    """Encode + write one flight bag (zstd MCAP)."""
    sim = Simulator(None, {**WIND_HOVER, 'duration_s': duration_s}, np.random.default_rng(0))
    sim.run()
    log = sim.flight_log()
    with tempfile.TemporaryDirectory() as tmp:
        write_flight_bag(log, Path(tmp) / 'warm')   # typestore and encoders built once per process
        wall, cpu = _timed(lambda: write_flight_bag(log, Path(tmp) / 'bag'))
        size = sum(f.stat().st_size for f in (Path(tmp) / 'bag').iterdir())
    return {'rtf_wall': duration_s / wall, 'rtf_cpu': duration_s / cpu, 'mb_per_min': size / 1e6 * 60 / duration_s}


def bench_generator(flights: int, duration: tuple[float, float]) -> dict[str, float]:
    """generate() with 2 workers into a temporary folder."""
    with tempfile.TemporaryDirectory() as tmp:
        man = generate(Path(tmp) / 'ds', flights=flights, seed=2, workers=2, duration_s=duration, progress=False)
    cpu = man['sim_cpu_s'] + man['write_cpu_s']
    return {'flights': flights, 'simulated_s': man['simulated_s'], 'wall_s': man['wall_s'],
            'rtf_wall': man['real_time_factor'], 'rtf_per_core_cpu': man['simulated_s'] / cpu,
            'rtf_two_cores_cpu': 2 * man['simulated_s'] / cpu,
            'write_share': man['write_cpu_s'] / cpu}


def bench_rotorpy(python: str, duration_s: float) -> dict[str, float] | str:
    """RotorPy's hover-in-wind flight in its own interpreter; an explanation string if it cannot run."""
    if not Path(python).exists():
        return f'RotorPy interpreter {python} not found (pip install rotorpy==3.0.0 into a throwaway venv)'
    env = {k: v for k, v in os.environ.items() if not k.startswith('_ROS_WHEELS')}
    env.update({'OMP_NUM_THREADS': '1', 'OPENBLAS_NUM_THREADS': '1', 'MKL_NUM_THREADS': '1', 'MPLBACKEND': 'Agg'})
    import torch  # only to locate the project venv's site-packages
    site = str(Path(torch.__file__).resolve().parents[1])
    proc = subprocess.run([python, '-c', ROTORPY_SCRIPT, str(duration_s), site], capture_output=True, text=True,
                          env=env, timeout=1800)
    if proc.returncode != 0:
        return f'RotorPy failed (exit {proc.returncode}): {proc.stderr.strip()[-600:]}'
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out['rtf_wall'] = out['sim_s'] / out['wall_s']
    out['rtf_cpu'] = out['sim_s'] / out['cpu_s']
    return out


def bench_node(seconds: float) -> dict[str, float] | str:
    """sim_node at real_time_factor 1.0 with a subscriber to every topic in this process; its own CPU %."""
    import re
    import signal

    import rclpy
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import qos_profile_sensor_data
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu

    from hdi_detector.ros_env import enforce_loopback, loopback_env
    from hdi_detector.system.processes import executable
    from hdi_detector_msgs.msg import InteractionLabel, MotorCommands

    enforce_loopback()
    domain = 60 + os.getpid() % 30
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    with tempfile.TemporaryDirectory() as tmp:
        log_path = Path(tmp) / 'sim_node.log'
        with open(log_path, 'wb') as log:
            proc = subprocess.Popen([executable('sim_node'), '--ros-args', '-p', 'scenario:=mixed',
                                     '-p', 'real_time_factor:=1.0'], env=loopback_env(domain), stdout=log,
                                    stderr=subprocess.STDOUT, start_new_session=True)
            rclpy.init()
            node = rclpy.create_node('bench_sim_peer')
            counts = {k: 0 for k in ('clock', 'imu', 'mocap', 'motors', 'setpoint', 'odom', 'label')}

            imu_stamps: list[float] = []

            def counter(key: str):
                def cb(msg) -> None:
                    counts[key] += 1
                    if key == 'imu':
                        imu_stamps.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
                return cb
            for key, typ, topic, qos in (('clock', Clock, '/clock', 10),
                                         ('imu', Imu, 'imu/data_raw', qos_profile_sensor_data),
                                         ('mocap', PoseStamped, 'mocap/pose', qos_profile_sensor_data),
                                         ('motors', MotorCommands, 'motor_commands', qos_profile_sensor_data),
                                         ('setpoint', PoseStamped, 'setpoint', 10),
                                         ('odom', Odometry, 'ground_truth/odom', qos_profile_sensor_data),
                                         ('label', InteractionLabel, 'ground_truth/interaction', 10)):
                node.create_subscription(typ, topic, counter(key), qos)
            ex = SingleThreadedExecutor()
            ex.add_node(node)
            t_end = time.monotonic() + seconds
            while time.monotonic() < t_end and proc.poll() is None:
                ex.spin_once(timeout_sec=0.05)
            os.killpg(proc.pid, signal.SIGINT)
            proc.wait(timeout=10)
            ex.shutdown()
            node.destroy_node()
            rclpy.try_shutdown()
        text = log_path.read_text(errors='replace')
    stats = re.findall(r'real-time factor ([0-9.]+) \(asked 1\), CPU ([0-9]+) % of one core, '
                       r'dropped steps ([0-9]+)', text)
    if not stats:
        return f'no statistics line in the node log: {text[-500:]}'
    rtf, cpu, dropped = stats[-1]
    span = (imu_stamps[-1] - imu_stamps[0]) if len(imu_stamps) > 1 else 0.0
    return {'rtf': float(rtf), 'cpu_pct': float(cpu), 'dropped_steps': int(dropped),
            'imu_rate_hz': (len(imu_stamps) - 1) / span if span > 0 else 0.0,
            'imu_received_fraction': len(imu_stamps) / (span / 0.001 + 1) if span > 0 else 0.0, 'counts': counts}


def main() -> int:
    """Run every figure and print it."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--quick', action='store_true', help='shorter runs (smoke test of the script)')
    ap.add_argument('--rotorpy-python', default='/work/scratch/rotorpy-venv/bin/python')
    ap.add_argument('--sections', default='core,batch,bags,gen,node,rotorpy',
                    help='comma-separated subset of core,batch,bags,gen,node,rotorpy '
                         '(the ratio needs core and rotorpy)')
    args = ap.parse_args()
    q = args.quick
    want = set(args.sections.split(','))
    print(f'machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} (others share these cores)')
    core = bench_core(5.0 if q else 20.0, 1 if q else 3) if want & {'core', 'rotorpy'} else None
    if core is not None:
        print(f'core  : 1 flight, 1 kHz physics, all sensors, hover in 3 m/s wind: '
              f'{core["steps_per_s_cpu"]:.0f} steps/s CPU = {core["rtf_cpu"]:.1f}x real time per core '
              f'(wall {core["rtf_wall"]:.1f}x); held within {core["max_xy_err_m"]:.3f} m')
    if 'batch' in want:
        batch = bench_batch(16 if q else 64, 5.0 if q else 10.0)
        print(f'batch : {batch["flights"]} flights stepped together: {batch["rtf_cpu"]:.0f}x real time per core CPU '
              f'({batch["rtf_cpu_with_logs"]:.0f}x with log extraction; wall {batch["rtf_wall"]:.0f}x)')
    if 'bags' in want:
        bags = bench_bags(24.0)
        print(f'bags  : write_flight_bag {bags["rtf_cpu"]:.0f}x real time per core CPU (wall {bags["rtf_wall"]:.0f}x), '
              f'{bags["mb_per_min"]:.1f} MB per flight minute')
    if 'gen' in want:
        gen = bench_generator(24 if q else 128, (10.0, 15.0) if q else (20.0, 40.0))
        print(f'gen   : generate_flights {gen["flights"]} flights ({gen["simulated_s"]:.0f} s), 2 workers: '
              f'{gen["rtf_wall"]:.0f}x real time wall on this shared machine; CPU: {gen["rtf_per_core_cpu"]:.0f}x '
              f'per core = {gen["rtf_two_cores_cpu"]:.0f}x on 2 free cores; '
              f'bag writing {100 * gen["write_share"]:.0f} % '
              'of worker CPU')
    if 'node' in want:
        nd = bench_node(12.0 if q else 22.0)
        if isinstance(nd, str):
            print(f'node  : not measured: {nd}')
        else:
            print(f'node  : sim_node at real_time_factor 1.0, every topic subscribed by a peer: achieved '
                  f'{nd["rtf"]:.2f}x, CPU {nd["cpu_pct"]:.0f} % of one core (its own statistics line), '
                  f'{nd["dropped_steps"]} steps dropped; the Python peer received '
                  f'{100 * nd["imu_received_fraction"]:.0f} % '
                  f'of the 1 kHz IMU stream (best effort; it also takes the other topics)')
    if 'rotorpy' not in want:
        return 0
    rp = bench_rotorpy(args.rotorpy_python, 5.0 if q else 20.0)
    if isinstance(rp, str):
        print(f'rotorpy: not measured: {rp}')
    else:
        print(f'rotorpy: RotorPy 3.0.0 hover in 3 m/s Dryden wind, 1 kHz, IMU + mocap: {rp["rtf_cpu"]:.2f}x real '
              f'time per core CPU (wall {rp["rtf_wall"]:.2f}x); held within {rp["max_xy_err_m"]:.3f} m')
        print(f'ratio : hdi_detector.sim core / RotorPy = {core["rtf_cpu"] / rp["rtf_cpu"]:.1f}x (CPU), '
              f'{core["rtf_wall"] / rp["rtf_wall"]:.1f}x (wall), same run')
    return 0


if __name__ == '__main__':
    sys.exit(main())
