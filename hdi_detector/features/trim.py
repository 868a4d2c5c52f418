"""Hover trim learnt online, hover-relative features and the external vertical force estimate.

Why: a real QDrone hovers with a constant CW/CCW split of 0.035 to 0.048 and a yaw error of -0.06 rad
(issue 15), and its hover collective depends on its mass; a model fed raw commands learns one
airframe's trim. The trim is learnt from the vehicle's own hover, online, by the same code in the
feature node and offline (``FeatureExtractor`` owns one :class:`DerivedFeatures`):

- for the first ``init_s`` of a stream (the vehicle hovers when the detector starts) the trim is the
  running mean of every step;
- then it follows slowly (time constant ``tau_s``) and only while the step looks quiet (small horizontal
  acceleration, small height error, no large yaw error or force against the trim), each step's pull
  on it clipped to ``clip``: a twist or pull of 1 to 2 s moves it by a few percent of its size at most.

The external force channel (issue 14 item 4, ``PULL_ACCEL``): thrust is ``F u^2`` per motor (eq 1), so
relative to the hover trim the vertical thrust is ``m g q / q_trim`` with ``q = (u_cw^2 + u_ccw^2) / 2
cos(tilt)``. The measured gravity-free vertical acceleration ``a_z`` then leaves the external vertical
force: ``f_ext / m = a_z - g (q / q_trim - 1)``. ``pull_accel_mps2`` is minus that (a downward pull is
positive), after ``q`` is lagged by the motors' response (``motor_lag_s``, eq 9) and the result smoothed
over ``smooth_s``. Aerodynamic drag on the air-relative velocity shows up in it too; a person's pull of 2
to 6 N on a 1.1 to 1.6 kg vehicle is 1.2 to 5 m/s^2.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from hdi_detector.geometry import STANDARD_GRAVITY_MPS2, wrap_angle


@dataclass(frozen=True)
class TrimParams:
    """Tunables of the online trim and the force estimate."""

    init_s: float = 1.0            # plain running mean this long from the first step
    tau_s: float = 5.0             # then a slow follower with this time constant ...
    clip_motor: float = 0.01       # ... whose step innovation is clipped (command units)
    clip_yaw_rad: float = 0.01
    clip_thrust: float = 0.01      # of q (command units squared)
    quiet_accel_xy_mps2: float = 1.0
    quiet_z_error_m: float = 0.03
    quiet_yaw_rad: float = 0.1
    quiet_pull_mps2: float = 0.7
    motor_lag_s: float = 0.05      # first-order lag standing for the motors' T_prop and dead time
    smooth_s: float = 0.04         # first-order smoothing of the force estimate


class TrimFilter:
    """One scalar trim: running mean for ``init_s``, then a clipped slow follower while quiet."""

    def __init__(self, params: TrimParams, clip: float) -> None:
        self.params = params
        self.clip = float(clip)
        self.reset()

    def reset(self) -> None:
        """Forget the trim (a new stream)."""
        self.value: float | None = None
        self._t0: float | None = None
        self._n = 0

    def update(self, stamp_s: float, x: float, dt_s: float, quiet: bool) -> float:
        """Take one step's value; returns the trim after it."""
        if self.value is None:
            self.value, self._t0, self._n = x, stamp_s, 1
            return x
        if stamp_s - self._t0 < self.params.init_s:
            self._n += 1
            self.value += (x - self.value) / self._n
        elif quiet:
            d = min(max(x - self.value, -self.clip), self.clip)
            self.value += d * min(1.0, dt_s / self.params.tau_s)
        return self.value


class DerivedFeatures:
    """``DERIVED_FEATURES`` of one stream, step by step (hover trim, force estimate)."""

    def __init__(self, rate_hz: float, params: TrimParams | None = None) -> None:
        self.params = params if params is not None else TrimParams()
        self.dt_s = 1.0 / float(rate_hz)
        p = self.params
        self.cw = TrimFilter(p, p.clip_motor)
        self.ccw = TrimFilter(p, p.clip_motor)
        self.yaw = TrimFilter(p, p.clip_yaw_rad)
        self.thrust = TrimFilter(p, p.clip_thrust)
        self.reset()

    def reset(self) -> None:
        """Forget everything (a new stream, a clock jump)."""
        for f in (self.cw, self.ccw, self.yaw, self.thrust):
            f.reset()
        self._q_lag: float | None = None
        self._pull = 0.0
        self._last_s: float | None = None

    def update(self, stamp_s: float, accel_norm_xy: float, tilt_norm: float, yaw_error_rad: float,
               motor_cw: float, motor_ccw: float, z_error_m: float | None,
               accel_z_mps2: float | None) -> tuple[float, float, float, float, float]:
        """(yaw_rel_rad, motor_cw_rel, motor_ccw_rel, accel_z_mps2, pull_accel_mps2) of one step.

        ``z_error_m`` None: no height setpoint known (not used for quietness); ``accel_z_mps2`` None: no
        vertical acceleration (the real-flight tables): both force outputs are NaN then.
        """
        p = self.params
        dt = self.dt_s if self._last_s is None else min(max(stamp_s - self._last_s, 0.0), 1.0)
        self._last_s = stamp_s
        # Force estimate first: its own size is part of what makes a step quiet.
        pull = math.nan
        if accel_z_mps2 is not None:
            cos_tilt = math.sqrt(max(1.0 - tilt_norm * tilt_norm, 0.0))
            q = 0.5 * (motor_cw * motor_cw + motor_ccw * motor_ccw) * cos_tilt
            a = 1.0 if self._q_lag is None else min(1.0, dt / (p.motor_lag_s + dt))
            self._q_lag = q if self._q_lag is None else self._q_lag + a * (q - self._q_lag)
            trim_q = self.thrust.value if self.thrust.value is not None else self._q_lag
            raw = STANDARD_GRAVITY_MPS2 * (self._q_lag / trim_q - 1.0) - accel_z_mps2 if trim_q > 1e-6 else 0.0
            b = min(1.0, dt / (p.smooth_s + dt))
            self._pull += b * (raw - self._pull)
            pull = self._pull
        yaw_trim = self.yaw.value if self.yaw.value is not None else yaw_error_rad
        quiet = (accel_norm_xy < p.quiet_accel_xy_mps2 and abs(yaw_error_rad - yaw_trim) < p.quiet_yaw_rad
                 and (z_error_m is None or abs(z_error_m) < p.quiet_z_error_m)
                 and (math.isnan(pull) or abs(pull) < p.quiet_pull_mps2))
        yaw_t = self.yaw.update(stamp_s, yaw_error_rad, dt, quiet)
        cw_t = self.cw.update(stamp_s, motor_cw, dt, quiet)
        ccw_t = self.ccw.update(stamp_s, motor_ccw, dt, quiet)
        if accel_z_mps2 is not None:
            self.thrust.update(stamp_s, self._q_lag, dt, quiet)
        yaw_rel = wrap_angle(yaw_error_rad - yaw_t)
        return (yaw_rel, motor_cw - cw_t, motor_ccw - ccw_t,
                math.nan if accel_z_mps2 is None else float(accel_z_mps2), pull)


def relative_columns(t_s, yaw_error_rad, motor_cw, motor_ccw, accel_norm_xy, tilt_norm, rate_hz: float,
                     z_error_m=None, params: TrimParams | None = None) -> dict[str, list[float]]:
    """The hover-relative columns of a recorded feature table (no vertical acceleration: the real flights),
    computed step by step with :class:`DerivedFeatures`, the extractor's code. Returns {name: values}."""
    from hdi_detector.features.definitions import MOTOR_CCW_REL, MOTOR_CW_REL, YAW_REL
    d = DerivedFeatures(rate_hz, params)
    out: dict[str, list[float]] = {YAW_REL: [], MOTOR_CW_REL: [], MOTOR_CCW_REL: []}
    for k in range(len(t_s)):
        ez = None if z_error_m is None else float(z_error_m[k])
        yr, cr, ccr, _, _ = d.update(float(t_s[k]), float(accel_norm_xy[k]), float(tilt_norm[k]),
                                     float(yaw_error_rad[k]), float(motor_cw[k]), float(motor_ccw[k]), ez, None)
        out[YAW_REL].append(yr)
        out[MOTOR_CW_REL].append(cr)
        out[MOTOR_CCW_REL].append(ccr)
    return out
