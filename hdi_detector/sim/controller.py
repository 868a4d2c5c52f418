"""The onboard flight controller, run at the physics rate: position, attitude and climb-rate loops and the mixer.

- PD altitude on the mocap height with a slow integral, giving a z command (Table 2's input units) that
  reaches the motors after an extra transport delay (``z_command_delay_s``), so that the z channel's total
  dead time is the paper's tau while the attitude loops keep a short one;
- PID horizontal position in the yaw-aligned horizon frame giving roll/pitch setpoints;
- PD attitude on the true attitude (standing in for the onboard attitude estimate) and the gyro rates,
  PD yaw;
- hover feed-forward for the start-of-flight mass, and an inner climb-rate damping loop
  (``z_velocity_damping_n_per_mps``) on the ground-relative vertical velocity plus the noise of the
  onboard estimate (:class:`ClimbRateNoise`), through the motor commands;
- X-quad mixing into four commands clipped to [0, 1] (MotorCommands numbering).

The position and velocity it flies on are the mocap samples as they arrive (:meth:`FlightController.measure`:
last delivered position, first-order filtered velocity, :class:`MocapEstimate`). Commands it takes in
flight: :meth:`FlightController.set_override` replaces one channel's output (MRFT),
:meth:`FlightController.set_z_gains` flies new altitude gains, :meth:`FlightController.hold_position`
holds a position (compliance). Not modelled: a real attitude estimator.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from hdi_detector.sim.actuators import Delay
from hdi_detector.sim.noise import Ar1
from hdi_detector.sim.platform import GRAVITY_MPS2, Platform
from hdi_detector.sim.scenario import Scenario

CHANNEL_Z = 0
CHANNEL_ROLL = 1
CHANNEL_PITCH = 2

Vec3 = tuple[Any, Any, Any]
Vec4 = tuple[Any, Any, Any, Any]


@dataclass(slots=True)
class MocapEstimate:
    """What the controller knows of the position: the last delivered mocap position_m (ENU), the
    velocity_mps differenced from the samples and low-passed, and the capture time stamp_s of that sample."""

    position_m: list
    velocity_mps: list
    stamp_s: Any


class FlightController:
    """The altitude, horizontal, attitude and yaw loops of one flight (or a batch sharing the gains).

    ``param`` turns a list of per-flight values into one step parameter (a float, or an array in a batch);
    ``math`` is :class:`~hdi_detector.sim.elementwise.ScalarMath` or ``ArrayMath``; ``position_m`` the start
    position (the first measurement); ``zero`` a zero of the step's number type.
    """

    def __init__(self, platforms: list[Platform], armed: bool, param: Callable[[list], Any], dt_s: float,
                 elementwise: Any, position_m: list, zero: Any) -> None:
        p = platforms[0]
        self.armed = armed
        self.dt_s = dt_s
        self.gains = p.controller
        self._math = elementwise
        self.feedforward_command = param([pl.hover_command(pl.total_mass_kg) if armed else 0.0 for pl in platforms])
        self._z_to_motor = param([pl.z_command_to_motor for pl in platforms])
        # Onboard vertical-velocity damping as a per-motor command per m/s of climb rate (same scaling as a
        # unit of z command: z_command_thrust_n newtons at the nominal hover).
        self._climb_damping = param([pl.z_command_to_motor * pl.z_velocity_damping_n_per_mps / pl.z_command_thrust_n
                                     for pl in platforms])
        self._vel_alpha = 1.0 - math.exp(-2.0 * math.pi * self.gains.velocity_filter_hz / p.mocap.rate_hz)
        # As if a sample had come one mocap period before the start.
        self.estimate = MocapEstimate(list(position_m), [zero, zero, zero],
                                      param([-1.0 / p.mocap.rate_hz for _ in platforms]))
        self.z_integral = zero
        self.xy_integral = [zero, zero]
        self._z_delay = Delay(p.z_command_delay_s, dt_s, zero)
        self._zero = zero
        self.override: dict[int, float] = {}
        self.hold_setpoint: tuple | None = None    # the setpoint row flown while holding position

    # ----------------------------------------------------------------- inputs
    def measure(self, sample: tuple) -> None:
        """Update the measured position and filtered velocity from one mocap sample as it arrives.

        ``sample`` is (capture t, px, py, pz, qw, qx, qy, qz, valid); ``valid`` is 1 for a delivered sample
        and 0 for a dropout (which changes nothing).
        """
        est = self.estimate
        valid = sample[8]
        gap = sample[0] - est.stamp_s            # > 0: time since the last delivered sample
        a = self._vel_alpha * valid
        pm, vm = est.position_m, est.velocity_mps
        for i in range(3):
            vm[i] = vm[i] + a * ((sample[1 + i] - pm[i]) / gap - vm[i])
            pm[i] = pm[i] + valid * (sample[1 + i] - pm[i])
        est.stamp_s = est.stamp_s + valid * gap

    def hold_position(self, q_wxyz: Vec4 | None) -> None:
        """Compliance: fly the measured position and the yaw of ``q_wxyz`` from now on (None: the scenario's)."""
        if q_wxyz is None:
            self.hold_setpoint = None
            return
        q = q_wxyz
        yaw = math.atan2(2.0 * (q[0] * q[3] + q[1] * q[2]), 1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]))
        pm = self.estimate.position_m
        self.hold_setpoint = (pm[0], pm[1], pm[2], yaw, 0.0, 0.0, 0.0)

    def set_override(self, channel: int, active: bool, command: float = 0.0) -> None:
        """Replace the z (z command units) or roll/pitch (per-motor differential) output; see Simulator.set_override."""
        if channel not in (CHANNEL_Z, CHANNEL_ROLL, CHANNEL_PITCH):
            raise ValueError(f'override channel must be 0 (z), 1 (roll) or 2 (pitch), got {channel}')
        if active:
            if not math.isfinite(command):
                raise ValueError(f'override command must be finite, got {command}')
            self.override[channel] = float(command)
        else:
            self.override.pop(channel, None)

    @property
    def z_gains(self) -> tuple[float, float, float]:
        """Altitude gains flown now: (kp_z, kd_z, ki_z)."""
        g = self.gains
        return (g.kp_z, g.kd_z, g.ki_z)

    def set_z_gains(self, kp_z: float, kd_z: float, ki_z: float | None = None) -> None:
        """Fly these altitude gains from the next step on; see Simulator.set_z_gains."""
        gains = {}
        for name, value in (('kp_z', kp_z), ('kd_z', kd_z), ('ki_z', self.gains.ki_z if ki_z is None else ki_z)):
            try:
                v = float(value)
            except (TypeError, ValueError):
                v = math.nan
            if isinstance(value, bool) or not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f'set_z_gains: {name} must be a finite number >= 0, got {value!r}')
            gains[name] = v
        self.gains = replace(self.gains, **gains)

    # ----------------------------------------------------------------- one step
    def commands(self, q_wxyz: Vec4, climb_rate_mps: Any, gyro_rps: Vec3, setpoint: tuple,
                 climb_noise_mps: Any) -> Vec4:
        """The four motor commands in [0, 1] this step (all 0 unarmed).

        ``q_wxyz`` the attitude (true), ``climb_rate_mps`` the true vertical velocity, ``gyro_rps`` the gyro's
        rates, ``setpoint`` (x, y, z, yaw, vx, vy, vz) ENU, ``climb_noise_mps`` the climb-rate estimate's error.
        """
        if not self.armed:
            z = self._zero
            return z, z, z, z
        mf = self._math
        atan2, sin, cos, sqrt, clip = mf.atan2, mf.sin, mf.cos, mf.sqrt, mf.clip
        dt = self.dt_s
        g = self.gains
        qw, qx, qy, qz = q_wxyz
        gyx, gyy, gyz = gyro_rps
        spx, spy, spz, spyaw, svx, svy, svz = setpoint
        roll = atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
        pitch = mf.asin(clip(2.0 * (qw * qy - qz * qx), -1.0, 1.0))
        yaw = atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        est = self.estimate
        pmx, pmy, pmz = est.position_m
        vmx, vmy, vmz = est.velocity_mps
        ov = self.override
        # Altitude PD (+ slow integral) -> z command [Table 2 input units].
        ez = spz - pmz
        if CHANNEL_Z in ov:
            uz = ov[CHANNEL_Z]
        else:
            lim = g.z_integral_limit
            self.z_integral = iz = clip(self.z_integral + g.ki_z * ez * dt, -lim, lim)
            uz = g.kp_z * ez + g.kd_z * (svz - vmz) + iz
        uzd = self._z_delay.push_read(uz)
        # Horizontal PID (world), applied in the yaw-aligned horizon frame as tilt setpoints.
        ex, ey = spx - pmx, spy - pmy
        ixy = self.xy_integral
        lim = g.xy_integral_limit_mps2
        ixy[0] = ix = clip(ixy[0] + g.ki_xy * ex * dt, -lim, lim)
        ixy[1] = iy = clip(ixy[1] + g.ki_xy * ey * dt, -lim, lim)
        awx = g.kp_xy * ex + g.kd_xy * (svx - vmx) + ix
        awy = g.kp_xy * ey + g.kd_xy * (svy - vmy) + iy
        cy, sy = cos(yaw), sin(yaw)
        tmax = g.max_tilt_rad
        pitch_d = clip((cy * awx + sy * awy) / GRAVITY_MPS2, -tmax, tmax)
        roll_d = clip((sy * awx - cy * awy) / GRAVITY_MPS2, -tmax, tmax)
        # Attitude PD on the attitude and the gyro, yaw PD.
        ur = ov[CHANNEL_ROLL] if CHANNEL_ROLL in ov else g.kp_att * (roll_d - roll) - g.kd_att * gyx
        up = ov[CHANNEL_PITCH] if CHANNEL_PITCH in ov else g.kp_att * (pitch_d - pitch) - g.kd_att * gyy
        eyaw = spyaw - yaw
        eyaw = atan2(sin(eyaw), cos(eyaw))
        ymax = g.max_yaw_command
        uy = clip(g.kp_yaw * eyaw - g.kd_yaw * gyz, -ymax, ymax)
        # The onboard inner loop damps the climb rate (true vertical velocity plus the estimate's noise
        # standing in for the flight controller's IMU-aided estimate): ground-relative, so a vertical
        # gust does not enter it.
        vz = climb_rate_mps + climb_noise_mps
        uc = self.feedforward_command + self._z_to_motor * uzd - self._climb_damping * vz
        if g.tilt_compensation:
            uc = uc / sqrt(mf.at_least(cos(roll) * cos(pitch), 0.5))
        return (clip(uc + ur + up + uy, 0.0, 1.0), clip(uc - ur + up - uy, 0.0, 1.0),
                clip(uc - ur - up + uy, 0.0, 1.0), clip(uc + ur - up - uy, 0.0, 1.0))


class ClimbRateNoise:
    """The onboard climb-rate estimate's error, drawn ahead in blocks: low-passed noise (none when ideal)."""

    def __init__(self, platform: Platform, scenario: Scenario, dt_s: float, rng: np.random.Generator) -> None:
        self._rng = rng
        self._noise = None
        if scenario.armed and not scenario.ideal_vehicle and platform.climb_rate_noise_std_mps > 0.0:
            a = math.exp(-dt_s / platform.climb_rate_noise_time_constant_s)
            self._noise = Ar1(a, np.full(1, platform.climb_rate_noise_std_mps), 1)

    def block(self, n: int) -> np.ndarray:
        """(n,) errors [m/s] for the next n steps."""
        return self._noise.block(self._rng.standard_normal((n, 1)))[:, 0] if self._noise is not None else np.zeros(n)
