"""The IMU and motion capture: measurement models and their error processes (drawn ahead in seeded blocks).

IMU: white noise from the continuous noise densities (sigma_d = density * sqrt(rate)), a turn-on bias
per axis, a bias random walk, and motor vibration while armed: a broadband part (white, or low-passed
at ``vibration_corner_hz``) and a narrow-band part around the rotors' frequency (a complex first-order
process, bandwidth ``vibration_bandwidth_hz``; calibrated to the real QDrone's hover spectrum,
doc/simulator.md). The vibration frequency is fixed per flight (it does not follow the rotor speed). The
IMU is sampled at the centre of mass with no scale-factor, quantisation or temperature effects (its
mounting misalignment is applied by :class:`Imu`, ``ImuParams.mounting_rpy_rad``), and no anti-alias
filter.

Motion capture: white position noise and a small random attitude rotation per sample, a fixed
latency, and optional Poisson dropouts of fixed length.

The error processes (:class:`ImuNoise`, :class:`MocapNoise`) are open-loop and drawn ahead; the
measurement models (:class:`Imu`, :class:`MotionCapture`) apply them to the vehicle's state at each
step (on floats for one flight, unchanged on numpy arrays for a batch).
"""
from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from hdi_detector.sim.noise import Ar1
from hdi_detector.sim.platform import ImuParams, MocapParams
from hdi_detector.sim.vehicle_dynamics import Vec3, VehicleState


class ImuNoise:
    """Additive gyro/accel error (bias + bias walk + white + vibration) for successive blocks of samples."""

    def __init__(self, params: ImuParams, rng: np.random.Generator, enabled: bool, armed: bool) -> None:
        self.params = params
        self._rng = rng
        self.enabled = enabled
        self.armed = armed
        p = params
        if enabled:
            self.gyro_bias_rps = rng.normal(0.0, p.gyro_bias_std_rps, 3)
            self.accel_bias_mps2 = rng.normal(0.0, p.accel_bias_std_mps2, 3)
        else:
            self.gyro_bias_rps = np.zeros(3)
            self.accel_bias_mps2 = np.zeros(3)
        rate = p.rate_hz
        gz = p.gyro_vibration_std_rps if p.gyro_z_vibration_std_rps is None else p.gyro_z_vibration_std_rps
        az = p.accel_vibration_std_mps2 if p.accel_z_vibration_std_mps2 is None else p.accel_z_vibration_std_mps2
        vib = np.array([p.gyro_vibration_std_rps] * 2 + [gz] + [p.accel_vibration_std_mps2] * 2 + [az])
        if not armed:
            vib[:] = 0.0
        self._vib = None
        if p.vibration_corner_hz is not None and enabled and np.any(vib > 0.0):
            # Coloured broadband vibration: the real airframe's falls off above a few tens of Hz.
            self._vib = Ar1(math.exp(-2.0 * math.pi * p.vibration_corner_hz / rate), vib, 6)
            vib[:] = 0.0
        white_a = p.accel_noise_density_mps2_per_sqrt_hz * math.sqrt(rate)
        white_g = p.gyro_noise_density_rps_per_sqrt_hz * math.sqrt(rate)
        self._white = np.hypot(np.array([white_g] * 3 + [white_a] * 3), vib)
        tones = np.array([*p.gyro_tone_std_rps, *p.accel_tone_std_mps2]) if armed else np.zeros(6)
        self._tone = None
        if enabled and np.any(tones > 0.0):
            dt = 1.0 / rate
            pole = complex(-math.pi * p.vibration_bandwidth_hz, 2.0 * math.pi * p.vibration_frequency_hz)
            a = complex(np.exp(pole * dt))
            self._tone = Ar1(a, tones, 6)
        self._walk = np.array([p.gyro_bias_walk_rps_per_sqrt_s / math.sqrt(rate)] * 3
                              + [p.accel_bias_walk_mps2_per_sqrt_s / math.sqrt(rate)] * 3)

    def block(self, n: int) -> np.ndarray:
        """(n, 6) additive errors [gyro x y z rad/s, accel x y z m/s^2] for the next n samples."""
        if not self.enabled:
            return np.zeros((n, 6))
        draws = self._rng.standard_normal((n, 12))
        bias0 = np.concatenate([self.gyro_bias_rps, self.accel_bias_mps2])
        bias = bias0 + np.cumsum(draws[:, 6:] * self._walk, axis=0)
        # The bias at sample i includes the walk up to i (first sample: one walk step after the last block).
        self.gyro_bias_rps = bias[-1, :3].copy()
        self.accel_bias_mps2 = bias[-1, 3:].copy()
        out = bias + draws[:, :6] * self._white
        if self._tone is not None:
            out += self._tone.block(self._rng.standard_normal((n, 12)))
        if self._vib is not None:
            out += self._vib.block(self._rng.standard_normal((n, 6)))
        return out


class MocapNoise:
    """Per-sample mocap noise (position 3, attitude rotation vector 3) and a validity mask (dropouts)."""

    def __init__(self, params: MocapParams, rng: np.random.Generator, enabled: bool,
                 dropout_rate_hz: float | None = None) -> None:
        self.params = params
        self._rng = rng
        self.enabled = enabled
        self.dropout_rate_hz = params.dropout_rate_hz if dropout_rate_hz is None else dropout_rate_hz
        self._dropout_left = 0   # samples still missing from a dropout that began in an earlier block

    def block(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """((n, 6) noise [m, m, m, rad, rad, rad], (n,) bool valid) for the next n mocap samples."""
        p = self.params
        if self.enabled:
            noise = self._rng.standard_normal((n, 6)) * np.array([p.position_noise_std_m] * 3
                                                                 + [p.attitude_noise_std_rad] * 3)
        else:
            noise = np.zeros((n, 6))
        valid = np.ones(n, dtype=bool)
        if self.dropout_rate_hz > 0.0:
            starts = self._rng.random(n) < self.dropout_rate_hz / p.rate_hz
            length = max(1, int(round(p.dropout_duration_s * p.rate_hz)))
            left = self._dropout_left
            for i in range(n):
                if starts[i]:
                    left = max(left, length)
                if left > 0:
                    valid[i] = False
                    left -= 1
            self._dropout_left = left
        return noise, valid


def imu_misalignment(rpy_rad: tuple[float, float, float]) -> tuple[float, ...]:
    """Row-major matrix taking body-frame vectors to the IMU's axes (IMU = body rotated by ZYX roll, pitch, yaw)."""
    cr, sr = math.cos(rpy_rad[0]), math.sin(rpy_rad[0])
    cp, sp = math.cos(rpy_rad[1]), math.sin(rpy_rad[1])
    cy, sy = math.cos(rpy_rad[2]), math.sin(rpy_rad[2])
    # R (IMU -> body) = Rz Ry Rx; return its transpose.
    r = ((cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
         (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
         (-sp, cp * sr, cp * cr))
    return tuple(r[c][rw] for rw in range(3) for c in range(3))


class Imu:
    """The IMU's measurement: body rates and specific force in its (slightly misaligned) axes plus its errors.

    ``rotation`` is the row-major body -> IMU matrix (:func:`imu_misalignment`), one entry per element (floats,
    or arrays in a batch).
    """

    def __init__(self, rotation: tuple) -> None:
        self.rotation = rotation

    def measure(self, t_s: float, angular_velocity_rps: Vec3, specific_force_mps2: Vec3, error: Any) -> tuple:
        """(t, gyro x y z [rad/s], accel x y z [m/s^2]) FLU, REP-145 specific force; ``error`` from ImuNoise (6)."""
        m00, m01, m02, m10, m11, m12, m20, m21, m22 = self.rotation
        wx, wy, wz = angular_velocity_rps
        sfx, sfy, sfz = specific_force_mps2
        ng = error
        return (t_s, m00 * wx + m01 * wy + m02 * wz + ng[0], m10 * wx + m11 * wy + m12 * wz + ng[1],
                m20 * wx + m21 * wy + m22 * wz + ng[2], m00 * sfx + m01 * sfy + m02 * sfz + ng[3],
                m10 * sfx + m11 * sfy + m12 * sfz + ng[4], m20 * sfx + m21 * sfy + m22 * sfz + ng[5])


class MotionCapture:
    """Mocap pose samples with their errors, delivered ``latency_steps`` physics steps after capture."""

    def __init__(self, latency_steps: int, sqrt: Callable[[Any], Any]) -> None:
        self.latency_steps = latency_steps
        self._sqrt = sqrt
        self._pending: deque = deque()
        # Step at which the oldest sample in flight arrives (checked every physics step, so not a call).
        self.next_arrival_k: float = math.inf

    def capture(self, k: int, t_s: float, state: VehicleState, error: Any) -> tuple:
        """Sample the pose at step ``k``: (t, px, py, pz, qw, qx, qy, qz, valid); queued for delivery.

        ``error`` is (position noise xyz [m], attitude rotation vector xyz [rad], valid) from MocapNoise.
        """
        px, py, pz = state.position_m
        qw, qx, qy, qz = state.q_wxyz
        nm = error
        # Small attitude error: q_meas = q * exp(n/2), first order in n.
        hx, hy, hz = 0.5 * nm[3], 0.5 * nm[4], 0.5 * nm[5]
        mw = qw - qx * hx - qy * hy - qz * hz
        mx = qx + qw * hx + qy * hz - qz * hy
        my = qy + qw * hy - qx * hz + qz * hx
        mz = qz + qw * hz + qx * hy - qy * hx
        inv = 1.0 / self._sqrt(mw * mw + mx * mx + my * my + mz * mz)
        sample = (t_s, px + nm[0], py + nm[1], pz + nm[2], mw * inv, mx * inv, my * inv, mz * inv, nm[6])
        pending = self._pending
        pending.append((k + self.latency_steps, sample))
        self.next_arrival_k = pending[0][0]
        return sample

    def arrivals(self, k: int) -> list[tuple] | None:
        """The samples (dropouts included, valid 0) delivered at step ``k``, oldest first; None when none is."""
        pending = self._pending
        if not pending or pending[0][0] > k:
            return None
        arrived = []
        while pending and pending[0][0] <= k:
            arrived.append(pending.popleft()[1])
        self.next_arrival_k = pending[0][0] if pending else math.inf
        return arrived
