"""The onboard state estimator (paper section 4.1): Madgwick attitude from the IMU, fused with motion capture.

- Attitude: Madgwick's IMU-only filter (``madgwick.py``), initialised from the accelerometer, dt from the stamps.
- Yaw: unobservable from gravity (no magnetometer), so it drifts with the gyro bias. Mocap yaw corrects it through a
  yaw offset applied about the world z axis: q_out = qz(yaw_offset) (x) q_madgwick. Turning about world z leaves the
  ZYX roll and pitch exactly as Madgwick estimated them (mocap tilt is not used: the IMU observes tilt well and the
  gravity reference is what the features relate to), and the Madgwick core stays a pure, verifiable filter (its
  update commutes with a world-z rotation, so this equals correcting its state).
- Position/velocity: a Kalman filter per axis (``position_filter.py``) propagates with the gravity-free world
  acceleration at the IMU rate and is corrected by mocap position (250 Hz): velocity is "mocap, filtered", and
  between fixes and through dropouts the estimate is IMU-propagated while ``mocap_age_s`` says how stale mocap is.

Frames and conventions: world ENU, body FLU (REP-103); quaternions [w, x, y, z] body -> world; the accelerometer is
REP-145 specific force. accel_world_mps2 = R(q) accel - [0, 0, g].

Bad input never corrupts the state: a rejected sample returns None / False and is counted in ``rejections`` by
reason; an input used only partly (free fall: accelerometer correction skipped, gyro still integrated; a stamp gap:
no integration across it; mocap timing out) is counted in ``events``.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hdi_detector.estimation.madgwick import QuatTuple, madgwick_update_imu, quat_from_accel
from hdi_detector.estimation.position_filter import PositionFilter
from hdi_detector.estimation.params import EstimatorParams
from hdi_detector.estimation.quaternion import rotate_about_world_z_cs
from hdi_detector.geometry import wrap_angle, yaw_of

# Reasons a sample is rejected (dropped, state untouched).
IMU_NONFINITE = 'imu_nonfinite'
IMU_OUT_OF_RANGE = 'imu_out_of_range'
IMU_DUPLICATE_STAMP = 'imu_duplicate_stamp'
IMU_OUT_OF_ORDER = 'imu_out_of_order'
IMU_NO_GRAVITY_AT_INIT = 'imu_no_gravity_at_init'
IMU_FUTURE_STAMP = 'imu_future_stamp'    # far ahead of the stream and not followed by the stream: corrupt
MOCAP_NONFINITE = 'mocap_nonfinite'
MOCAP_BAD_QUATERNION = 'mocap_bad_quaternion'
MOCAP_DUPLICATE_STAMP = 'mocap_duplicate_stamp'
MOCAP_OUT_OF_ORDER = 'mocap_out_of_order'
MOCAP_STALE = 'mocap_stale'
MOCAP_FROM_FUTURE = 'mocap_from_future'
MOCAP_OUTLIER = 'mocap_outlier'
REJECTION_REASONS: tuple[str, ...] = (
    IMU_NONFINITE, IMU_OUT_OF_RANGE, IMU_DUPLICATE_STAMP, IMU_OUT_OF_ORDER, IMU_NO_GRAVITY_AT_INIT, IMU_FUTURE_STAMP,
    MOCAP_NONFINITE, MOCAP_BAD_QUATERNION, MOCAP_DUPLICATE_STAMP, MOCAP_OUT_OF_ORDER, MOCAP_STALE,
    MOCAP_FROM_FUTURE, MOCAP_OUTLIER)

# Conditions handled without dropping the sample.
ACCEL_FREE_FALL = 'accel_free_fall'      # |a| below accel_min_mps2: gyro-only step
ACCEL_HIGH = 'accel_high'                # |a| above accel_max_correction_mps2: gyro-only step
IMU_GAP = 'imu_gap'                      # dt above max_dt_s: time re-anchored, no integration across the gap
MOCAP_TIMEOUT = 'mocap_timeout'          # mocap went stale (counted once per dropout)
MOCAP_RESET = 'mocap_reset'              # a streak of outliers was accepted as the truth: filter restarted on it
CLOCK_JUMP = 'clock_jump'                # IMU stamps went back for good (sim restart, bag loop): time re-anchored
MOCAP_CLOCK_JUMP = 'mocap_clock_jump'    # the same for mocap stamps
EVENT_REASONS: tuple[str, ...] = (ACCEL_FREE_FALL, ACCEL_HIGH, IMU_GAP, MOCAP_TIMEOUT, MOCAP_RESET, CLOCK_JUMP,
                                  MOCAP_CLOCK_JUMP)


@dataclass(slots=True)
class EstimatorOutput:
    """The estimate at one IMU sample. Frames: world ENU, body FLU; quaternion order [w, x, y, z]."""

    stamp_s: float
    q_wxyz: np.ndarray
    """(4,) attitude [w, x, y, z], body FLU -> world ENU, yaw corrected by mocap."""
    position_m: np.ndarray
    """(3,) ENU world position."""
    velocity_mps: np.ndarray
    """(3,) ENU world velocity."""
    accel_world_mps2: np.ndarray
    """(3,) ENU world linear acceleration, gravity removed: R(q) accel - [0, 0, g]."""
    angular_velocity_rps: np.ndarray
    """(3,) FLU body rate (the gyro sample)."""
    mocap_age_s: float
    """Time since the last accepted mocap fix [s] (0 when fresh; inf before the first fix)."""


ImuState = tuple[QuatTuple, tuple[float, float, float], tuple[float, float, float], float]
"""An accepted IMU sample's state as Python floats: (q_wxyz [w, x, y, z] body FLU -> world ENU, ENU position_m,
ENU accel_world_mps2 gravity removed, mocap_age_s), as in :class:`EstimatorOutput`."""


def _floats3(v: Sequence[float] | np.ndarray, what: str) -> tuple[float, float, float]:
    """Three Python floats from a 3-vector (Python floats: scalar arithmetic on np.float64 is several times slower)."""
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if len(v) != 3:
        raise ValueError(f'{what} must have 3 elements, got {len(v)}')
    return float(v[0]), float(v[1]), float(v[2])


class Estimator:
    """Attitude, position and velocity from a 1 kHz IMU and 250 Hz mocap, one sample at a time (stamp order).

    Feed ``update_imu`` and ``update_mocap`` as samples arrive; each returns without touching the state when the
    sample is bad, and counts why in ``rejections``.
    """

    def __init__(self, params: EstimatorParams | None = None):
        """Start uninitialised; the first usable IMU sample initialises the attitude from gravity."""
        self._p = params if params is not None else EstimatorParams()
        self._squares()
        self.rejections: dict[str, int] = dict.fromkeys(REJECTION_REASONS, 0)
        self.events: dict[str, int] = dict.fromkeys(EVENT_REASONS, 0)
        self.last_rejection: str | None = None
        self.last_event: str | None = None
        self.event_count = 0
        """Total of ``events`` (a cheap "anything new?" check for throttled logging)."""
        self.reset()

    @property
    def params(self) -> EstimatorParams:
        """The tuning in use (assigning it is ``set_params``)."""
        return self._p

    @params.setter
    def params(self, params: EstimatorParams) -> None:
        self.set_params(params)

    def _squares(self) -> None:
        # Squared thresholds, compared with squared norms once per 1 kHz sample.
        p = self._p
        self._accel_min2 = p.accel_min_mps2 ** 2
        self._accel_max_correction2 = p.accel_max_correction_mps2 ** 2
        self._accel_max2 = p.accel_max_mps2 ** 2
        self._gravity_mps2, self._mocap_timeout_s = p.gravity_mps2, p.mocap_timeout_s  # read per sample

    def set_params(self, params: EstimatorParams) -> None:
        """Retune on the fly (e.g. a ROS parameter change); the state carries on."""
        self._p = params
        self._squares()
        self._pos.set_noise(params.accel_noise_density, params.mocap_position_noise_m,
                            params.initial_velocity_sigma_mps)

    def reset(self) -> None:
        """Forget the state (counters are kept)."""
        p = self._p
        self._q_mad: QuatTuple = (1.0, 0.0, 0.0, 0.0)
        self._q: QuatTuple = self._q_mad
        self._initialised = False
        self._imu_stamp_s = -math.inf
        self._set_yaw_offset(0.0)
        self._have_mocap = False
        self._mocap_stale = True
        self._mocap_stamp_s = -math.inf      # last mocap stamp seen (ordering)
        self._mocap_fix_stamp_s = -math.inf  # last accepted fix (age)
        self._mocap_yaw_rad = 0.0            # last accepted fix's yaw (initialises the attitude's yaw)
        self._outlier_streak = 0
        self._imu_backward_streak = 0
        self._imu_jump_streak = 0
        self._imu_jump_stamp_s = -math.inf
        self._mocap_backward_streak = 0
        self._world_yaw_rate_rps = 0.0
        self._pos = PositionFilter(p.accel_noise_density, p.mocap_position_noise_m, p.initial_velocity_sigma_mps)

    # ------------------------------------------------------------------ IMU
    def update_imu(self, stamp_s: float, gyro_rps: Sequence[float] | np.ndarray,
                   accel_mps2: Sequence[float] | np.ndarray) -> EstimatorOutput | None:
        """Filter one IMU sample (gyro FLU rad/s, accel FLU specific force m/s^2); None when it is rejected."""
        gx, gy, gz = _floats3(gyro_rps, 'gyro_rps')
        ax, ay, az = _floats3(accel_mps2, 'accel_mps2')
        if self.update_imu_floats(float(stamp_s), gx, gy, gz, ax, ay, az) is None:
            return None
        return self.last_output()

    def update_imu_floats(self, stamp_s: float, gx: float, gy: float, gz: float,
                          ax: float, ay: float, az: float) -> ImuState | None:
        """``update_imu`` on Python floats, returning the state as tuples of floats (None when rejected).

        The one implementation of the IMU step: ``update_imu`` calls it and wraps the result in an
        :class:`EstimatorOutput` (``last_output``); offline replay calls it directly, which saves the
        conversions and the numpy arrays per 1 kHz sample (``hdi_detector.pipeline``).
        """
        p = self._p
        # One finiteness test for all seven numbers: any NaN/Inf makes the sum non-finite.
        if not math.isfinite(stamp_s + gx + gy + gz + ax + ay + az):
            return self._reject(IMU_NONFINITE)
        a_norm2 = ax * ax + ay * ay + az * az
        g_max = p.gyro_max_rps
        if abs(gx) > g_max or abs(gy) > g_max or abs(gz) > g_max or a_norm2 > self._accel_max2:
            return self._reject(IMU_OUT_OF_RANGE)
        usable_accel = self._accel_min2 <= a_norm2 <= self._accel_max_correction2

        if not self._initialised:
            if not usable_accel:
                return self._reject(IMU_NO_GRAVITY_AT_INIT)
            # Roll/pitch from gravity; yaw from mocap when a fix came first (then no yaw offset is needed).
            self._q_mad = quat_from_accel(ax, ay, az, self._mocap_yaw_rad if self._have_mocap else 0.0)
            self._set_yaw_offset(0.0)
            self._initialised = True
            self._imu_stamp_s = stamp_s
            self._q = self._q_mad
            return self._output(stamp_s, gx, gy, gz, ax, ay, az, 0.0)

        dt_s = stamp_s - self._imu_stamp_s
        if dt_s <= 0.0:
            if dt_s == 0.0:
                return self._reject(IMU_DUPLICATE_STAMP)
            self._imu_backward_streak += 1
            if self._imu_backward_streak < p.clock_jump_count:
                return self._reject(IMU_OUT_OF_ORDER)
            # Not a reordered sample but a clock that went back: re-anchor time (no integration across the jump);
            # mocap stamps of the old time base are forgotten, so the next fix is taken as after a dropout.
            self._event(CLOCK_JUMP)
            self._imu_backward_streak = 0
            self._imu_stamp_s = stamp_s
            self._mocap_stamp_s = self._mocap_fix_stamp_s = -math.inf
            return self._output(stamp_s, gx, gy, gz, ax, ay, az, 0.0)
        self._imu_backward_streak = 0
        if dt_s > p.max_imu_jump_s:
            # Far ahead: one corrupt stamp (it would otherwise become the filter time and every later sample
            # "out of order") unless the stream carries on from it.
            continues = 0.0 < stamp_s - self._imu_jump_stamp_s <= p.max_dt_s
            self._imu_jump_streak = self._imu_jump_streak + 1 if continues else 1
            self._imu_jump_stamp_s = stamp_s
            if self._imu_jump_streak < p.imu_jump_count:
                return self._reject(IMU_FUTURE_STAMP)
        self._imu_jump_streak = 0
        self._imu_jump_stamp_s = -math.inf
        self._imu_stamp_s = stamp_s
        if dt_s > p.max_dt_s:
            # The rate over a gap is unknown: do not integrate it; position coasts on velocity (covariance grows).
            self._event(IMU_GAP)
            return self._output(stamp_s, gx, gy, gz, ax, ay, az, dt_s, integrate=False)
        if not usable_accel:
            self._event(ACCEL_FREE_FALL if a_norm2 < self._accel_min2 else ACCEL_HIGH)
        self._q_mad = q_mad = madgwick_update_imu(self._q_mad, gx, gy, gz, ax, ay, az, p.beta, dt_s, usable_accel)
        self._q = rotate_about_world_z_cs(q_mad, *self._yaw_cs) if self._yaw_offset_rad else q_mad
        return self._output(stamp_s, gx, gy, gz, ax, ay, az, dt_s)

    def _output(self, stamp_s: float, gx: float, gy: float, gz: float, ax: float, ay: float, az: float,
                dt_s: float, integrate: bool = True) -> ImuState:
        """World acceleration, position propagation, staleness bookkeeping; the state as tuples of floats."""
        q = self._q
        qw, qx, qy, qz = q
        # R(q) rows (body -> world).
        r00, r01, r02 = 1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy - qw * qz), 2.0 * (qx * qz + qw * qy)
        r10, r11, r12 = 2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qx * qx + qz * qz), 2.0 * (qy * qz - qw * qx)
        r20, r21, r22 = 2.0 * (qx * qz - qw * qy), 2.0 * (qy * qz + qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy)
        accel = (r00 * ax + r01 * ay + r02 * az, r10 * ax + r11 * ay + r12 * az,
                 r20 * ax + r21 * ay + r22 * az - self._gravity_mps2)
        self._world_yaw_rate_rps = r20 * gx + r21 * gy + r22 * gz
        pos = self._pos
        if dt_s > 0.0:
            if integrate:
                pos.predict(dt_s, accel[0], accel[1], accel[2])
            else:
                pos.predict(dt_s, 0.0, 0.0, 0.0)
        age = stamp_s - self._mocap_fix_stamp_s
        if age < 0.0:
            age = 0.0  # the fix is newer than this IMU sample
        if age > self._mocap_timeout_s and not self._mocap_stale:
            self._mocap_stale = True
            self._event(MOCAP_TIMEOUT)
        self._last = state = (q, (pos.px, pos.py, pos.pz), accel, age)
        self._last_gyro = (stamp_s, gx, gy, gz)
        return state

    def last_output(self) -> EstimatorOutput:
        """The state after the last accepted IMU sample as an :class:`EstimatorOutput` (numpy arrays)."""
        q, position, accel, age = self._last
        stamp_s, gx, gy, gz = self._last_gyro
        pos = self._pos
        return EstimatorOutput(stamp_s, np.array(q), np.array(position), np.array((pos.vx, pos.vy, pos.vz)),
                               np.array(accel), np.array((gx, gy, gz)), age)

    # ------------------------------------------------------------------ mocap
    def update_mocap(self, stamp_s: float, position_m: Sequence[float] | np.ndarray,
                     q_wxyz: Sequence[float] | np.ndarray) -> bool:
        """Fuse one mocap fix (ENU position, attitude [w, x, y, z] body -> world); False when it is rejected."""
        x, y, z = _floats3(position_m, 'position_m')
        if isinstance(q_wxyz, np.ndarray):
            q_wxyz = q_wxyz.tolist()
        if len(q_wxyz) != 4:
            raise ValueError(f'q_wxyz must have 4 elements [w, x, y, z], got {len(q_wxyz)}')
        return self.update_mocap_floats(float(stamp_s), x, y, z, float(q_wxyz[0]), float(q_wxyz[1]),
                                        float(q_wxyz[2]), float(q_wxyz[3]))

    def update_mocap_floats(self, stamp_s: float, x: float, y: float, z: float,
                            mw: float, mx: float, my: float, mz: float) -> bool:
        """``update_mocap`` on Python floats (the implementation behind it; offline replay calls it directly)."""
        p = self._p
        if not math.isfinite(stamp_s + x + y + z + mw + mx + my + mz):
            return self._reject_fix(MOCAP_NONFINITE)
        q_norm = math.sqrt(mw * mw + mx * mx + my * my + mz * mz)
        if abs(q_norm - 1.0) > 0.1:  # a zero quaternion is how some mocap drivers say "lost"
            return self._reject_fix(MOCAP_BAD_QUATERNION)
        dt_s = stamp_s - self._mocap_stamp_s
        if dt_s <= 0.0:
            if dt_s == 0.0:
                return self._reject_fix(MOCAP_DUPLICATE_STAMP)
            self._mocap_backward_streak += 1
            if self._mocap_backward_streak < p.clock_jump_count:
                return self._reject_fix(MOCAP_OUT_OF_ORDER)
            self._event(MOCAP_CLOCK_JUMP)  # forget the old time base; then judged against the IMU time like any fix
            self._mocap_stamp_s = -math.inf
        self._mocap_backward_streak = 0
        lag_s = stamp_s - self._imu_stamp_s  # > 0: fix newer than the filter time; < 0: delayed fix
        if self._initialised:
            if lag_s < -p.mocap_timeout_s:
                return self._reject_fix(MOCAP_STALE)
            if lag_s > p.mocap_timeout_s:
                return self._reject_fix(MOCAP_FROM_FUTURE)  # clocks disagree: trusting it would teleport the state
        self._mocap_stamp_s = stamp_s
        yaw_m = yaw_of((mw, mx, my, mz))  # scale-invariant: no need to normalise

        if not self._initialised or not self._have_mocap:
            self._accept_fix(stamp_s, yaw_m)
            self._pos.reset(x, y, z)
            if self._initialised:
                self._set_yaw_offset(wrap_angle(yaw_m - yaw_of(self._q_mad) - self._world_yaw_rate_rps * lag_s))
                self._q = rotate_about_world_z_cs(self._q_mad, *self._yaw_cs)
            return True

        pos = self._pos
        nx, ny, nz, s = pos.innovation(lag_s, x, y, z)
        # Madgwick yaw predicted at the fix time (yaw rate about world z times the lag), plus the offset.
        yaw_meas_offset = yaw_m - yaw_of(self._q_mad) - self._world_yaw_rate_rps * lag_s
        yaw_innov = wrap_angle(yaw_meas_offset - self._yaw_offset_rad)
        if not self._mocap_stale and (nx * nx + ny * ny + nz * nz > p.mocap_max_innovation_m ** 2
                                      or abs(yaw_innov) > p.mocap_max_yaw_innovation_rad):
            self._outlier_streak += 1
            if self._outlier_streak < p.mocap_outlier_reset_count:
                return self._reject_fix(MOCAP_OUTLIER)
            # Persistently "wrong" mocap is the truth (the vehicle was displaced, or the estimate diverged).
            self._event(MOCAP_RESET)
            pos.reset(x, y, z)
            self._set_yaw_offset(wrap_angle(yaw_meas_offset))
        elif self._mocap_stale:
            # After a dropout the IMU-only estimate has drifted: take the fix's yaw; the grown covariance makes the
            # position update snap to it.
            pos.correct(lag_s, nx, ny, nz, s)
            self._set_yaw_offset(wrap_angle(yaw_meas_offset))
        else:
            pos.correct(lag_s, nx, ny, nz, s)
            self._set_yaw_offset(wrap_angle(self._yaw_offset_rad + p.mocap_yaw_gain * yaw_innov))
        self._q = rotate_about_world_z_cs(self._q_mad, *self._yaw_cs)
        self._accept_fix(stamp_s, yaw_m)
        return True

    def _set_yaw_offset(self, yaw_rad: float) -> None:
        # The offset changes at the mocap rate, the attitude turns by it at the IMU rate: its cos/sin once.
        self._yaw_offset_rad = yaw_rad
        self._yaw_cs = (math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad))

    def _accept_fix(self, stamp_s: float, yaw_m: float) -> None:
        self._have_mocap = True
        self._mocap_stale = False
        self._outlier_streak = 0
        self._mocap_fix_stamp_s = stamp_s
        self._mocap_yaw_rad = yaw_m

    def _event(self, reason: str) -> None:
        """Count a handled condition (the sample was used)."""
        self.events[reason] += 1
        self.event_count += 1
        self.last_event = reason

    def _reject(self, reason: str) -> None:
        """Count a rejected IMU sample; None is update_imu's "rejected" answer."""
        self.rejections[reason] += 1
        self.last_rejection = reason
        return None

    def _reject_fix(self, reason: str) -> bool:
        """Count a rejected mocap fix; False is update_mocap's "rejected" answer."""
        self.rejections[reason] += 1
        self.last_rejection = reason
        return False

    # ------------------------------------------------------------------ queries
    @property
    def initialised(self) -> bool:
        """True once the attitude was initialised from gravity."""
        return self._initialised

    @property
    def has_mocap(self) -> bool:
        """True once a mocap fix was accepted."""
        return self._have_mocap

    @property
    def q_madgwick_wxyz(self) -> np.ndarray:
        """The pure Madgwick quaternion [w, x, y, z] (IMU only, yaw not corrected)."""
        return np.array(self._q_mad)

    @property
    def yaw_offset_rad(self) -> float:
        """Mocap yaw correction applied about world z on top of Madgwick."""
        return self._yaw_offset_rad

    def position_variance_m2(self) -> float:
        """Per-axis position variance [m^2] (isotropic: world and body frames alike)."""
        return self._pos.p00

    def velocity_mps_floats(self) -> tuple[float, float, float]:
        """ENU world velocity [m/s] now, as Python floats (``last_output().velocity_mps`` without the arrays)."""
        pos = self._pos
        return pos.vx, pos.vy, pos.vz

    def velocity_variance_m2s2(self) -> float:
        """Per-axis velocity variance [m^2/s^2] (isotropic)."""
        return self._pos.p11

    def yaw_variance_rad2(self, mocap_age_s: float) -> float:
        """Yaw variance [rad^2]: mocap's sigma, growing with the assumed drift rate as mocap ages; without any fix
        yaw is relative to the start and the variance is (pi)^2."""
        p = self.params
        if not self._have_mocap or not math.isfinite(mocap_age_s):
            return math.pi ** 2
        sigma = p.yaw_sigma_rad + p.yaw_drift_rps * mocap_age_s
        return sigma * sigma

    def tilt_variance_rad2(self) -> float:
        """Roll and pitch variance [rad^2] (EstimatorParams.tilt_sigma_rad squared)."""
        return self.params.tilt_sigma_rad ** 2
