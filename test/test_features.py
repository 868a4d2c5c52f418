"""Feature equations and the stamp-driven fixed-rate extractor."""
from __future__ import annotations

import math

import numpy as np
import pytest

from hdi_detector.features import FEATURE_SETS, FeatureExtractor
from hdi_detector.features.compute import compute_features, step_features
from hdi_detector.features.state_pairing import StatePairer


def _q_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """[w, x, y, z] of ZYX Euler angles (body FLU -> world ENU)."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2), math.sin(pitch / 2),
                              math.cos(yaw / 2), math.sin(yaw / 2))
    return np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


def test_feature_equations():
    q = np.stack([_q_rpy(0.0, 0.0, 0.0), _q_rpy(math.radians(10), 0.0, 0.3), _q_rpy(0.0, math.radians(5), 0.0)])
    a = np.array([[0.0, 0.0, 0.0], [0.0, 2.0, 0.0], [-3.0, -4.0, 1.0]])
    p = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.8], [0.0, 0.0, 1.2]])
    sp = np.array([[0.0, 0.0, 1.0]] * 3)
    u = np.array([[0.5, 0.5, 0.5, 0.5], [0.1, 0.2, 0.3, 0.4], [1.0, 0.0, 1.0, 0.0]])
    f = compute_features(a, q, p, sp, np.array([0.0, 0.5, math.pi - 0.1]), u, normalisation_g=2.0)
    np.testing.assert_allclose(f['accel_norm_xy'], [0.0, 2.0, 5.0])
    np.testing.assert_allclose(f['tilt_norm'], [0.0, math.sin(math.radians(10)), math.sin(math.radians(5))], atol=1e-12)
    np.testing.assert_allclose(f['yaw_rad'], [0.0, 0.2, math.pi - 0.1], atol=1e-12)
    np.testing.assert_allclose(f['motor_cw'], [0.5, 0.2, 1.0])
    np.testing.assert_allclose(f['motor_ccw'], [0.5, 0.3, 0.0])
    np.testing.assert_allclose(f['z_error_m'], [0.0, 0.4, -0.4])
    for k in range(3):
        one = step_features(a[k], q[k], p[k], sp[k], [0.0, 0.5, math.pi - 0.1][k], u[k], 2.0)
        for name, value in one.items():
            assert value == pytest.approx(f[name][k], abs=1e-12), name
    assert np.all((f['accel_tilt_angle_rad'] >= 0) & (f['accel_tilt_angle_rad'] <= math.pi))
    # a is world-frame and eta body-frame (the authors' mixed-frame definition). Roll +10 deg about body x
    # puts the world z axis at body +y (eta = (0, sin 10 deg)), the same direction as a = (0, 2): angle 0.
    assert f['accel_tilt_angle_rad'][1] == pytest.approx(0.0, abs=1e-9)
    # Pitch +5 deg: eta = (-sin 5 deg, 0), direction pi; a = (-3, -4): |atan2(-4, -3) - pi| wrapped.
    assert f['accel_tilt_angle_rad'][2] == pytest.approx(2 * math.pi - abs(math.atan2(-4, -3) - math.pi), abs=1e-9)


def _feed(ext: FeatureExtractor, t_end: float = 0.5, imu_hz: float = 1000.0, motor_hz: float = 500.0):
    steps = []
    n = int(round(t_end * imu_hz))
    ext.update_setpoint(0.0, [0.0, 0.0, 1.0], 0.0)
    for i in range(n + 1):
        t = i / imu_hz
        if i % int(imu_hz / motor_hz) == 0:
            ext.update_motors(t, [0.5, 0.6, 0.5, 0.6])
        steps += ext.update_state_arrays(t, _q_rpy(0.0, 0.0, 0.0), [0.0, 0.0, 1.0 - 0.1 * t],
                                         [math.sin(40 * t), 0.0, 0.0])
    return steps


def test_extractor_fixed_rate_and_averaging():
    ext = FeatureExtractor('six_ez', rate_hz=100.0, normalisation_g=2.0)
    steps = _feed(ext)
    stamps = np.array([s.stamp_s for s in steps])
    np.testing.assert_allclose(stamps, np.arange(len(steps)) * 0.01, atol=1e-12)
    # Boundaries 0.00 .. 0.49: the setpoint is sent once, so each step waits for the state after it.
    assert len(steps) == 50 and steps[0].names == FEATURE_SETS['six_ez']
    # accel is the mean over (b - 10 ms, b] of the 1 kHz samples.
    b = stamps[20]
    ts = b - np.arange(10) / 1000.0
    assert steps[20].values[0] == pytest.approx(abs(np.mean(np.sin(40 * ts))), abs=1e-9)
    # z error uses the state at b and G.
    assert steps[20].values[6] == pytest.approx(0.1 * b * 2.0, abs=1e-9)
    assert steps[20].values[4] == pytest.approx(0.5) and steps[20].values[5] == pytest.approx(0.6)


@pytest.mark.parametrize('rate_hz', [50.0, 100.0, 250.0])
def test_extractor_rates(rate_hz):
    steps = _feed(FeatureExtractor('six', rate_hz=rate_hz))
    assert len(steps) == int(round(0.5 * rate_hz))


def test_extractor_rejections_and_gaps():
    ext = FeatureExtractor('six_ez', rate_hz=100.0)
    q = _q_rpy(0, 0, 0)
    assert ext.update_state_arrays(0.0, q, [0, 0, 1], [0, 0, 0]) == []
    assert ext.rejections == {}
    # No setpoint yet: the boundary is skipped, counted.
    ext.update_motors(0.0, [0.5] * 4)
    assert ext.update_state_arrays(0.011, q, [0, 0, 1], [0, 0, 0]) == []
    assert ext.rejections['no_setpoint'] >= 1
    ext.update_setpoint(0.011, [0, 0, 1], 0.0)
    assert ext.update_state_arrays(0.005, q, [0, 0, 1], [0, 0, 0]) == []  # out of order
    assert ext.rejections['out_of_order_state'] == 1
    assert ext.update_state_arrays(0.012, [np.nan, 0, 0, 0], [0, 0, 1], [0, 0, 0]) == []
    assert ext.rejections['non_finite_state'] == 1
    ext.update_motors(0.015, [0.5] * 4)
    steps = ext.update_state_arrays(0.021, q, [0, 0, 1], [0, 0, 0])
    assert [round(s.stamp_s, 6) for s in steps] == [0.02]
    # A 1 s gap in the state stream: boundaries in it are skipped, not filled with the held state.
    ext.update_motors(1.02, [0.5] * 4)
    steps = ext.update_state_arrays(1.021, q, [0, 0, 1], [0, 0, 0])
    assert len(steps) <= 5 and ext.rejections['stale_state'] >= 90
    with pytest.raises(ValueError):
        ext.normalisation_g = 0.0
    with pytest.raises(ValueError):
        FeatureExtractor('seven')


def test_extractor_independent_of_arrival_of_later_inputs():
    """Motor commands stamped after a boundary but arriving before the closing state do not change it."""
    a, b = FeatureExtractor('six', 100.0), FeatureExtractor('six', 100.0)
    q = _q_rpy(0.1, 0, 0)
    for ext in (a, b):
        ext.update_setpoint(0.0, [0, 0, 1], 0.0)
        ext.update_motors(0.0, [0.1, 0.2, 0.3, 0.4])
        ext.update_state_arrays(0.009, q, [0, 0, 1], [1, 0, 0])
        ext.update_state_arrays(0.010, q, [0, 0, 1], [1, 0, 0])
    b.update_motors(0.0105, [0.9, 0.9, 0.9, 0.9])  # later command, arrives early
    sa = a.update_state_arrays(0.011, q, [0, 0, 1], [1, 0, 0])
    sb = b.update_state_arrays(0.011, q, [0, 0, 1], [1, 0, 0])
    np.testing.assert_array_equal(sa[0].values, sb[0].values)


def test_extractor_waits_for_held_inputs_of_the_boundary():
    """On the boundary's own state, a step whose motor command stamped b is not in yet waits for the next state."""
    q = _q_rpy(0.0, 0.0, 0.0)
    ext = FeatureExtractor('six', 100.0)
    ext.update_setpoint(0.0, [0, 0, 1], 0.0)
    ext.update_motors(0.0, [0.1] * 4)
    assert [s.stamp_s for s in ext.update_state_arrays(0.0, q, [0, 0, 1], [0, 0, 0])] == [0.0]
    ext.update_setpoint(0.010, [0, 0, 1], 0.0)
    assert ext.update_state_arrays(0.010, q, [0, 0, 1], [0, 0, 0]) == []  # motors at 0.010 still to come
    ext.update_motors(0.010, [0.7] * 4)                                     # arrives late, still counts
    steps = ext.update_state_arrays(0.011, q, [0, 0, 1], [5, 0, 0])
    assert [round(s.stamp_s, 6) for s in steps] == [0.01]
    assert steps[0].values[4] == 0.7 and steps[0].values[0] == 0.0   # the 0.011 state is not in step 0.010


def test_extractor_emits_on_the_boundary_state():
    """A state stamped on a boundary closes it at once; off the grid, the first state after closes it.

    Both give the same values: the latest state <= b and the mean acceleration over (b - period, b]."""
    q = _q_rpy(0.0, 0.0, 0.0)
    on, off = FeatureExtractor('six_ez', 250.0), FeatureExtractor('six_ez', 250.0)
    got_on, got_off = [], []
    for i in range(1, 41):  # 1 kHz: every 4th state is on the 4 ms grid
        t = i / 1000.0
        a = [0.1 * i, 0.0, 0.0]
        for ext in (on, off):
            ext.update_setpoint(t, [0, 0, 1], 0.0)
            ext.update_motors(t, [0.5] * 4)
        closed = on.update_state_arrays(t, q, [0, 0, 1 - t], a)
        got_on += [(i, s) for s in closed]
        if i % 4 == 0:
            assert [round(s.stamp_s, 6) for s in closed] == [round(t, 6)]  # at once, no wait for t + 1 ms
        # The same stream shifted 0.5 ms off the grid: b closes on the first state after it.
        closed = off.update_state_arrays(t + 0.0005, q, [0, 0, 1 - t], a)
        got_off += [(i, s) for s in closed]
    for (i, s), (j, s_off) in zip(got_on[1:], got_off[1:]):
        k = round(s.stamp_s * 1000)
        assert i == k and j == k  # the boundary state itself / the next one (k + 0.5 ms)
        assert s.values[0] == pytest.approx(np.mean([0.1 * m for m in range(k - 3, k + 1)]))
        assert s_off.values[0] == pytest.approx(np.mean([0.1 * m for m in range(k - 4, k)]))
        assert s.values[6] == pytest.approx(k / 1000.0)


def test_state_pairer():
    pr = StatePairer(max_wait_s=0.002)
    assert pr.add_odom(1.000, [0, 0, 1], [1, 0, 0, 0]) == []
    assert pr.add_odom(1.001, [0, 0, 1], [1, 0, 0, 0]) == []
    assert pr.add_accel(1.001, [0.1, 0, 0]) == []          # 1.000 is still waiting for its accel
    out = pr.add_accel(1.000, [0.2, 0, 0])                  # now both, in stamp order
    assert [round(s.stamp_s, 3) for s in out] == [1.0, 1.001] and out[0].accel_world_mps2[0] == 0.2
    # 1.002's accel is lost: given up once a pair 3 ms newer completes; a late half is then dropped.
    assert pr.add_odom(1.002, [0, 0, 1], [1, 0, 0, 0]) == []
    assert pr.add_odom(1.005, [0, 0, 1], [1, 0, 0, 0]) == []
    out = pr.add_accel(1.005, [0, 0, 0])
    assert [round(s.stamp_s, 3) for s in out] == [1.005] and pr.dropped == 1
    assert pr.add_accel(1.002, [0, 0, 0]) == [] and pr.dropped == 2
