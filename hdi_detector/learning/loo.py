"""Leave-one-flight-out evaluation (the real-hardware figure on the five QDrone flights).

For each flight k: the other flights are the training data; the last ``val_fraction`` of each of them is
the inner validation set (so every kind of flight, with and without twists, is in both), a search of
``n_trials`` (possibly reduced) picks a network by validation accuracy and the confirmation n by
validation events; flight k, never seen, is then evaluated. Optionally the fold's model is an ensemble
of ``members`` seeds (probabilities averaged) and, with ``refit``, every member is retrained on the whole
training flights (tails included) for the epochs its early stopping chose on the tails. Everything is
chosen inside the fold: flight k is used only for the final evaluation.
"""
from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from hdi_detector.cli import progress_line
from hdi_detector.features.table import FeatureTable
from hdi_detector.learning.evaluation import FlightEval, choose_confirmation, evaluate_flight, pooled
from hdi_detector.learning.search import SearchSpace, best_config, run_search
from hdi_detector.learning.sources import split_tail
from hdi_detector.learning.train import (TrainConfig, TrainResult, calibrate_prior, fit_ensemble,
                                        refit as refit_result, shift_prior)


@dataclass
class FoldResult:
    """One held-out flight."""

    held_out: str
    config: TrainConfig
    confirmation_steps: int
    evaluation: FlightEval
    search_time_s: float
    val_accuracy: float


def confirmation_candidates(rate_hz: float) -> list[int]:
    """n from one step to 0.3 s of steps (the release budget leaves no room for more)."""
    top = max(1, int(round(0.3 * rate_hz)))
    return sorted({1, *range(max(1, top // 15), top + 1, max(1, top // 15))})


def choose_n(res: TrainResult, val: Sequence[FeatureTable], latency_budget_s: dict[str, float] | None = None) -> int:
    """The confirmation n of a trained network, chosen on the validation flights (see choose_confirmation)."""
    rate = res.config.rate_hz
    def at_n(n: int):
        evs = [evaluate_flight(res.model, res.norm_mean, res.norm_std, res.names, res.class_names, t, rate, n,
                               max_gap_s=res.config.max_gap_s) for t in val]
        return pooled(evs)[3]
    n, _ = choose_confirmation(at_n, confirmation_candidates(rate), latency_budget_s)
    return n


def fit_and_confirm(cfg: TrainConfig, train: Sequence[FeatureTable], val: Sequence[FeatureTable],
                    class_names: Sequence[str], latency_budget_s: dict[str, float] | None = None,
                    members: int = 1, refit_on: Sequence[FeatureTable] | None = None,
                    calibrate: bool = False) -> tuple[TrainResult, int]:
    """Train one network (or an ensemble of ``members`` seeds), optionally calibrate its class prior
    (``calibrate_prior``), and choose its confirmation n, all on the validation flights; with
    ``refit_on``, the returned model is then retrained on those flights (the chosen prior shift kept)."""
    res = fit_ensemble(cfg, train, val, class_names=class_names, members=members)  # members=1: fit's result
    if calibrate:
        res = calibrate_prior(res, val)
    n = choose_n(res, val, latency_budget_s)
    if refit_on is not None:
        gamma = res.prior_shift
        res = refit_result(res, refit_on)
        if gamma:
            res = shift_prior(res, gamma)
    return res, n


def validation_size(val: Sequence[FeatureTable], rate_hz: float) -> tuple[float, int]:
    """(minutes, labelled events) of a set of validation flights."""
    from hdi_detector.learning.metrics import true_events
    from hdi_detector.learning.train import at_rate
    tabs = at_rate(val, rate_hz)
    minutes = sum(t.duration_s for t in tabs) / 60.0
    return minutes, sum(len(true_events(t.t_s, t.labels)) for t in tabs)


def choose_n_by_lofo(cfg: TrainConfig, tables: Sequence[FeatureTable], class_names: Sequence[str],
                     latency_budget_s: dict[str, float] | None = None, val_fraction: float = 0.3,
                     log=print) -> tuple[int, dict[int, tuple[int, int]], float, int]:
    """n chosen on leave-one-flight-out predictions of ``cfg`` (one network per fold, early stopping on the
    tails of its training flights): every flight is predicted once by a network that never saw it, and
    the events of all of them decide n (``choose_confirmation``). Returns (n, scores, minutes, events)."""
    from hdi_detector.learning.metrics import event_metrics
    folds = leave_one_flight_out(tables, cfg, class_names, 0, None, None, val_fraction, log=log)
    evals = [f.evaluation for f in folds]

    def at_n(n: int):
        evs = [event_metrics(e.table.t_s, e.true, e.pred, n, e.class_names, cfg.rate_hz) for e in evals]
        out = evs[0]
        for e in evs[1:]:
            out = out.merge(e)
        return out
    n, scores = choose_confirmation(at_n, confirmation_candidates(cfg.rate_hz), latency_budget_s)
    minutes = sum(e.events.duration_s for e in evals) / 60.0
    return n, scores, minutes, sum(len(e.events.true_events) for e in evals)


def leave_one_flight_out(tables: Sequence[FeatureTable], base: TrainConfig, class_names: Sequence[str],
                         n_trials: int, space: SearchSpace | None, storage_dir: Path | None,
                         val_fraction: float = 0.3, log=print, members: int = 1,
                         refit: bool = False, calibrate: bool = False, show_progress: bool = False) -> list[FoldResult]:
    """Run the folds; ``n_trials`` 0 trains ``base`` as is (no search). ``show_progress`` logs each fold's
    start with the time left (estimated from the folds done) and shows the search's progress bar."""
    folds = []
    start = time.perf_counter()
    for k, held in enumerate(tables):
        t0 = time.perf_counter()
        if show_progress:
            log(progress_line('loo', k, len(tables), f'folds done; now holding out {Path(held.source).name}',
                              t0 - start))
        parts = [split_tail(t, val_fraction) for i, t in enumerate(tables) if i != k]
        train, val = [p[0] for p in parts], [p[1] for p in parts]
        cfg = base
        if n_trials > 0:
            assert storage_dir is not None
            storage_dir.mkdir(parents=True, exist_ok=True)
            study = run_search(train, val, base, storage=f'sqlite:///{(storage_dir / "loo.optuna.db").as_posix()}',
                               study_name=f'loo_fold{k}', n_trials=n_trials, space=space,
                               class_names=class_names, show_progress=show_progress)
            cfg = best_config(study)
        full = [t for i, t in enumerate(tables) if i != k]
        res, n = fit_and_confirm(cfg, train, val, class_names, members=members, refit_on=full if refit else None,
                                 calibrate=calibrate)
        ev = evaluate_flight(res.model, res.norm_mean, res.norm_std, res.names, res.class_names, held,
                             cfg.rate_hz, n, max_gap_s=cfg.max_gap_s)
        fold = FoldResult(Path(held.source).name, dataclasses.replace(cfg), n, ev, time.perf_counter() - t0,
                          res.val_accuracy)
        per = ev.events.per_class()
        log(f'fold {k} ({fold.held_out}): acc {ev.accuracy:.4f} | n={n} | '
            + ' '.join(f'{c}: {m["detected"]}/{m["events"]} false {m["false_events"]}' for c, m in per.items())
            + f' | {cfg.feature_set} L{cfg.layers} U{cfg.units} {cfg.optimizer} lr {cfg.lr:.2g} '
            + (f'prior shift {res.prior_shift:+.2f} ' if calibrate else '')
            + f'| {fold.search_time_s:.0f} s')
        folds.append(fold)
    return folds
