"""Windy carrying-flight sets for the handover evaluation (issue 14 item 2): drawn once, committed, simulated.

    python test/bench/windy_sets.py draw --seed 14001 -n 120 --out test/bench/sets/windy_eval.json
    python test/bench/windy_sets.py simulate test/bench/sets/windy_eval.json --out /tmp/windy_eval

Every flight carries the cup (``qdrone_payload`` with drawn mass, payload, drag and motor perturbations)
and hovers for 25 to 45 s in a mean wind of 0 to 3.5 m/s from any direction (a third of the flights with
a vertical mean component of up to 0.6 m/s), blowing from t = 0 (start-up included), with Dryden gusts
at one of five levels: 0 (steady), 0.5, 1, 1.5, 2 times the simulator's Dryden sigmas for that mean
wind; a fifth of the flights are calm (no wind at all). 60 % end with one pull by a person (2 to 6 N, a
quarter of them gentle: 1.5 to 2.5 N with 0.5 to 0.8 s ramps; ramps 0.1 to 0.8 s; 30 % of them 10 to
25 degrees off vertical); before it, and in the flights without a pull, 0 to 3 twists, pushes or taps.

The committed file holds each flight's drawn recipe (the manifest), not the data. The gust level is
kept as a factor and turned into sigmas by the simulator's own Dryden defaults when the set is
simulated, so the set keeps its meaning when the wind model is recalibrated. Sets:

- ``sets/windy_eval.json`` (seed 14001, 120 flights): the held-out evaluation set. Never trained or
  tuned on; every figure reported on it is measured once per model or rule.
- ``sets/windy_tuning.json`` (seed 14002, 60 flights): where release rules and thresholds are tuned.
- ``sets/windy_hard_tuning.json`` (seed 14003, 80 flights, ``--gust-levels 1.5,2``): strong gusts only, the
  second tuning set (the wind state's thresholds).
- ``sets/windy_eval2.json`` (seed 14004, 140 flights, drawn like windy_eval): a second held-out set, drawn
  after windy_eval had been measured with the wind state.

Training data use other seeds (``generate_flights`` seeds 101 and up, and ``draw --seed 14100`` and up).
"""
from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

GUST_LEVELS = (0.0, 0.5, 1.0, 1.5, 2.0)
PROFILE = 'qdrone_payload'


def _u(rng: np.random.Generator, lo: float, hi: float, nd: int = 3) -> float:
    return round(float(rng.uniform(lo, hi)), nd)


def draw_flight(seed: int, index: int, gust_levels: tuple[float, ...] = GUST_LEVELS) -> dict:
    """The recipe of flight ``index`` (a JSON-able dict), drawn from ``default_rng([seed, index])``;
    ``gust_levels`` other than GUST_LEVELS (a hard-negative set: strong gusts only) also makes it windy."""
    rng = np.random.default_rng([seed, index])
    duration = _u(rng, 25.0, 45.0, 1)
    calm = rng.random() < 0.2 and tuple(gust_levels) == GUST_LEVELS
    if calm:
        mean, gust = [0.0, 0.0, 0.0], 0.0
    else:
        speed = _u(rng, 0.3, 3.5)
        vertical = _u(rng, -0.6, 0.6) if rng.random() < 1.0 / 3.0 else 0.0
        horiz = math.sqrt(max(speed * speed - vertical * vertical, 0.0))
        ang = float(rng.uniform(0.0, 2.0 * math.pi))
        mean = [round(horiz * math.cos(ang), 3), round(horiz * math.sin(ang), 3), vertical]
        gust = float(gust_levels[int(rng.integers(len(gust_levels)))])
    plat = {'mass_scale': _u(rng, 0.95, 1.05), 'payload_mass_kg': _u(rng, 0.1, 0.3),
            'drag_scale': _u(rng, 0.9, 1.1), 'motor_time_constant_scale': _u(rng, 0.9, 1.1)}
    hover = [_u(rng, -0.5, 0.5), _u(rng, -0.5, 0.5), _u(rng, 0.8, 1.5)]
    yaw = _u(rng, -math.pi, math.pi)
    with_pull = rng.random() < 0.6
    n_pre = int(rng.integers(0, 3 if with_pull else 4))
    events = []
    t = _u(rng, 3.0, 6.0)
    for _ in range(n_pre):
        kind = ['twist', 'push', 'tap'][int(rng.integers(3))]
        ang = float(rng.uniform(0.0, 2.0 * math.pi))
        horiz_dir = [round(math.cos(ang), 4), round(math.sin(ang), 4), 0.0]
        if kind == 'twist':
            d = _u(rng, 0.8, 1.6)
            ev = {'type': 'twist', 't_s': round(t, 3), 'duration_s': d, 'ramp_s': min(_u(rng, 0.1, 0.4), d / 2),
                  'torque_nm': (1 if rng.random() < 0.5 else -1) * _u(rng, 0.03, 0.12)}
        elif kind == 'push':
            d = _u(rng, 0.5, 1.5)
            ev = {'type': 'push', 't_s': round(t, 3), 'duration_s': d, 'ramp_s': min(_u(rng, 0.1, 0.4), d / 2),
                  'magnitude_n': _u(rng, 1.5, 5.0), 'direction': horiz_dir}
        else:
            ev = {'type': 'tap', 't_s': round(t, 3), 'duration_s': _u(rng, 0.04, 0.12), 'ramp_s': 0.0,
                  'magnitude_n': _u(rng, 5.0, 15.0), 'direction': horiz_dir}
        events.append(ev)
        t = t + ev['duration_s'] + _u(rng, 2.0, 5.0)
    pull = None
    if with_pull:
        gentle = rng.random() < 0.25
        d = _u(rng, 0.8, 2.0)
        mag = _u(rng, 1.5, 2.5) if gentle else _u(rng, 2.0, 6.0)
        ramp = _u(rng, 0.5, 0.8) if gentle else _u(rng, 0.1, 0.8)
        ramp = min(ramp, math.floor(d * 500.0) / 1000.0)
        off = _u(rng, 10.0, 25.0, 1) if rng.random() < 0.3 else 0.0
        az = float(rng.uniform(0.0, 2.0 * math.pi))
        s = math.sin(math.radians(off))
        direction = [round(s * math.cos(az), 4), round(s * math.sin(az), 4), round(-math.cos(math.radians(off)), 4)]
        pull = {'type': 'pull', 't_s': round(max(t, 5.0), 3), 'duration_s': d, 'ramp_s': ramp, 'magnitude_n': mag,
                'direction': direction}
        duration = max(duration, round(pull['t_s'] + d + 2.0, 1))
        events.append(pull)
    else:
        duration = max(duration, round(t + 1.0, 1))
    dropout = 0.5 if rng.random() < 0.1 else 0.0
    return {'index': index, 'name': f'windy_{seed}_{index:04d}', 'duration_s': duration, 'platform': PROFILE,
            'platform_perturbation': plat, 'hover_m': hover, 'yaw_rad': yaw, 'wind_mean_mps': mean,
            'gust_level': gust, 'events': events, 'mocap_dropout_rate_hz': dropout,
            'tags': {'calm': calm, 'pull': with_pull,
                     'gentle': bool(pull and pull['magnitude_n'] <= 2.5 and pull['ramp_s'] >= 0.5),
                     'off_vertical_deg': (off if pull else 0.0), 'pre_events': [e['type'] for e in events if
                                                                                e['type'] != 'pull']}}


def draw_set(seed: int, n: int, gust_levels: tuple[float, ...] = GUST_LEVELS) -> dict:
    """The manifest of a set: its seed, this module's description, every flight's recipe."""
    return {'kind': 'hdi_detector windy carrying set', 'seed': seed,
            'flights': [draw_flight(seed, i, gust_levels) for i in range(n)],
            'drawn_by': 'test/bench/windy_sets.py draw', 'gust_levels': list(gust_levels)}


def build(recipe: dict):
    """(platform, scenario) of one recipe with the current simulator's profiles and Dryden defaults."""
    from hdi_detector.sim.disturbances import dryden_defaults
    from hdi_detector.sim.platform import load_platform
    from hdi_detector.sim.scenario import Scenario, Waypoint, Wind, load_scenario
    base = load_platform(recipe['platform'])
    p = recipe['platform_perturbation']
    platform = replace(
        base, mass_kg=base.mass_kg * p['mass_scale'], payload_mass_kg=p['payload_mass_kg'],
        drag_linear_n_per_mps=tuple(c * p['drag_scale'] for c in base.drag_linear_n_per_mps),
        drag_quadratic_n_per_m2ps2=tuple(c * p['drag_scale'] for c in base.drag_quadratic_n_per_m2ps2),
        motor_time_constant_s=base.motor_time_constant_s * p['motor_time_constant_scale'])
    mean = tuple(recipe['wind_mean_mps'])
    wind = None
    if any(mean):
        probe = Wind(mean_mps=mean, altitude_m=recipe['hover_m'][2])
        sigma, _ = dryden_defaults(probe)
        level = float(recipe['gust_level'])
        wind = Wind(mean_mps=mean, gusts=level > 0.0, sigma_mps=tuple(s * level for s in sigma),
                    altitude_m=recipe['hover_m'][2], start_s=0.0, ramp_s=1.0)
    scen = load_scenario({'name': recipe['name'], 'platform': recipe['platform'], 'duration_s': recipe['duration_s'],
                          'mocap_dropout_rate_hz': recipe['mocap_dropout_rate_hz'],
                          'events': recipe['events']})
    scen = replace(scen, setpoints=(Waypoint(0.0, tuple(recipe['hover_m']), recipe['yaw_rad']),), wind=wind)
    scen.validate('scenario')
    assert isinstance(scen, Scenario)
    return platform, scen


def _job(job: tuple) -> list[str]:
    from hdi_detector.sim.bag import write_flight_bag
    from hdi_detector.sim.simulator import BatchSimulator
    seed, recipes, out = job
    built = [build(r) for r in recipes]
    sim = BatchSimulator([p for p, _ in built], [s for _, s in built],
                         [np.random.default_rng([seed, r['index'], 1]) for r in recipes])
    sim.run()
    names = []
    for r, log in zip(recipes, sim.flight_logs(seeds=[seed] * len(recipes))):
        write_flight_bag(log, Path(out) / r['name'])
        names.append(r['name'])
    return names


def simulate(manifest: dict, out: Path, workers: int = 2, batch: int = 70, limit: int | None = None) -> list[Path]:
    """Simulate every flight of a manifest into ``out/<name>/`` bags (skips bags already there)."""
    out.mkdir(parents=True, exist_ok=True)
    recipes = [r for r in manifest['flights'][:limit] if not (out / r['name'] / 'metadata.yaml').exists()]
    recipes.sort(key=lambda r: r['duration_s'])
    jobs = [(manifest['seed'], recipes[i:i + batch], str(out)) for i in range(0, len(recipes), batch)]
    if workers <= 1 or len(jobs) <= 1:
        for j in jobs:
            _job(j)
    else:
        with multiprocessing.get_context('spawn').Pool(min(workers, len(jobs))) as pool:
            for names in pool.imap_unordered(_job, jobs):
                print(f'simulated {len(names)} flights', file=sys.stderr, flush=True)
    (out / 'manifest.json').write_text(json.dumps(manifest, indent=1))
    return [out / r['name'] for r in manifest['flights'][:limit]]


def main(argv: list[str] | None = None) -> int:
    """Command line: draw / simulate."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    sub = ap.add_subparsers(dest='cmd', required=True)
    d = sub.add_parser('draw')
    d.add_argument('--seed', type=int, required=True)
    d.add_argument('-n', type=int, default=120)
    d.add_argument('--out', type=Path, required=True)
    d.add_argument('--gust-levels', default='',
                   help='comma list of gust factors to draw from (default: all five levels, a fifth calm); e.g. '
                        '1.5,2 for a strong-gust hard-negative set, where every flight is windy')
    s = sub.add_parser('simulate')
    s.add_argument('manifest', type=Path)
    s.add_argument('--out', type=Path, required=True)
    s.add_argument('--workers', type=int, default=2)
    s.add_argument('--limit', type=int, default=None)
    s.add_argument('--batch', type=int, default=70,
                   help='flights stepped together (BatchSimulator: one step costs about the same for 1 or 70)')
    args = ap.parse_args(argv)
    if args.cmd == 'draw':
        args.out.parent.mkdir(parents=True, exist_ok=True)
        levels = tuple(float(v) for v in args.gust_levels.split(',')) if args.gust_levels else GUST_LEVELS
        args.out.write_text(json.dumps(draw_set(args.seed, args.n, levels), indent=1) + '\n')
        print(f'{args.out}: {args.n} flights, seed {args.seed}')
        return 0
    bags = simulate(json.loads(args.manifest.read_text()), args.out, args.workers, args.batch, limit=args.limit)
    print(f'{len(bags)} bags under {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
