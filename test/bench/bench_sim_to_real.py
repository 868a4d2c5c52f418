"""Benchmark: a model trained only on simulated flights, on the five real QDrone flights (issue 15 items 1, 7).

    python test/bench/bench_sim_to_real.py --model sim_six_rel.pt [--sim-tables SIM_CSV_DIR]

The model (``six`` or ``six_rel`` features: the six the real flights have, raw or relative to the
vehicle's own hover trim learnt online, ``hdi_detector.features.trim``, the same code as the feature
node) runs over each real flight as the detector does (zero state at the start and after every gap
> 0.1 s, the artifact's n). Reported per flight and pooled: per-step accuracy (every class the model
knows; and twist against not-twist, the real labels' two classes), twist events detected, false
events per minute (any confirmed event outside a labelled twist, and wrong-class confirmations).

With ``--sim-tables`` (feature-table CSVs of simulated flights, ``python -m hdi_detector.learning.sim_data``),
a table of real against simulated hover (label none, after the first second) per feature: mean, spread,
and the share of its variance in the bands 0-1, 1-5, 5-20, 20-50 Hz; and of twists: peak |yaw error|
and peak |motor split| (cw - ccw, relative to the hover trim), duration.
Targets (issue 15): at least 93 % per step, at most 1 false event per minute, 12 of 12 twists.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
REAL = REPO.parent / 'shared' / 'real_flights'
BANDS_HZ = ((0.0, 1.0), (1.0, 5.0), (5.0, 20.0), (20.0, 50.0))


def with_relative(table, rate_hz: float):
    """The table plus the hover-relative columns (``trim.relative_columns``, the extractor's code)."""
    from hdi_detector.features.trim import relative_columns
    from hdi_detector.features.table import FeatureTable
    cols = {n: table.values[:, i] for i, n in enumerate(table.names)}
    ez = cols.get('z_error_m')
    rel = relative_columns(table.t_s, cols['yaw_rad'], cols['motor_cw'], cols['motor_ccw'], cols['accel_norm_xy'],
                           cols['tilt_norm'], rate_hz, ez)
    names = tuple(n for n in table.names if n not in rel) + tuple(rel)
    values = np.column_stack([cols[n] if n in cols else np.asarray(rel[n]) for n in names])
    return FeatureTable(table.t_s, names, values, table.labels, table.class_names, table.source, dict(table.info))


def band_shares(x: np.ndarray, rate_hz: float) -> list[float]:
    """Share of the (mean-removed) variance of ``x`` in each of BANDS_HZ."""
    x = np.asarray(x, dtype=np.float64) - np.mean(x)
    p = np.abs(np.fft.rfft(x)) ** 2
    f = np.fft.rfftfreq(len(x), 1.0 / rate_hz)
    total = p[1:].sum() or 1.0
    return [float(p[(f > lo) & (f <= hi)].sum() / total) for lo, hi in BANDS_HZ]


def hover_stats(tables, names, rate_hz: float) -> dict[str, tuple[float, float, list[float]]]:
    """{name: (mean, std, band shares)} over the hover steps (label none, after 1 s) of ``tables``."""
    out = {}
    for n in names:
        seg_vals, shares = [], []
        for t in tables:
            if n not in t.names:
                continue
            keep = (t.labels == 0) & (t.t_s - t.t_s[0] > 1.0)
            v = t.values[keep, t.names.index(n)]
            if len(v) > 200:
                seg_vals.append(v)
                shares.append(band_shares(v, rate_hz))
        if seg_vals:
            allv = np.concatenate(seg_vals)
            out[n] = (float(allv.mean()), float(allv.std()), list(np.mean(shares, axis=0)))
    return out


def twist_stats(tables) -> tuple[float, float, float, int]:
    """(median peak |yaw_rel|, median peak |motor split rel|, median duration s, count) of labelled twists."""
    from hdi_detector.learning.metrics import true_events
    peaks_y, peaks_m, durs = [], [], []
    for t in tables:
        if 'yaw_rel_rad' not in t.names:
            continue
        yi, ci, cci = (t.names.index(n) for n in ('yaw_rel_rad', 'motor_cw_rel', 'motor_ccw_rel'))
        for ev in true_events(t.t_s, t.labels):
            if ev.interaction != 2:
                continue
            m = (t.t_s >= ev.start_s) & (t.t_s <= ev.end_s)
            peaks_y.append(np.abs(t.values[m, yi]).max())
            peaks_m.append(np.abs(t.values[m, ci] - t.values[m, cci]).max())
            durs.append(ev.end_s - ev.start_s)
    if not durs:
        return float('nan'), float('nan'), float('nan'), 0
    return float(np.median(peaks_y)), float(np.median(peaks_m)), float(np.median(durs)), len(durs)


def real_tables(folder: Path, rate_hz: float) -> list:
    """The real flights of ``folder`` at ``rate_hz``, with the hover-relative columns."""
    from hdi_detector.features.table import load_feature_csv
    from hdi_detector.learning.train import at_rate
    return [with_relative(t, rate_hz) for t in at_rate([load_feature_csv(p) for p in sorted(folder.glob('*.csv'))],
                                                       rate_hz)]


def evaluate_real(art, tables, n: int) -> list:
    """``evaluate_flight`` of the artifact's model on each table, as the detector runs (state reset after a
    gap > 0.1 s, n-step confirmation)."""
    from hdi_detector.learning.evaluation import evaluate_flight
    return [evaluate_flight(art.model, art.norm_mean, art.norm_std, art.feature_names, art.class_names, t,
                            art.feature_rate_hz, n, max_gap_s=0.1) for t in tables]


def print_real(evals) -> dict[str, float]:
    """Per-flight and pooled table of the real-flight evaluations; returns the pooled figures."""
    from hdi_detector.interactions import Interaction
    from hdi_detector.learning.evaluation import pooled
    print('| flight | minutes | per-step acc | twist vs not acc | twists | detected | false events | false / min |')
    print('|---|---|---|---|---|---|---|---|')
    tw_total = tw_hit = false_total = 0
    minutes_total = 0.0
    by_class: dict[str, int] = {}
    for e in evals:
        binary = float(np.mean((e.true == 2) == (e.pred == 2)))
        tw = [ev for ev in e.events.true_events if ev.interaction == 2]
        hit = sum(ev.detected for ev in tw)
        minutes = e.events.duration_s / 60.0
        nf = len(e.events.false_events)
        for _, c in e.events.false_events:
            by_class[Interaction(c).label] = by_class.get(Interaction(c).label, 0) + 1
        tw_total, tw_hit, false_total, minutes_total = tw_total + len(tw), tw_hit + hit, false_total + nf, minutes_total + minutes
        print(f'| {Path(e.source).name} | {minutes:.2f} | {e.accuracy:.4f} | {binary:.4f} | {len(tw)} | {hit} | {nf} | '
              f'{nf / minutes:.2f} |')
    acc, _, _, _ = pooled(evals)
    binary = float(np.mean(np.concatenate([(e.true == 2) == (e.pred == 2) for e in evals])))
    print(f'\n**Pooled: {acc:.4f} per step** (twist vs not {binary:.4f}); twists {tw_hit}/{tw_total}; '
          f'{false_total} false events in {minutes_total:.2f} min = {false_total / minutes_total:.2f} per minute '
          f'(by class: {", ".join(f"{k} {v}" for k, v in sorted(by_class.items())) or "none"}).')
    return {'accuracy': acc, 'twist_vs_not': binary, 'twists': tw_total, 'twists_detected': tw_hit,
            'false_events': false_total, 'minutes': minutes_total, 'false_per_min': false_total / minutes_total}


def main(argv: list[str] | None = None) -> int:
    """Command line."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--model', required=True)
    ap.add_argument('--real', type=Path, default=REAL)
    ap.add_argument('--sim-tables', type=Path, default=None)
    ap.add_argument('--confirmation-steps', type=int, default=0)
    args = ap.parse_args(argv)
    if not args.real.is_dir():
        print(f'bench_sim_to_real: {args.real} not found (the real flights live in ../shared)', file=sys.stderr)
        return 2
    import torch
    torch.set_num_threads(1)
    from hdi_detector.artifact.pt import load_artifact
    from hdi_detector.features.table import load_feature_csv
    from hdi_detector.learning.train import at_rate
    art = load_artifact(args.model)
    rate = art.feature_rate_hz
    n = args.confirmation_steps or art.meta.confirmation_steps
    real = real_tables(args.real, rate)
    evals = evaluate_real(art, real, n)
    print(f'# Sim-to-real: {art.model_id} ({art.feature_set}, n = {n}) on {len(real)} real flights\n')
    print_real(evals)
    if args.sim_tables:
        sim = [with_relative(load_feature_csv(p), rate) for p in sorted(args.sim_tables.rglob('*.csv'))[:60]]
        sim = at_rate(sim, rate)
        names = ('accel_norm_xy', 'tilt_norm', 'accel_tilt_angle_rad', 'yaw_rad', 'motor_cw', 'motor_ccw',
                 'yaw_rel_rad', 'motor_cw_rel', 'motor_ccw_rel')
        rs, ss = hover_stats(real, names, rate), hover_stats(sim, names, rate)
        bands = ', '.join(f'{lo:g}-{hi:g}' for lo, hi in BANDS_HZ)
        print(f'\n## Hover, real against simulated ({len(sim)} simulated flights)\n')
        print(f'| feature | real mean | sim mean | real std | sim std | real variance share ({bands} Hz) | sim |')
        print('|---|---|---|---|---|---|---|')
        for nme in names:
            if nme in rs and nme in ss:
                r, s = rs[nme], ss[nme]
                print(f'| {nme} | {r[0]:.4f} | {s[0]:.4f} | {r[1]:.4f} | {s[1]:.4f} | '
                      f'{" / ".join(f"{v:.2f}" for v in r[2])} | {" / ".join(f"{v:.2f}" for v in s[2])} |')
        ry, rm, rd, rc = twist_stats(real)
        sy, sm, sd, sc = twist_stats(sim)
        print('\n| twists | count | peak yaw error rad (median) | peak motor split (median) | duration s (median) |')
        print('|---|---|---|---|---|')
        print(f'| real | {rc} | {ry:.3f} | {rm:.3f} | {rd:.2f} |')
        print(f'| simulated | {sc} | {sy:.3f} | {sm:.3f} | {sd:.2f} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
