"""label_flights: ranges by hand or from a button recorded in flight -> the labels `train` reads."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hdi_detector.interactions import Interaction
from hdi_detector.labelling.cli import main as label_main
from hdi_detector.labelling.ranges import (LabelError, LabelRange, check_ranges, label_timeline, labels_at,
                                           load_ranges_file, parse_range, ranges_from_button)
from hdi_detector.pipeline import label_steps

ROOT = Path(__file__).resolve().parents[1]
PULL_BAG = ROOT / 'bags' / 'pull'
PULL, TWIST = Interaction.PULL, Interaction.TWIST


def test_parse_and_load_ranges(tmp_path):
    assert parse_range('12.5:14:pull') == LabelRange(12.5, 14.0, PULL)
    for bad, why in (('12.5-14:pull', 'START:END:CLASS'), ('a:2:pull', 'numbers'), ('3:2:pull', 'end 2 before'),
                     ('1:2:hug', "unknown interaction class 'hug'"), ('1:2:none', 'outside every range')):
        with pytest.raises(LabelError, match=why):
            parse_range(bad)
    f = tmp_path / 'l.yaml'
    f.write_text('ranges:\n  - {start_s: 1.0, end_s: 2.0, class: twist}\n  - {start_s: 3, end_s: 4, class: pull}\n')
    assert load_ranges_file(f) == [LabelRange(1.0, 2.0, TWIST), LabelRange(3.0, 4.0, PULL)]
    f.write_text('- {start_s: 1.0, class: twist}\n')
    with pytest.raises(LabelError, match='entry 0 needs start_s, end_s and class'):
        load_ranges_file(f)
    with pytest.raises(LabelError, match='ranges overlap'):
        check_ranges([LabelRange(1, 3, PULL), LabelRange(2, 4, TWIST)])


def test_button_presses_become_ranges():
    t = np.arange(0.0, 10.0, 0.01)
    pressed = ((t >= 2.0) & (t < 3.0)) | ((t >= 3.05) & (t < 3.5)) | ((t >= 6.0) & (t < 6.03)) | (t >= 8.0)
    got = ranges_from_button(t, pressed, PULL, debounce_s=0.1, min_duration_s=0.1, lead_s=0.2)
    # 2..3 and 3.05..3.5 merge (a 0.05 s bounce); 6.0..6.03 is dropped (too short); held to the end from 8 s
    assert [(round(r.start_s, 6), round(r.end_s, 6)) for r in got] == [(1.8, 3.5), (7.8, 9.99)]
    assert all(r.interaction == PULL for r in got)
    assert ranges_from_button(t, np.zeros_like(t), PULL) == []


def test_timeline_and_labels_at_agree_with_how_train_reads_labels():
    ranges = [LabelRange(2.0, 3.0, PULL), LabelRange(5.0, 6.5, TWIST)]
    stamps, classes = label_timeline(ranges, 0.0)
    assert stamps.tolist() == [0.0, 2.0, 3.0, 5.0, 6.5] and classes.tolist() == [0, 1, 0, 2, 0]
    t = np.round(np.arange(0.0, 8.0, 0.01), 9)
    np.testing.assert_array_equal(label_steps(t, stamps, classes), labels_at(t, ranges))


def _copy_with_button(src: Path, dst: Path, presses: list[tuple[float, float]]) -> None:
    """``src`` plus a std_msgs/Bool button at 50 Hz, held during ``presses`` (seconds from the first IMU stamp)."""
    from hdi_detector.rosio.bag import BagWriter, read_bag, typestore
    from hdi_detector.rosio.bag import iter_messages as iter_bag
    from hdi_detector.rosio.stamps import stamp_ns
    imu = read_bag(src, topics=['imu/data_raw'], fields=['header.stamp'])['imu/data_raw']
    t0, offset = float(imu.stamp_s[0]), float(np.median(imu.stamp_s - imu.recv_s))
    bool_type = typestore().types['std_msgs/msg/Bool']
    with BagWriter(dst) as w:
        for rec in iter_bag(src):
            if rec.topic.lstrip('/') != 'ground_truth/interaction':    # a real flight has no ground truth
                w.write(rec.topic, rec.msgtype, rec.data, rec.stamp_ns)
        for s in np.arange(0.0, float(imu.stamp_s[-1] - t0), 0.02):
            held = any(a <= s < b for a, b in presses)
            w.write('/hdi/label_button', 'std_msgs/msg/Bool', bool_type(data=held), stamp_ns(t0 + s - offset))


def test_a_bag_labelled_by_hand_trains(tmp_path, capsys):
    from hdi_detector.learning.sources import load_tables
    out = tmp_path / 'pull_labelled'
    assert label_main([str(PULL_BAG), '--out', str(out), '--range', '4.0:5.5:pull', '--range', '8:9:twist',
                       '--replace']) == 0
    assert '2 interaction(s)' in capsys.readouterr().out
    table = load_tables([out], rate_hz=100.0)[0]
    t = table.t_s - table.t_s[0]
    expected = labels_at(t + 0.0, [LabelRange(4.0, 5.5, PULL), LabelRange(8.0, 9.0, TWIST)])
    # feature steps start with the first state, a few ms after the first IMU stamp: compare away from the edges
    edges = np.zeros(len(t), bool)
    for e in (4.0, 5.5, 8.0, 9.0):
        edges |= np.abs(t - e) < 0.05
    np.testing.assert_array_equal(table.labels[~edges], expected[~edges])
    assert set(table.class_names) >= {'none', 'pull', 'twist'}
    # the input had labels: without --replace it is refused, and an existing output is never overwritten
    assert label_main([str(PULL_BAG), '--out', str(tmp_path / 'x'), '--range', '1:2:pull']) == 2
    assert label_main([str(PULL_BAG), '--out', str(out), '--range', '1:2:pull', '--replace']) == 2
    assert 'already has /ground_truth/interaction' in capsys.readouterr().err


def test_a_bag_labelled_from_its_button_topic(tmp_path):
    from hdi_detector.learning.sources import load_tables
    flight = tmp_path / 'flight'
    _copy_with_button(PULL_BAG, flight, [(3.0, 4.5), (7.0, 7.6)])
    out = tmp_path / 'flight_labelled'
    assert label_main([str(flight), '--out', str(out), '--button', '/hdi/label_button=pull']) == 0
    table = load_tables([out], rate_hz=100.0)[0]
    t = table.t_s - table.t_s[0]
    on = table.labels == int(PULL)
    assert on.any() and set(np.unique(table.labels)) <= {0, int(PULL)}
    # each press is labelled to the button's 50 Hz resolution
    for a, b in ((3.0, 4.5), (7.0, 7.6)):
        inside = (t > a + 0.05) & (t < b - 0.05)
        assert on[inside].all(), (a, b)
    assert not on[(t < 2.9) | ((t > 4.6) & (t < 6.9)) | (t > 7.7)].any()


def test_a_csv_gets_label_columns(tmp_path):
    from hdi_detector.features.table import FeatureTable, load_feature_csv, save_feature_csv
    t = np.arange(0.0, 10.0, 0.01) + 100.0
    table = FeatureTable(t_s=t, names=('z_error_m',), values=np.zeros((len(t), 1)), labels=np.zeros(len(t), np.int64),
                         class_names=('none',), source='x')
    src = save_feature_csv(table, tmp_path / 'f.csv')
    out = tmp_path / 'f_labelled.csv'
    assert label_main([str(src), '--out', str(out), '--range', '2:3:twist']) == 0
    got = load_feature_csv(out)
    assert got.class_names == ('none', 'twist')
    np.testing.assert_array_equal(got.labels, labels_at(t - 100.0, [LabelRange(2.0, 3.0, TWIST)]))
    assert label_main([str(src), '--out', str(tmp_path / 'g.csv'), '--button', 'b=pull']) == 2
