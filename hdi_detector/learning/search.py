"""The paper's hyperparameter search (Table 1) with optuna: shared, resumable studies, seeded trials.

Search space (Table 1): LSTM layers {1, 2, 3}, units per layer {100, 200, 250}, ReLU dense head,
optimiser {rmsprop, adam}, features {2, 3, 4, 6} (named sets; the multi-class simulated data adds
``six_ez``). The learning rate is searched too (log-uniform), the one axis the paper leaves implicit.
Trials are chosen by validation accuracy (``TrainConfig.objective``). The study lives in an optuna
storage (sqlite file by default), so several processes or machines can share it and an interrupted search
resumes where it stopped: ``run_search`` only runs the trials still missing to reach ``n_trials``.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import socket
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import optuna

from hdi_detector.features.definitions import FEATURE_SETS
from hdi_detector.features.table import FeatureTable
from hdi_detector.learning.train import TrainConfig, TrainResult, fit

LAYERS = (1, 2, 3)
UNITS = (100, 200, 250)
OPTIMIZERS = ('rmsprop', 'adam')
PAPER_SETS = ('two', 'three', 'four', 'six')
LR_RANGE = (3e-4, 3e-3)
DEFAULT_TRIALS = 55


@dataclass
class SearchSpace:
    """Table 1 (optionally reduced: fewer choices per axis for cheap searches such as LOO folds)."""

    layers: Sequence[int] = LAYERS
    units: Sequence[int] = UNITS
    optimizers: Sequence[str] = OPTIMIZERS
    feature_sets: Sequence[str] = PAPER_SETS
    lr_range: tuple[float, float] = LR_RANGE

    def sample(self, trial: optuna.Trial, base: TrainConfig) -> TrainConfig:
        """A TrainConfig for this trial (``base`` supplies the non-searched settings)."""
        return dataclasses.replace(
            base,
            layers=trial.suggest_categorical('layers', list(self.layers)),
            units=trial.suggest_categorical('units', list(self.units)),
            optimizer=trial.suggest_categorical('optimizer', list(self.optimizers)),
            feature_set=trial.suggest_categorical('feature_set', list(self.feature_sets)),
            lr=trial.suggest_float('lr', *self.lr_range, log=True) if self.lr_range[0] < self.lr_range[1]
            else self.lr_range[0],
            seed=base.seed + trial.number,
        )


def usable_feature_sets(tables: Sequence[FeatureTable], wanted: Sequence[str]) -> list[str]:
    """The sets of ``wanted`` whose features every table has (e.g. no ``six_ez`` on the real flights)."""
    return [s for s in wanted if all(all(n in t.names for n in FEATURE_SETS[s]) for t in tables)]


def default_storage(out_path: Path) -> str:
    """sqlite file next to the output artifact."""
    return f'sqlite:///{out_path.with_suffix("").as_posix()}.optuna.db'


def open_study(storage: str, study_name: str, seed: int, attempts: int = 8) -> optuna.Study:
    """Create or resume a maximising study (TPE sampler seeded, median pruner).

    Workers starting at the same moment race to create the storage's tables and the study; the loser
    gets a database integrity error, so creation is retried (then it simply loads what the winner made).
    """
    for attempt in range(attempts):
        try:
            return optuna.create_study(
                study_name=study_name, storage=storage, load_if_exists=True, direction='maximize',
                sampler=optuna.samplers.TPESampler(seed=seed, n_startup_trials=10),
                pruner=optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=4))
        except Exception:  # sqlalchemy IntegrityError/OperationalError, optuna DuplicatedStudyError
            if attempt == attempts - 1:
                raise
            time.sleep(0.2 + 0.3 * attempt)
    raise AssertionError('unreachable')


def finished_trials(study: optuna.Study) -> int:
    """Trials that count towards the total (complete or pruned)."""
    states = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    return len(study.get_trials(deepcopy=False, states=states))


def run_search(train: Sequence[FeatureTable], val: Sequence[FeatureTable], base: TrainConfig, *,
               storage: str, study_name: str, n_trials: int = DEFAULT_TRIALS, space: SearchSpace | None = None,
               class_names: Sequence[str] | None = None, trial_dir: Path | None = None,
               save_trial: Callable[[TrainResult, Path], None] | None = None,
               show_progress: bool = True, timeout_s: float | None = None, verbose: bool = False) -> optuna.Study:
    """Run (or resume, or join) the study until it holds ``n_trials`` finished trials.

    Each trial trains one network with ``fit``; ``save_trial(result, path)`` (if given) keeps its model as
    ``trial_dir/trial_<number>.pt`` so the best one need not be retrained.
    """
    space = space or SearchSpace()
    space = dataclasses.replace(space, feature_sets=usable_feature_sets([*train, *val], space.feature_sets))
    if not space.feature_sets:
        raise ValueError('no feature set of the search space is available in every table')
    study = open_study(storage, study_name, base.seed)
    study.set_user_attr('base_config', json.dumps(dataclasses.asdict(base)))

    def objective(trial: optuna.Trial) -> float:
        cfg = space.sample(trial, base)
        trial.set_user_attr('worker', f'{socket.gethostname()}:{os.getpid()}')

        def on_epoch(epoch: int, value: float) -> None:
            trial.report(value, epoch)
            if trial.should_prune():
                raise optuna.TrialPruned()

        res = fit(cfg, train, val, class_names=class_names, on_epoch=on_epoch, verbose=verbose)
        trial.set_user_attr('val_accuracy', res.val_accuracy)
        trial.set_user_attr('val_balanced_accuracy', res.val_balanced_accuracy)
        trial.set_user_attr('best_epoch', res.best_epoch)
        trial.set_user_attr('train_time_s', res.train_time_s)
        trial.set_user_attr('config', json.dumps(dataclasses.asdict(cfg)))
        if save_trial is not None and trial_dir is not None:
            save_trial(res, trial_dir / f'trial_{trial.number}.pt')
        value = res.objective_value
        return value if math.isfinite(value) else 0.0

    _optimize(study, objective, n_trials, show_progress, timeout_s)
    return study


_COUNTED = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED, optuna.trial.TrialState.RUNNING)


def _optimize(study: optuna.Study, objective, n_trials: int, show_progress: bool, timeout_s: float | None) -> None:
    """Ask/tell loop that stops the whole study at exactly ``n_trials`` counted trials, however many workers.

    A worker asks for a trial, then checks its place: if trials numbered before it (complete, pruned or
    running in other workers) already make ``n_trials``, it marks its own as failed (surplus) and stops.
    Ctrl-C marks the running trial failed, so a resumed search repeats it.
    """
    from tqdm import tqdm

    t0 = time.monotonic()
    bar = tqdm(total=n_trials, initial=finished_trials(study), desc='search', unit='trial',
               disable=not show_progress, dynamic_ncols=True)
    try:
        # Counting running trials too (other workers', and this worker's last one, which optuna's storage cache
        # may still show as running) stops asking once the study is full.
        while len(study.get_trials(deepcopy=False, states=_COUNTED)) < n_trials:
            if timeout_s is not None and time.monotonic() - t0 > timeout_s:
                break
            trial = study.ask()
            ahead = [t for t in study.get_trials(deepcopy=False, states=_COUNTED) if t.number < trial.number]
            if len(ahead) >= n_trials:
                study.tell(trial, state=optuna.trial.TrialState.FAIL)
                break
            try:
                value = objective(trial)
            except optuna.TrialPruned:
                study.tell(trial, state=optuna.trial.TrialState.PRUNED)
            except BaseException:
                study.tell(trial, state=optuna.trial.TrialState.FAIL)
                raise
            else:
                study.tell(trial, value)
            bar.n = finished_trials(study)
            best = [t for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))]
            if best:
                bar.set_postfix(best=f'{max(t.value for t in best):.4f}')
            bar.refresh()
    finally:
        bar.close()


def best_config(study: optuna.Study) -> TrainConfig:
    """The TrainConfig of the study's best trial."""
    return TrainConfig(**json.loads(study.best_trial.user_attrs['config']))
