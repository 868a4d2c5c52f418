"""Training data from feature tables: class indices, resampling, windows, statistics, augmentation.

A table (``hdi_detector.features.table.FeatureTable``, with its CSV I/O) labels rows with ``Interaction``
values; models map them to their own class indices with ``class_index``.
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from hdi_detector.features.table import FeatureTable
from hdi_detector.interactions import Interaction


def class_index(labels: np.ndarray, class_names: Sequence[str]) -> np.ndarray:
    """Map Interaction values to indices into ``class_names``; classes the model lacks map to 'none'."""
    lut = np.zeros(len(Interaction), dtype=np.int64)
    for i, name in enumerate(class_names):
        lut[int(Interaction.from_label(name))] = i
    return lut[np.asarray(labels, dtype=np.int64)]


def resample_table(table: FeatureTable, rate_hz: float, method: str = 'mean') -> FeatureTable:
    """Resample to fixed-rate steps at multiples of 1/rate_hz (the FeatureExtractor's grid).

    Each step b takes the rows with t in (b - period, b]: ``method='mean'`` averages them (box-car
    anti-alias, as the extractor does for the acceleration), ``'last'`` takes the latest row. The label is
    the latest row's. Steps with no rows (gaps in the log) are left out rather than filled, so a gap is a
    jump in time, as in the authors' own training data.
    """
    if method not in ('mean', 'last'):
        raise ValueError(f"method must be 'mean' or 'last', got {method!r}")
    period = 1.0 / float(rate_hz)
    # Step index of each row: the boundary at or after it (tolerance for float stamps on the grid).
    k = np.ceil(table.t_s / period - 1e-6).astype(np.int64)
    starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])
    ends = np.r_[starts[1:], len(k)]
    last = ends - 1
    if method == 'mean':
        sums = np.add.reduceat(table.values, starts, axis=0) if table.values.shape[1] else table.values[last]
        vals = sums / (ends - starts)[:, None]
    else:
        vals = table.values[last]
    return FeatureTable(t_s=k[starts] * period, names=table.names, values=vals, labels=table.labels[last],
                        class_names=table.class_names, source=table.source,
                        info={**table.info, 'resampled_hz': float(rate_hz), 'resample_method': method})


def norm_stats(tables: Iterable[FeatureTable], names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """Z-score mean and std per feature over all rows of ``tables`` (std floored to stay > 0)."""
    x = np.concatenate([t.select(names) for t in tables], axis=0)
    mean = x.mean(axis=0)
    std = np.maximum(x.std(axis=0), 1e-6)
    return mean, std


def class_weights(labels: np.ndarray, n_classes: int, power: float = 0.5) -> np.ndarray:
    """Loss weights (n_classes,) ~ (1 / frequency)^power, normalised to mean 1 over the present classes.

    power = 1 fully balances the classes; 0.5 (default) is a compromise that lifts rare interactions
    without making the model fire on every ambiguous 'none' step (false events cost more than a few
    steps of latency in a handover). Absent classes get weight 0.
    """
    counts = np.bincount(np.asarray(labels).reshape(-1), minlength=n_classes).astype(np.float64)
    w = np.zeros(n_classes)
    present = counts > 0
    w[present] = (counts[present].sum() / counts[present]) ** power
    w[present] /= w[present].mean()
    return w


def windows(x: np.ndarray, y: np.ndarray, window_steps: int, stride_steps: int,
            rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Cut one sequence (T, F) / (T,) into windows (N, W, F) / (N, W); a short sequence gives one window.

    With ``rng`` the first window starts at a random offset in [0, stride) (new cuts every epoch).
    """
    t = len(x)
    w = min(int(window_steps), t)
    off = int(rng.integers(0, max(1, min(stride_steps, t - w + 1)))) if rng is not None else 0
    starts = list(range(off, t - w + 1, max(1, int(stride_steps))))
    if not starts or starts[-1] + w < t:
        starts.append(t - w)  # cover the end too
    idx = np.asarray(starts)[:, None] + np.arange(w)[None, :]
    return x[idx], y[idx]


def mirror_yaw(table: FeatureTable) -> FeatureTable:
    """The flight mirrored about a vertical plane: a twist the other way, everything else alike.

    A reflection y -> -y leaves the horizontal norms and the wrapped accel/tilt angle unchanged, negates
    the yaw error and exchanges the roles of the CW and CCW motors. Both are mirrored about the flight's
    own median (hover) level, so the vehicle's hover offsets (yaw trim, CW/CCW trim) are kept as they are.
    Used as training augmentation: the real flights have few twists, not equally many each way.
    """
    from hdi_detector.features.definitions import MOTOR_CCW, MOTOR_CCW_REL, MOTOR_CW, MOTOR_CW_REL, YAW_ERROR, YAW_REL

    v = table.values.copy()
    names = table.names
    for yaw in (YAW_ERROR, YAW_REL):  # the hover-relative columns mirror like the raw ones
        if yaw in names:
            i = names.index(yaw)
            med = np.median(v[:, i])
            v[:, i] = 2.0 * med - v[:, i]
    for cw, ccw in ((MOTOR_CW, MOTOR_CCW), (MOTOR_CW_REL, MOTOR_CCW_REL)):
        if cw in names and ccw in names:
            i, j = names.index(cw), names.index(ccw)
            mi, mj = np.median(v[:, i]), np.median(v[:, j])
            v[:, i], v[:, j] = mi + (table.values[:, j] - mj), mj + (table.values[:, i] - mi)
    return FeatureTable(t_s=table.t_s.copy(), names=names, values=v, labels=table.labels.copy(),
                        class_names=table.class_names, source=table.source + '[mirrored]', info=dict(table.info))


def boundary_mask(labels: np.ndarray, onset_steps: int, offset_steps: int) -> np.ndarray:
    """Loss mask (T,) of 0/1: 0 for the first ``onset_steps`` of every event and the first ``offset_steps``
    after it ends, 1 elsewhere.

    The labels mark when the person's hand acts; the vehicle's sensors and motors answer 0.05 to 0.3 s
    later, and the motor split falls back before the label ends. A causal model cannot know those steps,
    so training on them only teaches it to fire on noise. They still count in every evaluation.
    """
    labels = np.asarray(labels)
    keep = np.ones(len(labels), np.int64)
    change = np.flatnonzero(labels[1:] != labels[:-1]) + 1
    for k in change:
        if labels[k] != 0 and onset_steps > 0:  # an event starts (from none or from another class)
            keep[k:k + onset_steps] = 0
        if labels[k - 1] != 0 and offset_steps > 0:  # an event ends
            keep[k:k + offset_steps] = 0
    if len(labels) and labels[0] != 0 and onset_steps > 0:
        keep[:onset_steps] = 0
    return keep


def time_warp(x: np.ndarray, y: np.ndarray, factor: float) -> tuple[np.ndarray, np.ndarray]:
    """The sequence played ``factor`` times faster (linear interpolation of x (T, F); y (T, ...) nearest).

    Augmentation: people twist faster or slower than the few recorded twists. factor 1 returns copies.
    """
    if not factor > 0.0:
        raise ValueError(f'time-warp factor must be > 0, got {factor}')
    t = len(x)
    n = max(1, int(np.floor((t - 1) / factor)) + 1)
    pos = np.arange(n) * factor
    i0 = np.minimum(np.floor(pos).astype(np.int64), t - 1)
    i1 = np.minimum(i0 + 1, t - 1)
    w = (pos - i0)[:, None]
    xw = (x[i0] * (1.0 - w) + x[i1] * w).astype(x.dtype, copy=False)
    return xw, y[np.minimum(np.rint(pos).astype(np.int64), t - 1)]


def jitter_windows(xb: np.ndarray, rng: np.random.Generator, noise_std: float = 0.0,
                   scale_jitter: float = 0.0) -> np.ndarray:
    """Augmented copy of z-scored windows (N, W, F): gain in [1 - a, 1 + a] per window and feature about the
    window's median, then Gaussian noise of ``noise_std`` (z units). Both 0: ``xb`` itself.

    The gain stands for another vehicle, trim or person (stronger/weaker twists, other motor responses)
    while keeping each feature's level; the noise for sensor noise the five flights under-sample.
    """
    if noise_std <= 0.0 and scale_jitter <= 0.0:
        return xb
    out = xb.astype(np.float32, copy=True)
    if scale_jitter > 0.0:
        med = np.median(out, axis=1, keepdims=True)
        gain = rng.uniform(1.0 - scale_jitter, 1.0 + scale_jitter, (out.shape[0], 1, out.shape[2]))
        out = med + (out - med) * gain.astype(np.float32)
    if noise_std > 0.0:
        out = out + rng.normal(0.0, noise_std, out.shape).astype(np.float32)
    return out


def gap_starts(t_s: np.ndarray, max_gap_s: float) -> np.ndarray:
    """Indices where a new continuous segment starts (0 first): after every step more than ``max_gap_s``
    after its predecessor. ``max_gap_s`` <= 0: one segment."""
    t_s = np.asarray(t_s, dtype=np.float64)
    if max_gap_s <= 0.0 or len(t_s) < 2:
        return np.zeros(1 if len(t_s) else 0, np.int64)
    return np.r_[0, np.flatnonzero(np.diff(t_s) > max_gap_s) + 1].astype(np.int64)


def split_at_gaps(table: FeatureTable, max_gap_s: float) -> list[FeatureTable]:
    """The flight's continuous segments: a new one after every gap longer than ``max_gap_s``.

    The streaming detector resets its LSTM state after such a gap (``max_gap_s``, 0.1 s by default), so
    training windows should not run across one, and evaluation should restart there as the detector does.
    """
    starts = gap_starts(table.t_s, max_gap_s)
    if len(starts) <= 1:
        return [table]
    ends = np.r_[starts[1:], len(table)]
    return [table.rows(slice(a, b), f'seg{k}') for k, (a, b) in enumerate(zip(starts, ends))]
