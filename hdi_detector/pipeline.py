"""Offline path: a bag's raw topics -> Estimator -> FeatureExtractor -> a labelled FeatureTable.

The same classes the nodes wrap (``hdi_detector.estimation.Estimator``, ``hdi_detector.features.
FeatureExtractor``) run over the bag's messages merged in header-stamp order, so the features equal what
the live node graph computes from the same messages. At equal stamps the order is setpoint, motor
commands, mocap, IMU: inputs stamped at a boundary are in before the state that closes it, and a mocap fix
is fused before the IMU sample of the same instant (as the estimator node sees them when the fix is due).

Labels: each feature step gets the latest ``ground_truth/interaction`` label stamped at or before it
(multi-class none/pull/twist/push/wind); bags without that topic (real flights) get 'none' and
``info['labelled'] = False``.
"""
from __future__ import annotations

import contextlib
import gc
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hdi_detector.estimation.offline import SensorStreams
from hdi_detector.rosio import bag as bag_io
from hdi_detector.rosio.topics import SIMULATOR_TOPICS
from hdi_detector.features.extractor import DEFAULT_RATE_HZ, FeatureExtractor, FeatureStep
from hdi_detector.interactions import CLASS_NAMES
from hdi_detector.features.table import FeatureTable
from hdi_detector.geometry import yaw_of_array

IMU_TOPIC = 'imu/data_raw'
MOCAP_TOPIC = 'mocap/pose'
SETPOINT_TOPIC = 'setpoint'
MOTORS_TOPIC = 'motor_commands'
LABEL_TOPIC = 'ground_truth/interaction'

# The fields read_streams uses (the rest of each message is not decoded).
_FIELDS = ('header.stamp', 'angular_velocity', 'linear_acceleration', 'pose.position', 'pose.orientation', 'commands',
           'interaction')

# Merge order at equal stamps (lower first).
_SETPOINT, _MOTORS, _MOCAP, _IMU = 0, 1, 2, 3


@dataclass
class BagStreams(SensorStreams):
    """The input columns of one bag (numpy, stamp seconds; quaternions [w, x, y, z]): the sensor streams, then
    setpoints, motor commands and (a labelled bag) labels."""

    setpoint_stamp_s: np.ndarray
    setpoint_position_m: np.ndarray
    setpoint_yaw_rad: np.ndarray
    motors_stamp_s: np.ndarray
    motors: np.ndarray
    label_stamp_s: np.ndarray | None = None
    labels: np.ndarray | None = None


def _xyz(t: bag_io.TopicArrays, prefix: str) -> np.ndarray:
    return np.stack([t[f'{prefix}.{a}'] for a in 'xyz'], axis=1).astype(np.float64)


def _wxyz(t: bag_io.TopicArrays, prefix: str) -> np.ndarray:
    # ROS messages are x, y, z, w; numpy here is [w, x, y, z].
    return np.stack([t[f'{prefix}.{a}'] for a in 'wxyz'], axis=1).astype(np.float64)


EXPECTED_TYPES = {t: SIMULATOR_TOPICS[t] for t in (IMU_TOPIC, MOCAP_TOPIC, SETPOINT_TOPIC, MOTORS_TOPIC, LABEL_TOPIC)}


def read_streams(path: str | Path) -> BagStreams:
    """Read the topics the offline path needs (BagError naming the file when any is missing or has another
    message type than the nodes subscribe with)."""
    types = bag_io.bag_topics(path)
    wrong = {t: types[t] for t, want in EXPECTED_TYPES.items() if t in types and types[t] != want}
    if wrong:
        raise bag_io.BagError(f'{path}: wrong message type on ' + ', '.join(
            f'{t} ({got}, expected {EXPECTED_TYPES[t]})' for t, got in wrong.items()))
    # Only these topics are decoded (not ground_truth/odom and the like); the label where the bag has it.
    b = bag_io.read_bag(path, topics=(IMU_TOPIC, MOCAP_TOPIC, SETPOINT_TOPIC, MOTORS_TOPIC),
                        optional_topics=(LABEL_TOPIC,), fields=_FIELDS)
    imu, mocap, sp, mot = b[IMU_TOPIC], b[MOCAP_TOPIC], b[SETPOINT_TOPIC], b[MOTORS_TOPIC]
    lab = b.get(LABEL_TOPIC)
    return BagStreams(
        imu_stamp_s=imu.stamp_s, gyro_rps=_xyz(imu, 'angular_velocity'), accel_mps2=_xyz(imu, 'linear_acceleration'),
        mocap_stamp_s=mocap.stamp_s, mocap_position_m=_xyz(mocap, 'pose.position'),
        mocap_q_wxyz=_wxyz(mocap, 'pose.orientation'),
        setpoint_stamp_s=sp.stamp_s, setpoint_position_m=_xyz(sp, 'pose.position'),
        setpoint_yaw_rad=yaw_of_array(_wxyz(sp, 'pose.orientation')),
        motors_stamp_s=mot.stamp_s, motors=np.asarray(mot['commands'], dtype=np.float64).reshape(-1, 4),
        label_stamp_s=lab.stamp_s if lab is not None else None,
        labels=np.asarray(lab['interaction'], dtype=np.int64) if lab is not None else None)


def merged_order(streams: BagStreams) -> tuple[np.ndarray, np.ndarray]:
    """(kind, index) of every input message in stamp order (ties: setpoint, motors, mocap, IMU)."""
    stamps = [streams.setpoint_stamp_s, streams.motors_stamp_s, streams.mocap_stamp_s, streams.imu_stamp_s]
    kinds = np.concatenate([np.full(len(s), k) for k, s in enumerate(stamps)])
    index = np.concatenate([np.arange(len(s)) for s in stamps])
    t_ns = np.round(np.concatenate(stamps) * 1e9).astype(np.int64)
    order = np.lexsort((index, kinds, t_ns))  # stable by stamp, then kind, then arrival
    return kinds[order], index[order]


def run_streams(streams: BagStreams, extractor: FeatureExtractor, estimator=None,
                on_state=None, on_steps=None) -> list[FeatureStep]:
    """Feed a bag's messages through estimator and extractor; ``on_state(EstimatorOutput)`` sees each state,
    ``on_steps(new_steps, estimator)`` each state that closed feature steps (at the feature rate: cheap).

    Message by message as the nodes get them, through the methods the nodes call, on Python floats
    (``Estimator.update_imu_floats`` / ``update_mocap_floats``, ``FeatureExtractor.update_state_floats`` /
    ``update_motors_floats`` / ``update_setpoint_floats``: the implementations behind ``update_imu``,
    ``update_state``, ..., without a numpy array or a conversion per message; tested equal).
    """
    if estimator is None:
        from hdi_detector.estimation import Estimator
        estimator = Estimator()
    steps: list[FeatureStep] = []
    kinds, index = merged_order(streams)
    s = streams
    # Rows as tuples of Python floats once, instead of a numpy row (and its conversion) per message.
    imu = list(zip(s.imu_stamp_s.tolist(), *s.gyro_rps.T.tolist(), *s.accel_mps2.T.tolist()))
    mocap = list(zip(s.mocap_stamp_s.tolist(), *s.mocap_position_m.T.tolist(), *s.mocap_q_wxyz.T.tolist()))
    setpoints = list(zip(s.setpoint_stamp_s.tolist(), map(tuple, s.setpoint_position_m.tolist()),
                         s.setpoint_yaw_rad.tolist()))
    motors = list(zip(s.motors_stamp_s.tolist(), map(tuple, s.motors.tolist())))
    update_imu, update_mocap = estimator.update_imu_floats, estimator.update_mocap_floats
    update_state, update_motors = extractor.update_state_floats, extractor.update_motors_floats
    update_setpoint = extractor.update_setpoint_floats
    isfinite = math.isfinite
    for kind, i in zip(kinds.tolist(), index.tolist()):
        if kind == _IMU:
            row = imu[i]
            state = update_imu(*row)
            # Like estimator_node, no state downstream before the first mocap fix (position unknown).
            if state is not None and isfinite(state[3]):
                if on_state is not None:
                    on_state(estimator.last_output())
                new = update_state(row[0], state[0], state[1], state[2])
                if new:
                    steps += new
                    if on_steps is not None:
                        on_steps(new, estimator)
        elif kind == _MOTORS:
            update_motors(*motors[i])
        elif kind == _MOCAP:
            update_mocap(*mocap[i])
        else:
            update_setpoint(*setpoints[i])
    return steps


@contextlib.contextmanager
def cyclic_gc_paused() -> Iterator[None]:
    """Pause Python's cyclic garbage collector for a bag's worth of streaming (refcounting still frees).

    The offline path allocates ~10^5 short-lived tuples per flight; they trigger full collections that
    walk the whole heap (with torch loaded, ~2x10^5 objects: ~0.1 s each, a quarter of a short bag's
    replay). The loops create no reference cycles, so nothing accumulates; collection resumes after.
    """
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


def label_steps(step_stamps_s: np.ndarray, label_stamp_s: np.ndarray | None, labels: np.ndarray | None) -> np.ndarray:
    """Latest label stamped at or before each step (0 'none' before the first / without labels)."""
    if label_stamp_s is None or labels is None or len(labels) == 0:
        return np.zeros(len(step_stamps_s), dtype=np.int64)
    lab_ns = np.round(np.asarray(label_stamp_s) * 1e9).astype(np.int64)
    idx = np.searchsorted(lab_ns, np.round(step_stamps_s * 1e9).astype(np.int64), side='right') - 1
    return np.where(idx >= 0, np.asarray(labels)[np.maximum(idx, 0)], 0).astype(np.int64)


def features_from_bag(path: str | Path, feature_set: str = 'six_ez', rate_hz: float = DEFAULT_RATE_HZ,
                      normalisation_g: float = 1.0, estimator_params=None,
                      velocity_out: list | None = None) -> FeatureTable:
    """The labelled feature table of one bag (see the module docstring).

    ``velocity_out``, when given, receives the estimator's world velocity (vx, vy, vz) [m/s] at each
    feature step (what the gripper's hover check reads from ``odom``), one tuple per table row.
    """
    from hdi_detector.estimation import Estimator
    on_steps = None
    if velocity_out is not None:
        def on_steps(new, est):
            velocity_out.extend([est.velocity_mps_floats()] * len(new))  # what estimator_node publishes in odom
    with cyclic_gc_paused():
        streams = read_streams(path)
        extractor = FeatureExtractor(feature_set, rate_hz, normalisation_g)
        estimator = Estimator(estimator_params) if estimator_params is not None else Estimator()
        steps = run_streams(streams, extractor, estimator, on_steps=on_steps)
    names = extractor.names
    t = np.array([st.stamp_s for st in steps], dtype=np.float64)
    values = np.stack([st.values for st in steps]) if steps else np.zeros((0, len(names)))
    labels = label_steps(t, streams.label_stamp_s, streams.labels)
    labelled = streams.labels is not None
    return FeatureTable(t_s=t, names=names, values=values, labels=labels,
                        class_names=CLASS_NAMES if labelled else ('none',), source=str(path),
                        info={'rate_hz': float(rate_hz), 'feature_set': feature_set, 'labelled': labelled,
                              'normalisation_g': float(normalisation_g),
                              'extractor_rejections': dict(extractor.rejections),
                              'estimator_rejections': {k: v for k, v in estimator.rejections.items() if v}})
