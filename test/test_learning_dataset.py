"""Feature tables: CSV I/O, resampling, windows, class weights, flight splits, mirroring, metrics."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import REAL_FLIGHTS, needs_real_flights
from hdi_detector.interactions import Interaction
from hdi_detector.features.table import DatasetError, FeatureTable, load_feature_csv, save_feature_csv
from hdi_detector.learning.dataset import class_index, class_weights, mirror_yaw, resample_table, windows
from hdi_detector.learning.metrics import event_metrics
from hdi_detector.learning.sources import split_flights, split_tail

NAMES = ('accel_norm_xy', 'tilt_norm', 'accel_tilt_angle_rad', 'yaw_rad', 'motor_cw', 'motor_ccw')


def _table(n: int = 1000, rate: float = 1000.0) -> FeatureTable:
    t = np.arange(n) / rate
    v = np.stack([np.sin(t + i) for i in range(len(NAMES))], axis=1)
    lab = np.where((t > 0.3) & (t < 0.6), int(Interaction.TWIST), 0)
    return FeatureTable(t, NAMES, v, lab, ('none', 'twist'), 'synthetic')


@needs_real_flights
def test_real_flight_csv_loads():
    tab = load_feature_csv(REAL_FLIGHTS / 'qdrone_twist_flight2.csv')
    assert tab.names == NAMES and tab.class_names == ('none', 'twist')
    assert len(tab) == 11169 and int(np.sum(tab.labels == int(Interaction.TWIST))) == 3126


def test_csv_round_trip_and_errors(tmp_path):
    tab = _table()
    path = save_feature_csv(tab, tmp_path / 'f.csv')
    back = load_feature_csv(path)
    np.testing.assert_allclose(back.values, tab.values, rtol=1e-8)
    np.testing.assert_array_equal(back.labels, tab.labels)
    bad = tmp_path / 'bad.csv'
    bad.write_text('t_s,accel_norm_xy,label_twist\n0.0,1.0,0\n0.0,1.0,0\n')
    with pytest.raises(DatasetError, match='increasing'):
        load_feature_csv(bad)
    bad.write_text('t_s,bogus\n0.0,1.0\n')
    with pytest.raises(DatasetError, match='unknown columns'):
        load_feature_csv(bad)
    with pytest.raises(DatasetError, match='lacks'):
        tab.select(['z_error_m'])


def test_resample_mean_last_and_gaps():
    tab = _table()
    t = np.r_[tab.t_s[:500], tab.t_s[700:]]  # a 200 ms gap
    tab = FeatureTable(t, tab.names, np.r_[tab.values[:500], tab.values[700:]], np.r_[tab.labels[:500], tab.labels[700:]],
                       tab.class_names)
    r = resample_table(tab, 100.0, 'mean')
    assert np.all(np.diff(r.t_s) > 0) and len(r) == 82  # 51 + 31 steps: the 19 empty ones are left out, not filled
    np.testing.assert_allclose(r.values[10], tab.values[91:101].mean(axis=0))  # rows in (0.09, 0.10]
    last = resample_table(tab, 100.0, 'last')
    np.testing.assert_allclose(last.values[10], tab.values[100])
    assert r.labels[40] == int(Interaction.TWIST)


def test_windows_weights_split_mirror():
    x, y = np.arange(100.0)[:, None], np.arange(100)
    xw, yw = windows(x, y, 30, 20)
    assert xw.shape == (5, 30, 1) and xw[-1, -1, 0] == 99  # the end is covered
    xw, _ = windows(x[:10], y[:10], 30, 20)
    assert xw.shape == (1, 10, 1)
    w = class_weights(np.array([0] * 90 + [1] * 10), 3, power=1.0)
    assert w[2] == 0.0 and w[1] / w[0] == pytest.approx(9.0)
    rng = np.random.default_rng(0)
    groups = split_flights([_table() for _ in range(10)], [0.7, 0.2, 0.1], rng)
    assert [len(g) for g in groups] == [7, 2, 1]
    head, tail = split_tail(_table(), 0.3)
    assert len(head) == 700 and len(tail) == 300
    tab = _table()
    m = mirror_yaw(tab)
    i, cw, ccw = NAMES.index('yaw_rad'), NAMES.index('motor_cw'), NAMES.index('motor_ccw')
    np.testing.assert_allclose(m.values[:, i] - np.median(tab.values[:, i]),
                               -(tab.values[:, i] - np.median(tab.values[:, i])))
    np.testing.assert_allclose(m.values[:, cw] - np.median(tab.values[:, cw]),
                               tab.values[:, ccw] - np.median(tab.values[:, ccw]))
    np.testing.assert_array_equal(m.values[:, 0], tab.values[:, 0])
    np.testing.assert_array_equal(class_index(np.array([0, 2, 1]), ('none', 'twist')), [0, 1, 0])


def test_event_metrics():
    rate = 100.0
    t = np.arange(1000) / rate
    true = np.zeros(1000, int)
    true[100:200] = int(Interaction.PULL)   # detected at step 110 (n = 5 -> confirmed at 114)
    true[500:600] = int(Interaction.TWIST)  # confirmed as PUSH: wrong class
    true[800:900] = int(Interaction.PULL)   # missed
    pred = np.zeros(1000, int)
    pred[110:150] = int(Interaction.PULL)
    pred[150:153] = int(Interaction.NONE)   # a flicker inside the pull ...
    pred[153:190] = int(Interaction.PULL)   # ... and its re-confirmation: a duplicate, not a false event
    pred[510:520] = int(Interaction.PUSH)
    pred[300:303] = int(Interaction.PULL)   # 3 steps: filtered out by n = 5
    pred[400:420] = int(Interaction.WIND)   # a false event outside any true event
    names = ('none', 'pull', 'twist', 'push', 'wind')
    ev = event_metrics(t, true, pred, 5, names, rate)
    per = ev.per_class()
    assert per['pull']['events'] == 2 and per['pull']['detected'] == 1
    assert per['pull']['latency_median_s'] == pytest.approx(0.14)
    assert per['twist']['detected'] == 0 and per['push']['false_events'] == 1 and per['wind']['false_events'] == 1
    assert ev.duplicates == 1
    assert ev.confusion[2, 3] == 1 and ev.confusion[1, 5] == 1 and ev.confusion[0, 4] == 1


def test_sim_platform_params_match_table2():
    from hdi_detector.learning.sim_data import platform_params
    pp = platform_params('qdrone')
    assert pp['k_eq'] == pytest.approx(0.1415, rel=1e-3) and pp['t_s'] == pytest.approx(0.2776, rel=1e-3)
