"""``generate_flights``: N randomised, labelled simulated flights written as rosbag2 bags, split by flight.

Each flight ``i`` draws everything from ``numpy.random.default_rng([seed, i])`` (so a flight does not
depend on N, the worker count or the order flights finish in): platform and its perturbations,
duration, setpoint, wind, the sequence of person events, payload release and mocap dropouts, from
the ranges in :data:`RANGES` (printed by ``--show-ranges``). Output::

    OUT/manifest.json                  # arguments, ranges, per-flight summary and split
    OUT/{train,val,test}/flight_0007/  # one rosbag2 bag per flight (topics: see hdi_detector.sim.bag)
    OUT/{train,val,test}/flight_0007.yaml   # the drawn scenario (re-run it with run_scenario)

Flights sharing a base profile are simulated ``--batch`` at a time by :class:`BatchSimulator` (the
single-flight step run on numpy arrays), in worker processes (``--workers``, default 2 = this
machine's cores); each worker writes the bags of its batch. A flight's arrays are reproducible bit
for bit for the same command line; against a single-flight :class:`Simulator` run of the same drawn
scenario and seed they agree to floating-point rounding (numpy vs math transcendental functions).
"""
from __future__ import annotations

import argparse
import json
import math
import contextlib
import multiprocessing
import os
import sys
import time
from pathlib import Path
from queue import Empty, SimpleQueue
from typing import Any

import numpy as np
import yaml

from hdi_detector import cli
from hdi_detector.sim.config import to_dict
from hdi_detector.sim.platform import load_platform
from hdi_detector.sim.scenario import Scenario, load_scenario
from hdi_detector.sim.simulator import BatchSimulator

from hdi_detector.sim.draw import (PLATFORM_OVERRIDES, RANGES, platform_with_overrides,
                                   random_flight, ranges_with)


def split_of(index: int, n: int, seed: int, fractions: tuple[float, float, float]) -> str:
    """'train' / 'val' / 'test' for flight ``index`` of ``n``: a seeded permutation cut by ``fractions``."""
    order = np.random.default_rng([seed, 0x5B117]).permutation(n)
    rank = int(np.flatnonzero(order == index)[0])
    n_train = int(round(fractions[0] * n))
    n_val = int(round(fractions[1] * n))
    return 'train' if rank < n_train else 'val' if rank < n_train + n_val else 'test'


PROGRESS_CHUNK_S = 1.0   # simulated seconds between two progress reports of a worker


def empty_splits(flights: int, seed: int, fractions: tuple[float, float, float]) -> list[str]:
    """The splits (train, val, test) with a non-zero fraction that ``split_of`` gives no flight."""
    n_train, n_val = int(round(fractions[0] * flights)), int(round(fractions[1] * flights))   # as split_of cuts
    counts = (n_train, min(n_val, flights - n_train), max(0, flights - n_train - n_val))
    return [s for s, f, c in zip(('train', 'val', 'test'), fractions, counts) if f > 0 and c == 0]


def _batch_job(job: tuple) -> list[dict[str, Any]]:
    """Worker: simulate a batch of flights (same base profile) together, write one bag per flight."""
    from hdi_detector.sim.bag import flight_summary, write_flight_bag
    seed, indices, splits, out, storage, duration, ranges, *rest = job
    progress = rest[0] if rest else None   # a queue taking simulated flight-seconds as they are done
    drawn = [random_flight(seed, i, ranges, duration_s=duration) for i in indices]
    t0, c0 = time.perf_counter(), time.process_time()
    sim = BatchSimulator([p for p, _ in drawn], [s for _, s in drawn],
                         [np.random.default_rng([seed, i, 1]) for i in indices])
    if progress is None:
        sim.run()
    else:   # the same steps in chunks (run() continues where it stopped), reporting as they go
        durations = [s.duration_s for _, s in drawn]
        t_s, t_end = 0.0, max(durations)
        while t_s < t_end:
            nxt = min(t_s + PROGRESS_CHUNK_S, t_end)
            sim.run(nxt)
            progress.put(sum(min(d, nxt) - min(d, t_s) for d in durations))
            t_s = nxt
    logs = sim.flight_logs(seeds=[seed] * len(indices))
    t1, c1 = time.perf_counter(), time.process_time()
    total_s = sum(s.duration_s for _, s in drawn)
    results = []
    for i, split, (platform, scenario), log in zip(indices, splits, drawn, logs):
        w0, wc0 = time.perf_counter(), time.process_time()
        folder = Path(out) / split
        folder.mkdir(parents=True, exist_ok=True)
        name = f'flight_{i:04d}'
        write_flight_bag(log, folder / name, storage=storage)
        scen = to_dict(scenario)
        scen['platform_overrides'] = {k: to_dict(getattr(platform, k)) for k in
                                      PLATFORM_OVERRIDES}
        (folder / f'{name}.yaml').write_text(yaml.safe_dump(scen, sort_keys=False))
        summary = flight_summary(log)
        summary.update({'index': i, 'split': split, 'bag': f'{split}/{name}', 'batch': list(indices),
                        'sim_wall_s': (t1 - t0) * scenario.duration_s / total_s,
                        'sim_cpu_s': (c1 - c0) * scenario.duration_s / total_s,
                        'write_wall_s': time.perf_counter() - w0, 'write_cpu_s': time.process_time() - wc0})
        results.append(summary)
    return results


def scenario_with_overrides(path: str | Path) -> tuple[Any, Scenario]:
    """Re-load a flight YAML written by the generator: (platform with its drawn overrides, scenario)."""
    data = yaml.safe_load(Path(path).read_text())
    overrides = data.pop('platform_overrides', {})
    scenario = load_scenario(data)
    return platform_with_overrides(load_platform(scenario.platform), overrides), scenario


def generate(out: str | Path, flights: int, seed: int = 0, workers: int = 2, storage: str = 'mcap',
             fractions: tuple[float, float, float] = (0.7, 0.15, 0.15), duration_s: tuple[float, float] | None = None,
             progress: bool = True, batch: int = 128, ranges: dict[str, Any] | None = None) -> dict[str, Any]:
    """Generate ``flights`` bags under ``out``; returns the manifest (also written to out/manifest.json).

    ``ranges`` replaces ``RANGES`` (build it with ``ranges_with``, e.g. more windy flights)."""
    ranges = RANGES if ranges is None else ranges
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise FileExistsError(f'{out} exists and is not empty; choose a new output folder')
    out.mkdir(parents=True, exist_ok=True)
    # Batches of flights that share a base profile (the batch steps them together in numpy).
    # Within a profile, flights of similar duration go together (a batch runs to its longest flight), and
    # the batches of a profile are of near-equal size.
    by_profile: dict[str, list[tuple[float, int]]] = {}
    for i in range(flights):
        platform, scenario = random_flight(seed, i, ranges, duration_s=duration_s)
        by_profile.setdefault(platform.name, []).append((scenario.duration_s, i))
    parts: list[list[int]] = []
    for entries in by_profile.values():
        idx = [i for _, i in sorted(entries)]
        n_jobs = math.ceil(len(idx) / batch)
        size = math.ceil(len(idx) / n_jobs)
        parts += [idx[b0:b0 + size] for b0 in range(0, len(idx), size)]
    # Enough jobs to keep every worker busy to the end (halving the largest), but batches of >= 32 flights.
    while workers > 1 and len(parts) < 2 * workers:
        parts.sort(key=len)
        if len(parts[-1]) < 64:
            break
        big = parts.pop()              # still in duration order: the halves are the shorter and longer flights
        parts += [big[:len(big) // 2], big[len(big) // 2:]]
    parts.sort(key=lambda p: -len(p))   # big batches first: the pool's last jobs are short ones
    jobs = [(seed, sorted(part), [split_of(i, flights, seed, fractions) for i in sorted(part)], str(out), storage,
             duration_s, ranges) for part in parts]
    t0 = time.perf_counter()
    results: list[dict[str, Any]] = []
    from tqdm import tqdm
    # Progress in simulated flight-seconds, reported by the workers every PROGRESS_CHUNK_S of simulated time
    # (a batch of 128 flights finishes all at once: counted in flights, the bar would stand still for minutes).
    total_s = sum(random_flight(seed, i, ranges, duration_s=duration_s)[1].duration_s for i in range(flights)) \
        if progress else 0.0
    bar = tqdm(total=round(total_s), unit='flight-s', disable=not progress, file=sys.stderr)
    shown = {'s': 0.0}

    def advance(queue) -> None:
        got = 0.0
        while True:
            try:
                got += queue.get_nowait()
            except Empty:
                break
        if got:
            new = min(total_s, shown['s'] + got)
            bar.update(round(new) - round(shown['s']))
            shown['s'] = new

    def done(res: list[dict[str, Any]]) -> None:
        results.extend(res)
        bar.set_postfix(flights=f'{len(results)}/{flights}',
                        rtf=f'{sum(r["duration_s"] for r in results) / (time.perf_counter() - t0):.0f}x')

    if workers <= 1 or len(jobs) == 1:
        queue = SimpleQueue() if progress else None
        for job in jobs:
            done(_batch_job((*job, queue)))
            if queue is not None:
                advance(queue)
    else:
        ctx = multiprocessing.get_context('spawn')   # no fork of a possibly threaded parent
        with ctx.Manager() if progress else contextlib.nullcontext() as manager, \
                ctx.Pool(min(workers, len(jobs))) as pool:
            queue = manager.Queue() if progress else None
            pending = pool.imap_unordered(_batch_job, [(*job, queue) for job in jobs])
            while len(results) < flights:
                try:
                    done(pending.next(timeout=0.5))
                except multiprocessing.TimeoutError:
                    pass
                except StopIteration:
                    break
                if queue is not None:
                    advance(queue)
    bar.close()
    wall = time.perf_counter() - t0
    results.sort(key=lambda r: r['index'])
    sim_s = sum(r['duration_s'] for r in results)
    manifest = {
        'generator': 'hdi_detector.sim.generate', 'seed': seed, 'flights': flights, 'workers': workers,
        'batch': batch,
        'storage': storage, 'fractions': list(fractions),
        # the ranges the flights were drawn from: --duration-s replaces the duration range
        'ranges': {k: list(v) if isinstance(v, tuple) else v
                   for k, v in {**ranges, **({'duration_s': duration_s} if duration_s else {})}.items()},
        'duration_s': list(duration_s or ranges['duration_s']),
        'empty_splits': empty_splits(flights, seed, fractions),
        'simulated_s': sim_s, 'wall_s': wall, 'real_time_factor': sim_s / wall if wall > 0 else math.inf,
        'sim_cpu_s': sum(r['sim_cpu_s'] for r in results), 'write_cpu_s': sum(r['write_cpu_s'] for r in results),
        'sim_worker_wall_s': sum(r['sim_wall_s'] for r in results),
        'write_worker_wall_s': sum(r['write_wall_s'] for r in results),
        'splits': {s: [r['bag'] for r in results if r['split'] == s] for s in ('train', 'val', 'test')},
        'flights_summary': results,
    }
    (out / 'manifest.json').write_text(json.dumps(manifest, indent=1))
    return manifest


def build_parser() -> argparse.ArgumentParser:
    """Command-line options of ``generate_flights``."""
    ap = cli.ArgumentParser(prog='generate_flights', description=__doc__)
    ap.add_argument('--out', required=False, help='output folder (new or empty; required unless --show-ranges)')
    ap.add_argument('--flights', '-n', type=int, default=20, help='number of flights (default 20)')
    ap.add_argument('--seed', type=int, default=0, help='master seed (default 0)')
    ap.add_argument('--workers', type=int, default=min(2, os.cpu_count() or 1), help='worker processes (default: min(2, CPUs))')
    ap.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap', help='rosbag2 storage of the bags')
    ap.add_argument('--split', type=float, nargs=3, default=(0.7, 0.15, 0.15), metavar=('TRAIN', 'VAL', 'TEST'),
                    help='fractions of flights per split (default 0.7 0.15 0.15)')
    ap.add_argument('--duration-s', type=float, nargs=2, default=None, metavar=('MIN', 'MAX'),
                    help=f'flight duration range (default {RANGES["duration_s"]})')
    ap.add_argument('--batch', type=int, default=128,
                    help='flights stepped together per worker job (numpy-vectorised; default 128, '
                         'about 1 GB per worker for 40 s flights)')
    ap.add_argument('--scenario', action='append', default=[], metavar='NAME_OR_PATH',
                    help='instead of random flights: simulate this scenario file or shipped name with --seed and '
                         'write OUT/<scenario name>/ (repeatable; --flights, --split are ignored)')
    ap.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                    help='override one randomisation range, VALUE in YAML (repeatable), e.g. '
                         '--set wind_probability=0.9 --set wind_speed_mps=[2.0,3.5]; see --show-ranges')
    ap.add_argument('--show-ranges', action='store_true', help='print the randomisation ranges and exit')
    ap.add_argument('--no-progress', action='store_true', help='no progress bar on stderr')
    return ap


def main(argv: list[str] | None = None) -> int:
    """Console script ``generate_flights``."""
    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        overrides = {}
        for item in args.set:
            key, sep, value = item.partition('=')
            if not sep:
                raise ValueError(f'--set needs KEY=VALUE, got {item!r}')
            overrides[key.strip()] = yaml.safe_load(value)
        ranges = ranges_with(overrides)
    except (ValueError, yaml.YAMLError) as exc:
        ap.error(str(exc))
    if args.show_ranges:
        print(json.dumps(ranges, indent=1))
        return 0
    if not args.out:
        ap.error('--out is required')
    if args.flights < 1:
        ap.error('--flights must be >= 1')
    if args.batch < 1:
        ap.error('--batch must be >= 1')
    if abs(sum(args.split) - 1.0) > 1e-6 or min(args.split) < 0:
        ap.error('--split fractions must be >= 0 and sum to 1')
    if args.duration_s is not None and not 1.0 <= args.duration_s[0] <= args.duration_s[1] <= 3600.0:
        ap.error('--duration-s needs 1 <= MIN <= MAX <= 3600')
    for split in empty_splits(args.flights, args.seed, tuple(args.split)):
        print(f'generate_flights: warning: the {split} split gets no flight of {args.flights} (--split '
              f'{" ".join(f"{x:g}" for x in args.split)}); generate more flights or change --split',
              file=sys.stderr)
    if args.scenario:
        return _scenario_bags(args.scenario, Path(args.out), args.seed, args.storage)
    try:
        man = generate(args.out, args.flights, args.seed, args.workers, args.storage, tuple(args.split),
                       tuple(args.duration_s) if args.duration_s else None, progress=not args.no_progress,
                       batch=args.batch, ranges=ranges)
    except FileExistsError as exc:
        print(f'generate_flights: {exc}', file=sys.stderr)
        return 2
    cpu = man['sim_cpu_s'] + man['write_cpu_s']
    print(f'{args.flights} flights, {man["simulated_s"]:.0f} s simulated in {man["wall_s"]:.1f} s wall '
          f'({man["real_time_factor"]:.0f}x real time); worker CPU: sim {man["sim_cpu_s"]:.1f} s + bags '
          f'{man["write_cpu_s"]:.1f} s = {man["simulated_s"] / cpu:.0f}x real time per core -> {args.out}')
    return 0


def _scenario_bags(scenarios: list[str], out: Path, seed: int, storage: str) -> int:
    """Write one bag per named scenario under ``out`` (e.g. the sample bags in bags/)."""
    from hdi_detector.sim.bag import flight_summary, write_flight_bag
    from hdi_detector.sim.config import ConfigError
    from hdi_detector.sim.simulator import run_scenario
    out.mkdir(parents=True, exist_ok=True)
    summaries = []
    for name in scenarios:
        try:
            sc = load_scenario(name)
        except ConfigError as exc:
            print(f'generate_flights: {exc}', file=sys.stderr)
            return 2
        target = out / sc.name
        if target.exists():
            print(f'generate_flights: {target} exists; a bag is never overwritten', file=sys.stderr)
            return 2
        log = run_scenario(sc, seed=seed)
        write_flight_bag(log, target, storage=storage)
        summaries.append({**flight_summary(log), 'bag': sc.name})
        print(f'{target}: {sc.duration_s:g} s flight, seed {seed}')
    (out / 'manifest.json').write_text(json.dumps({'generator': 'hdi_detector.sim.generate', 'seed': seed,
                                                   'scenarios': scenarios, 'flights_summary': summaries}, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
