"""Estimator accuracy against simulator ground truth (used by the accuracy tests and the benchmark's table)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hdi_detector.estimation.estimator import Estimator, EstimatorParams
from hdi_detector.estimation.offline import EstimateArrays, estimate_arrays
from hdi_detector.estimation.quaternion import euler_zyx_from_q
from hdi_detector.geometry import wrap_angle_array

# The issue-4 conditions: hover, a pull, a twist, a push, 3 m/s wind (Dryden gusts on), and hover through mocap
# dropouts (two 50 ms dropouts per second on average).
ACCURACY_SCENARIOS: dict[str, dict] = {
    'hover': {'name': 'hover', 'duration_s': 8.0},
    'pull': {'name': 'pull', 'duration_s': 8.0,
             'events': [{'type': 'pull', 't_s': 3.0, 'duration_s': 1.4, 'ramp_s': 0.2, 'magnitude_n': 4.0}]},
    'twist': {'name': 'twist', 'duration_s': 8.0,
              'events': [{'type': 'twist', 't_s': 3.0, 'duration_s': 1.2, 'torque_nm': 0.2}]},
    'push': {'name': 'push', 'duration_s': 8.0,
             'events': [{'type': 'push', 't_s': 3.0, 'duration_s': 1.0, 'magnitude_n': 3.0,
                         'direction': [0.0, 1.0, 0.0]}]},
    'wind_3mps': {'name': 'wind_3mps', 'duration_s': 8.0, 'wind': {'mean_mps': [3.0, 0.0, 0.0]}},
    'hover_mocap_dropouts': {'name': 'hover_mocap_dropouts', 'duration_s': 8.0, 'mocap_dropout_rate_hz': 2.0},
}
SETTLE_S = 1.0
"""The first second (attitude initialisation transient) is left out of the figures."""


@dataclass
class Accuracy:
    """RMS errors of one flight after SETTLE_S, and the estimates and estimator for further checks."""

    rpy_rms_deg: np.ndarray   # (3,) roll, pitch, yaw (ZYX)
    position_rms_m: float     # per axis
    velocity_rms_mps: float   # per axis
    n_compared: int
    estimates: EstimateArrays
    estimator: Estimator


def flight_accuracy(log, params: EstimatorParams | None = None) -> Accuracy:
    """Run the estimator over a simulator ``FlightLog`` as the live node would see it, and compare with the truth.

    Mocap reaches the estimator at ``arrival_s`` (capture + latency) with its capture stamp; truth samples are
    matched to IMU samples of the same stamp.
    """
    est = Estimator(params)
    out = estimate_arrays(log.imu.stamp_s, log.imu.gyro_rps, log.imu.accel_mps2, log.mocap.stamp_s,
                          log.mocap.position_m, log.mocap.q_wxyz, estimator=est, mocap_arrival_s=log.mocap.arrival_s)
    truth = log.truth
    idx = np.searchsorted(out.stamp_s, truth.stamp_s).clip(0, max(len(out.stamp_s) - 1, 0))
    ok = (np.abs(out.stamp_s[idx] - truth.stamp_s) < 1e-6) & (truth.stamp_s >= SETTLE_S)
    err = euler_zyx_from_q(out.q_wxyz[idx[ok]]) - euler_zyx_from_q(truth.q_wxyz[ok])
    err[:, 2] = wrap_angle_array(err[:, 2])
    return Accuracy(
        rpy_rms_deg=np.degrees(np.sqrt(np.mean(err ** 2, axis=0))),
        position_rms_m=float(np.sqrt(np.mean((out.position_m[idx[ok]] - truth.position_m[ok]) ** 2))),
        velocity_rms_mps=float(np.sqrt(np.mean((out.velocity_mps[idx[ok]] - truth.velocity_mps[ok]) ** 2))),
        n_compared=int(ok.sum()), estimates=out, estimator=est)
