"""``train``: the paper's hyperparameter search over feature tables or bags, writing a model artifact.

Examples::

    train /work/shared/real_flights --out twist.pt                 # 55 trials, sqlite study next to twist.pt
    train bags/ --storage postgresql://host/db --study-name hdi    # join a study shared across machines
    train /work/shared/real_flights --loo --trials 8 --report loo/  # leave-one-flight-out figure
    train /work/shared/real_flights --loo --trials 0 --recipe real-twist --report loo/   # the tuned recipe
    train /work/shared/real_flights --paper-split --trials 0 --recipe real-twist         # the paper's split
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from hdi_detector import cli
from hdi_detector.features.table import DatasetError
from hdi_detector.learning.search import DEFAULT_TRIALS, LAYERS, OPTIMIZERS, PAPER_SETS, UNITS, SearchSpace
from hdi_detector.learning.train import TrainConfig


def build_parser() -> argparse.ArgumentParser:
    """Command-line options."""
    p = cli.ArgumentParser(prog='train', description=__doc__)
    p.add_argument('data', nargs='+', help='feature-table CSVs, bags, or folders of them (training flights)')
    p.add_argument('--val', nargs='*', default=None, help='validation flights (default: split off --val-fraction)')
    p.add_argument('--test', nargs='*', default=None, help='held-out test flights, evaluated at the end')
    p.add_argument('--val-fraction', type=float, default=0.2, help='share of flights split off for validation')
    p.add_argument('--test-fraction', type=float, default=0.0, help='share of flights split off as test flights')
    p.add_argument('--out', type=Path, default=Path('hdi_model.pt'), help='artifact to write (.pt; + .json)')
    p.add_argument('--trials', type=int, default=DEFAULT_TRIALS, help='networks in the search (paper: 55)')
    p.add_argument('--storage', default=None, help='optuna storage URL (default sqlite file next to --out)')
    p.add_argument('--study-name', default='hdi_lstm', help='optuna study name (workers of one study share it)')
    p.add_argument('--seed', type=int, default=0, help='seed of the splits, the search and the networks')
    p.add_argument('--rate-hz', type=float, default=100.0, help='feature rate (bags are extracted at it)')
    p.add_argument('--epochs', type=int, default=30, help='most epochs per network')
    p.add_argument('--patience', type=int, default=8, help='stop after this many epochs without a better validation')
    p.add_argument('--window-s', type=float, default=4.0, help='training window length [s]')
    p.add_argument('--stride-s', type=float, default=1.0, help='step between training windows [s]')
    p.add_argument('--batch-size', type=int, default=16, help='windows per gradient step')
    p.add_argument('--weight-power', type=float, default=0.5, help='class weights ~ (1/freq)^power')
    p.add_argument('--onset-s', type=float, default=0.0, help='early part of each event weighted more ...')
    p.add_argument('--onset-boost', type=float, default=0.0, help='... by (1 + this) in the loss')
    p.add_argument('--no-mirror', action='store_true', help='do not add yaw-mirrored copies of training flights')
    p.add_argument('--objective', choices=('accuracy', 'balanced_accuracy'), default=None,
                   help='validation figure that selects (default accuracy; the recipe: balanced_accuracy)')
    g = p.add_argument_group('regularisation, augmentation, label handling (defaults off; --recipe sets them)')
    g.add_argument('--recipe', choices=sorted(RECIPES), default=None,
                   help='preset of the options below (and of --lr/--optimizers/--units/--layers/--feature-sets '
                        'when those are not given); explicit options win')
    g.add_argument('--ensemble', type=int, default=None, help='networks per model (seeds), probabilities averaged')
    g.add_argument('--refit', action='store_true', default=None,
                   help='retrain the chosen network(s) on training + validation data for the chosen epochs')
    g.add_argument('--calibrate', action='store_true', default=None,
                   help='shift the class prior (head biases) to the best per-step accuracy on validation')
    g.add_argument('--noise-std', type=float, default=None, help='Gaussian noise on training windows (z units)')
    g.add_argument('--scale-jitter', type=float, default=None, help='per-window feature gain in [1-a, 1+a]')
    g.add_argument('--time-warp', type=float, default=None, help='training flights replayed at speed [1-a, 1+a]')
    g.add_argument('--ignore-onset-s', type=float, default=None, help='first seconds of each event out of the loss')
    g.add_argument('--ignore-offset-s', type=float, default=None, help='first seconds after each event out of the loss')
    g.add_argument('--weight-decay', type=float, default=None, help='L2 weight decay of the optimiser')
    g.add_argument('--dropout', type=float, default=None, help='between stacked LSTM layers')
    g.add_argument('--warmup-s', type=float, default=None,
                   help='leading seconds of each training window out of the loss (default 0.3; the recipe: 0, '
                        'so the network also learns to answer from a zero state, as the detector starts)')
    g.add_argument('--max-gap-s', type=float, default=None,
                   help='cut flights at gaps longer than this (the detector resets its state there; its default '
                        'is 0.1 s): no training window spans one, evaluation restarts after one (default 0: off)')
    p.add_argument('--paper-split', action='store_true',
                   help="the paper's protocol instead: windows of all flights shuffled, 50/25/25 %% train/val/test")
    p.add_argument('--paper-window-s', type=float, default=0.25, help="its window (the authors': 0.25 s)")
    p.add_argument('--feature-sets', default=None, help='comma list (add six_ez for bags); default: '
                   + ','.join(PAPER_SETS))
    p.add_argument('--layers', default=None, help='comma list; default: ' + ','.join(map(str, LAYERS)))
    p.add_argument('--units', default=None, help='comma list; default: ' + ','.join(map(str, UNITS)))
    p.add_argument('--optimizers', default=None, help='comma list; default: ' + ','.join(OPTIMIZERS))
    p.add_argument('--lr', default=None, help='log-uniform range "lo,hi" or one value (default 3e-4,3e-3)')
    p.add_argument('--confirmation-steps', type=int, default=0, help='n (0: choose it, see --choose-n)')
    p.add_argument('--choose-n', choices=('auto', 'val', 'loo'), default='auto',
                   help='how n is chosen: on the validation flights (val), on leave-one-flight-out predictions '
                        'over training + validation flights of the chosen network (loo), or auto: val when the '
                        'validation flights hold at least 3 min and 10 events, else loo (8 flights at most; '
                        'val with a warning beyond)')
    p.add_argument('--pull-latency-budget-s', type=float, default=0.3,
                   help='choosing n, a pull confirmed later than this after onset counts as missed')
    p.add_argument('--classes', default='', help='comma list of class names (default: those labelled)')
    p.add_argument('--normalisation-g', type=float, default=1.0, help='G applied to z_error_m of bags')
    p.add_argument('--platform', default='', help='platform name the data were flown on (stored)')
    p.add_argument('--platform-params', default='{}', help='JSON {name: value} of its identification (for G)')
    p.add_argument('--model-id', default='', help="id stored in the artifact (default: '<study>-trial<n>')")
    p.add_argument('--version', default='0.1.0', help='model version stored in the artifact')
    p.add_argument('--loo', action='store_true', help='leave-one-flight-out over the data instead')
    p.add_argument('--report', type=Path, default=None, help='folder for a Markdown + PNG report (default: none; --loo: <out>.loo)')
    p.add_argument('--timeout-s', type=float, default=None, help='stop starting trials after this long (default: no limit)')
    p.add_argument('--threads', type=int, default=1, help='torch threads (the machine is shared)')
    p.add_argument('--quiet', action='store_true', help='no progress output')
    p.add_argument('--verbose', action='store_true', help='log every epoch')
    for action in p._actions:   # the recipe-resolved options: say the default resolve() applies
        if action.default is None and action.dest in DEFAULTS and 'default' not in (action.help or ''):
            action.help = f'{action.help} (default: {DEFAULTS[action.dest]}, or --recipe\'s)'
    return p


DEFAULTS = {'feature_sets': ','.join(PAPER_SETS), 'layers': ','.join(map(str, LAYERS)),
            'units': ','.join(map(str, UNITS)), 'optimizers': ','.join(OPTIMIZERS), 'lr': '3e-4,3e-3',
            'ensemble': 1, 'refit': False, 'calibrate': False,
            # the training options' defaults are TrainConfig's own, not a second copy of them
            **{k: getattr(TrainConfig, k) for k in ('objective', 'noise_std', 'scale_jitter', 'time_warp',
                                                    'ignore_onset_s', 'ignore_offset_s', 'weight_decay', 'dropout',
                                                    'max_gap_s', 'warmup_s')}}
RECIPES: dict[str, dict] = {
    # Chosen by leave-one-flight-out on the five real QDrone twist flights with every choice made inside
    # the folds (see README, "Real QDrone flights"); the first value of each list is the network trained
    # when --trials 0.
    'real-twist': {'feature_sets': 'six', 'layers': '1', 'units': '100', 'optimizers': 'adam', 'lr': '2e-3',
                   'objective': 'balanced_accuracy', 'max_gap_s': 0.1, 'warmup_s': 0.0, 'noise_std': 0.1,
                   'scale_jitter': 0.2, 'time_warp': 0.15, 'ensemble': 3, 'calibrate': True},
}


def resolve(args) -> argparse.Namespace:
    """Fill the options left unset from ``--recipe`` (if any), then from DEFAULTS."""
    recipe = RECIPES.get(args.recipe or '', {})
    for key, value in DEFAULTS.items():
        if getattr(args, key) is None:
            setattr(args, key, recipe.get(key, value))
    return args


def _space(args) -> SearchSpace:
    lr = [float(v) for v in args.lr.split(',')]
    return SearchSpace(layers=[int(v) for v in args.layers.split(',')], units=[int(v) for v in args.units.split(',')],
                       optimizers=args.optimizers.split(','), feature_sets=args.feature_sets.split(','),
                       lr_range=(lr[0], lr[-1]))


def _base(args) -> TrainConfig:
    sets = args.feature_sets.split(',')
    return TrainConfig(feature_set=sets[-1], rate_hz=args.rate_hz, epochs=args.epochs, patience=args.patience,
                       window_s=args.window_s, stride_s=args.stride_s, batch_size=args.batch_size,
                       weight_power=args.weight_power, mirror=not args.no_mirror, onset_s=args.onset_s,
                       onset_boost=args.onset_boost, objective=args.objective, seed=args.seed,
                       lr=float(args.lr.split(',')[0]), layers=int(args.layers.split(',')[0]),
                       units=int(args.units.split(',')[0]), optimizer=args.optimizers.split(',')[0],
                       dropout=args.dropout, weight_decay=args.weight_decay, noise_std=args.noise_std,
                       scale_jitter=args.scale_jitter, time_warp=args.time_warp,
                       ignore_onset_s=args.ignore_onset_s, ignore_offset_s=args.ignore_offset_s,
                       max_gap_s=args.max_gap_s, warmup_s=args.warmup_s)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``train`` console script."""
    parser = build_parser()
    args = resolve(parser.parse_args(argv))
    # answered before importing torch (seconds): paths that do not exist, parameters that do not parse
    if missing := cli.missing_path([*args.data, *(args.val or []), *(args.test or [])]):
        return cli.report(parser.prog, missing)
    try:
        json.loads(args.platform_params)
    except json.JSONDecodeError as exc:
        return cli.report(parser.prog, f'--platform-params is not JSON: {exc}')
    import torch
    torch.set_num_threads(max(1, args.threads))
    from hdi_detector.artifact.pt import load_artifact, save_artifact
    from hdi_detector.learning.train import TrainResult
    from hdi_detector.learning.evaluation import metrics_markdown, write_report
    from hdi_detector.learning.loo import choose_n, fit_and_confirm, leave_one_flight_out
    from hdi_detector.learning.search import best_config, default_storage, run_search
    from hdi_detector.learning.sources import load_tables, missing_features, split_flights

    log = (lambda *a: None) if args.quiet else (lambda *a: print(*a, file=sys.stderr, flush=True))
    try:
        tables = load_tables(args.data, args.rate_hz, normalisation_g=args.normalisation_g)
        val = load_tables(args.val, args.rate_hz, normalisation_g=args.normalisation_g) if args.val else None
        test = load_tables(args.test, args.rate_hz, normalisation_g=args.normalisation_g) if args.test else []
    except DatasetError as exc:
        return cli.report(parser.prog, exc)
    classes = tuple(args.classes.split(',')) if args.classes else \
        tuple(c for c in ('none', 'pull', 'twist', 'push', 'wind') if any(c in t.class_names for t in tables))
    base, space = _base(args), _space(args)
    if problem := missing_features([*tables, *(val or []), *test], [base.feature_set, *space.feature_sets]):
        return cli.report(parser.prog, problem)
    log(f'train: {len(tables)} flights, classes {classes}, rate {args.rate_hz:g} Hz')
    t0 = time.perf_counter()

    if args.paper_split:
        from hdi_detector.learning.paper_protocol import run_paper_protocol
        if args.trials:
            log('train: --paper-split trains the base network (first value of each option); --trials ignored')
        pr = run_paper_protocol(tables, base, classes, window_s=args.paper_window_s, seed=args.seed,
                                members=args.ensemble)
        print(f"Paper protocol (the authors' split: {args.paper_window_s:g} s windows of all {len(tables)} flights "
              f'shuffled, {pr.windows[0]}/{pr.windows[1]}/{pr.windows[2]} train/val/test windows, seed '
              f'{args.seed}): per-step test accuracy {pr.accuracy:.4f} (balanced {pr.balanced_accuracy:.4f}; '
              f'{100 * pr.twist_share:.1f} % of test steps are interactions); confusion (rows true) '
              f'{pr.confusion.tolist()}; {time.perf_counter() - t0:.0f} s')
        return 0

    if args.loo:
        out_dir = args.report or args.out.with_suffix('.loo')
        folds = leave_one_flight_out(tables, base, classes, args.trials, space, out_dir, log=log,
                                     members=args.ensemble, refit=args.refit, calibrate=args.calibrate,
                                     show_progress=not args.quiet)
        evals = [f.evaluation for f in folds]
        recipe = (f'; recipe {args.recipe}' if args.recipe else '') + \
            (f'; ensemble of {args.ensemble} seeds' if args.ensemble > 1 else '') + \
            ('; refit on whole training flights' if args.refit else '') + \
            ('; class prior calibrated on validation' if args.calibrate else '')
        pre = (f'Leave-one-flight-out over {len(tables)} flights; search of {args.trials} trials per fold '
               f'(space: layers {space.layers}, units {space.units}, optimisers {list(space.optimizers)}, feature '
               f'sets {list(space.feature_sets)}), inner validation = last 30% of each training flight{recipe}; '
               f'total {time.perf_counter() - t0:.0f} s.\n\n| held out | chosen network | n |\n|---|---|---|\n' +
               '\n'.join(f'| {f.held_out} | {f.config.feature_set} L{f.config.layers} U{f.config.units} '
                         f'{f.config.optimizer} lr {f.config.lr:.2g} | {f.confirmation_steps} |' for f in folds))
        path = write_report(evals, out_dir, 'Leave-one-flight-out', preamble=pre)
        print(metrics_markdown(evals, 'Leave-one-flight-out'))
        log(f'report: {path}')
        return 0

    if val is None:
        rng = np.random.default_rng(args.seed)
        if args.test_fraction > 0 and not test:
            tables, val, test = split_flights(tables, [1 - args.val_fraction - args.test_fraction,
                                                       args.val_fraction, args.test_fraction], rng)
        else:
            tables, val = split_flights(tables, [1 - args.val_fraction, args.val_fraction], rng)
    log(f'train: {len(tables)} training, {len(val)} validation, {len(test)} test flights')
    budget = {'pull': args.pull_latency_budget_s} if 'pull' in classes else None
    if args.trials <= 0:  # the recipe's (or the options') network as it is, no search
        cfg = base
        res, n = fit_and_confirm(cfg, tables, val, classes, budget, members=args.ensemble,
                                 refit_on=[*tables, *val] if args.refit else None, calibrate=args.calibrate)
        n, n_basis = _final_n(args, res, cfg, tables, val, classes, budget, n, log)
        training = {'study': None, 'best_trial': None, 'trials': 0, 'train_flights': [t.source for t in tables],
                    'val_flights': [t.source for t in val], 'test_flights': [t.source for t in test],
                    'search_time_s': time.perf_counter() - t0, 'confirmation_n_basis': n_basis}
        return _write(args, res, cfg, n, args.model_id or f'{args.recipe or "base"}-trials0', training, test, log)
    storage = args.storage or default_storage(args.out)
    trial_dir = args.out.with_suffix('.trials')
    trial_dir.mkdir(parents=True, exist_ok=True)

    def save_trial(res, path):
        save_artifact(path, res.model, res.meta(f'trial-{path.stem}', args.version), write_json=False)

    study = run_search(tables, val, base, storage=storage, study_name=args.study_name, n_trials=args.trials,
                       space=space, class_names=classes, trial_dir=trial_dir, save_trial=save_trial,
                       show_progress=not args.quiet, timeout_s=args.timeout_s, verbose=args.verbose)
    cfg = best_config(study)
    log(f'train: best trial {study.best_trial.number} value {study.best_value:.4f}: {cfg}')
    best_path = trial_dir / f'trial_{study.best_trial.number}.pt'
    if args.ensemble > 1 or args.refit or args.calibrate:  # more seeds / prior calibration / refit on train + val
        res, n = fit_and_confirm(cfg, tables, val, classes, budget, members=args.ensemble,
                                 refit_on=[*tables, *val] if args.refit else None, calibrate=args.calibrate)
    elif best_path.is_file():  # this worker (or a shared folder) kept the best trial's network
        art = load_artifact(best_path)
        ua = study.best_trial.user_attrs
        res = TrainResult(model=art.model, config=cfg, class_names=art.class_names, names=art.feature_names,
                          norm_mean=art.norm_mean, norm_std=art.norm_std, best_epoch=int(ua.get('best_epoch', -1)),
                          val_accuracy=float(ua.get('val_accuracy', float('nan'))),
                          val_balanced_accuracy=float(ua.get('val_balanced_accuracy', float('nan'))),
                          train_time_s=float(ua.get('train_time_s', 0.0)))
        n = choose_n(res, val, budget)
    else:  # trained by another machine: retrain it here (seeded, so the same network up to float order)
        res, n = fit_and_confirm(cfg, tables, val, classes, budget)
    n, n_basis = _final_n(args, res, cfg, tables, val, classes, budget, n, log)
    model_id = args.model_id or f'{args.study_name}-trial{study.best_trial.number}'
    training = {'study': args.study_name, 'best_trial': study.best_trial.number, 'trials': len(study.trials),
                'train_flights': [t.source for t in tables], 'val_flights': [t.source for t in val],
                'test_flights': [t.source for t in test], 'search_time_s': time.perf_counter() - t0,
                'confirmation_n_basis': n_basis}
    return _write(args, res, cfg, n, model_id, training, test, log)


def _final_n(args, res, cfg, tables, val, classes, budget, n_val: int, log) -> tuple[int, str]:
    """(n, how it was chosen): --confirmation-steps, else validation or leave-one-flight-out (--choose-n)."""
    from hdi_detector.learning.loo import choose_n_by_lofo, validation_size
    if args.confirmation_steps > 0:
        return args.confirmation_steps, f'given (--confirmation-steps {args.confirmation_steps})'
    minutes, events = validation_size(val, cfg.rate_hz)
    mode = args.choose_n
    small = minutes < 3.0 or events < 10
    flights = len(tables) + len(val)
    if mode == 'auto':
        mode = 'loo' if small and flights <= 8 else 'val'
    if mode == 'val':
        basis = f'validation: {len(val)} flights, {minutes:.1f} min, {events} events'
        if small:
            basis += ' (small: --choose-n loo chooses it on leave-one-flight-out predictions instead)'
            log(f'train: n = {n_val} chosen on little validation data ({basis})')
        return n_val, basis
    n, scores, minutes_l, events_l = choose_n_by_lofo(cfg, [*tables, *val], classes, budget, log=log)
    return n, (f'leave-one-flight-out over the {flights} training + validation flights ({minutes_l:.1f} min, '
               f'{events_l} events; (missed, false) per n: {scores})')


def _write(args, res, cfg, n: int, model_id: str, training: dict, test, log) -> int:
    """Save the artifact (+ .json) and evaluate the test flights."""
    from hdi_detector.artifact.pt import save_artifact
    from hdi_detector.learning.evaluation import evaluate_flight, metrics_markdown, write_report
    platform_params = json.loads(args.platform_params)
    if args.platform and not platform_params:
        try:  # a simulated platform: its analytic z-channel identification (P_T of eq 23)
            from hdi_detector.learning.sim_data import platform_params as sim_platform_params
            platform_params = sim_platform_params(args.platform)
        except Exception as exc:  # noqa: BLE001 - an unknown platform: stored without parameters, said so
            log(f'train: no parameters for platform {args.platform!r} ({exc}); pass --platform-params')
    meta = res.meta(model_id, args.version, n, args.platform, platform_params, training)
    save_artifact(args.out, res.model, meta)
    log(f'train: wrote {args.out} (n = {n}; {training.get("confirmation_n_basis", "")})')
    if test:
        evals = [evaluate_flight(res.model, res.norm_mean, res.norm_std, res.names, res.class_names, t,
                                 cfg.rate_hz, n, max_gap_s=cfg.max_gap_s) for t in test]
        print(metrics_markdown(evals, f'Test flights ({model_id})'))
        if args.report:
            write_report(evals, args.report, f'Test flights ({model_id})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
