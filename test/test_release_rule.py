"""Release rule (ConfirmationGate), the offline handover outcome and the hover-trim features: pure logic."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from hdi_detector.detection.release_rule import ConfirmationGate, GateParams, make_gate
from hdi_detector.features.trim import DerivedFeatures, relative_columns
from hdi_detector.interactions import Interaction
from hdi_detector.system.handover_replay import (IN_TIME, KEPT, LATE, PREMATURE, false_confirmed_pulls,
                                                 handover_outcome, pull_windows)

NAMES = ('z_error_m', 'pull_accel_mps2')
PULL = int(Interaction.PULL)


def _run(gate, force, classes, confirmed, rate=100.0):
    out = []
    for k, (f, c, ok) in enumerate(zip(force, classes, confirmed)):
        out.append(gate.update(k / rate, (0.0, f), c, ok))
    return out


def test_warmup_withholds_every_class_after_start_and_reset():
    gate = ConfirmationGate('warmup', NAMES, 100.0, GateParams(warmup_s=0.5))
    twist, none = int(Interaction.TWIST), int(Interaction.NONE)
    # A run that began in the warm-up is never confirmed, however long it lasts ...
    res = _run(gate, [0.0] * 100, [twist] * 100, [True] * 100)
    assert not any(c for c, _ in res)
    # ... a run that begins after it is.
    cls = [twist] * 40 + [none] * 20 + [twist] * 40
    res = _run(gate, [0.0] * 100, cls, [c == twist for c in cls])
    assert [k for k, (c, _) in enumerate(res) if c][0] == 60 and [k for k, (_, nw) in enumerate(res) if nw] == [60]
    gate.reset()
    assert gate.update(5.0, (0.0, 0.0), int(Interaction.TWIST), True) == (False, False)


def test_pull_gate_needs_a_sustained_force_and_confirms_once():
    gate = ConfirmationGate('pull_gate', NAMES, 100.0, GateParams(warmup_s=0.0, sustain_s=0.1, min_pull_mps2=0.35,
                                                                 wind_k=0.0))
    force = [0.0] * 100 + [0.5] * 100
    res = _run(gate, force, [PULL] * 200, [k >= 50 for k in range(200)])
    first = [k for k, (c, _) in enumerate(res) if c][0]
    assert first == 109  # ten steps (0.1 s) at or above 0.35 m/s^2
    assert sum(nw for _, nw in res) == 1 and all(c for c, _ in res[first:])
    # A pull run that ends before the force holds is never confirmed; a short force spike does not do.
    gate.reset()
    spike = [0.0] * 60 + [2.0] * 5 + [0.0] * 35
    res = _run(gate, spike, [PULL] * 100, [True] * 100)
    assert not any(c for c, _ in res)


def test_wind_state_raises_the_bar_for_a_pull_in_gusts():
    """A 1.2 m/s^2 pull held 1 s passes in calm air; after 10 s of gusts with an RMS of 0.5 m/s^2 the bar is
    3.5 x 0.5 = 1.75 m/s^2, so the same pull is withheld while a 2.5 m/s^2 one passes. The pull itself does
    not raise the bar (the state is lagged by 1 s), and reset() keeps the state (the wind is the same)."""
    params = GateParams(warmup_s=0.0, sustain_s=0.2, min_pull_mps2=0.7, wind_k=3.5, wind_tau_s=10.0,
                        wind_attack_s=10.0, wind_lag_s=1.0, wind_min_s=0.0)
    rng = np.random.default_rng(4)

    def fly(gust_rms, pull_mps2):
        gate = ConfirmationGate('pull_gate', NAMES, 100.0, params)
        force = list(gust_rms * np.sqrt(2.0) * np.sin(np.arange(1500) * 0.37 + rng.uniform(0, 6)))
        force += [pull_mps2] * 100
        cls = [0] * 1500 + [PULL] * 100
        res = _run(gate, force, cls, [c == PULL for c in cls])
        return gate, [k for k, (c, _) in enumerate(res) if c]

    gate, passed = fly(0.0, 1.2)
    assert gate.pull_bar() == pytest.approx(0.7) and passed[0] == 1519
    gate, passed = fly(0.5, 1.2)
    assert gate.wind_rms() == pytest.approx(0.5, rel=0.05) and gate.pull_bar() == pytest.approx(1.75, rel=0.05)
    assert passed == []
    gate, passed = fly(0.5, 2.5)
    assert passed[0] == 1519
    gate.reset()
    assert gate.pull_bar() == pytest.approx(1.75, rel=0.05)
    # Without wind_k the bar is the calm one whatever the wind.
    calm = ConfirmationGate('pull_gate', NAMES, 100.0, GateParams(wind_k=0.0))
    _run(calm, [1.0, -1.0] * 500, [0] * 1000, [False] * 1000)
    assert calm.pull_bar() == pytest.approx(GateParams().min_pull_mps2)


def test_wind_state_rises_fast_ignores_touches_and_needs_history():
    """The shipped defaults: no pull in the first wind_lag_s + wind_min_s (the wind is not known yet); a
    gust picking up raises the bar within seconds (attack 2 s), a lull lowers it slowly (10 s); a twist's
    or a push's steps do not count as wind."""
    p = GateParams()
    assert p.wind_k > 0 and p.wind_min_s > 0
    gate = ConfirmationGate('pull_gate', NAMES, 100.0, p)
    res = _run(gate, [2.0] * 250, [PULL] * 250, [True] * 250)
    assert not any(c for c, _ in res)  # a 2 m/s^2 "pull" from the first step: never let out at start-up
    gate = ConfirmationGate('pull_gate', NAMES, 100.0, p)
    _run(gate, [0.05, -0.05] * 1000, [0] * 2000, [False] * 2000)           # 20 s calm
    assert gate.pull_bar() == pytest.approx(p.min_pull_mps2)
    _run(gate, [0.5, -0.5] * 300, [0] * 600, [False] * 600)               # 6 s of 0.5 m/s^2 gusts
    assert gate.wind_rms() > 0.45
    _run(gate, [0.05, -0.05] * 150, [0] * 300, [False] * 300)             # 3 s lull: the bar stays up
    assert gate.wind_rms() > 0.35
    # A twist shaking the force estimate after a long calm does not raise the bar.
    gate = ConfirmationGate('pull_gate', NAMES, 100.0, p)
    _run(gate, [0.05, -0.05] * 1000, [0] * 2000, [False] * 2000)
    twist = int(Interaction.TWIST)
    _run(gate, [1.0, -1.0] * 50 + [0.05, -0.05] * 100, [twist] * 100 + [0] * 200, [False] * 300)
    assert gate.pull_bar() == pytest.approx(p.min_pull_mps2)
    # The same shaking called wind (no touch) does.
    gate = ConfirmationGate('pull_gate', NAMES, 100.0, p)
    _run(gate, [0.05, -0.05] * 1000 + [1.0, -1.0] * 50 + [0.05, -0.05] * 100, [0] * 2300, [False] * 2300)
    assert gate.pull_bar() > p.min_pull_mps2 + 0.3


def test_wind_peak_holds_the_bar_after_a_strong_gust():
    """wind_peak_k: the bar is also wind_peak_k times the largest |force| of the lagged last wind_peak_s, so one
    strong gust in a quiet spell (its RMS still small) raises the bar for the next seconds, then it expires."""
    p = GateParams(wind_k=4.0, wind_peak_k=2.0, wind_peak_s=5.0, wind_lag_s=1.0, wind_min_s=0.0)
    gate = ConfirmationGate('pull_gate', NAMES, 100.0, p)
    force = [0.05, -0.05] * 1000 + [0.8] * 30 + [0.05, -0.05] * 100   # 20 s quiet, 0.3 s of 0.8 m/s^2, 2 s quiet
    _run(gate, force, [0] * len(force), [False] * len(force))
    assert gate.pull_bar() == pytest.approx(1.6)        # 2 x 0.8, above 4 x RMS
    _run(gate, [0.05, -0.05] * 300, [0] * 600, [False] * 600)   # 6 s later the peak has left the window
    assert gate.pull_bar() < 1.0


def test_gate_rules_need_their_channel():
    with pytest.raises(ValueError, match='pull_accel_mps2'):
        ConfirmationGate('pull_gate', ('z_error_m',), 100.0)
    assert make_gate('none', NAMES, 100.0) is None
    assert make_gate('auto', NAMES, 100.0).rule == 'pull_gate'
    assert make_gate('auto', ('z_error_m',), 100.0).rule == 'warmup'
    with pytest.raises(ValueError, match='release rule'):
        ConfirmationGate('bogus', NAMES, 100.0)


def _det(cls, confirmed, newly=False, consecutive=10):
    return SimpleNamespace(interaction=cls, confirmed=confirmed, newly_confirmed=newly, consecutive_steps=consecutive)


def test_handover_outcome_by_the_gripper_state_machine():
    t = np.arange(0, 10.0, 0.01)
    labels = np.where((t >= 5.0) & (t < 6.0), PULL, 0)
    assert pull_windows(t, labels) == [(5.0, t[599])]
    none = [_det(0, False)] * len(t)
    out = handover_outcome(t, none, None, labels, 8)
    assert out.outcome == KEPT and out.pull_missed
    # As a detector emits them: the pull is the likeliest class for n - 1 unconfirmed steps first (the gripper
    # counts the pull steps it saw itself, issue 20), confirmed at k = 530 (5.30 s).
    def pull_run(k0, k1):
        return [_det(PULL, k >= k0 + 7, newly=(k == k0 + 7), consecutive=k - k0 + 1) if k0 <= k < k1
                else _det(0, False) for k in range(len(t))]
    dets = pull_run(523, 600)
    out = handover_outcome(t, dets, np.zeros((len(t), 3)), labels, 8, budget_s=0.5)
    assert out.outcome == IN_TIME and out.latency_s == pytest.approx(0.3) and out.release_s == pytest.approx(5.3)
    assert handover_outcome(t, dets, None, labels, 8, budget_s=0.2).outcome == LATE
    early = pull_run(193, 230)
    out = handover_outcome(t, early, None, labels, 8)
    assert out.outcome == PREMATURE and out.release_s == pytest.approx(2.0)
    assert false_confirmed_pulls(t, early, labels) == [pytest.approx(2.0)]
    assert false_confirmed_pulls(t, early, labels, skip_s=3.0) == []
    # Not hovering (1 m/s): the gripper's hover rule refuses, the cup is kept.
    out = handover_outcome(t, early, np.ones((len(t), 3)), labels, 8)
    assert out.outcome == KEPT and out.refusals.get('not_hovering') == 1
    # An unconfirmed run (fewer steps than n) never releases.
    out = handover_outcome(t, [_det(PULL, True, consecutive=3)] * len(t), None, labels, 8)
    assert out.outcome == KEPT


def test_hover_trim_removes_offsets_and_force_estimate_sees_a_pull():
    rng = np.random.default_rng(0)
    n = 2000
    t = np.arange(n) / 100.0
    yaw = -0.06 + 0.002 * rng.standard_normal(n)
    cw = 0.53 + 0.002 * rng.standard_normal(n)
    ccw = 0.57 + 0.002 * rng.standard_normal(n)
    twist = (t > 10) & (t < 11.5)
    yaw[twist] += 0.2
    rel = relative_columns(t, yaw, cw, ccw, np.full(n, 0.2), np.full(n, 0.02), 100.0)
    after = t > 2.0
    assert abs(np.median(np.asarray(rel['yaw_rel_rad'])[after & ~twist])) < 0.005
    assert abs(np.median(np.asarray(rel['motor_cw_rel'])[after])) < 0.005
    assert abs(np.median(np.asarray(rel['motor_ccw_rel'])[after])) < 0.005
    assert np.median(np.asarray(rel['yaw_rel_rad'])[twist]) > 0.18  # the twist is not learnt away
    # Thrust 10 % above the hover trim while the vehicle does not accelerate: an external downward force of
    # about g * 0.1 (0.98 m/s^2) pulls on it.
    d = DerivedFeatures(100.0)
    pull = []
    for k in range(n):
        u = 0.55 * (np.sqrt(1.1) if t[k] > 10.0 else 1.0)
        pull.append(d.update(t[k], 0.1, 0.0, 0.0, u, u, 0.0, 0.0)[4])
    pull = np.asarray(pull)
    assert abs(pull[(t > 2) & (t < 10)]).max() < 1e-6
    assert pull[t > 10.5].min() == pytest.approx(0.1 * 9.80665, rel=0.02)


def test_widened_network_ignores_the_added_input_and_gates_live(tmp_path):
    import torch

    from hdi_detector.detection import StreamingDetector
    from hdi_detector.artifact.pt import load_artifact, save_artifact
    from hdi_detector.learning.widen import widen
    art = load_artifact(None)
    model, meta = widen(art, 'six_ezf', 'widened-test')
    save_artifact(tmp_path / 'w.pt', model, meta)
    wide = load_artifact(tmp_path / 'w.pt')
    rng = np.random.default_rng(3)
    x = rng.normal(size=(1, 50, len(art.feature_names))).astype(np.float32)
    extra = rng.normal(size=(1, 50, 1)).astype(np.float32) * 10.0
    pos = wide.feature_names.index('pull_accel_mps2')
    xw = np.insert(x, pos, extra[..., 0], axis=2)
    with torch.no_grad():
        a, _ = art.model(torch.from_numpy(x))
        b, _ = wide.model(torch.from_numpy(xw))
    np.testing.assert_allclose(a.numpy(), b.numpy(), atol=1e-5)
    assert StreamingDetector(wide, 8, 0.1, release_rule='auto').release_rule == 'pull_gate'
