"""A feature table (one flight's features + labels over time) and its CSV file.

A table's labels are ``Interaction`` values (0 none, 1 pull, 2 twist, 3 push, 4 wind) per row, whatever
subset of classes the flight labels. It lives here, below the offline pipeline (which builds tables from
bags), labelling and learning (which read and write them).

CSV layout (the real-flight files of ``/work/shared/real_flights``): ``t_s``, feature columns named as
``hdi_detector.features.ALL_FEATURES``, and one ``label_<class>`` column (0/1) per labelled class; a row
with every label 0 is ``none``.
"""
from __future__ import annotations

import csv
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hdi_detector.features.definitions import ALL_FEATURES
from hdi_detector.interactions import CLASS_NAMES, Interaction


class DatasetError(ValueError):
    """A feature table is malformed or lacks what a model needs (names the file)."""


MIN_ROWS = 2
MAX_ABS_FEATURE = 1e6
"""No feature of ALL_FEATURES comes near it (accelerations in m/s^2, angles, motor commands in [0, 1], height
errors in m): a value beyond it is a corrupt file, refused before it reaches a network (where 1e300 overflows)."""
MAX_ABS_T_S = 1e10
"""Times up to ~300 years: epoch stamps (1.7e9 s) pass, 1e300 (which breaks resampling) does not."""


@dataclass
class FeatureTable:
    """One flight: times (T,), raw features (T, F) named ``names``, labels (T,) as Interaction values."""

    t_s: np.ndarray
    names: tuple[str, ...]
    values: np.ndarray
    labels: np.ndarray
    class_names: tuple[str, ...]
    """Classes this flight is labelled for ('none' first), e.g. ('none', 'twist') for the real flights."""
    source: str = ''
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.t_s = np.asarray(self.t_s, dtype=np.float64)
        self.values = np.asarray(self.values, dtype=np.float64).reshape(len(self.t_s), len(self.names))
        self.labels = np.asarray(self.labels, dtype=np.int64).reshape(len(self.t_s))

    def __len__(self) -> int:
        return len(self.t_s)

    def rows(self, sl: slice, tag: str, info: dict | None = None) -> 'FeatureTable':
        """The rows ``sl`` of this flight as a table of their own, its source tagged ``<source>[<tag>]``
        (``info``: a copy of this table's unless given)."""
        return FeatureTable(t_s=self.t_s[sl], names=self.names, values=self.values[sl], labels=self.labels[sl],
                            class_names=self.class_names, source=f'{self.source}[{tag}]',
                            info=dict(self.info) if info is None else info)

    def select(self, names: Sequence[str]) -> np.ndarray:
        """Values of the named features (T, len(names)); DatasetError naming what is missing."""
        missing = [n for n in names if n not in self.names]
        if missing:
            raise DatasetError(f'{self.source or "table"}: lacks feature(s) {missing} (has {list(self.names)})')
        idx = [self.names.index(n) for n in names]
        return self.values[:, idx]

    @property
    def duration_s(self) -> float:
        """Time covered, first to last row (gaps included)."""
        return float(self.t_s[-1] - self.t_s[0]) if len(self.t_s) else 0.0


def load_feature_csv(path: str | Path) -> FeatureTable:
    """Read a feature-table CSV (t_s, feature columns, label_<class> columns)."""
    path = Path(path)
    try:
        with path.open(newline='') as fh:
            header = next(csv.reader(fh))
        with warnings.catch_warnings():   # a header without rows: refused below, by row count
            warnings.simplefilter('ignore', UserWarning)
            data = np.loadtxt(path, delimiter=',', skiprows=1, ndmin=2)
    except (OSError, StopIteration, ValueError) as exc:
        raise DatasetError(f'{path}: cannot read feature table ({exc})') from None
    header = [h.strip() for h in header]
    unknown = [h for h in header if h != 't_s' and h not in ALL_FEATURES and not h.startswith('label_')]
    if unknown:
        raise DatasetError(f'{path}: unknown columns {unknown}')
    if len(data) < MIN_ROWS:
        raise DatasetError(f'{path}: {len(data)} data row(s); a flight table needs at least {MIN_ROWS}')
    if 't_s' not in header:
        raise DatasetError(f'{path}: no t_s column (columns: {header})')
    if data.shape[1] != len(header):
        raise DatasetError(f'{path}: {data.shape[1]} values per row for {len(header)} columns')
    if not np.all(np.isfinite(data)):
        raise DatasetError(f'{path}: non-finite values in the table')
    t = data[:, header.index('t_s')]
    if np.abs(t).max() > MAX_ABS_T_S:
        raise DatasetError(f'{path}: t_s reaches {float(np.abs(t).max()):.3g} s (limit {MAX_ABS_T_S:g} s)')
    if np.any(np.diff(t) <= 0):
        raise DatasetError(f'{path}: t_s is not strictly increasing')
    names = tuple(h for h in header if h in ALL_FEATURES)
    for n in names:
        col = data[:, header.index(n)]
        if (big := np.flatnonzero(np.abs(col) > MAX_ABS_FEATURE)).size:
            raise DatasetError(f'{path}: {n} is {col[big[0]]:.3g} in data row {big[0] + 1} (beyond '
                               f'+-{MAX_ABS_FEATURE:g}; {big.size} such value(s))')
    label_cols = [h for h in header if h.startswith('label_')]
    labels = np.zeros(len(t), dtype=np.int64)
    classes = ['none']
    for col in label_cols:
        try:
            cls = Interaction.from_label(col[len('label_'):])
        except ValueError as exc:
            raise DatasetError(f'{path}: column {col}: {exc}') from None
        on = data[:, header.index(col)] > 0.5
        if np.any(on & (labels != 0)):
            raise DatasetError(f'{path}: rows labelled with more than one class ({col})')
        labels[on] = int(cls)
        classes.append(cls.label)
    values = np.stack([data[:, header.index(n)] for n in names], axis=1) if names else np.zeros((len(t), 0))
    classes_sorted = tuple(c for c in CLASS_NAMES if c in classes)
    return FeatureTable(t_s=t, names=names, values=values, labels=labels, class_names=classes_sorted,
                        source=str(path))


def save_feature_csv(table: FeatureTable, path: str | Path) -> Path:
    """Write ``table`` in the CSV layout ``load_feature_csv`` reads (one label column per labelled class)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    label_classes = [c for c in table.class_names if c != 'none']
    cols = [table.t_s[:, None], table.values]
    cols += [(table.labels == int(Interaction.from_label(c)))[:, None].astype(float) for c in label_classes]
    header = ','.join(['t_s', *table.names, *(f'label_{c}' for c in label_classes)])
    np.savetxt(path, np.hstack(cols), delimiter=',', header=header, comments='', fmt='%.9g')
    return path
