"""Write a simulated :class:`~hdi_detector.sim.simulator.FlightLog` as a rosbag2 bag (via :mod:`hdi_detector.rosio.bag`).

Topics (the live system's, plus ground truth), bag receive time = when the message would arrive:

| topic | type | rate | notes |
|---|---|---|---|
| imu/data_raw | sensor_msgs/Imu | 1 kHz | frame base_link, orientation_covariance[0] = -1 (no orientation) |
| mocap/pose | geometry_msgs/PoseStamped | 250 Hz | frame world; header = capture time, received after the latency |
| motor_commands | hdi_detector_msgs/MotorCommands | 1 kHz | |
| setpoint | geometry_msgs/PoseStamped | truth rate | position + yaw (as a quaternion) in world |
| ground_truth/odom | nav_msgs/Odometry | truth rate | pose in world, twist in base_link (ROS convention) |
| ground_truth/interaction | hdi_detector_msgs/InteractionLabel | truth rate | |

Messages of a topic share one CDR layout, so they are encoded column-wise with numpy: one message of the
topic's constant fields is serialised (:func:`hdi_detector.rosio.cdr.serialize_fixed`), the layout engine
gives each field's byte offset, and every message's bytes are a copy of that template with its numbers
written at those offsets (:class:`~hdi_detector.rosio.cdr.CdrTemplate`). Which simulator value goes into
which field is :mod:`hdi_detector.sim.messages` (shared with sim_node). The bag is written through rosbags'
public writer (:class:`~hdi_detector.rosio.bag.BagWriter`). This keeps writing a flight far cheaper than
simulating it.
"""
from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from hdi_detector.interactions import Interaction
from hdi_detector.rosio import bag as rosbag
from hdi_detector.rosio.cdr import CdrTemplate, serialize_fixed
from hdi_detector.rosio.stamps import stamps_ns
from hdi_detector.rosio.topics import SIMULATOR_TOPICS
from hdi_detector.sim import messages as sm
from hdi_detector.sim.simulator import FlightLog

def _template(mmap: sm.MessageMap, constants: dict[str, Any]) -> CdrTemplate:
    defs = rosbag.typestore().fielddefs
    return CdrTemplate(defs, mmap.msgtype, serialize_fixed(defs, mmap.msgtype, constants))


def _encode(mmap: sm.MessageMap, constants: dict[str, Any], values: tuple) -> list[bytes]:
    """CDR bytes of a topic's messages: ``values`` (the map's fields, arrays; stamps in seconds) as columns."""
    columns: dict[str, Any] = {}
    elements: dict[str, list] = {}
    for name, value in zip(mmap.fields, values, strict=True):
        if name.endswith(']'):   # an array element: the elements make one (n, count) column
            elements.setdefault(name[:name.index('[')], []).append(value)
        else:
            columns[name] = value
    columns['header.stamp'] = stamps_ns(columns['header.stamp'])
    columns.update({name: np.stack(cols, axis=1) for name, cols in elements.items()})
    return _template(mmap, constants).encode(columns)


def _cols(a: np.ndarray) -> list[np.ndarray]:
    return [a[:, i] for i in range(a.shape[1])]


def encode_flight(log: FlightLog) -> dict[str, tuple[np.ndarray, list[bytes]]]:
    """Per topic: (bag receive times [ns], CDR bytes), all in the topic's time order."""
    out: dict[str, tuple[np.ndarray, list[bytes]]] = {}
    imu = log.imu
    out[sm.IMU.topic] = (stamps_ns(imu.stamp_s), _encode(sm.IMU, sm.imu_constants(*log.platform.imu.variances()), (
        imu.stamp_s, *_cols(imu.gyro_rps), *_cols(imu.accel_mps2))))
    mc = log.mocap
    if len(mc.stamp_s):
        out[sm.MOCAP.topic] = (stamps_ns(mc.arrival_s), _encode(sm.MOCAP, sm.pose_constants(), (
            mc.stamp_s, *_cols(mc.position_m), *_cols(mc.q_wxyz))))
    mo = log.motors
    out[sm.MOTORS.topic] = (stamps_ns(mo.stamp_s), _encode(sm.MOTORS, sm.motors_constants(), (
        mo.stamp_s, *_cols(mo.commands[:, :4]))))
    sp = log.setpoint
    out[sm.SETPOINT.topic] = (stamps_ns(sp.stamp_s), _encode(sm.SETPOINT, sm.pose_constants(), sm.setpoint_values(
        sp.stamp_s, *_cols(sp.position_m), sp.yaw_rad, xp=np)))
    tr = log.truth
    out[sm.ODOM.topic] = (stamps_ns(tr.stamp_s), _encode(sm.ODOM, sm.odom_constants(), sm.odom_values(
        tr.stamp_s, *_cols(tr.position_m), *_cols(tr.velocity_mps), *_cols(tr.q_wxyz),
        *_cols(tr.angular_velocity_rps))))
    lb = log.label
    raws: list[bytes] = [b''] * len(lb.stamp_s)
    for cls in np.unique(lb.interaction):   # the class name (a string) fixes the layout: one template per class
        sel = np.flatnonzero(lb.interaction == cls)
        values = (lb.stamp_s[sel], lb.interaction[sel], *_cols(lb.force_n[sel]), *_cols(lb.torque_nm[sel]),
                  *_cols(lb.wind_mps[sel]), lb.payload_attached[sel])
        for i, raw in zip(sel.tolist(), _encode(sm.LABEL, sm.label_constants(cls), values)):
            raws[i] = raw
    out[sm.LABEL.topic] = (stamps_ns(lb.stamp_s), raws)
    return out


def write_flight_bag(log: FlightLog, path: str | os.PathLike, storage: str = 'mcap', compress: bool = True) -> None:
    """Write ``log`` as a bag at ``path`` (must not exist), messages in receive-time order across topics.

    ``compress`` zstd-compresses the MCAP chunks (MCAP's own chunk compression, read transparently by
    rosbags and ros2 bag; about 5x smaller, since covariances and headers repeat).
    """
    encoded = encode_flight(log)
    topics = list(encoded)
    stamps = np.concatenate([encoded[t][0] for t in topics])
    which = np.concatenate([np.full(len(encoded[t][0]), i) for i, t in enumerate(topics)])
    index = np.concatenate([np.arange(len(encoded[t][0])) for t in topics])
    order = np.lexsort((which, stamps))
    # absolute names, as ros2 bag record and the recorder store them (readers accept both)
    names = ['/' + t.lstrip('/') for t in topics]
    with rosbag.BagWriter(path, storage=storage, compress=compress) as writer:
        for t, name in zip(topics, names):
            writer.add_topic(name, SIMULATOR_TOPICS[t])
        raws = [encoded[t][1] for t in topics]
        which_o, index_o = which[order].tolist(), index[order].tolist()
        writer.write_many(names, which_o, stamps[order].tolist(), [raws[w][i] for w, i in zip(which_o, index_o)])


def flight_summary(log: FlightLog) -> dict[str, Any]:
    """Small JSON-able description of a flight (for dataset manifests)."""
    sc = log.scenario
    return {'name': sc.name, 'platform': log.platform.name, 'seed': log.seed, 'duration_s': sc.duration_s,
            'payload_mass_kg': log.platform.payload_mass_kg, 'payload_release_s': log.payload_release_s,
            'wind_mean_mps': list(sc.wind.mean_mps) if sc.wind is not None else [0.0, 0.0, 0.0],
            'events': [{k: v for k, v in vars(ev).items() if v is not None} for ev in sc.events],
            'label_fraction': {Interaction(i).label: float(np.mean(log.label.interaction == i))
                               for i in range(len(Interaction))},
            'max_abs_tilt_rad': float(np.max(np.arccos(np.clip(1 - 2 * (log.truth.q_wxyz[:, 1] ** 2
                                                                         + log.truth.q_wxyz[:, 2] ** 2), -1, 1))))
            if len(log.truth.q_wxyz) else 0.0,
            'min_height_m': float(np.min(log.truth.position_m[:, 2])) if len(log.truth.stamp_s) else math.nan}
