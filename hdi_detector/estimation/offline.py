"""Run the estimator over recorded arrays (a simulator FlightLog, a bag): the live node's logic, in stamp order."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hdi_detector.estimation.estimator import Estimator, EstimatorParams


@dataclass
class SensorStreams:
    """IMU and motion-capture columns, the estimator's inputs (stamp seconds; quaternions [w, x, y, z], body FLU
    -> world ENU): what a bag (``pipeline.BagStreams``) and a synthetic test flight both carry."""

    imu_stamp_s: np.ndarray
    gyro_rps: np.ndarray
    accel_mps2: np.ndarray
    mocap_stamp_s: np.ndarray
    mocap_position_m: np.ndarray
    mocap_q_wxyz: np.ndarray


@dataclass
class EstimateArrays:
    """Estimator outputs stacked over the accepted IMU samples (frames and order as ``EstimatorOutput``)."""

    stamp_s: np.ndarray               # (N,)
    q_wxyz: np.ndarray                # (N, 4) [w, x, y, z], body FLU -> world ENU
    position_m: np.ndarray            # (N, 3) ENU
    velocity_mps: np.ndarray          # (N, 3) ENU
    accel_world_mps2: np.ndarray      # (N, 3) ENU, gravity removed
    angular_velocity_rps: np.ndarray  # (N, 3) FLU
    mocap_age_s: np.ndarray           # (N,)


def estimate_arrays(imu_stamp_s: np.ndarray, gyro_rps: np.ndarray, accel_mps2: np.ndarray,
                    mocap_stamp_s: np.ndarray | None = None, mocap_position_m: np.ndarray | None = None,
                    mocap_q_wxyz: np.ndarray | None = None, params: EstimatorParams | None = None,
                    estimator: Estimator | None = None, mocap_arrival_s: np.ndarray | None = None) -> EstimateArrays:
    """Feed IMU (N,) / (N, 3) / (N, 3) and optional mocap (M,) / (M, 3) / (M, 4) [w, x, y, z] in time order.

    Streams are merged by the time each sample reaches the estimator: the IMU's stamp, and for mocap
    ``mocap_arrival_s`` when given (capture stamp + transport latency, as the live node sees it), else its stamp.
    A fix arriving at the same time as an IMU sample goes first. The estimator always gets the capture stamp.
    Rejected IMU samples produce no row; pass ``estimator`` to read its counters afterwards.
    """
    est = estimator if estimator is not None else Estimator(params)
    imu_t = np.asarray(imu_stamp_s, dtype=float).reshape(-1)
    gyro = np.asarray(gyro_rps, dtype=float).reshape(-1, 3).tolist()
    accel = np.asarray(accel_mps2, dtype=float).reshape(-1, 3).tolist()
    if len(gyro) != len(imu_t) or len(accel) != len(imu_t):
        raise ValueError(f'IMU arrays disagree in length: {len(imu_t)} stamps, {len(gyro)} gyro, {len(accel)} accel')
    if mocap_stamp_s is None:
        mocap_t, mocap_p, mocap_q = np.zeros(0), [], []
    else:
        mocap_t = np.asarray(mocap_stamp_s, dtype=float).reshape(-1)
        mocap_p = np.asarray(mocap_position_m, dtype=float).reshape(-1, 3).tolist()
        mocap_q = np.asarray(mocap_q_wxyz, dtype=float).reshape(-1, 4).tolist()
        if len(mocap_p) != len(mocap_t) or len(mocap_q) != len(mocap_t):
            raise ValueError('mocap arrays disagree in length')
    arrival = mocap_t if mocap_arrival_s is None else np.asarray(mocap_arrival_s, dtype=float).reshape(-1)
    if len(arrival) != len(mocap_t):
        raise ValueError('mocap_arrival_s disagrees in length with mocap_stamp_s')
    # For each IMU sample, how many fixes have arrived by then (stable merge, mocap first on ties).
    n_mocap_before = np.searchsorted(arrival, imu_t, side='right') if len(mocap_t) else np.zeros(len(imu_t), int)
    rows = []
    j = 0
    imu_list = imu_t.tolist()
    for i, stamp in enumerate(imu_list):
        end = int(n_mocap_before[i])
        while j < end:
            est.update_mocap(mocap_t[j], mocap_p[j], mocap_q[j])
            j += 1
        out = est.update_imu(stamp, gyro[i], accel[i])
        if out is not None:
            rows.append(out)
    while j < len(mocap_t):
        est.update_mocap(mocap_t[j], mocap_p[j], mocap_q[j])
        j += 1
    if not rows:
        e3 = np.zeros((0, 3))
        return EstimateArrays(np.zeros(0), np.zeros((0, 4)), e3, e3.copy(), e3.copy(), e3.copy(), np.zeros(0))
    return EstimateArrays(
        stamp_s=np.array([r.stamp_s for r in rows]),
        q_wxyz=np.array([r.q_wxyz for r in rows]),
        position_m=np.array([r.position_m for r in rows]),
        velocity_mps=np.array([r.velocity_mps for r in rows]),
        accel_world_mps2=np.array([r.accel_world_mps2 for r in rows]),
        angular_velocity_rps=np.array([r.angular_velocity_rps for r in rows]),
        mocap_age_s=np.array([r.mocap_age_s for r in rows]))
