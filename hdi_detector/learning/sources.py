"""Load feature tables from CSV files, rosbag2 bags, or folders of either; split flights."""
from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from hdi_detector.features.table import DatasetError, FeatureTable, load_feature_csv


def is_bag(path: Path) -> bool:
    """A rosbag2 bag folder (metadata.yaml) or a single .mcap/.db3 file."""
    return (path.is_dir() and (path / 'metadata.yaml').is_file()) or path.suffix in ('.mcap', '.db3')


def expand_sources(paths: Iterable[str | Path]) -> list[Path]:
    """CSV files and bags named directly or found (sorted, one level of folders searched recursively)."""
    out: list[Path] = []
    for p in map(Path, paths):
        if not p.exists():
            raise DatasetError(f'{p}: no such file or folder')
        if p.suffix == '.csv' or is_bag(p):
            out.append(p)
        elif p.is_dir():
            found = sorted(q for q in p.rglob('*') if q.suffix == '.csv' or (q.is_dir() and is_bag(q)))
            out += [q for q in found if not any(parent in found for parent in q.parents)]
        else:
            raise DatasetError(f'{p}: not a feature-table CSV or a bag')
    return out


def load_tables(paths: Iterable[str | Path], rate_hz: float, feature_set: str = 'six_ez',
                normalisation_g: float = 1.0) -> list[FeatureTable]:
    """Feature tables of every source; bags go through ``hdi_detector.pipeline.features_from_bag``."""
    tables = []
    for p in expand_sources(paths):
        if p.suffix == '.csv':
            tables.append(load_feature_csv(p))
        else:
            from hdi_detector.pipeline import features_from_bag  # imports the estimator only when needed
            tables.append(features_from_bag(p, feature_set=feature_set, rate_hz=rate_hz,
                                            normalisation_g=normalisation_g))
    if not tables:
        raise DatasetError('no feature tables found in ' + ', '.join(map(str, paths)))
    return tables


def missing_features(tables: Iterable[FeatureTable], feature_sets: Iterable[str]) -> str | None:
    """Why ``tables`` cannot train every one of ``feature_sets`` (the first table lacking a feature), or None:
    asked before training starts, so a CSV without a column is one clear error, not a traceback mid-search."""
    from hdi_detector.features.definitions import feature_names
    for fs in dict.fromkeys(feature_sets):
        try:
            need = feature_names(fs)
        except ValueError as exc:
            return str(exc)
        for t in tables:
            if lacking := [n for n in need if n not in t.names]:
                return f'{t.source}: lacks feature(s) {lacking} of feature set {fs!r} (has {list(t.names)})'
    return None


def split_flights(tables: Sequence[FeatureTable], fractions: Sequence[float],
                  rng: np.random.Generator) -> list[list[FeatureTable]]:
    """Split whole flights into groups (e.g. train/val/test) of the given fractions, shuffled by ``rng``.

    Every group with a fraction > 0 gets at least one flight when there are enough flights.
    """
    order = rng.permutation(len(tables))
    counts = [int(round(f * len(tables))) for f in fractions]
    for i, f in enumerate(fractions):
        if f > 0 and counts[i] == 0 and sum(counts) < len(tables) - 1:
            counts[i] = 1
    counts[0] = len(tables) - sum(counts[1:])
    groups, start = [], 0
    for c in counts:
        groups.append([tables[i] for i in order[start:start + c]])
        start += c
    return groups


def split_tail(table: FeatureTable, fraction: float) -> tuple[FeatureTable, FeatureTable]:
    """(head, tail) of one flight in time; the tail holds ``fraction`` of the rows (inner validation)."""
    k = int(round(len(table) * (1.0 - fraction)))
    return table.rows(slice(0, k), 'head'), table.rows(slice(k, None), 'tail')
