"""Benchmark: offline bag replay (bag -> Estimator -> FeatureExtractor -> StreamingDetector), x real time.

    .venv/bin/python test/bench/bench_replay.py [BAGS...] [--rounds 5] [--baseline REV] [--workers]

One process on one core: per bag, the CPU time (``time.process_time``, what "one core" speed means on a
shared machine) and the wall time of ``replay_bag``, and the flight seconds processed per second of each
(x real time); then the CPU time per stage (bag reading and decoding, estimator alone, estimator +
features, detector). Every figure is the best of ``--rounds`` runs, each run in a fresh process.

``--baseline REV`` measures the code of a git revision the same way (``git archive`` into a temporary
folder, run with it first on ``PYTHONPATH``), alternating rounds with the working tree so both see the
same machine load; the ratios are printed. ``--workers`` adds the aggregate with one worker process per
core. The load average is printed before and after.
"""
from __future__ import annotations

import argparse
import gc
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
STAGES = ('read', 'estimator', 'estimator_features', 'detector')


def measure(bags: list[str], stages: bool = True) -> dict:
    """One run over ``bags`` in this process: per bag replay CPU/wall time and (``stages``) per-stage CPU time."""
    import torch
    torch.set_num_threads(1)
    from hdi_detector import pipeline
    from hdi_detector.detection import StreamingDetector
    from hdi_detector.estimation import Estimator
    from hdi_detector.features.extractor import FeatureExtractor
    try:
        from hdi_detector.artifact.pt import load_artifact
    except ImportError:  # a --baseline revision from before the artifact reader left learning/ (issue 18)
        from hdi_detector.learning.artifact import load_artifact
    from hdi_detector.system.replay_eval import replay_bag
    art = load_artifact()
    n = art.meta.confirmation_steps
    replay_bag(Path(bags[0]), art, n)  # warm-up: imports, first-call costs
    gc.freeze()  # as replay_eval does after loading the model
    cpu, wall = time.process_time, time.perf_counter
    out: dict = {'bags': {}, 'stages': dict.fromkeys(STAGES, 0.0)}
    for bag in bags:
        c0, w0 = cpu(), wall()
        r = replay_bag(Path(bag), art, n)
        c1, w1 = cpu(), wall()
        out['bags'][bag] = {'flight_s': r.flight_s, 'cpu_s': c1 - c0, 'wall_s': w1 - w0}
        if not stages:
            continue
        # Stages, each on its own (CPU time).
        t = cpu()
        streams = pipeline.read_streams(bag)
        out['stages']['read'] += cpu() - t
        kinds, index = pipeline.merged_order(streams)
        est = Estimator()
        imu_t, gyro, accel = streams.imu_stamp_s.tolist(), streams.gyro_rps.tolist(), streams.accel_mps2.tolist()
        mocap = streams.mocap_stamp_s.tolist(), streams.mocap_position_m.tolist(), streams.mocap_q_wxyz.tolist()
        fast = getattr(est, 'update_imu_floats', None)
        fast_mocap = getattr(est, 'update_mocap_floats', None)  # what run_streams calls, where the code has it
        t = cpu()
        for kind, i in zip(kinds.tolist(), index.tolist()):
            if kind == pipeline._IMU:
                g, a = gyro[i], accel[i]
                if fast is not None:
                    fast(imu_t[i], g[0], g[1], g[2], a[0], a[1], a[2])
                else:
                    est.update_imu(imu_t[i], g, a)
            elif kind == pipeline._MOCAP:
                if fast_mocap is not None:
                    fast_mocap(mocap[0][i], *mocap[1][i], *mocap[2][i])
                else:
                    est.update_mocap(mocap[0][i], mocap[1][i], mocap[2][i])
        out['stages']['estimator'] += cpu() - t
        t = cpu()
        steps = pipeline.run_streams(streams, FeatureExtractor(art.feature_set, art.feature_rate_hz), Estimator())
        out['stages']['estimator_features'] += cpu() - t
        det = StreamingDetector(art, n, 0.1)
        names = list(art.feature_names)
        t = cpu()
        for s in steps:
            det.step(s.stamp_s, names, s.values)
        out['stages']['detector'] += cpu() - t
    return out


def _run_worker(bags: list[str], src: Path | None) -> dict:
    env = dict(os.environ)
    if src is not None:
        env['PYTHONPATH'] = os.pathsep.join([str(src)] + [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p])
    res = subprocess.run([sys.executable, __file__, '--worker', *bags], env=env, cwd=REPO, capture_output=True,
                         text=True)
    if res.returncode != 0:
        sys.exit(f'bench_replay: the worker for {src or "the working tree"} failed:\n{res.stderr.strip()}')
    return json.loads(res.stdout.strip().splitlines()[-1])


def _best(runs: list[dict]) -> dict:
    bags = runs[0]['bags']
    best = {'bags': {b: {k: min(r['bags'][b][k] for r in runs) for k in ('cpu_s', 'wall_s')} | {
        'flight_s': bags[b]['flight_s']} for b in bags},
            'stages': {s: min(r['stages'][s] for r in runs) for s in STAGES}}
    # Whole rounds too: the per-bag bests above pick each bag's luckiest round on a shared machine.
    best['round_cpu_s'] = sorted(sum(b['cpu_s'] for b in r['bags'].values()) for r in runs)
    return best


def _report(label: str, best: dict) -> tuple[float, float, float]:
    print(f'\n{label}')
    print(f'  {"bag":28s} {"flight s":>9s} {"CPU s":>7s} {"x (CPU)":>8s} {"wall s":>7s} {"x (wall)":>8s}')
    for bag, r in best['bags'].items():
        print(f'  {Path(bag).name:28s} {r["flight_s"]:9.1f} {r["cpu_s"]:7.3f} {r["flight_s"] / r["cpu_s"]:8.1f} '
              f'{r["wall_s"]:7.3f} {r["flight_s"] / r["wall_s"]:8.1f}')
    flight = sum(r['flight_s'] for r in best['bags'].values())
    cpu_s = sum(r['cpu_s'] for r in best['bags'].values())
    wall_s = sum(r['wall_s'] for r in best['bags'].values())
    print(f'  {"all":28s} {flight:9.1f} {cpu_s:7.3f} {flight / cpu_s:8.1f} {wall_s:7.3f} {flight / wall_s:8.1f}')
    rounds = best['round_cpu_s']
    print(f'  whole rounds (all bags, CPU): best {flight / rounds[0]:.1f}x, median {flight / rounds[len(rounds) // 2]:.1f}x, '
          f'worst {flight / rounds[-1]:.1f}x real time')
    st = best['stages']
    ext = st['estimator_features'] - st['estimator']
    print(f'  stages (CPU s, x real time): read + decode {st["read"]:.3f} ({flight / st["read"]:.0f}x), '
          f'estimator {st["estimator"]:.3f} ({flight / st["estimator"]:.0f}x), '
          f'features (estimator + features - estimator) {ext:.3f} ({flight / max(ext, 1e-9):.0f}x), '
          f'detector {st["detector"]:.3f} ({flight / st["detector"]:.0f}x)')
    return flight, cpu_s, wall_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('bags', nargs='*',
                        default=[str(p) for p in sorted((REPO / 'bags').iterdir()) if (p / 'metadata.yaml').exists()])
    parser.add_argument('--rounds', type=int, default=5)
    parser.add_argument('--baseline', default='', help='git revision to measure alongside (e.g. HEAD~3)')
    parser.add_argument('--workers', action='store_true', help='also one worker process per core')
    parser.add_argument('--worker', action='store_true', help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(measure(args.bags)))
        return
    load = ' '.join(f'{x:.1f}' for x in os.getloadavg())
    print(f'{len(args.bags)} bags, {os.cpu_count()} cores, load average {load}')
    with tempfile.TemporaryDirectory() as tmp:
        base_src = None
        if args.baseline:
            archive = subprocess.run(['git', 'archive', args.baseline, 'hdi_detector'], cwd=REPO, capture_output=True,
                                     check=True).stdout
            with tarfile.open(fileobj=__import__('io').BytesIO(archive)) as tar:
                tar.extractall(tmp, filter='data')
            base_src = Path(tmp)
        now_runs, base_runs = [], []
        for _ in range(args.rounds):
            now_runs.append(_run_worker(args.bags, None))
            if base_src is not None:
                base_runs.append(_run_worker(args.bags, base_src))
    _, cpu_now, wall_now = _report(f'working tree (best of {args.rounds} rounds)', _best(now_runs))
    if base_runs:
        _, cpu_base, wall_base = _report(f'baseline {args.baseline} (best of {args.rounds} rounds, alternating)',
                                         _best(base_runs))
        print(f'\nspeed-up over {args.baseline}: {cpu_base / cpu_now:.2f}x CPU time, {wall_base / wall_now:.2f}x wall')
    if args.workers:
        jobs = os.cpu_count() or 1
        t0 = time.perf_counter()
        with ProcessPoolExecutor(jobs) as pool:
            rows = list(pool.map(measure, [args.bags] * jobs, [False] * jobs))
        wall = time.perf_counter() - t0
        flight_all = sum(r['flight_s'] for res in rows for r in res['bags'].values())
        print(f'{jobs} worker processes: {flight_all:.1f} s of flight in {wall:.2f} s wall = {flight_all / wall:.1f}x '
              'real time (each worker imports torch and loads the model)')
    print(f'load average after: {" ".join(f"{x:.1f}" for x in os.getloadavg())}')


if __name__ == '__main__':
    main()
