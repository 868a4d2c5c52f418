"""Timeline extraction and the handover verdict on synthetic topic arrays."""
from __future__ import annotations

import numpy as np

from hdi_detector.rosio.bag import TopicArrays
from hdi_detector.interactions import Interaction
from hdi_detector.system.timeline import build_timeline, format_timeline, handover_verdict, label_segments, plot_flight


def topic(name: str, stamp_s, **fields) -> TopicArrays:
    stamp_s = np.asarray(stamp_s, dtype=float)
    return TopicArrays(name, 'x', stamp_s, stamp_s, {k: np.asarray(v) for k, v in fields.items()}, [])


def flight(release_at: float | None, confirm_at: float = 5.3, pull_at: float = 5.0):
    t = np.round(np.arange(0, 10, 0.01), 6)
    labels = np.where((t >= 2) & (t < 3), Interaction.TWIST, 0)
    labels = np.where((t >= pull_at) & (t < pull_at + 1), Interaction.PULL, labels)
    det_cls = np.where(t >= confirm_at - 0.05, Interaction.PULL, 0) * (t < 6.2)
    confirmed = (t >= confirm_at) & (t < 6.2)
    state = np.zeros_like(t, dtype=int)
    if release_at is not None:
        state[t >= confirm_at] = 1
        state[t >= release_at - 0.05] = 2
        state[t >= release_at] = 3
    return {
        'ground_truth/interaction': topic('gt', t, interaction=labels),
        'detection': topic('det', t, interaction=det_cls, confirmed=confirmed),
        'gripper/state': topic('gs', t, state=state),
    }


def test_label_segments():
    t = np.arange(8.0)
    segs = label_segments(t, [0, 1, 1, 0, 2, 2, 2, 0])
    assert [(s.interaction, s.start_s, s.end_s) for s in segs] == [(Interaction.PULL, 1.0, 2.0),
                                                                    (Interaction.TWIST, 4.0, 6.0)]
    assert label_segments(t[:0], []) == []


def test_handover_verdict_and_text():
    tl = build_timeline(flight(release_at=5.45))
    assert [c for _, c in tl.confirmed] == [Interaction.PULL]
    assert abs(tl.detection_latency_s(tl.pull_events[0]) - 0.3) < 1e-6
    ok, why = handover_verdict(tl)
    assert ok, why
    assert abs(tl.first_release_command_s - 5.40) < 1e-6
    text = format_timeline(tl)
    assert 'twist was NOT confirmed' in text and 'pull confirmed, 300 ms after onset' in text


def test_handover_verdict_failures():
    ok, why = handover_verdict(build_timeline(flight(release_at=None)))
    assert not ok and 'exactly one release' in why
    ok, why = handover_verdict(build_timeline(flight(release_at=5.8, confirm_at=5.7)))
    assert not ok and 'ms after the pull onset' in why
    ok, why = handover_verdict(build_timeline(flight(release_at=4.5, confirm_at=4.4)))
    assert not ok and 'before the pull began' in why


def test_plot_flight_writes_png(tmp_path):
    data = flight(release_at=5.45)
    n = len(data['detection'])
    data['detection'].fields['probabilities'] = np.tile([0.75, 0.25], (n, 1))
    data['detection'].fields['class_names'] = np.array([['none', 'pull']] * n, dtype=object)
    path = plot_flight(data, build_timeline(data), tmp_path / 'f.png')
    assert path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
