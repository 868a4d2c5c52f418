"""Stamp-driven fixed-rate feature extraction, shared by the live feature node and the offline bag path.

Feature steps fall on absolute multiples of the feature period (``k / rate_hz`` seconds of the stamps'
clock), so the values depend only on message stamps and contents, never on arrival timing: fed the same
messages, the node and ``hdi_detector.pipeline`` produce identical steps.

Rule for boundary ``b``: it is emitted on the first estimator state stamped strictly after ``b`` (so all
inputs stamped <= b have been seen, in stamp order offline and in practice live), or earlier, on the state
stamped exactly ``b``, when the setpoint and motor streams have already delivered a sample stamped >= b
(each stream is in stamp order, so nothing stamped <= b can still come). With IMU stamps on the feature
grid (a 1 kHz IMU and a 100 or 250 Hz feature rate) and those topics at or above the feature rate, this
saves one state period of latency (4 ms with the estimator decimated to 250 Hz) for the same values;
offline the merge puts setpoints and motor commands before a state of the same stamp. It uses
- the latest state stamped <= b for attitude, position (smooth, mocap-fused signals);
- the mean of the world-frame accelerations stamped in (b - period, b] (the noisy 1 kHz IMU signal is
  box-car averaged over the step instead of point-sampled, a cheap anti-alias filter);
- the latest setpoint and motor commands stamped <= b (zero-order hold).
Boundaries with no recent enough state or motor data are skipped and counted, never filled with stale
values.
"""
from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from hdi_detector.features.compute import step_feature_values
from hdi_detector.features.definitions import (ALL_FEATURES, DERIVED_FEATURES, MOTOR_CCW, MOTOR_CCW_REL, MOTOR_CW,
                                               MOTOR_CW_REL, PULL_ACCEL, YAW_ERROR, Z_ERROR, feature_names)
from hdi_detector.features.trim import DerivedFeatures, TrimParams
from hdi_detector.rosio.stamps import stamp_ns

MAX_STATE_AGE_S = 0.05   # a step is skipped when the newest estimator state is older than this (feature_node's too)
MAX_MOTOR_AGE_S = 0.1    # ... or the newest motor command
DEFAULT_RATE_HZ = 100.0
"""Default feature rate. The force signatures last 0.3 to 1.6 s and the vehicle's closed loop responds
with time constants of 0.02 to 0.3 s (Table 2), so 100 Hz resolves them with margin (10 ms steps, a
10-step confirmation costs 100 ms of the 500 ms release budget), while the LSTM runs 2.5x fewer steps than
at 250 Hz and 10x fewer than at the 1 kHz IMU rate, which keeps training sequences short and inference
cheap. Any rate works (the detector benchmark uses 250 Hz); the model artifact records the one it
was trained at."""


class StateLike(Protocol):
    """What ``update_state`` reads from ``hdi_detector.estimation.EstimatorOutput``."""

    stamp_s: float
    q_wxyz: np.ndarray
    position_m: np.ndarray
    accel_world_mps2: np.ndarray


@dataclass(frozen=True)
class FeatureStep:
    """Raw (not z-scored) feature values at one fixed-rate boundary."""

    stamp_s: float
    names: tuple[str, ...]
    values: np.ndarray


def _positive(name: str, value: float) -> float:
    """``value`` as a float; ValueError unless finite and > 0."""
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f'{name} must be finite and > 0, got {value}')
    return value


class FeatureExtractor:
    """Turns estimator states, setpoints and motor commands (fed in stamp order) into fixed-rate features."""

    HISTORY = 256  # feature periods of setpoint / motor samples kept for the "latest <= boundary" lookup

    def __init__(self, feature_set: str = 'six_ez', rate_hz: float = DEFAULT_RATE_HZ, normalisation_g: float = 1.0,
                 max_state_age_s: float = MAX_STATE_AGE_S, max_motor_age_s: float = MAX_MOTOR_AGE_S,
                 average_accel: bool = True,
                 trim_params: TrimParams | None = None) -> None:
        if not (math.isfinite(rate_hz) and 0.0 < rate_hz <= 10000.0):
            raise ValueError(f'rate_hz must be in (0, 10000], got {rate_hz}')
        self.feature_set = feature_set
        self.names = feature_names(feature_set)
        self._index = tuple(ALL_FEATURES.index(n) for n in self.names)
        self.rate_hz = float(rate_hz)
        self.period_ns = int(round(1e9 / self.rate_hz))
        self.max_state_age_ns = int(round(max_state_age_s * 1e9))
        self.max_motor_age_ns = int(round(max_motor_age_s * 1e9))
        self.average_accel = bool(average_accel)
        # The derived (hover-relative, force) features need the vehicle's commands and yaw error: the whole
        # base set is computed for them (trim.DerivedFeatures), whichever of them the set names.
        self._derived = DerivedFeatures(rate_hz, trim_params) if any(n in DERIVED_FEATURES for n in self.names) else None
        self.needs_motors = any(n in self.names for n in (MOTOR_CW, MOTOR_CCW, MOTOR_CW_REL, MOTOR_CCW_REL, PULL_ACCEL))
        self.needs_setpoint = YAW_ERROR in self.names or Z_ERROR in self.names or self._derived is not None
        self._g = 1.0
        self.normalisation_g = normalisation_g
        self._motor_scale = 1.0
        self.rejections: Counter[str] = Counter()
        """Counted rejections/skips by reason (out_of_order_*, non_finite_*, stale_*, no_*)."""
        self.reset()

    @property
    def normalisation_g(self) -> float:
        """G of eq 23, multiplying z_error_m (1.0 on the platform the model was trained on)."""
        return self._g

    @normalisation_g.setter
    def normalisation_g(self, value: float) -> None:
        self._g = _positive('normalisation_g', value)

    @property
    def motor_scale(self) -> float:
        """Factor on the motor commands (motor_cw / motor_ccw): trained / flown hover command for the hover-relative
        normalisation (issue 16), 1.0 on the platform the model was trained on."""
        return self._motor_scale

    @motor_scale.setter
    def motor_scale(self, value: float) -> None:
        self._motor_scale = _positive('motor_scale', value)

    def reset(self) -> None:
        """Forget all inputs (e.g. after a clock jump); rejection counters are kept."""
        self._setpoints: deque[tuple[int, tuple, float]] = deque(maxlen=self.HISTORY)
        self._motors: deque[tuple[int, tuple]] = deque(maxlen=self.HISTORY)
        self._state: tuple[int, tuple, tuple, tuple] | None = None  # stamp_ns, q, p, accel
        self._accel_sum = [0.0, 0.0, 0.0]
        self._accel_n = 0
        self._next_boundary_ns: int | None = None
        if getattr(self, '_derived', None) is not None:
            self._derived.reset()

    # ---- inputs -------------------------------------------------------------------------------------
    def update_setpoint(self, stamp_s: float, position_m, yaw_rad: float) -> bool:
        """Add a position + yaw setpoint (ENU); False (counted) if rejected."""
        return self.update_setpoint_floats(stamp_s, _floats(position_m, 3), yaw_rad)

    def update_setpoint_floats(self, stamp_s: float, p: tuple[float, float, float], yaw_rad: float) -> bool:
        """``update_setpoint`` with the position as a tuple of three Python floats (offline replay's form)."""
        if not math.isfinite(stamp_s + p[0] + p[1] + p[2] + yaw_rad):
            self.rejections['non_finite_setpoint'] += 1
            return False
        ns = stamp_ns(stamp_s)
        if self._setpoints and ns < self._setpoints[-1][0]:
            self.rejections['out_of_order_setpoint'] += 1
            return False
        self._hold(self._setpoints, (ns, p, float(yaw_rad)))
        return True

    def update_motors(self, stamp_s: float, commands) -> bool:
        """Add motor commands u1..u4 (0..1, numbering of MotorCommands.msg); False (counted) if rejected."""
        return self.update_motors_floats(stamp_s, _floats(commands, 4))

    def update_motors_floats(self, stamp_s: float, u: tuple[float, float, float, float]) -> bool:
        """``update_motors`` with the commands as a tuple of four Python floats (offline replay's form: 1 kHz,
        where the conversion cost as much as the rest)."""
        if not math.isfinite(stamp_s + u[0] + u[1] + u[2] + u[3]):
            self.rejections['non_finite_motors'] += 1
            return False
        ns = stamp_ns(stamp_s)
        if self._motors and ns < self._motors[-1][0]:
            self.rejections['out_of_order_motors'] += 1
            return False
        self._hold(self._motors, (ns, u))
        return True

    def _hold(self, history: deque, entry: tuple) -> None:
        """Append ``entry`` to a zero-order-held stream's history, replacing the last entry when both fall in the
        same feature period: a boundary only ever uses the latest sample stamped <= it, so the history then
        spans HISTORY feature periods whatever the stream's rate. A fixed count of raw samples spanned 51 ms of
        motor commands fed at 5 kHz, less than the state stream lagged under load: every step found no motor
        command old enough and was skipped ('no_motors', issue 20 item 5)."""
        if history and _ceil_to(history[-1][0], self.period_ns) == _ceil_to(entry[0], self.period_ns):
            history[-1] = entry
        else:
            history.append(entry)

    def update_state(self, state: StateLike) -> list[FeatureStep]:
        """Add an estimator output; returns the feature steps whose boundaries this stamp closed."""
        return self.update_state_arrays(state.stamp_s, state.q_wxyz, state.position_m, state.accel_world_mps2)

    def update_state_arrays(self, stamp_s: float, q_wxyz, position_m, accel_world_mps2) -> list[FeatureStep]:
        """``update_state`` from plain arrays (q [w, x, y, z] body FLU -> world ENU; accel ENU, gravity removed)."""
        # Python floats, not numpy: this runs at the 1 kHz IMU rate and scalar numpy calls cost microseconds.
        return self.update_state_floats(float(stamp_s), _floats(q_wxyz, 4), _floats(position_m, 3),
                                        _floats(accel_world_mps2, 3))

    def update_state_floats(self, stamp_s: float, q: tuple[float, float, float, float],
                            p: tuple[float, float, float], a: tuple[float, float, float]) -> list[FeatureStep]:
        """``update_state`` from tuples of Python floats (q [w, x, y, z], position ENU, accel ENU gravity-free):
        the form ``Estimator.update_imu_floats`` returns, so offline replay converts nothing."""
        q0, q1, q2, q3 = q
        a0, a1, a2 = a
        if not math.isfinite(stamp_s + q0 + q1 + q2 + q3 + p[0] + p[1] + p[2] + a0 + a1 + a2) \
                or q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3 < 1e-12:
            self.rejections['non_finite_state'] += 1
            return []
        ns = stamp_ns(stamp_s)
        if self._state is not None and ns <= self._state[0]:
            self.rejections['out_of_order_state'] += 1
            return []
        steps: list[FeatureStep] = []
        if self._next_boundary_ns is None:
            self._next_boundary_ns = _ceil_to(ns, self.period_ns)
        while ns > self._next_boundary_ns:
            b = self._next_boundary_ns
            self._close(b, steps)
            # Jump over boundaries that fall inside a gap in the state stream (counted, not emitted).
            nxt = b + self.period_ns
            last_ok = self._state[0] + self.max_state_age_ns if self._state is not None else b
            if nxt > last_ok and ns > nxt:
                first_after = _ceil_to(ns, self.period_ns)
                self.rejections['stale_state'] += (first_after - nxt) // self.period_ns
                nxt = first_after
            self._next_boundary_ns = nxt
        self._state = (ns, q, p, a)
        acc = self._accel_sum
        acc[0] += a0
        acc[1] += a1
        acc[2] += a2
        self._accel_n += 1
        if ns == self._next_boundary_ns and self._held_inputs_reach(ns):
            self._close(ns, steps)
            self._next_boundary_ns = ns + self.period_ns
        return steps

    def _close(self, b_ns: int, steps: list[FeatureStep]) -> None:
        """Emit boundary ``b_ns`` into ``steps`` (unless skipped) and start the next step's accel average."""
        step = self._emit(b_ns)
        if step is not None:
            steps.append(step)
        self._accel_sum = [0.0, 0.0, 0.0]
        self._accel_n = 0

    def _held_inputs_reach(self, b_ns: int) -> bool:
        """True when the zero-order-held streams the features need have a sample stamped >= b_ns."""
        if self.needs_motors and not (self._motors and self._motors[-1][0] >= b_ns):
            return False
        return not self.needs_setpoint or bool(self._setpoints and self._setpoints[-1][0] >= b_ns)

    # ---- output -------------------------------------------------------------------------------------
    def _emit(self, b_ns: int) -> FeatureStep | None:
        if self._state is None or b_ns - self._state[0] > self.max_state_age_ns:
            self.rejections['stale_state'] += 1
            return None
        _, q, p, a_last = self._state
        if self.average_accel and self._accel_n:
            accel = (self._accel_sum[0] / self._accel_n, self._accel_sum[1] / self._accel_n,
                     self._accel_sum[2] / self._accel_n)
        else:
            accel = a_last
        sp_p, sp_yaw = (0.0, 0.0, 0.0), 0.0
        if self.needs_setpoint:
            sp = _latest_at(self._setpoints, b_ns)
            if sp is None:
                self.rejections['no_setpoint'] += 1
                return None
            sp_p, sp_yaw = sp[1], sp[2]
        u = (0.0, 0.0, 0.0, 0.0)
        if self.needs_motors:
            m = _latest_at(self._motors, b_ns)
            if m is None:
                self.rejections['no_motors'] += 1
                return None
            if b_ns - m[0] > self.max_motor_age_ns:
                self.rejections['stale_motors'] += 1
                return None
            u = m[1]
            if self._motor_scale != 1.0:
                k = self._motor_scale
                u = (u[0] * k, u[1] * k, u[2] * k, u[3] * k)
        f = step_feature_values(accel, q, p, sp_p, sp_yaw, u, self._g)
        if self._derived is not None:
            # z error for quietness is the vehicle's own (unscaled by G): the trim is about this vehicle.
            f = f + self._derived.update(b_ns * 1e-9, f[0], f[1], f[3], f[4], f[5], sp_p[2] - p[2], accel[2])
        values = np.array([f[i] for i in self._index], dtype=np.float64)
        values.setflags(write=False)
        return FeatureStep(stamp_s=b_ns * 1e-9, names=self.names, values=values)


def _floats(v, n: int) -> tuple[float, ...]:
    """n Python floats from a sequence or array (ValueError on a wrong length)."""
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if len(v) != n:
        raise ValueError(f'expected {n} values, got {len(v)}')
    return tuple(map(float, v))


def _ceil_to(ns: int, period_ns: int) -> int:
    return -(-ns // period_ns) * period_ns


def _latest_at(history: deque, b_ns: int):
    """Latest entry stamped <= b_ns (history is in stamp order; scan from the newest end)."""
    for entry in reversed(history):
        if entry[0] <= b_ns:
            return entry
    return None
