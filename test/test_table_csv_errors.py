"""Issue 20 item 6: malformed feature-table CSVs given to train or evaluate are one clear line naming the file
(exit status 2), never a traceback and never a model: a label outside the classes (label_dance), a feature
column the feature set needs but the table lacks, values at 1e300, a one-row table."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hdi_detector.features.definitions import feature_names
from hdi_detector.features.table import DatasetError, FeatureTable, load_feature_csv, save_feature_csv

NAMES = feature_names('six_ez')


def _table(rows: int = 300) -> FeatureTable:
    rng = np.random.default_rng(7)
    labels = np.zeros(rows, dtype=np.int64)
    labels[100:160] = 2   # twist
    return FeatureTable(t_s=np.arange(rows) / 100.0, names=NAMES, values=0.5 + 0.1 * rng.standard_normal((rows, len(NAMES))),
                        labels=labels, class_names=('none', 'twist'))


def _edit(path: Path, header=lambda h: h, rows=lambda r: r) -> Path:
    lines = path.read_text().splitlines()
    path.write_text('\n'.join([header(lines[0]), *rows(lines[1:])]) + '\n')
    return path


def _drop_column(path: Path, column: str) -> Path:
    lines = [ln.split(',') for ln in path.read_text().splitlines()]
    k = lines[0].index(column)
    path.write_text('\n'.join(','.join(cells[:k] + cells[k + 1:]) for cells in lines) + '\n')
    return path


def _set_value(row: int, column: str, value: str):
    def edit(rows: list[str]) -> list[str]:
        cells = rows[row].split(',')
        cells[['t_s', *NAMES].index(column)] = value
        return [*rows[:row], ','.join(cells), *rows[row + 1:]]
    return edit


def _bad_tables(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    """name -> (CSV, what the one-line error must say)."""
    def fresh(name: str) -> Path:
        return save_feature_csv(_table(), tmp_path / f'{name}.csv')
    return {
        'label_dance': (_edit(fresh('dance'), header=lambda h: h.replace('label_twist', 'label_dance')),
                        "column label_dance: unknown interaction class 'dance'"),
        'missing_column': (_drop_column(fresh('nomotor'), 'motor_ccw'), "lacks feature(s) ['motor_ccw']"),
        'huge_value': (_edit(fresh('huge'), rows=_set_value(41, 'tilt_norm', '1e300')),
                       'tilt_norm is 1e+300 in data row 42'),
        'huge_time': (_edit(fresh('huge_t'), rows=_set_value(299, 't_s', '1e300')), 't_s reaches 1e+300 s'),
        'one_row': (_edit(fresh('one_row'), rows=lambda r: r[:1]), '1 data row(s); a flight table needs at least 2'),
        'no_row': (_edit(fresh('no_row'), rows=lambda r: []), '0 data row(s)'),
    }


@pytest.mark.parametrize('case', ['label_dance', 'huge_value', 'huge_time', 'one_row', 'no_row'])
def test_load_feature_csv_refuses_with_the_file_and_the_reason(tmp_path, case):
    path, why = _bad_tables(tmp_path)[case]
    with pytest.raises(DatasetError, match=str(path).replace('.', r'\.')) as err:
        load_feature_csv(path)
    assert why in str(err.value)


def test_a_good_table_round_trips(tmp_path):
    t = load_feature_csv(save_feature_csv(_table(), tmp_path / 'good.csv'))
    assert t.names == NAMES and len(t) == 300 and t.class_names == ('none', 'twist')


def test_missing_features_names_the_table_the_column_and_the_set(tmp_path):
    from hdi_detector.learning.sources import missing_features

    path, why = _bad_tables(tmp_path)['missing_column']
    table = load_feature_csv(path)
    assert missing_features([table], ['six']) == (
        f"{path}: lacks feature(s) ['motor_ccw'] of feature set 'six' (has {list(table.names)})")
    assert missing_features([table], ['two']) is None   # a set the table has
    assert 'unknown feature set' in missing_features([table], ['nine'])


@pytest.mark.parametrize('case', ['label_dance', 'missing_column', 'huge_value', 'one_row'])
def test_train_says_one_line_and_writes_no_model(tmp_path, capsys, case):
    from hdi_detector.learning.train_cli import main

    path, why = _bad_tables(tmp_path)[case]
    out = tmp_path / 'model.pt'
    assert main([str(path), '--out', str(out), '--trials', '0', '--epochs', '1', '--quiet']) == 2
    err = capsys.readouterr().err
    assert why in err and str(path) in err and 'Traceback' not in err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.parametrize('case', ['label_dance', 'huge_value', 'one_row'])
def test_evaluate_says_one_line(tmp_path, capsys, case):
    from hdi_detector.learning.evaluate_cli import main

    path, why = _bad_tables(tmp_path)[case]
    assert main([str(path)]) == 2
    err = capsys.readouterr().err
    assert why in err and 'Traceback' not in err and len(err.strip().splitlines()) == 1
