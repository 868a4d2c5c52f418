"""The open-loop inputs of one simulated flight, drawn ahead in blocks of steps.

Everything the closed loop does not feed back into: the person's forces and torques, the wind and the
labels (:mod:`hdi_detector.sim.disturbances`), the setpoints (piecewise linear in time, with their
velocity), the IMU and mocap errors (:mod:`hdi_detector.sim.sensors`), each rotor's thrust factor
(:mod:`hdi_detector.sim.actuators`) and the climb-rate estimate's error
(:mod:`hdi_detector.sim.controller`).

Determinism: every random draw comes from the ``numpy.random.Generator`` passed in, spawned into
independent IMU, mocap, wind and thrust streams (the climb-rate error draws from the thrust stream after
the thrust fluctuation of the same block), in fixed-size blocks; the same scenario and seed give
identical arrays bit for bit.
"""
from __future__ import annotations

import numpy as np

from hdi_detector.sim.actuators import ThrustFactors
from hdi_detector.sim.controller import ClimbRateNoise
from hdi_detector.sim.disturbances import Disturbances
from hdi_detector.sim.platform import Platform
from hdi_detector.sim.scenario import Scenario
from hdi_detector.sim.sensors import ImuNoise, MocapNoise


class FlightInputs:
    """The open-loop inputs of one flight (disturbances, labels, setpoints, sensor and thrust errors), in blocks."""

    def __init__(self, platform: Platform, scenario: Scenario, rng: np.random.Generator, dt_s: float,
                 imu_every: int, mocap_every: int) -> None:
        imu_rng, mocap_rng, wind_rng, thrust_rng = rng.spawn(4)
        self.imu = ImuNoise(platform.imu, imu_rng, scenario.sensor_noise, scenario.armed)
        self.mocap = MocapNoise(platform.mocap, mocap_rng, scenario.sensor_noise, scenario.mocap_dropout_rate_hz)
        self.disturbances = Disturbances(scenario, wind_rng)
        self.thrust = ThrustFactors(platform, scenario, dt_s, thrust_rng)
        self.climb = ClimbRateNoise(platform, scenario, dt_s, thrust_rng)
        self.scenario = scenario
        self.dt_s = dt_s
        self.imu_every = imu_every
        self.mocap_every = mocap_every
        wps = scenario.setpoints
        self._sp_t = np.array([w.t_s for w in wps])
        self._sp_cols = [[w.position_m[i] for w in wps] for i in range(3)] + [np.unwrap([w.yaw_rad for w in wps])]

    def setpoints(self, t: np.ndarray) -> np.ndarray:
        """(n, 4) position ENU [m] and yaw [rad], piecewise linear in time."""
        return np.stack([np.interp(t, self._sp_t, c) for c in self._sp_cols], axis=1)

    def block(self, k0: int, n: int) -> dict[str, np.ndarray]:
        """Inputs for steps k0 .. k0+n-1 (IMU/mocap errors only at their sample steps).

        Keys: force_n, torque_nm, wind_mps, label (:meth:`Disturbances.block`), setpoint (n, 7: x, y, z, yaw,
        vx, vy, vz), imu (n, 6), mocap_noise (samples, 6), mocap_valid (samples,), thrust (n, 4: the factor
        without the static scale), climb_noise (n,).
        """
        k = k0 + np.arange(n)
        t = k * self.dt_s
        out = self.disturbances.block(t)
        sp = self.setpoints(t)
        vsp = (self.setpoints(t + self.dt_s)[:, :3] - sp[:, :3]) / self.dt_s
        out['setpoint'] = np.concatenate([sp, vsp], axis=1)
        imu = np.zeros((n, 6))
        sel = (k % self.imu_every) == 0
        imu[sel] = self.imu.block(int(sel.sum()))
        out['imu'] = imu
        noise, valid = self.mocap.block(int(np.sum((k % self.mocap_every) == 0)))
        out['mocap_noise'] = noise
        out['mocap_valid'] = valid.astype(float)
        out['thrust'] = self.thrust.block(t)
        out['climb_noise'] = self.climb.block(n)
        return out
