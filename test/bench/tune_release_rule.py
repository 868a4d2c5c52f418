"""Tune the release rule's thresholds on the tuning set (never on the evaluation set).

    python test/bench/tune_release_rule.py /tmp/windy_tuning --model m.pt [--cache DIR]

For every (min_pull_mps2, sustain_s) of the grid, the ``pull_gate`` rule runs on every flight of the
tuning set (``windy_sets.py simulate test/bench/sets/windy_tuning.json``); printed per setting: cups
dropped, false confirmed pulls per minute, pull recall, release latency median / p95. The chosen
setting: fewest cups dropped, then fewest false pulls, among those with recall >= 0.99 and latency
p95 <= 550 ms; if none qualifies, the best recall. The figures to report come from the evaluation set
afterwards (bench_wind_handover.py with the chosen GateParams as defaults).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_wind_handover import batch_results, cached_features, gated, judge


def main(argv: list[str] | None = None) -> int:
    """Command line."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('set', type=Path)
    ap.add_argument('--model', default='')
    ap.add_argument('--cache', type=Path, default=None)
    ap.add_argument('--min-pull', default='0.3,0.4,0.5,0.6')
    ap.add_argument('--sustain', default='0.05,0.1,0.15,0.2')
    args = ap.parse_args(argv)
    import torch
    torch.set_num_threads(1)
    from hdi_detector.detection.release_rule import GateParams
    from hdi_detector.artifact.pt import load_artifact
    art = load_artifact(args.model or None)
    n = art.meta.confirmation_steps
    man = json.loads((args.set / 'manifest.json').read_text())
    flights = [(args.set / r['name'], r) for r in man['flights'] if (args.set / r['name'] / 'metadata.yaml').exists()]
    tables = [(rec, *cached_features(bag, art.feature_rate_hz, args.cache)) for bag, rec in flights]
    minutes = sum(t.duration_s for _, t, _ in tables) / 60.0
    print(f'# Release rule tuning: {art.model_id}, n = {n}, {len(tables)} flights, {minutes:.1f} min\n')
    print('| min_pull m/s^2 | sustain s | cups dropped | false pulls / min | recall | latency median ms | p95 ms |')
    print('|---|---|---|---|---|---|---|')
    scored = []
    # The network's output does not depend on the rule: run it once per flight, gate afterwards (the same
    # ConfirmationGate the detector runs, fed the same features).
    plain = []
    for rec, table, vel in tables:
        plain.append(batch_results(art, table, n))
    for a in [float(v) for v in args.min_pull.split(',')]:
        for s in [float(v) for v in args.sustain.split(',')]:
            gp = GateParams(min_pull_mps2=a, sustain_s=s)
            dropped = false = pulls = hit = 0
            lat = []
            for (rec, table, vel), results in zip(tables, plain):
                res = gated(results, table, art, 'pull_gate', gp)
                out, false_all, _ = judge(res, table, vel, n, 0.5)
                dropped += out.outcome == 'premature'
                false += len(false_all)
                if out.pulls:
                    pulls += 1
                    if out.outcome in ('in_time', 'late'):
                        hit += 1
                        lat.append(out.latency_s)
            recall = hit / max(pulls, 1)
            med = 1000 * float(np.median(lat)) if lat else float('nan')
            p95 = 1000 * float(np.percentile(lat, 95)) if lat else float('nan')
            print(f'| {a:g} | {s:g} | {dropped} | {false / minutes:.3f} | {recall:.3f} | {med:.0f} | {p95:.0f} |', flush=True)
            scored.append((a, s, dropped, false, recall, p95))
    ok = [x for x in scored if x[4] >= 0.99 and x[5] <= 550]
    best = min(ok, key=lambda x: (x[2], x[3], x[5])) if ok else max(scored, key=lambda x: (x[4], -x[2], -x[3]))
    print(f'\nchosen: min_pull_mps2 {best[0]:g}, sustain_s {best[1]:g} '
          f'({"meets recall >= 0.99 and p95 <= 550 ms" if ok else "nothing met recall >= 0.99 and p95 <= 550 ms"})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
