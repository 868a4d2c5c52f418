"""The paper's own evaluation protocol, reproduced for a fair comparison with its 96 %.

The paper (section 4.3) says only that the best of 55 networks was chosen "based on the prediction accuracy
on the testing dataset". The authors' own notebook (``twist_network_test.ipynb`` in their public
repository ``AneesPeringal/handover``) shows how that set was made: the flights were concatenated, cut into
consecutive windows of 250 samples (0.25 s at 1 kHz), twist windows duplicated until the classes balanced,
four noisy copies of everything added, and the windows then shuffled and split 50 / 25 / 25 % into
training, validation and test windows; the reported figure is Keras's per-step accuracy over the test
windows, each run from a zero LSTM state.

So their test windows lie between training windows of the *same* flights, seconds apart (and, after
duplication and noisy copies, include near-copies of training windows). Leave-one-flight-out, this
project's real-hardware figure, tests on a flight never seen in training: a much harder question.

``paper_split`` reproduces the split without the duplication and copies (which would only leak more):
each flight cut into consecutive windows of ``window_s``, the windows of all flights shuffled with a
seeded generator and split by ``fractions``. ``run_paper_protocol`` trains on the training windows, stops
early on the validation windows and reports per-step accuracy over the test windows.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hdi_detector.features.table import FeatureTable
from hdi_detector.learning.dataset import class_index
from hdi_detector.learning.metrics import confusion_matrix
from hdi_detector.learning.train import TrainConfig, TrainResult, accuracies, at_rate, fit_ensemble, predict_proba

AUTHORS_WINDOW_S = 0.25
"""The authors' window: 250 samples of their 1 kHz logs."""
AUTHORS_FRACTIONS = (0.5, 0.25, 0.25)
"""Their train / validation / test shares of the shuffled windows."""


def window_tables(tables: Sequence[FeatureTable], window_s: float, rate_hz: float) -> list[FeatureTable]:
    """Every flight (resampled to ``rate_hz``) cut into consecutive, non-overlapping windows of ``window_s``
    (a flight's last, shorter remainder is dropped, as the authors' reshape did); each window a table."""
    steps = max(1, int(round(window_s * rate_hz)))
    out = []
    for t in at_rate(tables, rate_hz):
        for k in range(len(t) // steps):
            out.append(t.rows(slice(k * steps, (k + 1) * steps), f'w{k}',
                              info={**t.info, 'resampled_hz': float(rate_hz)}))
    return out


def paper_split(tables: Sequence[FeatureTable], window_s: float, rate_hz: float, rng: np.random.Generator,
                fractions: Sequence[float] = AUTHORS_FRACTIONS) -> tuple[list[FeatureTable], ...]:
    """(train, validation, test) windows: the windows of all flights shuffled by ``rng`` and split by
    ``fractions`` (the authors': 50 / 25 / 25 %)."""
    if len(fractions) != 3 or min(fractions) < 0 or not np.isclose(sum(fractions), 1.0):
        raise ValueError(f'fractions must be three shares summing to 1, got {list(fractions)}')
    wins = window_tables(tables, window_s, rate_hz)
    if len(wins) < 3:
        raise ValueError(f'only {len(wins)} windows of {window_s} s: too few to split')
    order = rng.permutation(len(wins))
    n_train = int(len(wins) * fractions[0])
    n_val = int(len(wins) * fractions[1])
    pick = lambda idx: [wins[i] for i in idx]  # noqa: E731 - a one-line local helper
    return pick(order[:n_train]), pick(order[n_train:n_train + n_val]), pick(order[n_train + n_val:])


@dataclass
class PaperResult:
    """Per-step figures over the test windows (each window run from a zero state)."""

    accuracy: float
    balanced_accuracy: float
    confusion: np.ndarray
    windows: tuple[int, int, int]
    """Number of (train, validation, test) windows."""
    twist_share: float
    """Share of test steps labelled as an interaction (the accuracy of always answering 'none' is 1 - this)."""
    result: TrainResult


def evaluate_windows(res: TrainResult, windows: Sequence[FeatureTable]) -> tuple[float, float, np.ndarray]:
    """(per-step accuracy, balanced accuracy, confusion) of ``res`` over windows, each from a zero state."""
    cn = res.class_names
    true = np.concatenate([class_index(w.labels, cn) for w in windows])
    pred = np.concatenate([predict_proba(res.model, res.norm_mean, res.norm_std, w.select(res.names)).argmax(1)
                           for w in windows])
    acc, bacc = accuracies(true, pred, len(cn))
    return acc, bacc, confusion_matrix(true, pred, len(cn))


def run_paper_protocol(tables: Sequence[FeatureTable], config: TrainConfig, class_names: Sequence[str],
                       window_s: float = AUTHORS_WINDOW_S, seed: int = 0, members: int = 1,
                       fractions: Sequence[float] = AUTHORS_FRACTIONS) -> PaperResult:
    """Split as the authors did, train ``config`` (every step of a window in the loss, as Keras does:
    no warm-up; one window per training example; no mirrored copies, which the authors did not make and
    which would mirror each short window about its own median), stop early on the validation windows, test."""
    train, val, test = paper_split(tables, window_s, config.rate_hz, np.random.default_rng(seed), fractions)
    cfg = dataclasses.replace(config, window_s=window_s, stride_s=window_s, warmup_s=0.0, mirror=False)
    res = fit_ensemble(cfg, train, val, class_names=class_names, members=members)
    acc, bacc, conf = evaluate_windows(res, test)
    # Rows of the confusion are the true classes, 'none' first: the test steps labelled otherwise, counted once.
    twist_share = float((conf.sum() - conf[0].sum()) / conf.sum())
    return PaperResult(acc, bacc, conf, (len(train), len(val), len(test)), twist_share, res)
