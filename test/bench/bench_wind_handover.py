"""Benchmark: would the vehicle keep the cup in wind and hand it over on a pull? (issue 14 items 1 and 4)

    python test/bench/bench_wind_handover.py /tmp/windy_eval [--model m.pt] [--rules none,pull_gate]

Each bag of a windy set (``windy_sets.py simulate``; its ``manifest.json`` gives each flight's gust level,
mean wind and tags) goes through the nodes' offline path (estimator, features, ``StreamingDetector``)
and the gripper's own state machine (``hdi_detector.system.handover_replay``). Per release rule
(``--rules``: ``none`` = the detector's plain n-consecutive confirmation; ``pull_gate`` = the default
release rule of ``hdi_detector.detection.release_rule``), by gust level, by mean wind speed and in total:
flights, minutes, false confirmed pulls per minute (outside labelled pulls, start-up included and also
shown apart), cups dropped (premature releases), pull recall (released during the pull, in time or
late), release latency from the pull's onset (median / p95), and the calm/windy latency split the
targets are stated in. Feature tables are cached under ``--cache`` (the rules then replay in seconds).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

WIND_BINS = ((0.0, 0.01, 'calm'), (0.01, 1.0, '0-1'), (1.0, 2.0, '1-2'), (2.0, 3.0, '2-3'), (3.0, 9.9, '3-3.5'))


def cached_features(bag: Path, rate_hz: float, cache: Path | None):
    """(FeatureTable of every feature, velocities (N, 3)) of one bag, from ``cache`` when there."""
    from hdi_detector.features.table import FeatureTable
    from hdi_detector.pipeline import features_from_bag
    key = f'{bag.name}_all_{rate_hz:g}.npz'
    if cache is not None and (cache / key).exists():
        z = np.load(cache / key, allow_pickle=False)
        names = tuple(str(n) for n in z['names'])
        cls = tuple(str(c) for c in z['class_names'])
        table = FeatureTable(t_s=z['t_s'], names=names, values=z['values'], labels=z['labels'], class_names=cls,
                             source=str(bag), info={'labelled': bool(z['labelled']), 'rate_hz': rate_hz,
                                                    'feature_set': 'all'})
        return table, z['velocity']
    vel: list = []
    table = features_from_bag(bag, 'all', rate_hz, velocity_out=vel)
    velocity = np.asarray(vel, dtype=np.float64).reshape(-1, 3)
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
        np.savez(cache / key, t_s=table.t_s, names=np.array(table.names), values=table.values, labels=table.labels,
                 class_names=np.array(table.class_names), labelled=bool(table.info.get('labelled')), velocity=velocity)
    return table, velocity


def _cache_one(job: tuple) -> str:
    bag, rate_hz, cache = job
    cached_features(Path(bag), rate_hz, Path(cache))
    return str(bag)


def warm_cache(bags: list[Path], rate_hz: float, cache: Path, jobs: int) -> None:
    """Fill the feature cache of ``bags`` with ``jobs`` worker processes."""
    todo = [(str(b), rate_hz, str(cache)) for b in bags if not (cache / f'{b.name}_all_{rate_hz:g}.npz').exists()]
    if jobs <= 1 or len(todo) <= 1:
        for j in todo:
            _cache_one(j)
        return
    import multiprocessing
    with multiprocessing.get_context('spawn').Pool(jobs) as pool:
        for _ in pool.imap_unordered(_cache_one, todo):
            pass


def gated(results: list, table, artifact, rule: str, gate_params=None) -> list:
    """``results`` of a plain detector (no rule) as a detector with ``rule`` would have output them: the
    same ConfirmationGate, fed the model's features plus the rule's channel from the same extraction."""
    import dataclasses
    from hdi_detector.detection.release_rule import PULL_ACCEL, Z_ERROR, ConfirmationGate
    names = tuple(artifact.feature_names)
    need = {'pull_gate': PULL_ACCEL, 'z_gate': Z_ERROR}.get(rule)
    extra_names = () if need is None or need in names else (need,)
    gate = ConfirmationGate(rule, names + extra_names, artifact.feature_rate_hz, gate_params)
    values = table.select(names + extra_names)
    out = []
    for r, v in zip(results, values):
        if r is None:
            out.append(None)
            continue
        if r.reset_reason is not None:
            gate.reset()
        c, nw = gate.update(r.stamp_s, v, int(r.interaction), r.confirmed)
        out.append(dataclasses.replace(r, confirmed=c, newly_confirmed=nw))
    return out


def run_rule(artifact, table, velocity, rule: str, n: int, budget_s: float, gate_params=None):
    """(HandoverOutcome, false pull stamps, start-up false pull stamps, detections) of one flight.

    A rule whose physics channel the model does not have as an input (the shipped six_ez model and
    ``pull_gate``) runs as the same ConfirmationGate after the plain detector, fed the channel from the
    same extraction: what a detector with that gate would output.
    """
    from hdi_detector.detection import StreamingDetector
    from hdi_detector.detection.release_rule import PULL_ACCEL, Z_ERROR
    names = tuple(artifact.feature_names)
    need = {'pull_gate': PULL_ACCEL, 'z_gate': Z_ERROR}.get(rule)
    inside = need is None or need in names
    det = StreamingDetector(artifact, n, 0.1, release_rule=rule if inside else 'none', gate_params=gate_params)
    values = table.select(names)
    results = [det.step(t, names, v) for t, v in zip(table.t_s.tolist(), values)]
    if not inside:
        results = gated(results, table, artifact, rule, gate_params)
    return (*judge(results, table, velocity, n, budget_s), results)


def batch_results(artifact, table, n: int, max_gap_s: float = 0.1) -> list:
    """What ``StreamingDetector(artifact, n, max_gap_s)`` outputs (no rule) for a clean feature table, with the
    LSTM run over each gap-free segment in one batch call (``train.predict_proba``, tested equal to the
    streaming step to 1e-5) and the detector's own ConfirmationFilter per step: ~20x cheaper on a busy machine."""
    from hdi_detector.detection.confirmation import ConfirmationFilter
    from hdi_detector.detection.streaming import DetectionResult, class_interactions
    from hdi_detector.learning.train import predict_proba
    names = tuple(artifact.feature_names)
    probs = predict_proba(artifact.model, np.asarray(artifact.norm_mean), np.asarray(artifact.norm_std),
                          table.select(names), table.t_s, max_gap_s).astype(np.float32)
    classes = class_interactions(artifact.class_names)
    filt = ConfirmationFilter(n)
    out = []
    last = None
    for t, p in zip(table.t_s.tolist(), probs):
        reason = None
        if last is not None and t - last > max_gap_s:
            reason = f'gap of {t - last:.3f} s'
            filt.reset()
        last = t
        cls = classes[int(p.argmax())]
        c = filt.update(cls)
        out.append(DetectionResult(t, cls, p, tuple(artifact.class_names), c.consecutive_steps, c.confirmed,
                                   c.newly_confirmed, reason))
    return out


def judge(results: list, table, velocity, n: int, budget_s: float):
    """(HandoverOutcome, false pull stamps, how many of them in the first second) of one flight's results."""
    from hdi_detector.system.handover_replay import false_confirmed_pulls, handover_outcome
    labels = table.labels if table.info.get('labelled') else None
    out = handover_outcome(table.t_s, results, velocity, labels, n, budget_s)
    false_all = false_confirmed_pulls(table.t_s, results, labels)
    false_steady = false_confirmed_pulls(table.t_s, results, labels, skip_s=1.0)
    return out, false_all, len(false_all) - len(false_steady)


def summarise(rows: list[dict], title: str) -> list[str]:
    """Markdown lines: one row per group."""
    lines = [f'### {title}', '', '| group | flights | minutes | false pulls / min | of them in start-up | cups dropped | '
             'pull flights | recall | in time | latency median ms | latency p95 ms |',
             '|---|---|---|---|---|---|---|---|---|---|---|']
    groups: dict[str, list[dict]] = {}
    for r in rows:
        for g in r['groups']:
            groups.setdefault(g, []).append(r)
    for g, rs in groups.items():
        minutes = sum(r['minutes'] for r in rs)
        false = sum(r['false'] for r in rs)
        pulls = [r for r in rs if r['pull']]
        released = [r for r in pulls if r['outcome'] in ('in_time', 'late')]
        lat = np.array([r['latency_s'] for r in released]) * 1000.0
        lines.append(f'| {g} | {len(rs)} | {minutes:.1f} | {false / minutes:.3f} | {sum(r["false_startup"] for r in rs)} | '
                     f'{sum(r["outcome"] == "premature" for r in rs)} | {len(pulls)} | '
                     f'{len(released) / len(pulls) if pulls else float("nan"):.3f} | '
                     f'{sum(r["outcome"] == "in_time" for r in pulls)} | '
                     f'{np.median(lat) if lat.size else float("nan"):.0f} | '
                     f'{np.percentile(lat, 95) if lat.size else float("nan"):.0f} |')
    return lines + ['']


def main(argv: list[str] | None = None) -> int:
    """Command line."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('sets', nargs='+', type=Path, help='folders written by windy_sets.py simulate')
    ap.add_argument('--model', default='', help='model artifact (default: the shipped one)')
    ap.add_argument('--rules', default='none,warmup,z_gate,pull_gate',
                    help='comma list of release rules to compare (hdi_detector.detection.release_rule.RULES), each '
                         'with the default GateParams or other ones after a colon: '
                         'pull_gate:min_pull_mps2=0.7+sustain_s=0.2+wind_k=0 (the rule before the wind state)')
    ap.add_argument('--confirmation-steps', type=int, default=0)
    ap.add_argument('--cache', type=Path, default=None, help='feature-table cache folder')
    ap.add_argument('--budget-s', type=float, default=0.5, help='in-time budget for the outcome column')
    ap.add_argument('--json', type=Path, default=None, help='write every flight row here')
    ap.add_argument('--verbose', action='store_true', help='print every premature release and missed pull')
    ap.add_argument('--jobs', type=int, default=1, help='processes extracting the features (cache needed)')
    ap.add_argument('--batch-lstm', action='store_true',
                    help='run the LSTM over each flight in one batch call instead of step by step (same outputs '
                         'to 1e-5, ~20x cheaper; see batch_results)')
    args = ap.parse_args(argv)
    import torch
    torch.set_num_threads(1)
    from hdi_detector.artifact.pt import load_artifact
    art = load_artifact(args.model or None)
    n = args.confirmation_steps or art.meta.confirmation_steps
    rules = args.rules.split(',')
    flights = []
    for folder in args.sets:
        man = json.loads((folder / 'manifest.json').read_text())
        flights += [(folder / r['name'], r) for r in man['flights'] if (folder / r['name'] / 'metadata.yaml').exists()]
    print(f'# Wind handover benchmark: {art.model_id}, n = {n}, {len(flights)} flights from '
          f'{", ".join(str(s) for s in args.sets)}\n')
    t0 = time.perf_counter()
    if args.cache is not None and args.jobs > 1:
        warm_cache([b for b, _ in flights], art.feature_rate_hz, args.cache, args.jobs)
    tables = [(bag, rec, *cached_features(bag, art.feature_rate_hz, args.cache)) for bag, rec in flights]
    print(f'features of {len(tables)} flights in {time.perf_counter() - t0:.0f} s\n')
    all_rows = {}
    # The network's output does not depend on the rule: it runs once per flight (no rule), and each rule is
    # the detector's own ConfirmationGate applied to those results (what StreamingDetector(release_rule=...)
    # computes: the gate only reads the step's values, class and confirmation).
    if args.batch_lstm:
        plain = [batch_results(art, table, n) for _, _, table, _ in tables]
    else:
        plain = [run_rule(art, table, vel, 'none', n, args.budget_s)[3] for _, _, table, vel in tables]
    import dataclasses
    from hdi_detector.detection.release_rule import GateParams
    for rule_spec in rules:
        rule, _, spec = rule_spec.partition(':')
        gp = dataclasses.replace(GateParams(), **{k: float(v) for k, v in (kv.split('=') for kv in spec.split('+'))}) \
            if spec else None
        t1 = time.perf_counter()
        rows = []
        for (bag, rec, table, vel), res0 in zip(tables, plain):
            res = res0 if rule == 'none' else gated(res0, table, art, rule, gp)
            out, false_all, false_startup = judge(res, table, vel, n, args.budget_s)
            speed = float(np.linalg.norm(rec['wind_mean_mps']))
            wbin = next(lab for lo, hi, lab in WIND_BINS if lo <= speed < hi)
            gl = 'calm' if rec['tags']['calm'] else f'gusts {rec["gust_level"]:g}x'
            groups = ['all', 'calm'] if rec['tags']['calm'] else ['all', 'windy', gl, f'mean wind {wbin} m/s']
            if rec['tags']['pull'] and rec['tags']['gentle']:
                groups.append('gentle pulls')
            if rec['tags']['pull'] and rec['tags']['off_vertical_deg'] > 0:
                groups.append('off-vertical pulls')
            if rec['tags']['pre_events']:
                groups.append('twist/push/tap before')
            row = {'bag': bag.name, 'rule': rule_spec, 'groups': groups, 'minutes': table.duration_s / 60.0,
                   'false': len(false_all), 'false_startup': false_startup, 'false_s': false_all,
                   'pull': bool(out.pulls), 'outcome': out.outcome, 'release_s': out.release_s,
                   'latency_s': out.latency_s, 'gust_level': rec['gust_level'], 'wind_mps': speed}
            rows.append(row)
            if args.verbose and (out.outcome in ('premature', 'late') or out.pull_missed):
                print(f'  {rule}: {bag.name} ({gl}, {speed:.1f} m/s): {out.describe()}; pulls {out.pulls}; '
                      f'false pulls at {[round(x, 2) for x in false_all]}')
        all_rows[rule_spec] = rows
        order = ['all', 'calm', 'windy'] + [f'gusts {g:g}x' for g in (0.0, 0.5, 1.0, 1.5, 2.0)] + \
            [f'mean wind {lab} m/s' for _, _, lab in WIND_BINS[1:]] + ['gentle pulls', 'off-vertical pulls',
                                                                       'twist/push/tap before']
        rows_sorted = sorted(rows, key=lambda r: 0)
        lines = summarise(rows_sorted, f'rule {rule_spec} ({gp or GateParams()}; {time.perf_counter() - t1:.0f} s)'
                          if rule != 'none' else f'rule none ({time.perf_counter() - t1:.0f} s)')
        head, body = lines[:4], lines[4:-1]
        body.sort(key=lambda line: order.index(line.split(' | ')[0][2:]) if line.split(' | ')[0][2:] in order else 99)
        print('\n'.join(head + body + ['']))
    if args.json:
        args.json.write_text(json.dumps(all_rows, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
