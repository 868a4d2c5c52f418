"""Estimator fusion and bad input: every bad sample is rejected or handled, counted, and never corrupts the state."""
from __future__ import annotations

import math

import numpy as np
import pytest

from hdi_detector.estimation import EVENT_REASONS, REJECTION_REASONS, Estimator, EstimatorOutput, EstimatorParams
from hdi_detector.estimation.offline import estimate_arrays
from hdi_detector.estimation.quaternion import euler_zyx_from_q
from hdi_detector.geometry import wrap_angle_array, yaw_of
from hdi_detector.testing.synthetic_flight import synthetic_flight

G = 9.81
LEVEL = (0.0, 0.0, G)
YAW0 = math.radians(40.0)
Q_YAW0 = (math.cos(YAW0 / 2), 0.0, 0.0, math.sin(YAW0 / 2))


def _clean_run(est: Estimator, n: int, bad: dict[int, tuple] | None = None) -> EstimatorOutput:
    """1 kHz IMU with a slow roll rate and mocap every 4th sample; ``bad[k]`` = extra calls injected before sample k.

    Each injected item is ('imu', stamp, gyro, accel) or ('mocap', stamp, position, q).
    """
    out = None
    for k in range(n):
        t = 1.0 + k * 1e-3
        for item in (bad or {}).get(k, ()):
            kind, *args = item
            assert (est.update_imu(*args) if kind == 'imu' else est.update_mocap(*args)) in (None, False)
        if k % 4 == 0:
            assert est.update_mocap(t, (0.5, -0.2, 1.0 + 0.1 * t), Q_YAW0)
        roll = 0.1 * math.sin(t)
        out = est.update_imu(t, (0.1 * math.cos(t), 0.001, 0.002), (0.0, G * math.sin(roll), G * math.cos(roll)))
        assert out is not None
    return out


def _same(a: EstimatorOutput, b: EstimatorOutput) -> None:
    for name in ('stamp_s', 'q_wxyz', 'position_m', 'velocity_mps', 'accel_world_mps2', 'angular_velocity_rps',
                 'mocap_age_s'):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


NAN = math.nan
INF = math.inf
BAD_INPUTS = {
    'imu_nonfinite': [('imu', 1.1005, (NAN, 0.0, 0.0), LEVEL), ('imu', 1.1005, (0.0, 0.0, 0.0), (0.0, INF, G)),
                      ('imu', NAN, (0.0, 0.0, 0.0), LEVEL)],
    'imu_out_of_range': [('imu', 1.1005, (80.0, 0.0, 0.0), LEVEL), ('imu', 1.1005, (0.0, 0.0, 0.0), (0.0, 0.0, 1e4))],
    'imu_duplicate_stamp': [('imu', 1.099, (5.0, 5.0, 5.0), (3.0, 3.0, 3.0))],   # same stamp as the last sample
    'imu_out_of_order': [('imu', 1.05, (5.0, 5.0, 5.0), (3.0, 3.0, 3.0))],
    'mocap_nonfinite': [('mocap', 1.1005, (NAN, 0.0, 0.0), Q_YAW0), ('mocap', 1.1005, (0.0, 0.0, 0.0),
                                                                    (INF, 0.0, 0.0, 0.0))],
    'mocap_bad_quaternion': [('mocap', 1.1005, (0.5, -0.2, 1.11), (0.0, 0.0, 0.0, 0.0))],
    'mocap_duplicate_stamp': [('mocap', 1.096, (9.0, 9.0, 9.0), (1.0, 0.0, 0.0, 0.0))],
    'mocap_out_of_order': [('mocap', 1.05, (9.0, 9.0, 9.0), (1.0, 0.0, 0.0, 0.0))],
    'mocap_from_future': [('mocap', 5.0, (9.0, 9.0, 9.0), (1.0, 0.0, 0.0, 0.0))],
    'mocap_outlier': [('mocap', 1.0985, (3.0, -0.2, 1.11), Q_YAW0), ('mocap', 1.0987, (0.5, -0.2, 1.11), (1, 0, 0, 0))],
}


@pytest.mark.parametrize('reason', sorted(BAD_INPUTS))
def test_bad_input_is_counted_and_leaves_state_untouched(reason: str) -> None:
    """Inject bad samples mid-run (at k=100; stale/outlier ones are timed for their case): the trajectory
    afterwards equals the clean run bit for bit, and the rejection is counted under its reason."""
    clean = _clean_run(Estimator(), 300)
    est = Estimator()
    # The outlier / duplicate items must come after the fix at 1.096 and before the next at 1.100.
    k = 99 if reason in ('mocap_outlier', 'mocap_duplicate_stamp') else 100
    dirty = _clean_run(est, 300, {k: BAD_INPUTS[reason]})
    _same(clean, dirty)
    assert est.rejections[reason] == len(BAD_INPUTS[reason])
    assert sum(est.rejections.values()) == len(BAD_INPUTS[reason])
    assert est.last_rejection == reason
    assert set(est.rejections) == set(REJECTION_REASONS) and set(est.events) == set(EVENT_REASONS)


def test_wrong_shapes_raise() -> None:
    est = Estimator()
    with pytest.raises(ValueError):
        est.update_imu(0.0, (0.0, 0.0), LEVEL)
    with pytest.raises(ValueError):
        est.update_mocap(0.0, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0))
    with pytest.raises(ValueError):
        EstimatorParams(beta=math.nan)
    with pytest.raises(ValueError):
        EstimatorParams(accel_min_mps2=5.0, accel_max_correction_mps2=4.0)


def test_initialises_from_accelerometer_and_waits_for_gravity() -> None:
    est = Estimator()
    assert est.update_imu(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.01)) is None  # no gravity direction yet
    assert est.rejections['imu_no_gravity_at_init'] == 1
    roll, pitch = math.radians(5.0), math.radians(-3.0)
    # Specific force of a body at rest with this roll/pitch: R^T [0, 0, g].
    acc = (-G * math.sin(pitch), G * math.sin(roll) * math.cos(pitch), G * math.cos(roll) * math.cos(pitch))
    out = est.update_imu(0.001, (0.0, 0.0, 0.0), acc)
    assert out is not None and est.initialised
    assert euler_zyx_from_q(out.q_wxyz) == pytest.approx([roll, pitch, 0.0], abs=1e-12)
    assert out.mocap_age_s == math.inf and not est.has_mocap
    assert np.allclose(out.accel_world_mps2, 0.0, atol=1e-12)


def test_yaw_initialised_from_mocap_that_came_first() -> None:
    est = Estimator()
    assert est.update_mocap(0.0, (1.0, 2.0, 3.0), Q_YAW0)
    out = est.update_imu(0.0005, (0.0, 0.0, 0.0), LEVEL)
    assert yaw_of(tuple(out.q_wxyz)) == pytest.approx(YAW0, abs=1e-12)
    assert out.position_m == pytest.approx([1.0, 2.0, 3.0]) and out.mocap_age_s == pytest.approx(0.0005)


def test_free_fall_skips_accelerometer_keeps_gyro() -> None:
    """Near free fall the accelerometer correction is skipped: the attitude follows the gyro alone."""
    est = Estimator()
    est.update_imu(0.0, (0.0, 0.0, 0.0), LEVEL)
    for k in range(1, 501):  # 0.5 s at 1 rad/s about body x with the accelerometer reading ~0
        out = est.update_imu(k * 1e-3, (1.0, 0.0, 0.0), (0.02, -0.01, 0.3))
    assert est.events['accel_free_fall'] == 500 and sum(est.rejections.values()) == 0
    assert euler_zyx_from_q(out.q_wxyz)[0] == pytest.approx(0.5, abs=1e-6)  # first-order integration
    # And an impact-size reading is not trusted either.
    est.update_imu(0.501, (0.0, 0.0, 0.0), (0.0, 200.0, 0.0))
    assert est.events['accel_high'] == 1


def test_imu_gap_is_not_integrated() -> None:
    est = Estimator(EstimatorParams(max_imu_jump_s=5.0))  # a gap below the corrupt-jump bound is taken at once
    est.update_imu(0.0, (0.0, 0.0, 0.0), LEVEL)
    est.update_imu(0.001, (0.0, 0.0, 0.0), LEVEL)
    out = est.update_imu(2.0, (3.0, 0.0, 0.0), LEVEL)  # 2 s gap with a big rate: integrating would roll 6 rad
    assert est.events['imu_gap'] == 1 and out is not None
    assert euler_zyx_from_q(out.q_wxyz) == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)
    assert est.update_imu(2.001, (0.0, 0.0, 0.0), LEVEL) is not None


def test_mocap_dropout_propagates_with_imu_and_reports_age() -> None:
    """Mocap stops: the estimate coasts on the IMU (a known 1 m/s^2 push along x), mocap_age_s grows, the timeout is
    counted once; mocap returns: the age drops and the position snaps back to the fixes."""
    est = Estimator()
    t = 0.0
    for k in range(1000):
        t = k * 1e-3
        if k % 4 == 0:
            est.update_mocap(t, (0.0, 0.0, 1.0), (1.0, 0.0, 0.0, 0.0))
        est.update_imu(t, (0.0, 0.0, 0.0), LEVEL)
    t_drop = t
    ages = []
    for k in range(1, 501):  # 0.5 s without mocap, accelerating at 1 m/s^2 up (vertical: no tilt illusion)
        out = est.update_imu(t_drop + k * 1e-3, (0.0, 0.0, 0.0), (0.0, 0.0, G + 1.0))
        ages.append(out.mocap_age_s)
    assert ages[-1] == pytest.approx(0.5 + (t_drop - 0.996), abs=1e-9)
    assert np.all(np.diff(ages) > 0) and est.events['mocap_timeout'] == 1
    assert out.position_m[2] == pytest.approx(1.0 + 0.5 * 0.5 ** 2, abs=1e-3)  # 1/2 a t^2
    assert out.velocity_mps[2] == pytest.approx(0.5, abs=1e-3)
    assert est.position_variance_m2() > 1e-4  # the covariance says it is uncertain now
    t_back = t_drop + 0.5005
    assert est.update_mocap(t_back, (0.0, 0.0, 1.0), Q_YAW0)  # stale-state fix: accepted without gating
    out = est.update_imu(t_back + 0.0005, (0.0, 0.0, 0.0), LEVEL)
    assert out.mocap_age_s == pytest.approx(0.0005, abs=1e-9)
    assert out.position_m[2] == pytest.approx(1.0, abs=0.01)
    assert yaw_of(tuple(out.q_wxyz)) == pytest.approx(YAW0, abs=1e-6)


def test_stale_fix_is_rejected() -> None:
    """A fix newer than the last one but older than the filter time by more than mocap_timeout_s (transport delay
    after a dropout) is rejected: applying it would pull the state back in time."""
    est = Estimator()
    est.update_mocap(0.0, (0.0, 0.0, 1.0), (1.0, 0.0, 0.0, 0.0))
    for k in range(300):
        out = est.update_imu(k * 1e-3, (0.0, 0.0, 0.0), LEVEL)
    before = est.update_imu(0.3, (0.0, 0.0, 0.0), LEVEL)
    assert not est.update_mocap(0.15, (5.0, 5.0, 5.0), Q_YAW0)
    assert est.rejections['mocap_stale'] == 1 and sum(est.rejections.values()) == 1
    after = est.update_imu(0.301, (0.0, 0.0, 0.0), LEVEL)
    assert after.mocap_age_s == pytest.approx(0.301) and np.array_equal(after.q_wxyz, before.q_wxyz)
    assert out.position_m[2] == pytest.approx(1.0, abs=1e-9) and after.position_m[2] == pytest.approx(1.0, abs=1e-9)


def test_outlier_streak_resets_onto_mocap() -> None:
    """Persistent disagreement means mocap is right (the vehicle was really moved): after the streak, reset."""
    params = EstimatorParams(mocap_outlier_reset_count=5)
    est = Estimator(params)
    for k in range(400):
        t = k * 1e-3
        if k % 4 == 0:
            est.update_mocap(t, (0.0, 0.0, 1.0), (1.0, 0.0, 0.0, 0.0))
        est.update_imu(t, (0.0, 0.0, 0.0), LEVEL)
    for j in range(5):
        t += 1e-3
        accepted = est.update_mocap(t, (2.0, 0.0, 1.0), (1.0, 0.0, 0.0, 0.0))
        assert accepted == (j == 4)
    assert est.rejections['mocap_outlier'] == 4 and est.events['mocap_reset'] == 1
    assert est.update_imu(t + 1e-4, (0.0, 0.0, 0.0), LEVEL).position_m[0] == pytest.approx(2.0, abs=1e-3)


def test_set_params_keeps_state() -> None:
    est = Estimator()
    _clean_run(est, 50)
    q_before = est.q_madgwick_wxyz
    est.set_params(EstimatorParams(beta=0.2, accel_noise_density=2.0))
    assert est.params.beta == 0.2 and np.array_equal(est.q_madgwick_wxyz, q_before)


def test_analytic_rotation_accuracy() -> None:
    """A known rotation (roll/pitch +-11 deg, yaw turning 0.3 rad/s) and a gentle path, BMI160-like noise with gyro
    bias: attitude, position, velocity and world acceleration match the analytic truth."""
    flight = synthetic_flight(np.random.default_rng(3), duration_s=8.0)
    est = Estimator()
    out = estimate_arrays(flight.imu_stamp_s, flight.gyro_rps, flight.accel_mps2, flight.mocap_stamp_s,
                          flight.mocap_position_m, flight.mocap_q_wxyz, estimator=est)
    assert len(out.stamp_s) == len(flight.imu_stamp_s) and sum(est.rejections.values()) == 0
    settled = out.stamp_s >= 1.0
    err = euler_zyx_from_q(out.q_wxyz) - flight.truth_rpy_rad
    err[:, 2] = wrap_angle_array(err[:, 2])
    rms_deg = np.degrees(np.sqrt(np.mean(err[settled] ** 2, axis=0)))
    assert rms_deg[0] < 1.5 and rms_deg[1] < 2.0  # the path's 0.4 m/s^2 accelerations bias Madgwick's tilt
    assert rms_deg[2] < 0.5
    pos_rms = np.sqrt(np.mean((out.position_m - flight.truth_position_m)[settled] ** 2))
    vel_rms = np.sqrt(np.mean((out.velocity_mps - flight.truth_velocity_mps)[settled] ** 2))
    acc_rms = np.sqrt(np.mean((out.accel_world_mps2 - flight.truth_accel_world_mps2)[settled] ** 2))
    assert pos_rms < 0.002 and vel_rms < 0.03 and acc_rms < 0.3
    assert np.all(out.mocap_age_s[settled] < 0.0045)


def test_clock_going_back_is_reanchored_not_fatal() -> None:
    """A simulator restart (stamps start again from 0) must not reject every sample forever: after clock_jump_count
    consecutive out-of-order samples time is re-anchored; fewer are plain out-of-order rejections."""
    est = Estimator()
    for k in range(500):
        t = 10.0 + k * 1e-3
        if k % 4 == 0:
            est.update_mocap(t, (0.0, 0.0, 1.0), Q_YAW0)
        est.update_imu(t, (0.0, 0.0, 0.0), LEVEL)
    outs = []
    for k in range(100):  # the clock restarts at 0
        t = k * 1e-3
        if k % 4 == 0:
            est.update_mocap(t, (0.0, 0.0, 1.0), Q_YAW0)
        outs.append(est.update_imu(t, (0.0, 0.0, 0.0), LEVEL))
    n = est.params.clock_jump_count
    assert all(o is None for o in outs[:n - 1]) and all(o is not None for o in outs[n - 1:])
    assert est.rejections['imu_out_of_order'] == n - 1 and est.events['clock_jump'] == 1
    assert outs[-1].mocap_age_s < 0.004  # mocap of the new time base accepted again
    assert outs[-1].position_m == pytest.approx([0.0, 0.0, 1.0], abs=1e-3)
    assert yaw_of(tuple(outs[-1].q_wxyz)) == pytest.approx(YAW0, abs=1e-6)


def test_one_corrupt_future_stamp_is_recovered() -> None:
    """A single far-future stamp is rejected and counted (it never becomes the filter time); the stream goes on
    without a gap or a clock jump (issue 20: one +1000 s stamp used to switch off every freshness check)."""
    est = Estimator()
    for k in range(100):
        est.update_imu(k * 1e-3, (0.0, 0.0, 0.0), LEVEL)
    assert est.update_imu(1e6, (0.0, 0.0, 0.0), LEVEL) is None
    assert est.rejections['imu_future_stamp'] == 1 and est.last_rejection == 'imu_future_stamp'
    outs = [est.update_imu(0.1 + k * 1e-3, (0.0, 0.0, 0.0), LEVEL) for k in range(100)]
    assert all(o is not None for o in outs) and outs[-1].stamp_s == pytest.approx(0.199)
    assert est.events['clock_jump'] == 0 and est.events['imu_gap'] == 0


def test_forward_jump_confirmed_by_the_stream_is_a_gap() -> None:
    """A real outage: the samples after it continue from the jumped stamp, so after imu_jump_count of them the
    jump is believed (a gap, not integrated across); the first few are rejected as possible corrupt stamps."""
    est = Estimator(EstimatorParams(imu_jump_count=5))
    for k in range(100):
        est.update_imu(k * 1e-3, (0.0, 0.0, 0.0), LEVEL)
    outs = [est.update_imu(5.0 + k * 1e-3, (0.0, 0.0, 0.0), LEVEL) for k in range(10)]
    assert [o is None for o in outs] == [True] * 4 + [False] * 6
    assert est.rejections['imu_future_stamp'] == 4 and est.events['imu_gap'] == 1
    # Zero and jumping-back stamps after that: old against the stream, rejected, the state untouched.
    assert est.update_imu(0.0, (0.0, 0.0, 0.0), LEVEL) is None and est.rejections['imu_out_of_order'] == 1
    # Two corrupt stamps far apart never confirm each other.
    assert est.update_imu(1e3, (0.0, 0.0, 0.0), LEVEL) is None
    assert est.update_imu(2e3, (0.0, 0.0, 0.0), LEVEL) is None
    assert est.update_imu(5.011, (0.0, 0.0, 0.0), LEVEL) is not None


def test_mocap_clock_going_back_is_judged_against_imu_time() -> None:
    """Mocap stamps restart while the IMU clock runs on: after the streak they are no longer 'out of order' but
    stale against the IMU time, and rejected as such (the clocks disagree; the IMU carries the state)."""
    est = Estimator(EstimatorParams(clock_jump_count=5))
    for k in range(200):
        t = 10.0 + k * 1e-3
        if k % 4 == 0:
            est.update_mocap(t, (0.0, 0.0, 1.0), Q_YAW0)
        est.update_imu(t, (0.0, 0.0, 0.0), LEVEL)
    for k in range(6):
        assert not est.update_mocap(k * 4e-3, (0.0, 0.0, 1.0), Q_YAW0)
    assert est.rejections['mocap_out_of_order'] == 4 and est.events['mocap_clock_jump'] == 1
    assert est.rejections['mocap_stale'] == 2
