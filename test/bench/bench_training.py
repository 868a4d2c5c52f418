"""Training cost on this machine: one network of Table 1 sizes, and a whole search (real QDrone flights).

Usage (venv python; nice it, the machine is shared)::

    nice -n 19 .venv/bin/python test/bench/bench_training.py                 # one network per size
    nice -n 19 .venv/bin/python test/bench/bench_training.py --search 55     # + a full 55-trial search
    .venv/bin/python test/bench/bench_training.py --study sqlite:///twist.optuna.db   # figures of a study run

Prints, per LSTM size, seconds per epoch and per network (--epochs epochs, early stopping off) on the
five real flights (4 train + mirrored copies, 1 validation) at --rate-hz, one torch thread, plus the
ratio to the smallest network; with --search N the wall time of an N-trial optuna search (Table 1
space) and its extrapolation to 55 trials. With --study URL (e.g. the sqlite file ``train`` wrote next to its
``--out``) it trains nothing and prints that study's trials: count, wall time from the first start to the
last end, time per trial by network size (complete and pruned), and the best trial.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from hdi_detector.features.table import load_feature_csv
from hdi_detector.learning.search import SearchSpace, finished_trials, run_search
from hdi_detector.learning.train import TrainConfig, fit

REAL = Path(__file__).resolve().parents[3] / 'shared' / 'real_flights'


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument('--rate-hz', type=float, default=100.0)
    ap.add_argument('--epochs', type=int, default=5)
    ap.add_argument('--sizes', default='1x100,2x200,3x250')
    ap.add_argument('--search', type=int, default=0, help='also run a search of this many trials')
    ap.add_argument('--search-epochs', type=int, default=30)
    ap.add_argument('--study', default='', help='optuna storage URL of a finished (or running) search to report')
    ap.add_argument('--study-name', default='hdi_lstm')
    args = ap.parse_args()
    if args.study:
        return report_study(args.study, args.study_name)
    torch.set_num_threads(1)
    tables = [load_feature_csv(REAL / f'qdrone_twist_flight{i}.csv') for i in range(1, 6)]
    train, val = tables[:4], tables[4:]
    print(f'machine: {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}; torch threads 1; '
          f'{args.rate_hz:g} Hz; {sum(t.duration_s for t in train):.0f} s of training flights (+ mirrored)')
    base_s = None
    for size in args.sizes.split(','):
        layers, units = map(int, size.split('x'))
        cfg = TrainConfig(feature_set='six', layers=layers, units=units, optimizer='adam', lr=2e-3,
                          rate_hz=args.rate_hz, epochs=args.epochs, patience=args.epochs)
        t0 = time.perf_counter()
        res = fit(cfg, train, val, class_names=('none', 'twist'))
        wall = time.perf_counter() - t0
        per_epoch = wall / len(res.history)
        base_s = base_s or per_epoch
        print(f'LSTM {layers}x{units}: {per_epoch:6.2f} s/epoch, {wall:7.1f} s for {len(res.history)} epochs '
              f'(x{per_epoch / base_s:.1f} vs the smallest); a 30-epoch network ~ {30 * per_epoch:.0f} s')
    if args.search:
        with tempfile.TemporaryDirectory() as tmp:
            base = TrainConfig(rate_hz=args.rate_hz, epochs=args.search_epochs)
            t0 = time.perf_counter()
            study = run_search(train, val, base, storage=f'sqlite:///{tmp}/bench.db', study_name='bench',
                               n_trials=args.search, space=SearchSpace(), class_names=('none', 'twist'),
                               show_progress=True)
            wall = time.perf_counter() - t0
        n = finished_trials(study)
        print(f'search: {n} trials in {wall:.0f} s ({wall / n:.1f} s per trial, pruned ones included); '
              f'55 trials ~ {55 * wall / n / 60:.1f} min; best validation accuracy {study.best_value:.4f}')
    return 0


def report_study(storage: str, name: str) -> int:
    """Print the timing figures of a search held in ``storage``."""
    import optuna
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.load_study(study_name=name, storage=storage)
    done = [t for t in study.trials if t.datetime_complete is not None and t.state.name in ('COMPLETE', 'PRUNED')]
    if not done:
        print(f'{name}: no finished trials')
        return 1
    start = min(t.datetime_start for t in study.trials if t.datetime_start is not None)
    end = max(t.datetime_complete for t in done)
    wall = (end - start).total_seconds()
    running = sum(t.state.name == 'RUNNING' for t in study.trials)
    print(f'study {name}: {len(done)} finished trials ({sum(t.state.name == "PRUNED" for t in done)} pruned), '
          f'{running} running; wall {wall:.0f} s ({wall / 3600:.2f} h) from first start to last end, '
          f'{wall / len(done):.0f} s per finished trial')
    by_size: dict[str, list[float]] = {}
    for t in done:
        by_size.setdefault(f'{t.params["layers"]}x{t.params["units"]}', []).append(
            (t.datetime_complete - t.datetime_start).total_seconds())
    for size in sorted(by_size, key=lambda s: tuple(map(int, s.split('x')))):
        v = by_size[size]
        print(f'  LSTM {size}: {len(v)} trials, median {sorted(v)[len(v) // 2]:.0f} s, max {max(v):.0f} s')
    best = study.best_trial
    print(f'best trial {best.number}: validation accuracy {best.value:.4f}, {best.params}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
