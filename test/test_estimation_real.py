"""The estimator on the real QDrone IMU and motion capture (../shared/real_handover; issue 15 item 4).

The bounds are the figures of ``test/bench/bench_estimator_real.py`` (doc/estimation.md) with headroom
for nothing but the rounding: the recordings and the estimator are deterministic.
"""
from __future__ import annotations

import math
import sys

import pytest

from conftest import REAL_HANDOVER, REPO_ROOT, needs_real_handover

sys.path.insert(0, str(REPO_ROOT / 'test' / 'bench'))

DEG = math.radians(1.0)


@pytest.fixture(scope='module')
def pulls_recording():
    from bench_estimator_real import evaluate
    return evaluate(REAL_HANDOVER / 'qdrone_handover_2021-04-04_22-18-28.csv.gz')


@needs_real_handover
def test_real_imu_frames_are_body_flu(pulls_recording):
    """The inferred columns hold: gyro rates follow the motion capture's roll and pitch rates with gain 1, and
    the estimated world acceleration follows the motion capture position's second derivative."""
    r = pulls_recording
    assert all(r.rate_corr[:2] > 0.95), r.rate_corr
    assert all(abs(g - 1.0) < 0.06 for g in r.rate_gain[:3]), r.rate_gain
    assert all(r.accel_corr > 0.7), r.accel_corr   # the motion capture's world: right-handed, z up (ENU-like)
    assert 0.005 <= r.lag_s <= 0.015   # the motion capture arrives about 10 ms after the IMU sample
    assert len(r.segments.pulls) == 3


@needs_real_handover
def test_estimator_attitude_and_position_on_real_pulls(pulls_recording):
    """Hover and the three real pulls: the attitude within a degree, the position within millimetres."""
    r = pulls_recording
    assert r.counters == {}   # nothing rejected or handled specially: the data need no special case
    for seg, tilt_rms, tilt_max in (('hover', 0.45, 1.1), ('pulls', 0.6, 1.1)):
        q = r.table[seg]
        assert q['roll'][0] < 0.35 * DEG and q['pitch'][0] < 0.4 * DEG, (seg, q)
        assert q['tilt'][0] < tilt_rms * DEG and q['tilt'][1] < tilt_max * DEG, (seg, q)
        assert q['yaw'][0] < 0.1 * DEG and q['yaw'][1] < 0.6 * DEG, (seg, q)
        assert q['pos'][0] < 0.001 and q['pos'][1] < 0.003, (seg, q)
    # Half a second without motion capture: the real IMU's vibration and bias drift the position < 15 mm.
    for seg in ('hover', 'pulls'):
        assert r.dropout_count[seg] >= 4
        assert r.dropout[seg]['pos'][1] < 0.015 and r.dropout[seg]['yaw'][1] < 0.15 * DEG, r.dropout
    assert abs(r.yaw_drift_dps) < 0.1   # gyro z bias: IMU-only yaw drift well under the 1 deg/s assumed


@needs_real_handover
def test_estimator_on_the_crash_recording():
    """14-30-03: a wobbling hover (pitch to 27 deg), the motors cut, a crash. On the ground the attitude is
    exact; airborne the estimator is closer to the motion capture than the gyro alone (the two sensors
    disagree there: the motion capture's pitch rate is 1.85x the gyro's); the free fall is handled."""
    from bench_estimator_real import evaluate
    r = evaluate(REAL_HANDOVER / 'qdrone_handover_2021-04-04_14-30-03.csv.gz')
    ground = r.table['ground (motors off)']
    assert ground['roll'][0] < 0.1 * DEG and ground['pitch'][0] < 0.1 * DEG and ground['pos'][1] < 0.001
    assert r.rate_gain[1] > 1.5   # the disagreement the figures below come from
    assert r.table['hover']['pitch'][0] < r.gyro_only_rad[1]
    assert r.table['hover']['tilt'][0] < 4.5 * DEG and r.table['hover']['pos'][0] < 0.003
    assert r.counters.get('accel_free_fall', 0) > 200 and r.segments.free_fall is not None
