"""Benchmark: the shipped default model on the five real QDrone flights (issue 15 item 7).

    python test/bench/bench_default_real.py [--model hdi_detector/models/default.pt] [--sibling SIBLING.pt]
        [--sim-val CSV_DIR]

The real flights (../shared/real_flights, twists only) carry the paper's six features and nothing else:
no position (so no ``z_error_m``), no vertical acceleration (so no ``accel_z_mps2`` or
``pull_accel_mps2``). Two honest ways to put the default on them, both printed:

1. **The shipped weights, missing inputs at their hover value.** The hover-relative columns are computed
   from the flights by the extractor's code (``trim.relative_columns``); each feature the flights cannot
   give is held at what it reads in an undisturbed hover: ``z_error_m`` 0 (the height hold at its
   setpoint), ``pull_accel_mps2`` and ``accel_z_mps2`` 0 (no external vertical force, no vertical
   acceleration). That is an assumption about the real vehicle, true on average in hover and not checked
   during a twist; ``--sim-val`` measures what it costs where the truth is known: the same model on
   simulated validation flights, with the real features and with the same inputs held.
2. **A sibling** (``--sibling``): the default's recipe (architecture, optimiser, epochs, loss weights,
   the way n is chosen) trained on the same kind of simulated flights with only the features the real
   flights have (the default's feature set minus the missing ones). It needs no assumption, but it is not
   the shipped network. ``test/bench/train_sibling.py MODEL`` prints the command that trains it.

Reported for each: per-step accuracy (over the model's classes; the real labels are none / twist), twist
against not-twist, twists detected, false events per minute (any confirmation outside a labelled twist or
of the wrong class) with their classes. Confirmation as ``evaluate --max-gap-s 0.1`` (the artifact's n,
state reset after gaps; the gripper's release rule, which only withholds pulls, is not applied).
Targets (issue 15): at least 96 % per step, 0 false events, all twists.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_sim_to_real import REAL, evaluate_real, print_real, real_tables

REPO = Path(__file__).resolve().parents[2]
HOVER_VALUE = {'z_error_m': 0.0, 'pull_accel_mps2': 0.0, 'accel_z_mps2': 0.0}
"""What each feature the real flights lack reads in an undisturbed hover (the value it is held at)."""


def with_held(table, names, held: dict[str, float]):
    """``table`` with each of ``names`` it lacks added as a constant column (``held``'s value); KeyError
    for a missing feature without a hover value (no honest constant for it)."""
    from hdi_detector.features.table import FeatureTable
    missing = [n for n in names if n not in table.names]
    if not missing:
        return table
    extra = np.column_stack([np.full(len(table), held[n]) for n in missing])
    return FeatureTable(table.t_s, table.names + tuple(missing), np.hstack([table.values, extra]), table.labels,
                        table.class_names, table.source, dict(table.info))


def missing_features(art, tables) -> list[str]:
    """The artifact's features that the real tables do not carry."""
    have = set(tables[0].names)
    return [n for n in art.feature_names if n not in have]


def sim_cost(art, sim_dir: Path, missing: list[str], n: int) -> None:
    """The model on simulated validation flights: with its real inputs, and with ``missing`` held."""
    from hdi_detector.features.table import load_feature_csv
    from hdi_detector.learning.evaluation import pooled
    tables = [load_feature_csv(p) for p in sorted(sim_dir.glob('*.csv'))]
    if not tables:
        print(f'(no simulated tables in {sim_dir})')
        return
    print(f'\nWhat holding {", ".join(missing)} costs on {len(tables)} simulated validation flights ({sim_dir}):\n')
    print('| inputs | per-step acc | twists | pulls | false events / min |\n|---|---|---|---|---|')
    for label, held in (('as simulated', None), ('held at hover value', missing)):
        if held:
            tables_h = []
            for t in tables:
                keep = [i for i, nme in enumerate(t.names) if nme not in held]
                base = type(t)(t.t_s, tuple(t.names[i] for i in keep), t.values[:, keep], t.labels, t.class_names,
                               t.source, dict(t.info))
                tables_h.append(with_held(base, art.feature_names, HOVER_VALUE))
        else:
            tables_h = tables
        evals = evaluate_real(art, tables_h, n)
        acc, _, _, ev = pooled(evals)
        pc = ev.per_class()
        cells = [f'{int(pc[c]["detected"])}/{int(pc[c]["events"])}' if c in pc else '-' for c in ('twist', 'pull')]
        print(f'| {label} | {acc:.4f} | {cells[0]} | {cells[1]} | {len(ev.false_events) / (ev.duration_s / 60):.2f} |')


def report(path: Path, real_dir: Path, sim_val: Path | None, what: str) -> dict[str, float]:
    """Evaluate one artifact on the real flights (missing features held) and print the tables."""
    from hdi_detector.artifact.pt import load_artifact
    art = load_artifact(path)
    n = art.meta.confirmation_steps
    real = real_tables(real_dir, art.feature_rate_hz)
    missing = missing_features(art, real)
    print(f'\n## {what}: {art.model_id} ({path}; {art.feature_set}: {", ".join(art.feature_names)}; n = {n})\n')
    if missing:
        print('Not in the real flights, held at the hover value: '
              + ', '.join(f'{m} = {HOVER_VALUE[m]:g}' for m in missing) + '\n')
    else:
        print('Every feature it needs is in (or computed from) the real flights.\n')
    out = print_real(evaluate_real(art, [with_held(t, art.feature_names, HOVER_VALUE) for t in real], n))
    if missing and sim_val is not None:
        sim_cost(art, sim_val, missing, n)
    return out


def main(argv: list[str] | None = None) -> int:
    """Command line."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--model', type=Path, default=REPO / 'hdi_detector' / 'models' / 'default.pt')
    ap.add_argument('--sibling', type=Path, default=None, help='the same recipe on the real flights\' features')
    ap.add_argument('--real', type=Path, default=REAL)
    ap.add_argument('--sim-val', type=Path, default=None, help='simulated validation tables (feature set all)')
    args = ap.parse_args(argv)
    if not args.real.is_dir():
        print(f'bench_default_real: {args.real} not found (the real flights live in ../shared)', file=sys.stderr)
        return 2
    import torch
    torch.set_num_threads(1)
    print('# The default model on the five real QDrone flights')
    report(args.model, args.real, args.sim_val, 'Shipped weights')
    if args.sibling is not None:
        report(args.sibling, args.real, None, 'Sibling (same recipe, the real flights\' features)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
