"""SysidSession (the node's logic) on a linear eq 11 plant with a fake clock: start, limits, aborts, result."""
from __future__ import annotations

import math

import numpy as np
import pytest

from hdi_detector.sysid import MrftConfig, PlantParams
from hdi_detector.sysid.plant_model import LinearPlantBank
from hdi_detector.sysid.session import Phase, SessionLimits, SysidSession

QDRONE = PlantParams(0.1415, 0.2776, 0.0224, 0.0656)
DT = 0.004   # 250 Hz mocap


def _fly(session: SysidSession, p: PlantParams, n_steps: int, rng, bias: float = 0.0, noise: float = 3e-4,
         gap_at: int | None = None):
    """Close the loop sample by sample at 250 Hz (the relay command applies over the next sample)."""
    plant = LinearPlantBank(p.k_eq, p.t1_s, p.t_prop_s, p.tau_s, DT)
    session.start(0.0)
    u, y, out = 0.0, 0.0, None
    for k in range(1, n_steps + 1):
        y = float(plant.step(u + bias)[0])
        t = k * DT
        if gap_at is not None and k >= gap_at:
            out = session.tick(t)
            if out is not None:
                return out
            continue
        out = session.update(t, -y + rng.normal(0, noise), received_s=t)
        session.tick(t)
        if out.ended:
            return out
        u = out.command
    return out


def test_hover_check_refuses_with_reasons():
    lim = SessionLimits()
    assert SysidSession.check_hover(lim, 10.0, None, 0.0, 0.0)[0] is False
    ok, why = SysidSession.check_hover(lim, 10.0, 9.0, 0.0, 0.0)
    assert not ok and 'old' in why
    ok, why = SysidSession.check_hover(lim, 10.0, 9.99, 0.5, 0.0)
    assert not ok and 'speed' in why
    ok, why = SysidSession.check_hover(lim, 10.0, 9.99, 0.0, 0.3)
    assert not ok and 'z error' in why
    assert SysidSession.check_hover(lim, 10.0, 9.99, float('nan'), 0.0)[0] is False
    assert SysidSession.check_hover(lim, 10.0, 9.99, 0.05, 0.02) == (True, 'hovering')


def test_full_run_identifies_and_ends_inactive():
    s = SysidSession(MrftConfig(h=5.0, beta=-0.5, noise_band=0.0015), SessionLimits(max_duration_s=10.0))
    out = _fly(s, QDRONE, 4000, np.random.default_rng(0), bias=0.5)
    assert out.ended and not out.active and not out.abort_reason
    assert s.phase is Phase.DONE
    assert s.elapsed_s == pytest.approx(10.0, abs=DT)
    res = s.finish()
    assert res.success, res.message
    errs = res.params.relative_errors(QDRONE)
    # One extra sample of loop delay is part of this loop (the command applies over the next sample),
    # and it belongs to the plant the relay sees: tau grows by about DT / 2 + DT.
    assert errs['k_eq'] < 0.05 and errs['t1_s'] < 0.05
    assert res.pd.kp > 0 and res.pd.kd > 0


def test_excursion_aborts_and_hands_back():
    # A relay far too strong for the limit: the first half-wave exceeds 5 cm.
    s = SysidSession(MrftConfig(h=40.0, beta=-0.5, noise_band=0.0015),
                     SessionLimits(max_duration_s=10.0, max_excursion_m=0.05))
    out = _fly(s, QDRONE, 4000, np.random.default_rng(1))
    assert out.ended and not out.active
    assert 'excursion' in out.abort_reason
    assert s.phase is Phase.ABORTED
    assert not s.finish().success


def test_measurement_gap_aborts():
    s = SysidSession(MrftConfig(h=5.0, beta=-0.5, noise_band=0.0015), SessionLimits(measurement_timeout_s=0.1))
    out = _fly(s, QDRONE, 1000, np.random.default_rng(2), gap_at=300)
    assert out is not None and out.ended and not out.active
    assert 'no z measurement' in out.abort_reason


def test_bad_samples_are_counted_not_used():
    s = SysidSession(MrftConfig(h=5.0, beta=-0.5), SessionLimits())
    s.start(0.0)
    assert s.update(0.004, 0.0).active
    s.update(0.008, math.nan)
    s.update(0.004, 0.01)          # stamp going backwards
    assert s.rejected_samples == 2
    assert len(s.record().t_s) == 1
    with pytest.raises(RuntimeError):
        s.start(0.1)
    assert s.abort('test').abort_reason == 'test'
    assert not s.update(0.02, 0.0).active   # not running any more: no override


def test_hover_motor_level_window_and_rejections():
    from hdi_detector.sysid.hover_level import HoverMotorLevel

    h = HoverMotorLevel(window_s=1.0)
    assert math.isnan(h.level)
    for k in range(300):
        h.add(k * 0.004, [0.55, 0.56, 0.55, 0.56])
    assert h.level == pytest.approx(0.555)
    assert h.span_s == pytest.approx(1.0, abs=0.005)
    h.add(0.0, [0.9] * 4)                 # older than the newest sample
    h.add(2.0, [float('nan')] * 4)
    assert h.rejected == 2
    h.add(5.0, [0.65] * 4)                # the old window slides out
    assert h.level == pytest.approx(0.65)
    with pytest.raises(ValueError):
        HoverMotorLevel(0.0)


def test_one_late_timer_tick_after_a_stall_does_not_abort():
    """A stalled node may run its timer before the measurements queued meanwhile: one tick past the timeout
    followed by a measurement is not a gap; two ticks in a row are."""
    s = SysidSession(MrftConfig(h=5.0, beta=-0.5), SessionLimits(measurement_timeout_s=0.1))
    s.start(0.0)
    s.update(0.004, 0.0, received_s=0.004)
    assert s.tick(0.5) is None               # the stale tick
    s.update(0.008, 0.0, received_s=0.5)     # the queued sample, processed right after
    assert s.tick(0.52) is None and s.running
    assert s.tick(0.7) is None               # a real gap: the first strike ...
    out = s.tick(0.72)                       # ... and the second
    assert out is not None and out.ended and 'no z measurement' in out.abort_reason
