"""Evaluate a model on feature tables: per-step accuracy, event metrics, Markdown report with PNG plots."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hdi_detector.interactions import Interaction
from hdi_detector.features.table import FeatureTable
from hdi_detector.learning.dataset import class_index
from hdi_detector.learning.metrics import EventMetrics, confusion_matrix, event_metrics
from hdi_detector.artifact.network import HdiLstm
from hdi_detector.learning.train import accuracies, at_rate, predict_proba


@dataclass
class FlightEval:
    """One flight's predictions and metrics (labels as Interaction values)."""

    table: FeatureTable
    class_names: tuple[str, ...]
    probs: np.ndarray
    true: np.ndarray
    pred: np.ndarray
    accuracy: float
    balanced_accuracy: float
    events: EventMetrics

    @property
    def source(self) -> str:
        return self.table.source


def to_interaction(idx: np.ndarray, class_names: Sequence[str]) -> np.ndarray:
    """Class indices of a model's outputs to Interaction values."""
    lut = np.array([int(Interaction.from_label(c)) for c in class_names])
    return lut[idx]


def evaluate_flight(model: HdiLstm, mean: np.ndarray, std: np.ndarray, names: Sequence[str],
                    class_names: Sequence[str], table: FeatureTable, rate_hz: float, n: int,
                    tolerance_s: float = 0.5, max_gap_s: float = 0.0) -> FlightEval:
    """Run the model over one flight from a zero state (what the streaming detector computes); with
    ``max_gap_s`` > 0 the state restarts after every longer gap in the steps, as the detector's does."""
    table = at_rate([table], rate_hz)[0]
    class_names = tuple(class_names)
    probs = predict_proba(model, mean, std, table.select(names), table.t_s, max_gap_s)
    pred_idx = probs.argmax(1)
    true_idx = class_index(table.labels, class_names)
    acc, bacc = accuracies(true_idx, pred_idx, len(class_names))
    true = to_interaction(true_idx, class_names)
    pred = to_interaction(pred_idx, class_names)
    ev = event_metrics(table.t_s, true, pred, n, class_names, rate_hz, tolerance_s)
    return FlightEval(table, class_names, probs, true, pred, acc, bacc, ev)


def evaluate_artifact(artifact, tables: Sequence[FeatureTable], n: int | None = None) -> list[FlightEval]:
    """``evaluate_flight`` for every table with an artifact's model, statistics and confirmation n."""
    n = int(n or artifact.meta.confirmation_steps)
    return [evaluate_flight(artifact.model, artifact.norm_mean, artifact.norm_std, artifact.feature_names,
                            artifact.class_names, t, artifact.feature_rate_hz, n) for t in tables]


def pooled(evals: Sequence[FlightEval]) -> tuple[float, float, np.ndarray, EventMetrics]:
    """(per-step accuracy, balanced accuracy, per-step confusion, pooled event metrics) over flights."""
    cn = evals[0].class_names
    ti = np.concatenate([class_index(e.true, cn) for e in evals])
    pi = np.concatenate([class_index(e.pred, cn) for e in evals])
    acc, bacc = accuracies(ti, pi, len(cn))
    ev = evals[0].events
    for e in evals[1:]:
        ev = ev.merge(e.events)
    return acc, bacc, confusion_matrix(ti, pi, len(cn)), ev


def choose_confirmation(evals_fn, candidates: Sequence[int],
                        latency_budget_s: dict[str, float] | None = None) -> tuple[int, dict[int, tuple[int, int]]]:
    """Pick n: fewest (missed + false) events on validation, ties to the smaller n (lower latency).

    ``evals_fn(n)`` returns the pooled EventMetrics at n. With ``latency_budget_s`` ({class: seconds}), an
    event of that class confirmed later than its budget counts as missed (the pull must be confirmed in
    time for the 500 ms release). Returns (n, {n: (missed, false)}).
    """
    budget = {int(Interaction.from_label(c)): v for c, v in (latency_budget_s or {}).items()}
    scores = {}
    for n in candidates:
        ev = evals_fn(n)
        missed = sum((not e.detected) or (e.interaction in budget and e.latency_s > budget[e.interaction])
                     for e in ev.true_events)
        scores[n] = (missed, len(ev.false_events))
    best = min(candidates, key=lambda n: (sum(scores[n]), scores[n][1], n))
    return best, scores


def metrics_markdown(evals: Sequence[FlightEval], title: str = 'Evaluation') -> str:
    """Markdown tables: per flight, pooled per step, per class events, confusion matrices."""
    cn = evals[0].class_names
    n = evals[0].events.n
    rate = evals[0].events.rate_hz
    ns = sorted({e.events.n for e in evals})
    n_text = (f'confirmation n = {n} steps ({1000.0 * n / rate:.0f} ms at {rate:g} Hz)' if len(ns) == 1
              else f'confirmation n per flight (column n) at {rate:g} Hz')
    lines = [f'# {title}', '', f'Classes: {", ".join(cn)}; {n_text}.', '',
             '| flight | duration s | per-step acc | balanced acc | n | events | detected | false events | '
             'latency median ms |', '|---|---|---|---|---|---|---|---|---|']
    for e in evals:
        lat = [t.latency_s for t in e.events.true_events if t.detected]
        lines.append(f'| {Path(e.source).name} | {e.events.duration_s:.1f} | {e.accuracy:.4f} | '
                     f'{e.balanced_accuracy:.4f} | {e.events.n} | {len(e.events.true_events)} | '
                     f'{sum(t.detected for t in e.events.true_events)} | {len(e.events.false_events)} | '
                     + (f'{1000 * np.median(lat):.0f} |' if lat else '- |'))
    acc, bacc, conf, ev = pooled(evals)
    lines += ['', f'**Pooled per-step accuracy {acc:.4f}** (balanced {bacc:.4f}) over {len(evals)} flights, '
              f'{ev.duration_s / 60.0:.2f} min; {ev.duplicates} duplicate confirmations inside detected events '
              f'(not counted as false).', '', '## Events per class (after confirmation)', '',
              '| class | events | detected | recall | false events | false / min | latency median ms | latency p95 ms |',
              '|---|---|---|---|---|---|---|---|']
    for name, m in ev.per_class().items():
        lines.append(f'| {name} | {m["events"]} | {m["detected"]} | {m["recall"]:.3f} | {m["false_events"]} | '
                     f'{m["false_per_min"]:.2f} | {1000 * m["latency_median_s"]:.0f} | '
                     f'{1000 * m["latency_p95_s"]:.0f} |')
    lines += ['', '## Per-step confusion (rows true, columns predicted)', '',
              '| | ' + ' | '.join(cn) + ' |', '|---' * (len(cn) + 1) + '|']
    lines += [f'| {cn[i]} | ' + ' | '.join(str(v) for v in conf[i]) + ' |' for i in range(len(cn))]
    lines += ['', '## Event confusion (rows true event, columns first confirmed class; row none = false events '
              'outside events)', '', '| | ' + ' | '.join(cn) + ' | missed |', '|---' * (len(cn) + 2) + '|']
    lines += [f'| {cn[i]} | ' + ' | '.join(str(v) for v in ev.confusion[i]) + ' |' for i in range(len(cn))]
    return '\n'.join(lines) + '\n'


def write_report(evals: Sequence[FlightEval], out_dir: str | Path, title: str = 'Evaluation',
                 preamble: str = '', max_plots: int = 12, appendix: str = '') -> Path:
    """``out_dir/report.md`` plus PNGs (signals with true/predicted labels per flight, named after the
    flight's file or bag; confusion matrix); ``appendix`` (Markdown) goes after the tables."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    md = metrics_markdown(evals, title)
    if preamble:
        head, _, rest = md.partition('\n\n')
        md = head + '\n\n' + preamble.strip() + '\n\n' + rest
    cn = evals[0].class_names
    _, _, conf, _ = pooled(evals)
    fig, ax = plt.subplots(figsize=(1.2 * len(cn) + 2, 1.0 * len(cn) + 1.5))
    norm = conf / np.maximum(conf.sum(axis=1, keepdims=True), 1)
    ax.imshow(norm, cmap='Blues', vmin=0, vmax=1)
    for i in range(len(cn)):
        for j in range(len(cn)):
            ax.text(j, i, f'{conf[i, j]}\n{norm[i, j]:.2f}', ha='center', va='center', fontsize=8,
                    color='white' if norm[i, j] > 0.5 else 'black')
    ax.set_xticks(range(len(cn)), cn)
    ax.set_yticks(range(len(cn)), cn)
    ax.set_xlabel('predicted')
    ax.set_ylabel('true')
    ax.set_title('per-step confusion')
    fig.tight_layout()
    fig.savefig(out / 'confusion.png', dpi=110)
    plt.close(fig)
    if appendix:
        md += '\n' + appendix.strip() + '\n'
    md += '\n![per-step confusion](confusion.png)\n'
    used: set[str] = set()
    for k, e in enumerate(evals[:max_plots]):
        name = plot_name(e.source, used)
        t = e.table.t_s
        n_feat = len(e.table.names)
        fig, axes = plt.subplots(n_feat + 1, 1, figsize=(10, 1.3 * (n_feat + 1) + 0.6), sharex=True)
        for i, fname in enumerate(e.table.names):
            axes[i].plot(t, e.table.values[:, i], lw=0.6)
            axes[i].set_ylabel(fname, fontsize=7, rotation=0, ha='right')
        ax = axes[-1]
        ax.step(t, e.true, where='post', label='true', lw=1.2)
        ax.step(t, e.pred, where='post', label='predicted (per step)', lw=0.7, alpha=0.8)
        for ev_t, c in [(t_, c_) for t_, c_ in _confirmations(e)]:
            ax.axvline(ev_t, color='red', lw=0.8, alpha=0.7)
        ax.set_yticks([int(Interaction.from_label(c)) for c in cn], cn)
        ax.set_xlabel('t [s] (red: confirmed events)')
        ax.legend(fontsize=7, loc='upper right')
        fig.suptitle(f'{Path(e.source).name}: per-step acc {e.accuracy:.3f}', fontsize=9)
        fig.tight_layout()
        fig.savefig(out / name, dpi=90)
        plt.close(fig)
        md += f'\n![{Path(e.source).name}]({name})\n'
    path = out / 'report.md'
    path.write_text(md)
    return path


def plot_name(source: str, used: set[str]) -> str:
    """A PNG file name after a flight's file or bag (``flight_0007.png``, ``test_flight_0007.png`` when two
    flights share a name), unique within ``used`` (updated)."""
    p = Path(source)
    stem = p.stem if p.suffix in ('.csv', '.gz') else p.name
    name = f'{stem}.png'
    if name in used:
        name = f'{p.parent.name}_{stem}.png'
    k = 2
    base = name[:-4]
    while name in used:
        name, k = f'{base}_{k}.png', k + 1
    used.add(name)
    return name


def _confirmations(e: FlightEval) -> list[tuple[float, int]]:
    from hdi_detector.detection.confirmation import confirmed_events
    return [(float(e.table.t_s[k]), c) for k, c in confirmed_events(e.pred, e.events.n)]
