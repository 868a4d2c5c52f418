"""Training one HdiLstm on feature tables (windows, weighted loss, early stopping on validation accuracy)."""
from __future__ import annotations

import copy
import dataclasses
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field

import numpy as np
import torch
from torch import nn

from hdi_detector.features.definitions import feature_names
from hdi_detector.artifact.meta import ArtifactMeta
from hdi_detector.features.table import FeatureTable
from hdi_detector.learning.dataset import (boundary_mask, class_index, class_weights, gap_starts, jitter_windows,
                                           mirror_yaw, norm_stats, resample_table, split_at_gaps, time_warp, windows)
from hdi_detector.artifact.network import HdiEnsemble, HdiLstm


@dataclass
class TrainConfig:
    """Hyperparameters of one network (Table 1's axes first, then the training procedure's)."""

    feature_set: str = 'six'
    layers: int = 1
    units: int = 100
    optimizer: str = 'rmsprop'
    lr: float = 1e-3
    dense_units: int = 64
    dropout: float = 0.0
    rate_hz: float = 100.0
    window_s: float = 4.0
    stride_s: float = 1.0
    warmup_s: float = 0.3
    """Leading steps of each window left out of the loss: the LSTM starts from a zero state there."""
    batch_size: int = 16
    epochs: int = 30
    patience: int = 8
    weight_power: float = 0.5
    grad_clip: float = 1.0
    seed: int = 0
    onset_s: float = 0.0
    onset_boost: float = 0.0
    """Steps in the first ``onset_s`` of an event weigh (1 + onset_boost) in the loss: early detection matters
    (the handover must release within 500 ms of a pull's onset, confirmation included)."""
    mirror: bool = True
    """Add each training flight mirrored (``dataset.mirror_yaw``): twists both ways, twice the data."""
    objective: str = 'accuracy'
    """'accuracy' (per-step, the paper's) or 'balanced_accuracy' (mean per-class recall) for selection."""
    weight_decay: float = 0.0
    """L2 penalty of the optimiser (decoupled for adam: AdamW)."""
    ignore_onset_s: float = 0.0
    """The first seconds of every event are left out of the loss (``dataset.boundary_mask``): the sensors
    answer a hand only 0.05 to 0.3 s after the label starts, so a causal model cannot know those steps."""
    ignore_offset_s: float = 0.0
    """Likewise the first seconds after every event (the motors relax before the label ends)."""
    noise_std: float = 0.0
    """Augmentation: Gaussian noise (z-score units) added to every training window, new each epoch."""
    scale_jitter: float = 0.0
    """Augmentation: each window's features scaled about their median by a gain in [1 - a, 1 + a]."""
    time_warp: float = 0.0
    """Augmentation: each training flight replayed at a speed in [1 - a, 1 + a], new each epoch."""
    max_gap_s: float = 0.0
    """> 0: flights are cut at gaps longer than this (the detector's ``max_gap_s``, which resets its state
    there): no training window spans a gap, and validation restarts from a zero state after one."""

    def steps(self, seconds: float) -> int:
        """Seconds -> feature steps at ``rate_hz``."""
        return max(1, int(round(seconds * self.rate_hz)))


@dataclass
class TrainResult:
    """A trained network (best validation epoch), its normalisation, and the training history."""

    model: HdiLstm | HdiEnsemble
    config: TrainConfig
    class_names: tuple[str, ...]
    names: tuple[str, ...]
    norm_mean: np.ndarray
    norm_std: np.ndarray
    best_epoch: int
    val_accuracy: float
    val_balanced_accuracy: float
    history: list[dict] = field(default_factory=list)
    train_time_s: float = 0.0
    members: list['TrainResult'] = field(default_factory=list)
    """For an ensemble: each member's own result (its seed's config and best epoch)."""
    class_weights: np.ndarray | None = None
    """The loss weights the network was trained with (``dataset.class_weights`` of its training labels)."""
    prior_shift: float = 0.0
    """gamma of ``shift_prior`` applied to the model (0: none)."""

    @property
    def objective_value(self) -> float:
        """The validation figure the search maximises."""
        return self.val_balanced_accuracy if self.config.objective == 'balanced_accuracy' else self.val_accuracy

    def meta(self, model_id: str, version: str, confirmation_steps: int = 1, platform_name: str = '',
             platform_params: dict[str, float] | None = None, training: dict | None = None) -> ArtifactMeta:
        """Artifact metadata for this network."""
        info = {'config': asdict(self.config), 'best_epoch': self.best_epoch, 'val_accuracy': self.val_accuracy,
                'val_balanced_accuracy': self.val_balanced_accuracy, 'train_time_s': self.train_time_s}
        info.update(training or {})
        return ArtifactMeta(feature_names=self.names, feature_set=self.config.feature_set,
                            feature_rate_hz=self.config.rate_hz, norm_mean=tuple(map(float, self.norm_mean)),
                            norm_std=tuple(map(float, self.norm_std)), class_names=self.class_names,
                            model_id=model_id, version=version, platform_name=platform_name,
                            platform_params=dict(platform_params or {}), confirmation_steps=int(confirmation_steps),
                            window_steps=self.config.steps(self.config.window_s), training=info)


def at_rate(tables: Sequence[FeatureTable], rate_hz: float, method: str = 'mean') -> list[FeatureTable]:
    """Tables on the ``rate_hz`` grid (resampled unless already at that rate)."""
    out = []
    for t in tables:
        if math.isclose(float(t.info.get('resampled_hz', t.info.get('rate_hz', -1.0))), rate_hz):
            out.append(t)
        else:
            out.append(resample_table(t, rate_hz, method))
    return out


def predict_proba(model: HdiLstm | HdiEnsemble, mean: np.ndarray, std: np.ndarray, x_raw: np.ndarray,
                  t_s: np.ndarray | None = None, max_gap_s: float = 0.0) -> np.ndarray:
    """Class probabilities (T, C) of one whole raw sequence from a zero state (= streaming output); with
    ``t_s`` and ``max_gap_s`` > 0 the state restarts after every longer gap, as the detector's does."""
    starts = gap_starts(t_s, max_gap_s) if t_s is not None else np.zeros(1, np.int64)
    if len(starts) > 1:
        ends = np.r_[starts[1:], len(x_raw)]
        return np.concatenate([predict_proba(model, mean, std, x_raw[a:b]) for a, b in zip(starts, ends)])
    x = torch.as_tensor((x_raw - mean) / std, dtype=torch.float32).unsqueeze(0)
    model.eval()
    with torch.no_grad():
        logits, _ = model(x)
    return torch.softmax(logits[0], dim=-1).numpy()


def accuracies(true_idx: np.ndarray, pred_idx: np.ndarray, n_classes: int) -> tuple[float, float]:
    """(per-step accuracy, balanced accuracy = mean recall over the classes present)."""
    acc = float(np.mean(true_idx == pred_idx)) if len(true_idx) else float('nan')
    recalls = [np.mean(pred_idx[true_idx == c] == c) for c in range(n_classes) if np.any(true_idx == c)]
    return acc, float(np.mean(recalls)) if recalls else float('nan')


def _onset_steps(labels: np.ndarray, n: int) -> np.ndarray:
    """1 for the first ``n`` steps of every event (a run of one non-none class), else 0."""
    labels = np.asarray(labels)
    out = np.zeros(len(labels), np.int64)
    starts = np.flatnonzero((labels != 0) & np.r_[True, labels[1:] != labels[:-1]])
    for s in starts:
        end = s + n
        run_end = s + int(np.argmax(labels[s:] != labels[s])) if np.any(labels[s:] != labels[s]) else len(labels)
        out[s:min(end, run_end)] = 1
    return out


def _steps0(config: TrainConfig, seconds: float) -> int:
    """Seconds -> steps, 0 for 0 (``TrainConfig.steps`` gives at least one)."""
    return int(round(seconds * config.rate_hz)) if seconds > 0 else 0


def _warped(x: np.ndarray, y: np.ndarray, amount: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) replayed at a random speed in [1 - amount, 1 + amount] (itself for amount 0)."""
    if amount <= 0.0:
        return x, y
    return time_warp(x, y, float(rng.uniform(1.0 - amount, 1.0 + amount)))


def fit(config: TrainConfig, train: Sequence[FeatureTable], val: Sequence[FeatureTable],
        class_names: Sequence[str] | None = None,
        on_epoch: Callable[[int, float], None] | None = None, verbose: bool = False) -> TrainResult:
    """Train one network; the returned model holds the weights of the best validation epoch.

    ``on_epoch(epoch, objective)`` is called after each epoch (optuna pruning raises from it).
    """
    t0 = time.perf_counter()
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    names = feature_names(config.feature_set)
    if class_names is None:
        class_names = tuple(c for c in ('none', 'pull', 'twist', 'push', 'wind')
                            if any(c in t.class_names for t in train))
    class_names = tuple(class_names)
    n_classes = len(class_names)
    train = at_rate(train, config.rate_hz)
    val = at_rate(val, config.rate_hz)
    if config.mirror:
        train = [*train, *(mirror_yaw(t) for t in train)]
    if config.max_gap_s > 0:  # segments the detector would run without a reset
        train = [s for t in train for s in split_at_gaps(t, config.max_gap_s)]
        val = [s for t in val for s in split_at_gaps(t, config.max_gap_s)]
    mean, std = norm_stats(train, names)
    seqs = [(((t.select(names) - mean) / std).astype(np.float32),
             np.stack([class_index(t.labels, class_names), _onset_steps(t.labels, config.steps(config.onset_s))
                       if config.onset_boost > 0 and config.onset_s > 0 else np.zeros(len(t), np.int64),
                       boundary_mask(t.labels, _steps0(config, config.ignore_onset_s),
                                     _steps0(config, config.ignore_offset_s))], axis=1))
            for t in train]
    weights = class_weights(np.concatenate([y[:, 0] for _, y in seqs]), n_classes, config.weight_power)
    model = HdiLstm(len(names), n_classes, config.layers, config.units, config.dense_units, config.dropout)
    opt_cls = {'adam': torch.optim.Adam, 'rmsprop': torch.optim.RMSprop}[config.optimizer]
    if config.optimizer == 'adam' and config.weight_decay > 0:
        opt_cls = torch.optim.AdamW
    opt = opt_cls(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    loss_fn = nn.CrossEntropyLoss(weight=torch.as_tensor(weights, dtype=torch.float32), reduction='none')
    class_w = torch.as_tensor(weights, dtype=torch.float32)
    w_steps, s_steps, warm = config.steps(config.window_s), config.steps(config.stride_s), config.steps(config.warmup_s)
    val_data = [(t.select(names), class_index(t.labels, class_names)) for t in val]
    best = (-1.0, -1, None, 0.0, 0.0)
    history = []
    for epoch in range(config.epochs):
        model.train()
        xs, ys = zip(*(windows(*_warped(x, y, config.time_warp, rng), w_steps, s_steps, rng) for x, y in seqs))
        # Windows of different flights may differ in length (short flights): group by length.
        batches = []
        for length in sorted({a.shape[1] for a in xs}):
            xl = np.concatenate([a for a in xs if a.shape[1] == length])
            yl = np.concatenate([b for a, b in zip(xs, ys) if a.shape[1] == length])
            order = rng.permutation(len(xl))
            batches += [(xl[order[i:i + config.batch_size]], yl[order[i:i + config.batch_size]])
                        for i in range(0, len(xl), config.batch_size)]
        total = 0.0
        for bi in rng.permutation(len(batches)):
            xb, yb = batches[bi]
            xb = jitter_windows(xb, rng, config.noise_std, config.scale_jitter)
            w0 = min(warm, xb.shape[1] - 1)
            logits, _ = model(torch.from_numpy(xb))
            target = torch.from_numpy(yb[:, w0:, 0]).reshape(-1)
            step_w = (1.0 + config.onset_boost * torch.from_numpy(yb[:, w0:, 1]).reshape(-1).float()) \
                * torch.from_numpy(yb[:, w0:, 2]).reshape(-1).float()
            per_step = loss_fn(logits[:, w0:].reshape(-1, n_classes), target) * step_w
            loss = per_step.sum() / (class_w[target] * step_w).sum().clamp_min(1e-9)
            opt.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
            opt.step()
            total += loss.item()
        true = np.concatenate([y for _, y in val_data]) if val_data else np.zeros(0, np.int64)
        pred = np.concatenate([predict_proba(model, mean, std, x).argmax(1) for x, _ in val_data]) \
            if val_data else np.zeros(0, np.int64)
        acc, bacc = accuracies(true, pred, n_classes)
        objective = bacc if config.objective == 'balanced_accuracy' else acc
        history.append({'epoch': epoch, 'loss': total / max(1, len(batches)), 'val_accuracy': acc,
                        'val_balanced_accuracy': bacc})
        if verbose:
            print(f'epoch {epoch:3d} loss {history[-1]["loss"]:.4f} val acc {acc:.4f} bal {bacc:.4f} '
                  f'({time.perf_counter() - t0:.0f} s)', file=sys.stderr, flush=True)
        if not val_data or objective > best[0]:
            best = (objective, epoch, copy.deepcopy(model.state_dict()), acc, bacc)
        if on_epoch is not None:
            on_epoch(epoch, objective)
        if val_data and epoch - best[1] >= config.patience:
            break
    if best[2] is not None:
        model.load_state_dict(best[2])
    model.eval()
    return TrainResult(model=model, config=config, class_names=class_names, names=names, norm_mean=mean,
                       norm_std=std, best_epoch=best[1], val_accuracy=best[3], val_balanced_accuracy=best[4],
                       history=history, train_time_s=time.perf_counter() - t0, class_weights=weights)


def evaluate_val(model: HdiLstm | HdiEnsemble, mean: np.ndarray, std: np.ndarray, names: Sequence[str],
                 class_names: Sequence[str], val: Sequence[FeatureTable], rate_hz: float,
                 max_gap_s: float = 0.0) -> tuple[float, float]:
    """(per-step accuracy, balanced accuracy) of a model over validation flights, each from a zero state."""
    val = at_rate(val, rate_hz)
    if not val:
        return float('nan'), float('nan')
    true = np.concatenate([class_index(t.labels, class_names) for t in val])
    pred = np.concatenate([predict_proba(model, mean, std, t.select(names), t.t_s, max_gap_s).argmax(1)
                           for t in val])
    return accuracies(true, pred, len(class_names))


def fit_ensemble(config: TrainConfig, train: Sequence[FeatureTable], val: Sequence[FeatureTable],
                 class_names: Sequence[str] | None = None, members: int = 1,
                 on_epoch: Callable[[int, float], None] | None = None, verbose: bool = False) -> TrainResult:
    """``members`` networks of ``config`` with seeds seed, seed + 1000, ...; probabilities averaged.

    One member returns ``fit``'s result itself. Each member stops early on ``val`` on its own; the
    returned validation figures are the averaged model's.
    """
    if members < 1:
        raise ValueError(f'members must be >= 1, got {members}')
    t0 = time.perf_counter()
    results = [fit(dataclasses.replace(config, seed=config.seed + 1000 * k), train, val, class_names,
                   on_epoch=on_epoch if k == 0 else None, verbose=verbose) for k in range(members)]
    if members == 1:
        return results[0]
    return _ensemble_result(results, config, val, time.perf_counter() - t0)


def _ensemble_result(results: Sequence[TrainResult], config: TrainConfig, val: Sequence[FeatureTable],
                     train_time_s: float) -> TrainResult:
    first = results[0]
    model = HdiEnsemble([r.model for r in results]).eval()
    acc, bacc = evaluate_val(model, first.norm_mean, first.norm_std, first.names, first.class_names, val,
                             config.rate_hz, config.max_gap_s)
    return TrainResult(model=model, config=config, class_names=first.class_names, names=first.names,
                       norm_mean=first.norm_mean, norm_std=first.norm_std,
                       best_epoch=int(round(float(np.mean([r.best_epoch for r in results])))),
                       val_accuracy=acc, val_balanced_accuracy=bacc, history=first.history,
                       train_time_s=train_time_s, members=list(results), class_weights=first.class_weights)


def refit(result: TrainResult, train: Sequence[FeatureTable]) -> TrainResult:
    """Retrain every member on ``train`` (e.g. the whole training flights, validation tails included) for
    the number of epochs its early stopping chose; no validation is left, so none is reported.

    Nested selection: the epoch count (and anything else) is chosen on held-out validation data, then
    the final network learns from all the training data the fold has.
    """
    t0 = time.perf_counter()
    members = result.members or [result]
    out = [fit(dataclasses.replace(r.config, epochs=max(1, r.best_epoch + 1)), train, [], r.class_names)
           for r in members]
    if len(out) == 1 and not result.members:
        res = out[0]
    else:
        model = HdiEnsemble([r.model for r in out]).eval()
        res = TrainResult(model=model, config=result.config, class_names=out[0].class_names, names=out[0].names,
                          norm_mean=out[0].norm_mean, norm_std=out[0].norm_std, best_epoch=result.best_epoch,
                          val_accuracy=float('nan'), val_balanced_accuracy=float('nan'), history=out[0].history,
                          members=out, class_weights=out[0].class_weights)
    res.train_time_s = time.perf_counter() - t0
    return res


def shift_prior(result: TrainResult, gamma: float) -> TrainResult:
    """A copy whose head biases (every member's) are moved by gamma * log(class weight).

    The weighted loss trains logits that favour class c by about log(w_c) over its frequency in the data;
    gamma -1 removes that (per-step accuracy at the true class shares), gamma > 0 favours the rare
    classes more. A bias change is a threshold change: streamed and batch outputs stay identical.
    """
    if result.class_weights is None:
        raise ValueError('the result carries no class weights (trained before they were recorded)')
    w = np.asarray(result.class_weights, dtype=np.float64)
    shift = torch.as_tensor(gamma * np.log(np.where(w > 0, w, 1.0)), dtype=torch.float32)
    model = copy.deepcopy(result.model)
    for m in (model.members if isinstance(model, HdiEnsemble) else [model]):
        with torch.no_grad():
            m.head.bias += shift
    return dataclasses.replace(result, model=model.eval(), prior_shift=result.prior_shift + gamma)


PRIOR_SHIFTS = tuple(float(g) for g in np.arange(-1.0, 2.01, 0.25))


def calibrate_prior(result: TrainResult, val: Sequence[FeatureTable],
                    gammas: Sequence[float] = PRIOR_SHIFTS) -> TrainResult:
    """``shift_prior`` with the gamma of best per-step accuracy on ``val`` (ties: the smallest |gamma|).

    Nested selection: ``val`` must be data the network did not train on (never a test flight).
    """
    scored = []
    for g in gammas:
        cand = shift_prior(result, g)
        acc, bacc = evaluate_val(cand.model, cand.norm_mean, cand.norm_std, cand.names, cand.class_names, val,
                                 result.config.rate_hz, result.config.max_gap_s)
        scored.append((acc, -abs(g), g, cand, bacc))
    acc, _, g, best, bacc = max(scored, key=lambda s: (s[0], s[1]))
    best.val_accuracy, best.val_balanced_accuracy = acc, bacc
    return best
