"""Load benchmark (issue 17; a benchmark, not a timed test): the demo and the detection chain with a CPU-bound
competitor on every core.

For each mode it flies the demo scenario through the real node graph and prints:
  * live-versus-offline agreement: the class of every recorded live detection against replay_eval's class for
    the same step of the flight's own bag (steps missing live count as disagreeing), and the steps that differ;
  * stale detections the gripper refused (its summary's refusals), the handover verdict and the release latency
    (release commanded after the pull onset, sim time);
  * messages lost by the recorder (received against the publishers' counts, per topic);
  * wall time.
Modes: ``realtime`` (the demo as `bash .ci/hdi demo` flies it, sim time paced by the wall clock) and ``lockstep``
(sim time waits for the onboard nodes). ``replay`` plays a shipped bag lock-step into the live detection chain and
compares every step with replay_eval.

    python test/bench/bench_load.py                       # both flight modes + replay, competitors on every core
    python test/bench/bench_load.py --competitors 0       # the same on an otherwise idle machine
    python test/bench/bench_load.py --modes lockstep --rounds 3
"""
from __future__ import annotations

import argparse
import ast
import multiprocessing as mp
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))


def _burn() -> None:
    os.nice(0)
    x = 0
    while True:
        x = (x * 1103515245 + 12345) & 0x7FFFFFFF


def _node_dict(log: str, key: str) -> dict:
    lines = [ln for ln in log.splitlines() if key in ln]
    if not lines:
        return {}
    text = lines[-1][lines[-1].index(key) + len(key):]
    try:
        return ast.literal_eval(text[:text.index('}') + 1])
    except (ValueError, SyntaxError):
        return {}


def agreement(bag: Path) -> tuple[float, int, list[float]]:
    """(share of offline steps whose live class is the same, offline steps, stamps that differ or are missing)."""
    from hdi_detector.rosio.bag import read_bag
    from hdi_detector.artifact.pt import load_artifact
    from hdi_detector.system.replay_eval import replay_bag

    art = load_artifact()
    off = replay_bag(bag, art, art.meta.confirmation_steps)
    off_t = np.round(off.evaluation.table.t_s, 6)
    off_cls = np.array([r.interaction if r is not None else -1 for r in off.detections])
    det = read_bag(bag, topics=('detection',))['detection']
    live = dict(zip(np.round(det.stamp_s, 6).tolist(), np.asarray(det['interaction']).tolist()))
    same = np.array([live.get(t, -2) == c for t, c in zip(off_t.tolist(), off_cls.tolist())])
    return float(same.mean()) if len(same) else float('nan'), len(same), off_t[~same].tolist()


def fly(mode: str, out: Path, rtf: float, domain_id: int) -> dict:
    from hdi_detector.system.demo import run_flight

    t0 = time.monotonic()
    s = run_flight(out, 'qdrone_payload', 'demo_handover', rtf, domain_id=domain_id, progress=False,
                   lockstep=(mode == 'lockstep'), wall_timeout_s=1800.0)
    wall = time.monotonic() - t0
    grip = (out / 'logs' / 'gripper_node.log').read_text(errors='replace')
    refusals = _node_dict(grip, 'refusals ')
    agree, steps, differ = agreement(Path(s['bag']))
    lost = {t: r['lost'] for t, r in s['messages']['per_topic'].items() if r['lost']}
    onset = [lat for lat in s['pull_latency_s'] if lat is not None]
    return {'mode': mode, 'ok': s['ok'], 'verdict': s['verdict'], 'wall_s': wall, 'sim_s': s['sim_s'],
            'agree': agree, 'steps': steps, 'differ': differ, 'stale_refused': int(refusals.get('stale', 0)),
            'refusals': refusals, 'lost': sum(lost.values()), 'lost_per_topic': lost,
            'received': sum(r['received'] for r in s['messages']['per_topic'].values()),
            'detection_latency_s': onset[0] if onset else None}


def replay(out: Path, domain_id: int) -> dict:
    """A shipped bag played lock-step into estimator, feature and detector nodes: agreement on every step."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from hdi_detector.artifact.pt import load_artifact
    from hdi_detector.nodes.lockstep import Participant
    from hdi_detector.system.processes import NodeSpec, ProcessGroup
    from hdi_detector.system.replay_eval import replay_bag
    from hdi_detector_msgs.msg import Detection

    bag = REPO / 'bags' / 'pull'
    art = load_artifact()
    off = replay_bag(bag, art, art.meta.confirmation_steps)
    off_t = np.round(off.evaluation.table.t_s, 6)
    off_cls = [r.interaction for r in off.detections]
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    node = rclpy.create_node('replay_listener', context=ctx,
                             parameter_overrides=[Parameter('use_sim_time', value=True)])
    live: list = []
    node.create_subscription(Detection, 'detection', live.append, 10000)
    listener = Participant(node, publish_acks=True)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    chain = ('estimator_node', 'feature_node', 'detector_node')
    t0 = time.monotonic()
    with ProcessGroup(out / 'logs', domain_id) as group:
        for name in chain:
            group.start(NodeSpec(name, name, params={'use_sim_time': True, 'lockstep': True}))
        player = group.start(NodeSpec('bag_player', 'bag_player', params={
            'bag': str(bag), 'lockstep': True, 'lockstep_participants': ['/' + n for n in chain + ('replay_listener',)],
            'wait_for_subscribers': ['imu/data_raw', 'mocap/pose', 'motor_commands', 'setpoint']}))
        while player.poll() is None:
            ex.spin_once(timeout_sec=0.02)
            listener.flush()
    wall = time.monotonic() - t0
    ex.shutdown()
    node.destroy_node()
    ctx.try_shutdown()
    got = {round(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, 6): m.interaction for m in live}
    same = np.array([got.get(t, -2) == c for t, c in zip(off_t.tolist(), off_cls)])
    return {'mode': 'replay', 'ok': player.returncode == 0, 'wall_s': wall, 'steps': len(same),
            'agree': float(same.mean()), 'differ': off_t[~same].tolist(), 'live': len(live)}


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; prints one block per run."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--competitors', type=int, default=os.cpu_count() or 1,
                        help='CPU-bound processes started for the run (default: one per core)')
    parser.add_argument('--modes', nargs='+', default=['realtime', 'lockstep', 'replay'],
                        choices=['realtime', 'lockstep', 'replay'])
    parser.add_argument('--rounds', type=int, default=1)
    parser.add_argument('--real-time-factor', type=float, default=1.0,
                        help='realtime: the pace; lockstep: the fastest pace')
    parser.add_argument('--domain-id', type=int, default=100, help='ROS domain (outside other sessions\' 10..99)')
    parser.add_argument('--out', type=Path, default=None)
    args = parser.parse_args(argv)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    out = args.out or Path(tempfile.mkdtemp(prefix='bench_load_'))
    burners = [mp.Process(target=_burn, daemon=True) for _ in range(args.competitors)]
    for b in burners:
        b.start()
    print(f'bench_load: {args.competitors} CPU-bound competitor(s) on {os.cpu_count()} core(s); '
          f'load average {os.getloadavg()[0]:.1f}; output in {out}')
    try:
        for r in range(args.rounds):
            for mode in args.modes:
                where = out / f'{mode}-{r}'
                res = replay(where, args.domain_id) if mode == 'replay' else fly(mode, where, args.real_time_factor,
                                                                                  args.domain_id)
                print(f'\n[{mode} round {r}] wall {res["wall_s"]:.1f} s, load average {os.getloadavg()[0]:.1f}')
                print(f'  live vs offline: {100 * res["agree"]:.2f} % of {res["steps"]} steps agree'
                      + (f'; differ at {res["differ"][:12]}{" ..." if len(res["differ"]) > 12 else ""}'
                         if res['differ'] else ''))
                if mode != 'replay':
                    lat = res['detection_latency_s']
                    print(f'  handover: {"OK" if res["ok"] else "FAILED"} ({res["verdict"]}); pull confirmed '
                          f'{"-" if lat is None else f"{1e3 * lat:.0f} ms"} after onset')
                    print(f'  gripper refusals: {res["refusals"] or "none"} (stale: {res["stale_refused"]})')
                    print(f'  recorder: {res["received"]} messages received, {res["lost"]} lost'
                          + (f' {res["lost_per_topic"]}' if res['lost'] else ''))
                else:
                    print(f'  played: {"OK" if res["ok"] else "FAILED"}; {res["live"]} live detections')
    finally:
        for b in burners:
            b.terminate()
    return 0


if __name__ == '__main__':
    sys.exit(main())
