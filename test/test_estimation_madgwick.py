"""The scalar Madgwick step equals ahrs.filters.Madgwick.updateIMU (ahrs 0.4.0) on the same input, to 1e-9."""
from __future__ import annotations

import math

import numpy as np
import pytest
from ahrs.common.orientation import acc2q
from ahrs.filters import Madgwick

from hdi_detector.estimation import madgwick_update_imu, quat_from_accel
from hdi_detector.estimation.madgwick import quat_from_euler_zyx
from hdi_detector.estimation.quaternion import euler_zyx_from_q, rotate_about_world_z
from hdi_detector.geometry import yaw_of


def _random_imu(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gyro (rad/s), accel (m/s^2, gravity + motion), irregular dt (s) like a jittery 1 kHz stream."""
    t = np.arange(n) * 1e-3
    gyro = np.c_[0.8 * np.sin(3.0 * t), 0.5 * np.cos(2.0 * t), 0.3 * np.sin(1.3 * t)] + rng.normal(0, 0.05, (n, 3))
    accel = np.array([0.0, 0.0, 9.81]) + rng.normal(0, 1.5, (n, 3))
    dt = 1e-3 + rng.uniform(-2e-4, 2e-4, n)
    return gyro, accel, dt


@pytest.mark.parametrize('beta', [0.033, 0.1, 0.5])
def test_equals_ahrs_update_imu(beta: float) -> None:
    rng = np.random.default_rng(42)
    gyro, accel, dt = _random_imu(rng, 3000)
    # ahrs takes (q, gyr, acc, dt) with q as [w, x, y, z]; its `gain` is beta. dt passed per call (not frequency).
    reference = Madgwick(gain=beta)
    q_ref = acc2q(accel[0].copy())
    q_mine = quat_from_accel(*accel[0])
    assert np.max(np.abs(q_ref - np.array(q_mine))) < 1e-12
    worst = 0.0
    for i in range(1, len(dt)):
        q_ref = reference.updateIMU(q_ref, gyro[i], accel[i], dt=dt[i])
        q_mine = madgwick_update_imu(q_mine, *gyro[i], *accel[i], beta, dt[i])
        worst = max(worst, float(np.max(np.abs(np.asarray(q_ref) - np.array(q_mine)))))
    assert worst < 1e-9
    # The inputs really exercised the filter: it moved far from the start.
    assert abs(q_ref[0]) < 0.999


def test_equals_ahrs_batch_with_frequency() -> None:
    """ahrs' batch mode (constant Dt = 1/frequency, q0 from acc2q) gives the same trajectory."""
    rng = np.random.default_rng(7)
    gyro, accel, _ = _random_imu(rng, 1000)
    batch = Madgwick(gyr=gyro, acc=accel, frequency=1000.0, gain=0.033).Q
    q = quat_from_accel(*accel[0])
    mine = [q]
    for i in range(1, len(gyro)):
        q = madgwick_update_imu(q, *gyro[i], *accel[i], 0.033, 1e-3)
        mine.append(q)
    assert np.max(np.abs(batch - np.array(mine))) < 1e-9


def test_gyro_only_step_is_pure_integration() -> None:
    """use_accel=False (free fall) integrates the gyro only: a 1 rad/s yaw rate for 1 s turns 1 rad."""
    q = (1.0, 0.0, 0.0, 0.0)
    for _ in range(1000):
        q = madgwick_update_imu(q, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.1, 1e-3, use_accel=False)
    assert yaw_of(q) == pytest.approx(1.0, abs=1e-6)


def test_converges_to_tilt_from_gravity() -> None:
    """From level, a steady 10 deg roll in the accelerometer is reached by the gradient steps."""
    roll = math.radians(10.0)
    acc = (0.0, 9.81 * math.sin(roll), 9.81 * math.cos(roll))
    q = (1.0, 0.0, 0.0, 0.0)
    for _ in range(20000):
        q = madgwick_update_imu(q, 0.0, 0.0, 0.0, *acc, 0.1, 1e-3)
    assert euler_zyx_from_q(np.array(q))[0] == pytest.approx(roll, abs=1e-3)


def test_quaternion_helpers() -> None:
    q = quat_from_euler_zyx(0.1, -0.2, 0.3)
    assert np.allclose(euler_zyx_from_q(np.array(q)), [0.1, -0.2, 0.3])
    turned = rotate_about_world_z(q, 0.5)
    assert np.allclose(euler_zyx_from_q(np.array(turned)), [0.1, -0.2, 0.8])
    with pytest.raises(ValueError):
        quat_from_accel(0.0, 0.0, 0.0)


def test_documented_difference_exactly_zero_gyro() -> None:
    """ahrs 0.4.0 returns q unchanged when the gyro reads exactly zero (no accelerometer correction either); this
    filter still corrects towards gravity (a quantised gyro at rest reads exactly zero)."""
    q0 = quat_from_euler_zyx(0.2, 0.0, 0.0)
    level = np.array([0.0, 0.0, 9.81])
    q_ahrs = Madgwick(gain=0.1).updateIMU(np.array(q0), np.zeros(3), level, dt=0.01)
    assert np.array_equal(q_ahrs, np.array(q0))
    q_mine = madgwick_update_imu(q0, 0.0, 0.0, 0.0, *level, 0.1, 0.01)
    assert euler_zyx_from_q(np.array(q_mine))[0] < 0.2  # moved towards level
