"""Dynamics invariance study (issue 16): one model trained on one platform, evaluated on platforms it never saw.

    OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python test/bench/bench_invariance.py [--full] [--out DIR]

What it does, in order (every platform flies its own MRFT-tuned altitude PD, as sysid_node hands it over):

1. Platforms. The trained platform is the nominal ``qdrone`` profile. The targets are drawn from a stated
   family around it (``FAMILY``: total mass 0.8 to 2.0 kg of which payload 0 to 0.3 kg, motor time
   constant x0.7 to x1.5, drag x0.7 to x1.4, inertia x0.7 to x1.5 of the mass-scaled one, thrust per z
   command x0.8 to x1.25), seeded.
2. Identification: each platform's z channel is identified in process exactly as the node graph does it
   (``sim.mrft_flight.run_session_on_sim``: the relay on the vehicle, two experiments, 10 s, DNN-MRFT + time-domain
   fit), its PD tuned (``tune_pd``) and that PD flown from then on.
3. Flights: ``generate.random_flight`` scenarios (pulls, twists, pushes, taps, slow moves, no payload release)
   on each platform: training/validation flights on the trained platform only (the generator's wind mix),
   test flights on every platform in two conditions, calm (no wind) and gusty (2 m/s mean wind with the
   Dryden gusts of ``dryden_defaults`` over the whole flight). Features through the offline path
   (Estimator + FeatureExtractor, the nodes' code) at G = 1; a normalisation then rescales columns.
4. Model: the shipped recipe (``models/default.json`` training config: six_ez, 1 x 100 LSTM, dense 64, adam,
   balanced-accuracy selection, onset boost, mirror) trained with ``fit_and_confirm`` (confirmation n
   chosen on validation with the 0.5 s pull budget), on the trained platform's flights only.
5. Normalisations compared (all from identified parameters and the gains flown, see sysid/tuning.py):
   none; eq23 (the paper's G on z_error_m); force (force-equivalent G = c_P K_PP / (c_T K_PT), c = m K_eq/T1);
   hover (motor features x u_hover,T / u_hover,P, the hover level measured over each flight's first 1.5 s);
   force+hover; and the upper bound: a model trained the same way on the target platform itself
   (``--upper-bound`` of the targets at the reduced scale, all with --full).
6. Figures per platform x condition x normalisation: pull recall, false events per minute (all classes),
   release latency (median pull confirmation latency from the pull's onset), per-step accuracy; with
   --seeds > 1 the mean and a 95 % t interval over training seeds, else a 95 % bootstrap interval over
   flights (said in the output). Fig 8's normalised RMS: the same 4 N, 1.4 s pull on the trained platform
   and each target (calm, no sensor noise), rms(e_T - s e_P) / rms(e_T) over the pull and 2 s after, for the
   z-error scale s of each normalisation (hover: s = 1).

The default is a reduced scale (compute is scarce); --full is the scale the issue asks for. The scale used
is printed with the results and written to results.json.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault('OMP_NUM_THREADS', '1')

import numpy as np

FAMILY = {'total_mass_kg': (0.8, 2.0), 'payload_kg': (0.0, 0.3), 'motor_time_constant_scale': (0.7, 1.5),
          'drag_scale': (0.7, 1.4), 'inertia_scale': (0.7, 1.5), 'z_command_thrust_scale': (0.8, 1.25)}
NORMS = ('none', 'eq23', 'force', 'hover', 'force+hover', 'force+thrust')
MOTOR_COLUMNS = ('motor_cw', 'motor_ccw')
HOVER_WINDOW_S = 1.5
PULL = {'type': 'pull', 't_s': 2.0, 'duration_s': 1.4, 'ramp_s': 0.2, 'magnitude_n': 4.0}
FIG8_WINDOW_S = (1.8, 5.4)
SCALES = {
    'reduced': {'platforms': 8, 'train': 24, 'val': 6, 'test': 5, 'duration_s': (20.0, 26.0), 'seeds': 1,
                'upper_bound': 2, 'epochs': 16},
    'full': {'platforms': 12, 'train': 110, 'val': 20, 'test': 10, 'duration_s': (20.0, 40.0), 'seeds': 3,
             'upper_bound': 12, 'epochs': 16},
}


def family_platform(rng: np.random.Generator, name: str):
    """One platform of ``FAMILY`` (see the module docstring) around the nominal qdrone profile."""
    from hdi_detector.sim import load_platform
    base = load_platform('qdrone')
    u = lambda key: float(rng.uniform(*FAMILY[key]))  # noqa: E731 - a one-line local helper
    total = u('total_mass_kg')
    payload = min(u('payload_kg'), total - FAMILY['total_mass_kg'][0] * 0.75)
    drag, inertia = u('drag_scale'), u('inertia_scale') * total / base.total_mass_kg
    return replace(base, name=name, mass_kg=total - payload, payload_mass_kg=payload,
                   motor_time_constant_s=base.motor_time_constant_s * u('motor_time_constant_scale'),
                   drag_linear_n_per_mps=tuple(c * drag for c in base.drag_linear_n_per_mps),
                   drag_quadratic_n_per_m2ps2=tuple(c * drag for c in base.drag_quadratic_n_per_m2ps2),
                   inertia_kgm2=tuple(j * inertia for j in base.inertia_kgm2),
                   z_command_thrust_n=base.z_command_thrust_n * u('z_command_thrust_scale'))


def identify_and_tune(platform, seed: int) -> dict:
    """MRFT identification as the node graph runs it; returns the identified parameters and the tuned PD."""
    from hdi_detector.sysid.dnn_mrft import DnnMrftModel
    from hdi_detector.sysid.identify import identify
    from hdi_detector.sysid.mrft import MrftConfig
    from hdi_detector.sim.mrft_flight import run_session_on_sim
    from hdi_detector.sim import z_channel_linearisation
    recs = run_session_on_sim(platform, MrftConfig(h=7.0, beta=-0.5, noise_band=0.0015),   # sysid_node's h, h2_ratio
                              MrftConfig(h=9.8, beta=-0.8, noise_band=0.0015), 10.0, np.random.default_rng(seed))
    r = identify(recs, DnnMrftModel.load())
    if not r.success or r.pd is None:
        raise RuntimeError(f'identification of {platform.name} failed: {r.message}')
    z = z_channel_linearisation(platform)
    return {'k_eq': r.params.k_eq, 't1_s': r.params.t1_s, 't_prop_s': r.params.t_prop_s, 'tau_s': r.params.tau_s,
            'kp': r.pd.kp, 'kd': r.pd.kd, 'mass_kg': platform.total_mass_kg, 'true_k_eq': z.k_eq,
            'true_t1_s': z.t1_s}


def flown(platform, ident: dict):
    """The platform flying its MRFT-tuned PD (integral gain kept)."""
    return replace(platform, controller=replace(platform.controller, kp_z=ident['kp'], kd_z=ident['kd']))


def params_of(ident: dict):
    """PlatformParams from identified K_eq, T1, the gains flown and the mass."""
    from hdi_detector.sysid.tuning import PlatformParams
    return PlatformParams(ident['k_eq'], ident['kp'], ident['kd'], ident['t1_s'], mass_kg=ident['mass_kg'])


def scenario_for(seed: int, index: int, duration_s: tuple[float, float], condition: str):
    """A random flight scenario: 'mixed' (the generator's wind mix), 'calm' or 'gusty' (2 m/s all flight)."""
    from hdi_detector.sim.disturbances import dryden_defaults
    from hdi_detector.sim.generate import RANGES, random_flight
    from hdi_detector.sim.scenario import Wind
    ranges = dict(RANGES, platforms={'qdrone': 1.0}, release_after_pull_probability=0.0)
    if condition != 'mixed':
        ranges['wind_probability'] = 0.0
    _, sc = random_flight(seed, index, ranges, duration_s=duration_s)
    if condition == 'gusty':
        ang = float(np.random.default_rng([seed, index, 7]).uniform(0.0, 2.0 * math.pi))
        mean = (2.0 * math.cos(ang), 2.0 * math.sin(ang), 0.0)
        sigma, _ = dryden_defaults(Wind(mean_mps=mean))
        sc = replace(sc, wind=Wind(mean_mps=mean, sigma_mps=sigma, start_s=0.0, end_s=None))
    return sc


def flight_table(platform, scenario, seed: int):
    """Simulate one flight and compute its labelled six_ez feature table at G = 1 (offline node path)."""
    from hdi_detector.estimation import Estimator
    from hdi_detector.features.extractor import FeatureExtractor
    from hdi_detector.interactions import CLASS_NAMES
    from hdi_detector.features.table import FeatureTable
    from hdi_detector.pipeline import BagStreams, cyclic_gc_paused, label_steps, run_streams
    from hdi_detector.sim import Simulator
    sim = Simulator(platform, scenario, np.random.default_rng(seed))
    sim.run()
    log = sim.flight_log(seed=seed)
    streams = BagStreams(
        imu_stamp_s=log.imu.stamp_s, gyro_rps=log.imu.gyro_rps, accel_mps2=log.imu.accel_mps2,
        mocap_stamp_s=log.mocap.stamp_s, mocap_position_m=log.mocap.position_m, mocap_q_wxyz=log.mocap.q_wxyz,
        setpoint_stamp_s=log.setpoint.stamp_s, setpoint_position_m=log.setpoint.position_m,
        setpoint_yaw_rad=log.setpoint.yaw_rad, motors_stamp_s=log.motors.stamp_s, motors=log.motors.commands,
        label_stamp_s=log.label.stamp_s, labels=log.label.interaction)
    with cyclic_gc_paused():
        ext = FeatureExtractor('six_ez', 100.0, 1.0)
        steps = run_streams(streams, ext, Estimator())
    t = np.array([s.stamp_s for s in steps])
    return FeatureTable(t_s=t, names=ext.names, values=np.stack([s.values for s in steps]),
                        labels=label_steps(t, streams.label_stamp_s, streams.labels), class_names=CLASS_NAMES,
                        source=f'{platform.name}/{scenario.name}/{seed}', info={'rate_hz': 100.0})


def hover_level(table) -> float:
    """Mean motor feature over the flight's first HOVER_WINDOW_S (hover, before any event)."""
    cols = [list(table.names).index(c) for c in MOTOR_COLUMNS]
    return float(np.mean(table.values[table.t_s < table.t_s[0] + HOVER_WINDOW_S][:, cols]))


def normalised(table, z_scale: float, motor_scale: float, motor_about: float = 0.0, motor_to: float = 0.0):
    """A copy of the table with z_error_m x z_scale and the motor features u -> motor_to + (u - motor_about) x
    motor_scale (about = to = 0: a plain scale)."""
    import copy
    out = copy.copy(table)
    v = table.values.copy()
    v[:, list(table.names).index('z_error_m')] *= z_scale
    for c in MOTOR_COLUMNS:
        i = list(table.names).index(c)
        v[:, i] = motor_to + (v[:, i] - motor_about) * motor_scale
    out.values = v
    return out


def norm_scales(norm: str, trained: dict, target: dict, table, hover_t: float) -> tuple[float, ...]:
    """normalised()'s arguments of one normalisation for one flight of the target platform.

    'hover': u x u_hT / u_hP. 'thrust' (force-equivalent motors): with thrust F_max u^2 at hover 4 F_max u_h^2 =
    m g, a force dF moves the commands by du = dF u_h / (2 m g), so u -> u_hT + (u - u_hP) (u_hT m_P) / (u_hP m_T).
    """
    from hdi_detector.sysid.tuning import normalisation_factor
    z_kind, _, motor = norm.partition('+')
    if z_kind == 'hover':
        z_kind, motor = 'none', 'hover'
    z = normalisation_factor(z_kind, params_of(trained), params_of(target))
    hover_p = hover_level(table)
    if motor == 'hover':
        return z, hover_t / hover_p
    if motor == 'thrust':
        return z, hover_t * target['mass_kg'] / (hover_p * trained['mass_kg']), hover_p, hover_t
    return z, 1.0


def train_model(tables_train, tables_val, seed: int, epochs: int):
    """The shipped recipe on these flights; returns (TrainResult, confirmation n)."""
    from hdi_detector.artifact.pt import load_artifact
    from hdi_detector.learning.loo import fit_and_confirm
    from hdi_detector.learning.train import TrainConfig
    cfg = dict(load_artifact().meta.training['config'])
    cfg.update(seed=seed, epochs=epochs)
    cfg = TrainConfig(**{k: v for k, v in cfg.items() if k in TrainConfig.__dataclass_fields__})
    return fit_and_confirm(cfg, tables_train, tables_val, ('none', 'pull', 'twist', 'push', 'wind'),
                           {'pull': 0.5})


def cached_model(path: Path, train, val, seed: int, epochs: int):
    """train_model, kept as an artifact at ``path`` (a rerun evaluates the same network)."""
    from types import SimpleNamespace

    from hdi_detector.artifact.pt import load_artifact, save_artifact
    from hdi_detector.learning.train import TrainConfig
    if not path.exists():
        res, n = train_model(train, val, seed, epochs)
        save_artifact(path, res.model, res.meta(path.stem, '0', n, training={'best_epoch': res.best_epoch}))
    art = load_artifact(path)
    cfg = TrainConfig(**{k: v for k, v in art.meta.training['config'].items() if k in TrainConfig.__dataclass_fields__})
    res = SimpleNamespace(model=art.model, norm_mean=art.norm_mean, norm_std=art.norm_std, names=art.feature_names,
                          class_names=art.class_names, config=cfg, best_epoch=art.meta.training['best_epoch'],
                          val_accuracy=float(art.meta.training.get('val_accuracy', float('nan'))))
    return res, art.meta.confirmation_steps


def evaluate(res, n: int, tables) -> dict:
    """Pooled figures of one model on flights, plus per-flight values for the bootstrap."""
    from hdi_detector.learning.evaluation import evaluate_flight, pooled
    evs = [evaluate_flight(res.model, res.norm_mean, res.norm_std, res.names, res.class_names, t,
                           res.config.rate_hz, n) for t in tables]
    acc, _bacc, _conf, ev = pooled(evs)
    pc = ev.per_class()
    per_flight = []
    for e in evs:
        p = e.events.per_class()
        per_flight.append((p['pull']['events'], p['pull']['detected'], sum(v['false_events'] for v in p.values()),
                           e.events.duration_s, e.accuracy, len(e.true)))
    return {'pull_recall': pc['pull']['recall'], 'pull_events': pc['pull']['events'],
            'false_per_min': sum(v['false_per_min'] for v in pc.values()),
            'release_latency_s': pc['pull']['latency_median_s'], 'step_accuracy': acc, 'per_flight': per_flight}


def bootstrap_ci(per_flight: list, rng: np.random.Generator, n: int = 400) -> dict:
    """95 % bootstrap intervals over flights of pull recall, false events / min and per-step accuracy."""
    a = np.array(per_flight, dtype=float)
    out = {'pull_recall': [], 'false_per_min': [], 'step_accuracy': []}
    for _ in range(n):
        s = a[rng.integers(0, len(a), len(a))]
        out['pull_recall'].append(s[:, 1].sum() / max(s[:, 0].sum(), 1))
        out['false_per_min'].append(s[:, 2].sum() / (s[:, 3].sum() / 60.0))
        out['step_accuracy'].append((s[:, 4] * s[:, 5]).sum() / s[:, 5].sum())
    return {k: [float(np.percentile(v, 2.5)), float(np.percentile(v, 97.5))] for k, v in out.items()}


def fig8_nrms(trained_platform, trained: dict, target_platform, target: dict) -> dict:
    """Fig 8: normalised RMS difference of the same pull's z error on both platforms, per z scale."""
    from hdi_detector.sim import Event, Scenario, Simulator, Waypoint
    from hdi_detector.sysid.tuning import normalisation_factor

    def pull_error(plat):
        sc = Scenario(duration_s=6.0, name='fig8_pull', setpoints=(Waypoint(0.0, (0.0, 0.0, 1.0), 0.0),),
                      events=(Event(**PULL),), sensor_noise=False)
        sim = Simulator(plat, sc, np.random.default_rng(0))
        sim.run()
        log = sim.flight_log()
        t = log.mocap.stamp_s
        return t, np.interp(t, log.setpoint.stamp_s, log.setpoint.position_m[:, 2]) - log.mocap.position_m[:, 2]
    t, e_t = pull_error(trained_platform)
    t_p, e_p = pull_error(target_platform)
    e_p = np.interp(t, t_p, e_p)
    sel = (t >= FIG8_WINDOW_S[0]) & (t <= FIG8_WINDOW_S[1])
    rms = float(np.sqrt(np.mean(e_t[sel] ** 2)))
    out = {}
    for kind in ('none', 'eq23', 'force'):
        s = normalisation_factor(kind, params_of(trained), params_of(target))
        out[kind] = {'scale': s, 'nrms': float(np.sqrt(np.mean((e_t[sel] - s * e_p[sel]) ** 2)) / rms)}
    s_opt = float(np.dot(e_t[sel], e_p[sel]) / np.dot(e_p[sel], e_p[sel]))
    out['best scalar'] = {'scale': s_opt, 'nrms': float(np.sqrt(np.mean((e_t[sel] - s_opt * e_p[sel]) ** 2)) / rms)}
    return out


class Cache:
    """Feature tables and identifications under OUT/cache (npz / json): a rerun resumes where it stopped."""

    def __init__(self, root: Path) -> None:
        self.root = root / 'cache'
        self.root.mkdir(parents=True, exist_ok=True)

    def table(self, key: str, make):
        from hdi_detector.interactions import CLASS_NAMES
        from hdi_detector.features.table import FeatureTable
        path = self.root / f'{key}.npz'
        if path.exists():
            z = np.load(path, allow_pickle=False)
            return FeatureTable(t_s=z['t'], names=tuple(z['names'].tolist()), values=z['v'], labels=z['y'],
                                class_names=CLASS_NAMES, source=key, info={'rate_hz': 100.0})
        t = make()
        np.savez(path, t=t.t_s, names=np.array(t.names), v=t.values, y=t.labels)
        return t

    def json(self, key: str, make) -> dict:
        path = self.root / f'{key}.json'
        if path.exists():
            return json.loads(path.read_text())
        d = make()
        path.write_text(json.dumps(d))
        return d


def tables_of(cache: Cache, platform, tag: str, condition: str, seed: int, n: int, duration_s) -> list:
    """n flights of one platform in one condition (flight i uses generator stream [seed, i])."""
    return [cache.table(f'{platform.name}_{tag}_{condition}_{seed}_{i}',
                        lambda i=i: flight_table(platform, scenario_for(seed, i, duration_s, condition),
                                                 seed * 1000 + i)) for i in range(n)]


def summary(rows: list) -> dict:
    """Mean and 95 % t interval over seeds of each figure (a single seed: its value, no interval)."""
    out = {}
    for key in ('pull_recall', 'false_per_min', 'release_latency_s', 'step_accuracy'):
        v = np.array([r[key] for r in rows], dtype=float)
        half = float(2.776 * v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 2 else (
            float(12.706 * v.std(ddof=1) / math.sqrt(2)) if len(v) == 2 else float('nan'))
        out[key] = [float(np.nanmean(v)), half]
    return out


def main(argv: list[str] | None = None) -> int:
    """Command line (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--full', action='store_true', help='the issue\'s scale (hours of CPU); default reduced')
    ap.add_argument('--out', type=Path, default=Path('invariance_out'))
    for k in ('platforms', 'train', 'val', 'test', 'seeds', 'upper_bound', 'epochs'):
        ap.add_argument(f'--{k.replace("_", "-")}', type=int, default=None, help=f'override the scale\'s {k}')
    ap.add_argument('--family-seed', type=int, default=16)
    ap.add_argument('--report', type=Path, default=None, help='only print the report of a results.json')
    ap.add_argument('--ident-only', action='store_true',
                    help='identify and tune every platform and compute Fig 8, no flights or models (minutes, not hours)')
    a = ap.parse_args(argv)
    if a.report is not None:
        print(report(json.loads(a.report.read_text())))
        return 0
    import torch
    torch.set_num_threads(1)
    from hdi_detector.sim import load_platform
    scale = dict(SCALES['full' if a.full else 'reduced'])
    for k in scale:
        if getattr(a, k, None) is not None:
            scale[k] = getattr(a, k)
    dur = tuple(scale['duration_s'])
    a.out.mkdir(parents=True, exist_ok=True)
    cache = Cache(a.out)
    t0 = time.perf_counter()
    log = lambda *m: print(f'[{time.perf_counter() - t0:7.0f} s]', *m, file=sys.stderr, flush=True)  # noqa: E731 - a one-line local helper

    base = replace(load_platform('qdrone'), name='trained_qdrone')
    frng = np.random.default_rng(a.family_seed)
    targets = [family_platform(frng, f'family_{i:02d}') for i in range(scale['platforms'])]
    ident = {p.name: cache.json(f'ident_{p.name}', lambda p=p: identify_and_tune(p, 5)) for p in [base, *targets]}
    fly = {p.name: flown(p, ident[p.name]) for p in [base, *targets]}
    log('identified:', {k: {q: round(v[q], 4) for q in ('k_eq', 't1_s', 'kp', 'kd', 'mass_kg')}
                        for k, v in ident.items()})
    if a.ident_only:
        results = {'scale': scale, 'family': FAMILY, 'identification': ident, 'platforms': {},
                   'fig8': {p.name: fig8_nrms(fly[base.name], ident[base.name], fly[p.name], ident[p.name])
                            for p in targets}, 'ident_only': True}
        results['elapsed_s'] = time.perf_counter() - t0
        (a.out / 'results.json').write_text(json.dumps(results, indent=1))
        print(report(results))
        return 0
    train = tables_of(cache, fly[base.name], 'train', 'mixed', 101, scale['train'], dur)
    val = tables_of(cache, fly[base.name], 'val', 'mixed', 202, scale['val'], dur)
    hover_t = float(np.median([hover_level(t) for t in train]))
    log(f'{len(train)} training + {len(val)} validation flights on the trained platform; hover level {hover_t:.4f}')
    models = []
    for s in range(scale['seeds']):
        res, n = cached_model(a.out / f'model_{base.name}_{scale["train"]}_{s}.pt', train, val, s, scale['epochs'])
        models.append((res, n))
        log(f'seed {s}: trained (best epoch {res.best_epoch}, val acc {res.val_accuracy:.4f}), n = {n}')
    results: dict = {'scale': scale, 'family': FAMILY, 'identification': ident, 'hover_trained': hover_t,
                     'platforms': {}, 'fig8': {}}
    brng = np.random.default_rng(0)
    for plat in [base, *targets]:
        name = plat.name
        pres = results['platforms'][name] = {}
        if name != base.name:
            results['fig8'][name] = fig8_nrms(fly[base.name], ident[base.name], fly[name], ident[name])
        for cond in ('calm', 'gusty'):
            tabs = tables_of(cache, fly[name], 'test', cond, 303, scale['test'], dur)
            for norm in NORMS if name != base.name else ('none',):
                normed = [normalised(t, *norm_scales(norm, ident[base.name], ident[name], t, hover_t)) for t in tabs]
                rows = [evaluate(res, n, normed) for res, n in models]
                pres[f'{cond}/{norm}'] = {'mean_ci': summary(rows), 'bootstrap_ci': bootstrap_ci(
                    [f for r in rows for f in r['per_flight']], brng), 'seeds': [
                    {k: v for k, v in r.items() if k != 'per_flight'} for r in rows]}
            log(name, cond, {k: round(v['mean_ci']['pull_recall'][0], 3) for k, v in pres.items()
                             if k.startswith(cond)})
    for plat in targets[:scale['upper_bound']]:   # upper bound: the recipe trained on the target itself
        name = plat.name
        tr = tables_of(cache, fly[name], 'train', 'mixed', 101, scale['train'], dur)
        va = tables_of(cache, fly[name], 'val', 'mixed', 202, scale['val'], dur)
        own = [cached_model(a.out / f'model_{name}_{scale["train"]}_{s}.pt', tr, va, s, scale['epochs'])
               for s in range(scale['seeds'])]
        for cond in ('calm', 'gusty'):
            tabs = tables_of(cache, fly[name], 'test', cond, 303, scale['test'], dur)
            rows = [evaluate(res, n, tabs) for res, n in own]
            results['platforms'][name][f'{cond}/own model'] = {'mean_ci': summary(rows), 'bootstrap_ci': bootstrap_ci(
                [f for r in rows for f in r['per_flight']], brng), 'seeds': [
                {k: v for k, v in r.items() if k != 'per_flight'} for r in rows]}
        log(name, 'upper bound done')
    results['elapsed_s'] = time.perf_counter() - t0
    (a.out / 'results.json').write_text(json.dumps(results, indent=1))
    print(report(results))
    return 0


def report(results: dict) -> str:
    """Markdown tables of the results."""
    sc = results['scale']
    lines = [f"Scale: {sc['platforms']} unseen platforms, {sc['train']} training + {sc['val']} validation flights "
             f"on the trained platform, {sc['test']} test flights per platform and condition, "
             f"{sc['duration_s'][0]:g} to {sc['duration_s'][1]:g} s, {sc['seeds']} training seed(s), "
             f"{sc['epochs']} epochs; upper bound on {sc['upper_bound']} platform(s). Intervals: "
             + ('95 % t over seeds.' if sc['seeds'] > 1 else '95 % bootstrap over flights (one seed).'), '']
    ident = results['identification']
    if results.get('ident_only'):
        lines = ['Identification and Fig 8 only (--ident-only): no flights, no models.', '']
    lines += ['| platform | mass kg | K_eq (true) | T1 s (true) | kp flown | kd flown |', '|---|---|---|---|---|---|']
    lines += [f"| {k} | {v['mass_kg']:.3f} | {v['k_eq']:.4f} ({v.get('true_k_eq', float('nan')):.4f}) | "
              f"{v['t1_s']:.4f} ({v.get('true_t1_s', float('nan')):.4f}) | {v['kp']:.2f} | {v['kd']:.2f} |"
              for k, v in ident.items()]
    if results['platforms']:
        lines += ['', '| platform | condition | normalisation | pull recall | false/min | release latency s | '
                  'step accuracy |', '|---|---|---|---|---|---|---|']
    for name, pres in results['platforms'].items():
        for key, r in pres.items():
            cond, norm = key.split('/')
            m, ci = r['mean_ci'], r['bootstrap_ci'] if sc['seeds'] == 1 else None

            def fmt(k, digits=3):
                v = m[k][0]
                if ci is not None and k in ci:
                    return f'{v:.{digits}f} [{ci[k][0]:.{digits}f}, {ci[k][1]:.{digits}f}]'
                return f'{v:.{digits}f}' + (f' +- {m[k][1]:.{digits}f}' if math.isfinite(m[k][1]) else '')
            ev = r['seeds'][0]['pull_events']
            lines.append(f"| {name} | {cond} | {norm} | {fmt('pull_recall')} ({ev} pulls) | "
                         f"{fmt('false_per_min', 2)} | {fmt('release_latency_s')} | {fmt('step_accuracy')} |")
    kinds = ('none', 'eq23', 'force', 'best scalar')
    lines += ['', '| platform | ' + ' | '.join(f'{k} scale / nRMS' for k in kinds) + ' |',
              '|---|---|---|---|---|']
    for name, f in results['fig8'].items():
        lines.append(f'| {name} | ' + ' | '.join(f"{f[k]['scale']:.3f} / {f[k]['nrms']:.3f}"
                                                 for k in ('none', 'eq23', 'force', 'best scalar')) + ' |')
    if results['platforms']:
        lines += ['', pooled_table(results), '', verdict(results)]
    lines.append(f"\nElapsed {results['elapsed_s']:.0f} s.")
    return '\n'.join(lines)


def pooled_table(results: dict) -> str:
    """Per condition and normalisation, pooled over the unseen platforms: pulls found (sum), per-step accuracy
    (mean over platforms, worst), false events per minute and release latency (means over platforms)."""
    plat = results['platforms']
    base = next(iter(plat))
    lines = ['| condition | normalisation | pulls found | per-step accuracy mean (worst platform) | false events/min '
             '| release latency s |', '|---|---|---|---|---|---|']
    for cond in ('calm', 'gusty'):
        for norm in (*NORMS, 'own model'):
            cells = [p[f'{cond}/{norm}'] for name, p in plat.items() if name != base and f'{cond}/{norm}' in p]
            if not cells:
                continue
            found = sum(round(c['seeds'][0]['pull_recall'] * c['seeds'][0]['pull_events']) for c in cells)
            events = sum(c['seeds'][0]['pull_events'] for c in cells)
            acc = [c['mean_ci']['step_accuracy'][0] for c in cells]
            fpm = float(np.mean([c['mean_ci']['false_per_min'][0] for c in cells]))
            lat = [c['mean_ci']['release_latency_s'][0] for c in cells]
            lat_s = f'{np.nanmean(lat):.2f}' if np.isfinite(lat).any() else '-'
            lines.append(f'| {cond} | {norm} ({len(cells)} platforms) | {found}/{events} | {np.mean(acc):.3f} '
                         f'({min(acc):.3f}) | {fpm:.2f} | {lat_s} |')
    return '\n'.join(lines)


def verdict(results: dict) -> str:
    """The issue's targets per normalisation: worst unseen platform against the trained one, per condition."""
    plat = results['platforms']
    base = next(iter(plat))
    lines = ['| condition | normalisation | worst pull recall | worst accuracy - trained | max false/min (trained) | '
             'recall >= 0.98 and accuracy within 1 point everywhere |', '|---|---|---|---|---|---|']
    for cond in ('calm', 'gusty'):
        ref = plat[base][f'{cond}/none']['mean_ci']
        for norm in (*NORMS, 'own model'):
            cells = [p[f'{cond}/{norm}']['mean_ci'] for name, p in plat.items()
                     if name != base and f'{cond}/{norm}' in p]
            if not cells:
                continue
            rec = min(c['pull_recall'][0] for c in cells)
            dacc = min(c['step_accuracy'][0] for c in cells) - ref['step_accuracy'][0]
            fpm = max(c['false_per_min'][0] for c in cells)
            met = rec >= 0.98 and dacc >= -0.01
            lines.append(f"| {cond} | {norm} ({len(cells)} platforms) | {rec:.3f} | {100 * dacc:+.2f} points | "
                         f"{fpm:.2f} ({ref['false_per_min'][0]:.2f}) | {'met' if met else 'missed'} |")
    return '\n'.join(lines)


if __name__ == '__main__':
    sys.exit(main())
