"""Tune the release rule's thresholds on the tuning sets (never on the evaluation set).

    python test/bench/tune_release_rule.py /tmp/windy_tuning /tmp/windy_hard --model m.pt --cache DIR \
        --min-pull 0.7 --sustain 0.2 --wind-k 0,2,2.5,3 --wind-tau 10

Sets: folders written by ``windy_sets.py simulate`` of ``sets/windy_tuning.json`` (seed 14002) and
``sets/windy_hard_tuning.json`` (seed 14003, gusts 1.5x and 2x only). For every setting of the grid
(``min_pull_mps2`` x ``sustain_s`` x ``wind_k`` x ``wind_tau_s``) the ``pull_gate`` rule runs on every
flight; printed per setting: cups dropped, false confirmed pulls per minute, pull recall (calm / windy),
release latency median / p95 (calm / windy). The chosen setting: fewest cups dropped, then the best
recall, then the lowest windy p95. The figures to report come from the evaluation set afterwards
(bench_wind_handover.py with the chosen GateParams as defaults), measured once.

The network's output does not depend on the rule: it runs once per flight (cached under ``--cache`` as
``<bag>_<model>_plain.npz``), and each setting is the detector's own ConfirmationGate applied to it.
"""
from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_wind_handover import batch_results, cached_features, gated, judge


def plain_results(art, table, n: int, bag: Path, cache: Path | None) -> list:
    """The plain detector's results of one flight (batch LSTM), from ``cache`` when there."""
    from hdi_detector.detection.streaming import DetectionResult, class_interactions
    key = cache / f'{bag.name}_{art.model_id}_n{n}_plain.npz' if cache is not None else None
    if key is not None and key.exists():
        z = np.load(key)
        classes = class_interactions(art.class_names)
        names = tuple(art.class_names)
        out = []
        for t, p, c, cf, nw, rs in zip(z['t_s'].tolist(), z['probs'], z['consecutive'].tolist(),
                                       z['confirmed'].tolist(), z['newly'].tolist(), z['reset'].tolist()):
            out.append(DetectionResult(t, classes[int(p.argmax())], p, names, c, cf, nw, 'gap' if rs else None))
        return out
    res = batch_results(art, table, n)
    if key is not None:
        np.savez(key, t_s=np.array([r.stamp_s for r in res]), probs=np.array([r.probabilities for r in res]),
                 consecutive=np.array([r.consecutive_steps for r in res]),
                 confirmed=np.array([r.confirmed for r in res]), newly=np.array([r.newly_confirmed for r in res]),
                 reset=np.array([r.reset_reason is not None for r in res]))
    return res


def score(flights: list, art, n: int, gp) -> dict:
    """Totals of one gate setting over ``flights`` [(rec, table, vel, plain results), ...]."""
    from hdi_detector.interactions import Interaction
    tot = {'dropped': 0, 'dropped_flights': [], 'false': 0, 'minutes': 0.0,
           'calm': [0, 0], 'windy': [0, 0], 'lat_calm': [], 'lat_windy': []}
    pull = int(Interaction.PULL)
    for rec, table, vel, plain in flights:
        tot['minutes'] += table.duration_s / 60.0
        if not any(r.confirmed and int(r.interaction) == pull for r in plain):
            res = plain  # the gate only withholds pulls here: nothing to withhold
        else:
            res = gated(plain, table, art, 'pull_gate', gp)
        out, false_all, _ = judge(res, table, vel, n, 0.5)
        tot['false'] += len(false_all)
        if out.outcome == 'premature':
            tot['dropped'] += 1
            tot['dropped_flights'].append(rec['name'])
        if out.pulls:
            key = 'calm' if rec['tags']['calm'] else 'windy'
            tot[key][0] += 1
            if out.outcome in ('in_time', 'late'):
                tot[key][1] += 1
                tot['lat_' + key].append(out.latency_s * 1000.0)
    return tot


def _p(xs: list, q: float) -> float:
    return float(np.percentile(xs, q)) if xs else float('nan')


def main(argv: list[str] | None = None) -> int:
    """Command line."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('sets', nargs='+', type=Path)
    ap.add_argument('--model', default='')
    ap.add_argument('--cache', type=Path, default=None)
    ap.add_argument('--min-pull', default='0.7')
    ap.add_argument('--sustain', default='0.2')
    ap.add_argument('--wind-k', default='0', help='comma list of GateParams.wind_k (0: no wind state)')
    ap.add_argument('--wind-tau', default='10', help='comma list of GateParams.wind_tau_s')
    ap.add_argument('--wind-lag', default='1', help='comma list of GateParams.wind_lag_s')
    ap.add_argument('--wind-attack', default='10', help='comma list of GateParams.wind_attack_s')
    ap.add_argument('--wind-min', default='0', help='comma list of GateParams.wind_min_s')
    ap.add_argument('--wind-peak-k', default='0', help='comma list of GateParams.wind_peak_k')
    ap.add_argument('--confirmation-steps', default='',
                    help="comma list of the confirmation filter's n (default: the artifact's)")
    ap.add_argument('--show-dropped', action='store_true', help='name the flights that dropped the cup')
    args = ap.parse_args(argv)
    import torch
    torch.set_num_threads(1)
    from hdi_detector.artifact.pt import load_artifact
    from hdi_detector.detection.release_rule import GateParams
    art = load_artifact(args.model or None)
    ns = [int(v) for v in args.confirmation_steps.split(',')] if args.confirmation_steps else \
        [art.meta.confirmation_steps]
    recs = []
    for folder in args.sets:
        man = json.loads((folder / 'manifest.json').read_text())
        for rec in man['flights']:
            bag = folder / rec['name']
            if (bag / 'metadata.yaml').exists():
                recs.append((rec, bag, *cached_features(bag, art.feature_rate_hz, args.cache)))
    minutes = sum(r[2].duration_s for r in recs) / 60.0
    print(f'# Release rule tuning: {art.model_id}, {len(recs)} flights, {minutes:.1f} min, sets '
          f'{", ".join(str(s) for s in args.sets)}\n')
    print('| n | min_pull m/s^2 | sustain s | wind_k | wind_tau s | wind_lag s | attack s | wind_min s | peak k | cups dropped | false pulls / min | '
          'recall calm | recall windy | latency median ms | p95 calm ms | p95 windy ms |')
    print('|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|')
    floats = [[float(v) for v in a.split(',')] for a in (args.min_pull, args.sustain, args.wind_k, args.wind_tau,
                                                          args.wind_lag, args.wind_attack, args.wind_min,
                                                          args.wind_peak_k)]
    scored = []
    for n, (a, s, k, tau, lag, att, wmin, pk) in itertools.product(ns, itertools.product(*floats)):
        flights = [(rec, table, vel, plain_results(art, table, n, bag, args.cache)) for rec, bag, table, vel in recs]
        gp = dataclasses.replace(GateParams(), min_pull_mps2=a, sustain_s=s, wind_k=k, wind_tau_s=tau, wind_lag_s=lag,
                                 wind_attack_s=att, wind_min_s=wmin, wind_peak_k=pk)
        t = score(flights, art, n, gp)
        rc = t['calm'][1] / max(t['calm'][0], 1)
        rw = t['windy'][1] / max(t['windy'][0], 1)
        lat = t['lat_calm'] + t['lat_windy']
        print(f'| {n} | {a:g} | {s:g} | {k:g} | {tau:g} | {lag:g} | {att:g} | {wmin:g} | {pk:g} | {t["dropped"]} | {t["false"] / minutes:.3f} | '
              f'{rc:.3f} ({t["calm"][1]}/{t["calm"][0]}) | {rw:.3f} ({t["windy"][1]}/{t["windy"][0]}) | '
              f'{_p(lat, 50):.0f} | {_p(t["lat_calm"], 95):.0f} | {_p(t["lat_windy"], 95):.0f} |', flush=True)
        if args.show_dropped and t['dropped_flights']:
            print(f'|   dropped: {" ".join(t["dropped_flights"])} |')
        scored.append((t['dropped'], -(t['calm'][1] + t['windy'][1]), _p(t['lat_windy'], 95), (n, a, s, k, tau, lag, att, wmin, pk)))
    best = min(scored)
    n, a, s, k, tau, lag, att, wmin, pk = best[3]
    print(f'\nchosen: n {n}, min_pull_mps2 {a:g}, sustain_s {s:g}, wind_k {k:g}, wind_tau_s {tau:g}, wind_lag_s {lag:g}, wind_attack_s {att:g}, '
          f'wind_min_s {wmin:g}, wind_peak_k {pk:g} '
          f'({best[0]} cups dropped, {-best[1]} pulls released)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
