"""The four motors and rotors: command dead time, speed lag, and each rotor's thrust with its imperfections.

Modelled (the paper's section 3, calibrated to the real QDrone in doc/simulator.md):

- Per-motor thrust ``f_i = F_max k_i s_i^2`` (eq 1), ``s_i`` the motor speed in command units;
- ``s_i`` a first-order lag (T_prop, exact discretisation) of the command after a dead time (eq 9; a ring
  buffer with linear interpolation between steps, :class:`Delay`);
- ``k_i``, the thrust factor of each rotor: a static per-motor scale (``motor_thrust_scale``) times
  1 + the rotor's low-passed thrust fluctuation (inflow turbulence, ``thrust_noise_*``) times the battery
  sag (``battery_sag_per_s``, at most 25 %). ``ideal_vehicle`` in the scenario switches all three off.

Not modelled: motor saturation dynamics beyond clipping commands to [0, 1] (the controller's mixer),
vibration that follows the rotor speed.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from hdi_detector.sim.noise import Ar1
from hdi_detector.sim.platform import Platform
from hdi_detector.sim.scenario import Scenario

Vec4 = tuple[Any, Any, Any, Any]


class Delay:
    """Fixed dead time: ring buffer with linear interpolation between steps.

    One value per step (a float or an array), or, when ``initial`` is a tuple, four (the motor commands,
    written out rather than looped: this runs every physics step).
    """

    def __init__(self, delay_s: float, dt_s: float, initial: Any) -> None:
        steps = delay_s / dt_s
        self.n = int(math.floor(steps))
        self.frac = steps - self.n
        self.size = self.n + 2
        self.buf = [initial] * self.size
        self.idx = 0
        self._four = isinstance(initial, tuple)
        if self._four and len(initial) != 4:
            raise ValueError(f'Delay takes one value or four per step, got {len(initial)}')

    def push_read(self, value: Any) -> Any:
        """Store this step's value(s), return those ``delay_s`` ago."""
        size = self.size
        self.idx = i = (self.idx + 1) % size
        buf = self.buf
        buf[i] = value
        a = buf[(i - self.n) % size]
        f = self.frac
        if f == 0.0:
            return a
        b = buf[(i - self.n - 1) % size]
        if self._four:
            a1, a2, a3, a4 = a
            b1, b2, b3, b4 = b
            return a1 + f * (b1 - a1), a2 + f * (b2 - a2), a3 + f * (b3 - a3), a4 + f * (b4 - a4)
        return a + f * (b - a)


class Motors:
    """Four motors of one airframe (or a batch sharing F_max and the dead time): speeds and rotor thrusts.

    ``speeds`` (command units) is the state; :meth:`thrusts_n` gives each rotor's thrust now and
    :meth:`step` advances the speeds by one step towards the commands sent ``motor_dead_time_s`` ago.
    """

    def __init__(self, platforms: list[Platform], ideal: list[bool], param: Callable[[list], Any], dt_s: float,
                 initial_speed: Any) -> None:
        p = platforms[0]
        self.max_thrust_n = p.max_thrust_per_motor_n
        # Trim imperfection (per flight): the static thrust scale of each motor.
        self.static_scale = tuple(param([1.0 if ok else pl.motor_thrust_scale[i] for pl, ok in zip(platforms, ideal)])
                                  for i in range(4))
        self._a_lag = param([1.0 - math.exp(-dt_s / pl.motor_time_constant_s) for pl in platforms])
        s0 = initial_speed
        self._dead_time = Delay(p.motor_dead_time_s, dt_s, (s0, s0, s0, s0))
        self.speeds: Vec4 = (s0, s0, s0, s0)

    def thrusts_n(self, factor: Vec4) -> Vec4:
        """Each rotor's thrust [N] at the current speed; ``factor`` is k_i (scale x fluctuation x sag) this step."""
        fmax = self.max_thrust_n
        k1, k2, k3, k4 = factor
        s1, s2, s3, s4 = self.speeds
        return fmax * k1 * s1 * s1, fmax * k2 * s2 * s2, fmax * k3 * s3 * s3, fmax * k4 * s4 * s4

    def step(self, commands: Vec4) -> None:
        """Send this step's commands; the speeds lag the commands of one dead time ago (exact discretisation)."""
        d1, d2, d3, d4 = self._dead_time.push_read(commands)
        s1, s2, s3, s4 = self.speeds
        am = self._a_lag
        self.speeds = (s1 + (d1 - s1) * am, s2 + (d2 - s2) * am, s3 + (d3 - s3) * am, s4 + (d4 - s4) * am)


class ThrustFactors:
    """The time-varying part of each rotor's thrust factor, drawn ahead in blocks: fluctuation and battery sag."""

    def __init__(self, platform: Platform, scenario: Scenario, dt_s: float, rng: np.random.Generator) -> None:
        self._rng = rng
        self._fluctuation = None
        self._sag = 0.0 if scenario.ideal_vehicle else platform.battery_sag_per_s
        if scenario.armed and not scenario.ideal_vehicle and platform.thrust_noise_std > 0.0:
            a = math.exp(-dt_s / platform.thrust_noise_time_constant_s)
            self._fluctuation = Ar1(a, np.full(4, platform.thrust_noise_std), 4)

    def block(self, t_s: np.ndarray) -> np.ndarray:
        """(n, 4) factors at the times ``t_s``: 1 + each rotor's low-passed fluctuation, times the battery sag."""
        n = len(t_s)
        out = 1.0 + (self._fluctuation.block(self._rng.standard_normal((n, 4))) if self._fluctuation is not None
                     else np.zeros((n, 4)))
        if self._sag > 0.0:
            out *= np.maximum(1.0 - self._sag * t_s, 0.75)[:, None]
        return out
