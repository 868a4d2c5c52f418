"""What one simulated flight produced, as arrays: the sensor, command, truth and label logs.

The simulator keeps one row per sample while it runs (the live outputs ``imu_out``, ``motor_out``,
``mocap_out``, ``truth_out``, ``label_out``, ``setpoint_out``, in the field order of ``*_FIELDS`` below);
:func:`flight_log_from_rows` turns them into a :class:`FlightLog` of named arrays.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hdi_detector.interactions import Interaction
from hdi_detector.sim.platform import Platform
from hdi_detector.sim.scenario import Scenario

# Field order of the live outputs. They stay plain tuples: a named tuple costs about 0.8 us more to build, and
# each step (about 21 us) builds two to five of them.
IMU_FIELDS = ('t_s', 'gyro_x_rps', 'gyro_y_rps', 'gyro_z_rps', 'accel_x_mps2', 'accel_y_mps2', 'accel_z_mps2')
MOTOR_FIELDS = ('t_s', 'u1', 'u2', 'u3', 'u4')
# 'valid' (0 for a dropout) is in the recorded rows and the batch's mocap_out, not in a single flight's.
MOCAP_FIELDS = ('t_s', 'x_m', 'y_m', 'z_m', 'qw', 'qx', 'qy', 'qz', 'valid')
TRUTH_FIELDS = ('t_s', 'x_m', 'y_m', 'z_m', 'vx_mps', 'vy_mps', 'vz_mps', 'qw', 'qx', 'qy', 'qz',
                'wx_rps', 'wy_rps', 'wz_rps')
LABEL_FIELDS = ('t_s', 'interaction', 'force_x_n', 'force_y_n', 'force_z_n', 'torque_x_nm', 'torque_y_nm',
                'torque_z_nm', 'wind_x_mps', 'wind_y_mps', 'wind_z_mps', 'payload_attached')
SETPOINT_FIELDS = ('t_s', 'x_m', 'y_m', 'z_m', 'yaw_rad')


@dataclass
class ImuLog:
    """IMU samples: stamp_s (N,), gyro_rps (N,3) FLU, accel_mps2 (N,3) FLU specific force (REP-145)."""

    stamp_s: np.ndarray
    gyro_rps: np.ndarray
    accel_mps2: np.ndarray


@dataclass
class MocapLog:
    """Mocap samples: stamp_s (capture time), arrival_s (capture + latency), position_m ENU, q_wxyz."""

    stamp_s: np.ndarray
    arrival_s: np.ndarray
    position_m: np.ndarray
    q_wxyz: np.ndarray


@dataclass
class MotorLog:
    """Commands sent to the ESCs: stamp_s (N,), commands (N,4) in [0, 1], MotorCommands numbering."""

    stamp_s: np.ndarray
    commands: np.ndarray


@dataclass
class SetpointLog:
    """Position (ENU) and yaw setpoint in force at stamp_s (includes hold-position setpoints)."""

    stamp_s: np.ndarray
    position_m: np.ndarray
    yaw_rad: np.ndarray


@dataclass
class TruthLog:
    """True state: position_m, velocity_mps (ENU world), q_wxyz (FLU->ENU), angular_velocity_rps (FLU)."""

    stamp_s: np.ndarray
    position_m: np.ndarray
    velocity_mps: np.ndarray
    q_wxyz: np.ndarray
    angular_velocity_rps: np.ndarray


@dataclass
class LabelLog:
    """Ground truth: interaction (N,) int (Interaction), force_n ENU, torque_nm FLU, wind_mps ENU, payload_attached."""

    stamp_s: np.ndarray
    interaction: np.ndarray
    force_n: np.ndarray
    torque_nm: np.ndarray
    wind_mps: np.ndarray
    payload_attached: np.ndarray


@dataclass
class FlightLog:
    """Everything one simulated flight produced. ``t_s`` is the truth/label time base."""

    t_s: np.ndarray
    imu: ImuLog
    mocap: MocapLog
    motors: MotorLog
    setpoint: SetpointLog
    truth: TruthLog
    label: LabelLog
    platform: Platform
    scenario: Scenario
    seed: int | None = None
    payload_release_s: float | None = None

    @property
    def duration_s(self) -> float:
        """Simulated time covered."""
        return float(self.scenario.duration_s)


def flight_log_from_rows(rows: dict[str, np.ndarray], latency_s: float, platform: Platform, scenario: Scenario,
                         seed: int | None, payload_release_s: float | None) -> FlightLog:
    """A FlightLog from the recorded rows (``rows[name]``: (N, len(NAME_FIELDS)), imu, mocap, motors,
    setpoint, truth, label; mocap rows with their valid flag, dropouts removed here)."""
    imu, mot, moc = rows['imu'], rows['motors'], rows['mocap']
    tru, sp, lab = rows['truth'], rows['setpoint'], rows['label']
    moc = moc[moc[:, 8] > 0.5]
    release = payload_release_s
    return FlightLog(
        t_s=tru[:, 0].copy(),
        imu=ImuLog(imu[:, 0].copy(), imu[:, 1:4].copy(), imu[:, 4:7].copy()),
        mocap=MocapLog(moc[:, 0].copy(), moc[:, 0] + latency_s, moc[:, 1:4].copy(), moc[:, 4:8].copy()),
        motors=MotorLog(mot[:, 0].copy(), mot[:, 1:5].copy()),
        setpoint=SetpointLog(sp[:, 0].copy(), sp[:, 1:4].copy(), sp[:, 4].copy()),
        truth=TruthLog(tru[:, 0].copy(), tru[:, 1:4].copy(), tru[:, 4:7].copy(), tru[:, 7:11].copy(),
                       tru[:, 11:14].copy()),
        label=LabelLog(lab[:, 0].copy(), lab[:, 1].astype(np.int64), lab[:, 2:5].copy(), lab[:, 5:8].copy(),
                       lab[:, 8:11].copy(), lab[:, 11] > 0.5),
        platform=platform, scenario=scenario, seed=seed,
        payload_release_s=release if release is None or release <= scenario.duration_s else None)


def interaction_at(log: FlightLog, t_s: float) -> Interaction:
    """Ground-truth label of ``log`` at time ``t_s`` (nearest earlier label sample)."""
    i = int(np.searchsorted(log.label.stamp_s, t_s, side='right')) - 1
    return Interaction(int(log.label.interaction[max(i, 0)]))


__all__ = ['FlightLog', 'IMU_FIELDS', 'ImuLog', 'LABEL_FIELDS', 'LabelLog', 'MOCAP_FIELDS', 'MOTOR_FIELDS',
           'MocapLog', 'MotorLog', 'SETPOINT_FIELDS', 'SetpointLog', 'TRUTH_FIELDS', 'TruthLog', 'flight_log_from_rows',
           'interaction_at']
