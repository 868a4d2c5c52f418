"""Event-level pull detection on qdrone_payload flights with and without the normalisation G (issue 7).

    nice .venv/bin/python tools/g_event_eval.py [--model PATH] [--flights 8] [--seed 7]

Flights: ``generate.random_flight`` restricted to the qdrone_payload profile and without payload
release (after a release the platform is no longer the identified one), simulated and written as
bags, run through the offline pipeline (bag -> Estimator -> FeatureExtractor). The z error feature
is linear in G (features.compute), so the table is computed once with G = 1 and its z_error_m
column scaled for every G compared. The detector: the artifact's model, statistics and
confirmation n (learning.evaluation.evaluate_artifact), event metrics pooled over flights.
"""
from __future__ import annotations

import argparse
import copy
import sys
import tempfile
from pathlib import Path

import numpy as np

# Run from a checkout (``python tools/g_event_eval.py``): the package beside this folder.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def platform_flights(n: int, seed: int, out_dir: Path, profile: str = 'qdrone_payload') -> list[Path]:
    """Simulate n random flights of one profile (no payload release) into bags under out_dir."""
    from hdi_detector.sim import Simulator, write_flight_bag
    from hdi_detector.sim.draw import RANGES, random_flight

    ranges = copy.deepcopy(RANGES)
    ranges['platforms'] = {profile: 1.0}
    ranges['release_after_pull_probability'] = 0.0
    paths = []
    for i in range(n):
        platform, scenario = random_flight(seed, i, ranges, duration_s=(20.0, 30.0))
        sim = Simulator(platform, scenario, np.random.default_rng([seed, i]))
        sim.run()
        path = out_dir / f'{profile}_{i:03d}'
        write_flight_bag(sim.flight_log(seed=seed), path)
        paths.append(path)
    return paths


def train_qdrone_only(n_flights: int, out: Path, platform_params: dict[str, float], seed: int = 11) -> Path:
    """A small detector trained on qdrone flights only (train CLI, 2 trials, 1x32 LSTM, six_ez at 100 Hz)."""
    import json

    from hdi_detector.learning.train_cli import main as train_main

    bag_dir = out.parent / (out.stem + '_bags')
    bag_dir.mkdir(parents=True, exist_ok=True)
    bags = platform_flights(n_flights, seed, bag_dir, 'qdrone')
    rc = train_main([*map(str, bags), '--out', str(out), '--trials', '2', '--feature-sets', 'six_ez',
                     '--layers', '1', '--units', '32', '--epochs', '12', '--rate-hz', '100', '--platform', 'qdrone',
                     '--platform-params', json.dumps(platform_params), '--model-id', 'qdrone-only-sysid',
                     '--quiet'])
    if rc != 0:
        raise RuntimeError(f'training failed with exit code {rc}')
    return out


MOTOR_COLUMNS = ('motor_cw', 'motor_ccw')
HOVER_WINDOW_S = 1.5


def hover_motor_level(table) -> float:
    """Mean motor feature over the first HOVER_WINDOW_S of a flight (hover, before any event)."""
    cols = [list(table.names).index(c) for c in MOTOR_COLUMNS if c in table.names]
    sel = table.t_s < table.t_s[0] + HOVER_WINDOW_S
    return float(np.mean(table.values[sel][:, cols])) if cols else float('nan')


def evaluate_with_g(artifact, bags: list[Path], g_values: dict[str, float],
                    motor_reference: float | None = None) -> dict[str, dict]:
    """{label: pull metrics} for every G (z_error_m scaled; other features untouched).

    motor_reference: when given, the motor features of each flight are also scaled by
    motor_reference / hover_motor_level(flight), i.e. expressed relative to the trained platform's
    hover command (the hover level is measured on the flight's first seconds).
    """
    from hdi_detector.learning.evaluation import evaluate_artifact, pooled
    from hdi_detector.pipeline import features_from_bag

    base = [features_from_bag(b, artifact.feature_set, artifact.feature_rate_hz, 1.0) for b in bags]
    out = {}
    for label, g in g_values.items():
        tables = []
        for t in base:
            t2 = copy.copy(t)
            vals = t.values.copy()
            if 'z_error_m' in t.names:
                vals[:, list(t.names).index('z_error_m')] *= g
            if motor_reference is not None:
                k = motor_reference / hover_motor_level(t)
                for c in MOTOR_COLUMNS:
                    if c in t.names:
                        vals[:, list(t.names).index(c)] *= k
            t2.values = vals
            tables.append(t2)
        acc, bacc, _conf, ev = pooled(evaluate_artifact(artifact, tables))
        pc = ev.per_class()
        out[label] = {'g': g, 'step_accuracy': acc, 'balanced_accuracy': bacc, 'pull': pc.get('pull', {}),
                      'false_per_min_all': sum(v.get('false_per_min', 0.0) for v in pc.values())}
    return out


def main() -> None:
    """CLI (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--model', default='')
    ap.add_argument('--flights', type=int, default=8)
    ap.add_argument('--seed', type=int, default=7)
    ap.add_argument('--g', type=float, nargs='*', default=None, help='extra G values to compare')
    ap.add_argument('--train-qdrone-only', type=int, default=0, metavar='N',
                    help='first train a small detector on N qdrone-only flights (written next to --out-model)')
    ap.add_argument('--out-model', type=Path, default=Path('qdrone_only.pt'))
    a = ap.parse_args()
    import torch
    torch.set_num_threads(1)
    from normalisation_demo import run_demo  # tools/, first on the path of a script run from it

    from hdi_detector.artifact.pt import load_artifact

    demo = run_demo(seed=0)
    if a.train_qdrone_only:
        q = demo.ident['qdrone']
        pp = {'k_eq': q.params.k_eq, 'kp': 40.0, 'kd': 18.0, 't_s': q.params.t1_s}
        a.model = str(train_qdrone_only(a.train_qdrone_only, a.out_model, pp))
    art = load_artifact(a.model or None)
    print(f'model {art.model_id} ({art.path}): features {art.feature_names}, {art.feature_rate_hz:g} Hz, '
          f'platform {getattr(art.meta, "platform_name", "?")}, platform_params {art.platform_params}')
    g_values = {'G = 1 (none)': 1.0, **{k: v for k, v in demo.scales.items() if k != 'none'}}
    for g in a.g or []:
        g_values[f'G = {g:g}'] = g
    from hdi_detector.pipeline import features_from_bag
    with tempfile.TemporaryDirectory() as d:
        q_bags = platform_flights(a.flights, a.seed + 1000, Path(d), 'qdrone')
        ref = float(np.median([hover_motor_level(features_from_bag(b, art.feature_set, art.feature_rate_hz))
                               for b in q_bags]))
        res = {'qdrone flights (trained platform), G = 1': evaluate_with_g(art, q_bags, {'': 1.0})['']}
        bags = platform_flights(a.flights, a.seed, Path(d))
        res.update({f'payload, {k}': v for k, v in evaluate_with_g(art, bags, g_values).items()})
        res.update({f'payload + motor/hover, {k}': v
                    for k, v in evaluate_with_g(art, bags, g_values, motor_reference=ref).items()})
    print(f'hover motor level of the trained platform (qdrone flights, first {HOVER_WINDOW_S} s): {ref:.4f}')
    for label, r in res.items():
        p = r['pull']
        print(f'  {label:<62s} G {r["g"]:.4f}: pull recall {p.get("detected", 0)}/{p.get("events", 0)} '
              f'({p.get("recall", float("nan")):.2f}), pull false/min {p.get("false_per_min", float("nan")):.2f}, '
              f'latency median {p.get("latency_median_s", float("nan")):.3f} s | step acc {r["step_accuracy"]:.3f}, '
              f'balanced {r["balanced_accuracy"]:.3f}, all-class false/min {r["false_per_min_all"]:.2f}')


if __name__ == '__main__':
    main()
