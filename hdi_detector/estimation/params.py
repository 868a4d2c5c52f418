"""The estimator's tuning, one dataclass whose fields carry their range and description (``estimator_node``
declares one ROS parameter per field from them)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from hdi_detector.geometry import GRAVITY_MPS2


def _param(default: float, lo: float, hi: float, doc: str):
    """A tunable with its valid range and description (the node declares them as ROS parameters from this)."""
    return field(default=default, metadata={'range': (lo, hi), 'doc': doc})


@dataclass(frozen=True)
class EstimatorParams:
    """Estimator tuning. Defaults were chosen on the simulator (test/test_estimation_sim.py holds the bounds).

    Each field carries ``metadata['range']`` (inclusive) and ``metadata['doc']``; ``estimator_node`` declares one
    ROS parameter per field from them.
    """

    beta: float = _param(0.033, 1e-4, 10.0, (
        'Madgwick gain [rad/s], the gradient-step rate. Madgwick suggests sqrt(3/4) * gyro error; 0.033 (the ahrs '
        'default) keeps the hover tilt error small and rejects the short linear accelerations of touches and wind.'))
    gravity_mps2: float = _param(GRAVITY_MPS2, 9.0, 10.5, 'Gravity removed from the world-frame acceleration [m/s^2].')
    accel_min_mps2: float = _param(0.3 * GRAVITY_MPS2, 0.0, GRAVITY_MPS2, (
        'Below this specific-force norm [m/s^2] (free fall, a dead sensor) the accelerometer correction is skipped '
        'and the gyro alone is integrated.'))
    accel_max_correction_mps2: float = _param(3.0 * GRAVITY_MPS2, GRAVITY_MPS2, 400.0, (
        'Above this norm [m/s^2] (impacts) the accelerometer says little about gravity: correction skipped.'))
    accel_max_mps2: float = _param(32.0 * GRAVITY_MPS2, GRAVITY_MPS2, 1000.0, (
        'Samples beyond any accelerometer range [m/s^2] (+-16 g on the BMI160, with margin) are rejected as corrupt.'))
    gyro_max_rps: float = _param(50.0, 1.0, 200.0, (
        'Samples beyond any gyro range [rad/s] (2000 deg/s = 34.9 rad/s, with margin) are rejected as corrupt.'))
    max_dt_s: float = _param(0.05, 1e-4, 10.0, (
        'An IMU stamp gap longer than this [s] is not integrated across (the rate over the gap is unknown).'))
    mocap_timeout_s: float = _param(0.1, 1e-3, 10.0, (
        'Mocap older than this [s] is stale: such a fix is rejected on arrival, and the state runs on the IMU alone '
        'once the last fix is this old.'))
    mocap_yaw_gain: float = _param(0.05, 0.0, 1.0, (
        'Fraction of the mocap yaw innovation applied per fix (time constant 1 / (gain * 250 Hz) = 80 ms).'))
    mocap_position_noise_m: float = _param(0.0005, 1e-5, 1.0, (
        'Mocap position noise, 1 sigma [m] (OptiTrack-class: 0.1 to 0.5 mm; the simulator draws 0.3 mm).'))
    accel_noise_density: float = _param(0.1, 1e-3, 100.0, (
        'World-acceleration error as white noise [m/s^2/sqrt(Hz)], the position filter process noise. It covers tilt '
        'error times g and vibration, which are mostly slow biases, so the white model is conservative: on the '
        'simulator the stated position/velocity sigmas (0.29 mm, 1.6 cm/s) are about 2x and 3x the actual RMS errors.'))
    initial_velocity_sigma_mps: float = _param(1.0, 1e-3, 100.0, 'Prior velocity 1 sigma at the first fix [m/s].')
    mocap_max_innovation_m: float = _param(0.3, 1e-3, 100.0, (
        'A fix further than this [m] from the prediction is an outlier (marker swap) and rejected...'))
    mocap_max_yaw_innovation_rad: float = _param(0.5, 1e-3, math.pi, (
        '... as is a fix whose yaw disagrees by more than this [rad] ...'))
    mocap_outlier_reset_count: int = field(default=25, metadata={'range': (1, 100000), 'doc': (
        '... unless this many outliers come in a row (0.1 s at 250 Hz): then mocap is believed and the filter '
        'restarts on it.')})
    clock_jump_count: int = field(default=50, metadata={'range': (2, 100000), 'doc': (
        'This many consecutive out-of-order samples mean the clock itself went back (simulator restart, bag loop, '
        'or one corrupt future stamp before): time is re-anchored there, the attitude and position kept.')})
    max_imu_jump_s: float = _param(1.0, 1e-3, 3600.0, (
        'An IMU stamp more than this [s] after the last one is taken as corrupt and rejected, unless '
        'imu_jump_count samples continue from it (an outage ended): then time is re-anchored there as a gap.'))
    imu_jump_count: int = field(default=5, metadata={'range': (2, 100000), 'doc': (
        'Consecutive samples, each within max_dt_s of the one before, that confirm a forward jump of the IMU '
        'stamps as real (5 ms at 1 kHz); one corrupt future stamp alone never moves the filter time.')})
    tilt_sigma_rad: float = _param(math.radians(0.6), 0.0, 1.0, (
        'Roll/pitch 1 sigma [rad] reported in covariances (Madgwick has none): the worst simulator hover RMS over five '
        'seeds (0.55 deg, mostly accelerometer bias), rounded up.'))
    yaw_sigma_rad: float = _param(math.radians(0.5), 0.0, 1.0, (
        'Yaw 1 sigma [rad] with fresh mocap: the simulator gives 0.02 deg RMS, but a real rigid body is only as well '
        'aligned with the IMU as its markers were defined (tenths of a degree).'))
    yaw_drift_rps: float = _param(math.radians(1.0), 0.0, 1.0, (
        'Assumed yaw drift rate without mocap (gyro z bias) [rad/s]: yaw sigma grows by this times mocap_age_s.'))
    gyro_noise_rps: float = _param(0.011, 0.0, 1.0, (
        'Gyro noise 1 sigma per sample [rad/s], the angular-velocity covariance: BMI160 white noise at 1 kHz '
        '(0.004) with motor vibration (0.01) as the simulator draws them while armed.'))

    def __post_init__(self) -> None:
        """Reject nonsensical tuning with a clear message (NaN included)."""
        for f in fields(self):
            value = getattr(self, f.name)
            lo, hi = f.metadata['range']
            if not lo <= value <= hi:  # False for NaN as well
                raise ValueError(f'EstimatorParams.{f.name} must be in [{lo}, {hi}], got {value!r}')
        if not self.accel_min_mps2 < self.accel_max_correction_mps2 <= self.accel_max_mps2:
            raise ValueError('EstimatorParams: need accel_min_mps2 < accel_max_correction_mps2 <= accel_max_mps2')
