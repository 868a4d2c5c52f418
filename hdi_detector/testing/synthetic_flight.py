"""Analytic test trajectories for the estimator: a known rotation and path, with the IMU and mocap they produce.

The rotation is ZYX Euler angles given as closed-form functions of time; the body rate comes from the quaternion's
derivative (central difference with a tiny step, ~1e-9 accurate), the specific force from the analytic acceleration:
accel_body = R^T (p'' + [0, 0, g]) (REP-145). Noise and biases are drawn from a seeded Generator.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hdi_detector.estimation.offline import SensorStreams
from hdi_detector.geometry import GRAVITY_MPS2


@dataclass
class SyntheticFlight(SensorStreams):
    """IMU and mocap streams with their ground truth (quaternions [w, x, y, z], body FLU -> world ENU)."""

    truth_rpy_rad: np.ndarray       # (N, 3) at the IMU stamps
    truth_q_wxyz: np.ndarray        # (N, 4)
    truth_position_m: np.ndarray    # (N, 3)
    truth_velocity_mps: np.ndarray  # (N, 3)
    truth_accel_world_mps2: np.ndarray  # (N, 3) gravity removed


def _rpy(t: np.ndarray, amplitude_rad: float, yaw_rate_rps: float) -> np.ndarray:
    roll = amplitude_rad * np.sin(2 * np.pi * 0.5 * t)
    pitch = 0.7 * amplitude_rad * np.sin(2 * np.pi * 0.7 * t + 1.0)
    yaw = 0.5 * np.sin(2 * np.pi * 0.2 * t) + yaw_rate_rps * t
    return np.stack([roll, pitch, yaw], axis=-1)


def _quat(rpy: np.ndarray) -> np.ndarray:
    half = 0.5 * rpy
    cr, sr = np.cos(half[..., 0]), np.sin(half[..., 0])
    cp, sp = np.cos(half[..., 1]), np.sin(half[..., 1])
    cy, sy = np.cos(half[..., 2]), np.sin(half[..., 2])
    return np.stack([cy * cp * cr + sy * sp * sr, cy * cp * sr - sy * sp * cr,
                     cy * sp * cr + sy * cp * sr, sy * cp * cr - cy * sp * sr], axis=-1)


def _rotation_matrices(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def synthetic_flight(rng: np.random.Generator, duration_s: float = 10.0, imu_rate_hz: float = 1000.0,
                     mocap_rate_hz: float = 250.0, amplitude_rad: float = 0.2, yaw_rate_rps: float = 0.3,
                     path_amplitude_m: float = 0.1, gyro_noise_rps: float = 0.003,
                     gyro_bias_rps: tuple[float, float, float] = (0.002, -0.002, 0.01),
                     accel_noise_mps2: float = 0.05, mocap_noise_m: float = 0.0005,
                     mocap_yaw_noise_rad: float = 0.002) -> SyntheticFlight:
    """A flight of ``duration_s`` with roll/pitch oscillating at ``amplitude_rad``, yaw turning, a gentle path."""
    t = np.arange(int(round(duration_s * imu_rate_hz))) / imu_rate_hz
    rpy = _rpy(t, amplitude_rad, yaw_rate_rps)
    q = _quat(rpy)
    h = 1e-6
    dq = (_quat(_rpy(t + h, amplitude_rad, yaw_rate_rps)) - _quat(_rpy(t - h, amplitude_rad, yaw_rate_rps))) / (2 * h)
    # omega_body = 2 * vec(conj(q) (x) dq)
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    dw, dx, dy, dz = dq[:, 0], dq[:, 1], dq[:, 2], dq[:, 3]
    omega = 2.0 * np.stack([w * dx - x * dw - y * dz + z * dy,
                            w * dy + x * dz - y * dw - z * dx,
                            w * dz - x * dy + y * dx - z * dw], axis=-1)
    f = np.array([0.3, 0.25, 0.5]) * 2 * np.pi
    amp = path_amplitude_m * np.array([1.0, 0.8, 0.4])
    pos = np.array([0.0, 0.0, 1.0]) + amp * np.sin(f * t[:, None])
    vel = amp * f * np.cos(f * t[:, None])
    acc = -amp * f * f * np.sin(f * t[:, None])
    r = _rotation_matrices(q)
    specific_world = acc + np.array([0.0, 0.0, GRAVITY_MPS2])
    accel_body = np.einsum('nji,nj->ni', r, specific_world)  # R^T f
    gyro = omega + np.asarray(gyro_bias_rps) + rng.normal(0.0, gyro_noise_rps, omega.shape)
    accel = accel_body + rng.normal(0.0, accel_noise_mps2, accel_body.shape)
    step = int(round(imu_rate_hz / mocap_rate_hz))
    m_idx = np.arange(0, len(t), step)
    m_rpy = rpy[m_idx] + np.c_[np.zeros((len(m_idx), 2)), rng.normal(0.0, mocap_yaw_noise_rad, len(m_idx))]
    return SyntheticFlight(
        imu_stamp_s=t, gyro_rps=gyro, accel_mps2=accel, mocap_stamp_s=t[m_idx],
        mocap_position_m=pos[m_idx] + rng.normal(0.0, mocap_noise_m, (len(m_idx), 3)),
        mocap_q_wxyz=_quat(m_rpy), truth_rpy_rad=rpy, truth_q_wxyz=q, truth_position_m=pos,
        truth_velocity_mps=vel, truth_accel_world_mps2=acc)
