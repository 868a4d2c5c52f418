"""The simulator's outputs as ROS messages, stated once for the live node (``sim_node``) and the bag writer
(:mod:`hdi_detector.sim.bag`).

Per topic, a :class:`MessageMap` names the message fields (leaf names of :mod:`hdi_detector.rosio.cdr`:
``'pose.position.x'``, ``'commands[2]'`` for an array element) that the simulator's values fill, in the
order of its output tuples (``Simulator.imu_out`` and friends, the columns of a ``FlightLog``); the
``*_constants`` functions give the fields that stay the same in every message (frames, covariances, the
class name of a label). The value functions take Python floats (one sample: sim_node) or numpy arrays (a
whole flight: sim.bag): plain arithmetic, and ``xp`` (``math`` or ``numpy``) for the transcendental
functions, so each path keeps computing exactly the numbers it computed before.

Stamps are seconds here; the node writes them into ``header.stamp`` with :func:`~hdi_detector.rosio.stamps.set_stamp`,
the bag writer as nanoseconds.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from operator import attrgetter
from typing import Any

import numpy as np

from hdi_detector.frames import BASE_FRAME
from hdi_detector.frames import MAP_FRAME as WORLD_FRAME
from hdi_detector.interactions import Interaction
from hdi_detector.rosio.stamps import set_stamp
from hdi_detector.rosio.topics import SIMULATOR_TOPICS

_XYZ = ('x', 'y', 'z')
_WXYZ = ('w', 'x', 'y', 'z')   # the simulator's quaternion order; ROS messages name the fields


@dataclass(frozen=True)
class MessageMap:
    """A topic's message type and the fields the simulator's values fill, ``'header.stamp'`` first."""

    topic: str
    fields: tuple[str, ...]

    @property
    def msgtype(self) -> str:
        """The ROS type (``'sensor_msgs/msg/Imu'``), from the topic table."""
        return SIMULATOR_TOPICS[self.topic]


def _names(prefix: str, axes: Sequence[str]) -> tuple[str, ...]:
    return tuple(f'{prefix}.{a}' for a in axes)


IMU = MessageMap('imu/data_raw', ('header.stamp', *_names('angular_velocity', _XYZ),
                                  *_names('linear_acceleration', _XYZ)))
MOCAP = MessageMap('mocap/pose', ('header.stamp', *_names('pose.position', _XYZ), *_names('pose.orientation', _WXYZ)))
MOTORS = MessageMap('motor_commands', ('header.stamp', *(f'commands[{i}]' for i in range(4))))
SETPOINT = MessageMap('setpoint', ('header.stamp', *_names('pose.position', _XYZ), 'pose.orientation.w',
                                   'pose.orientation.z'))
ODOM = MessageMap('ground_truth/odom', ('header.stamp', *_names('pose.pose.position', _XYZ),
                                        *_names('pose.pose.orientation', _WXYZ), *_names('twist.twist.linear', _XYZ),
                                        *_names('twist.twist.angular', _XYZ)))
LABEL = MessageMap('ground_truth/interaction', ('header.stamp', 'interaction', *_names('force_n', _XYZ),
                                                *_names('torque_nm', _XYZ), *_names('wind_mps', _XYZ),
                                                'payload_attached'))
MAPS: tuple[MessageMap, ...] = (IMU, MOCAP, MOTORS, SETPOINT, ODOM, LABEL)   # SIMULATOR_TOPICS' order


def imu_constants(gyro_var: Any, accel_var: Any) -> dict[str, Any]:
    """sensor_msgs/Imu: base_link, no orientation (covariance[0] = -1, REP-145), diagonal noise covariances."""
    return {'header.frame_id': BASE_FRAME, 'orientation.w': 1.0, 'orientation_covariance': [-1.0] + [0.0] * 8,
            'angular_velocity_covariance': np.diag(np.broadcast_to(gyro_var, 3)).ravel(),
            'linear_acceleration_covariance': np.diag(np.broadcast_to(accel_var, 3)).ravel()}


def pose_constants() -> dict[str, Any]:
    """geometry_msgs/PoseStamped (mocap, setpoint): the world frame."""
    return {'header.frame_id': WORLD_FRAME}


def motors_constants() -> dict[str, Any]:
    """hdi_detector_msgs/MotorCommands: base_link."""
    return {'header.frame_id': BASE_FRAME}


def odom_constants() -> dict[str, Any]:
    """nav_msgs/Odometry: pose in world, twist in base_link (ROS convention), zero covariances (ground truth)."""
    return {'header.frame_id': WORLD_FRAME, 'child_frame_id': BASE_FRAME}


def label_constants(interaction: int) -> dict[str, Any]:
    """hdi_detector_msgs/InteractionLabel of one class: world frame and the class name."""
    return {'header.frame_id': WORLD_FRAME, 'interaction_name': Interaction(int(interaction)).label}


def setpoint_values(t: Any, x: Any, y: Any, z: Any, yaw: Any, xp: Any = math) -> tuple:
    """:data:`SETPOINT` fields of a position + yaw setpoint (the yaw as a quaternion about z)."""
    return t, x, y, z, xp.cos(yaw / 2), xp.sin(yaw / 2)


def body_velocity(qw: Any, qx: Any, qy: Any, qz: Any, vx: Any, vy: Any, vz: Any) -> tuple:
    """R(q)^T v: a world velocity in the body frame (q rotates body FLU -> world ENU), as v + w t + u x t
    with u the conjugate's vector part and t = 2 u x v."""
    ux, uy, uz = -qx, -qy, -qz
    tx, ty, tz = 2.0 * (uy * vz - uz * vy), 2.0 * (uz * vx - ux * vz), 2.0 * (ux * vy - uy * vx)
    return (vx + qw * tx + (uy * tz - uz * ty), vy + qw * ty + (uz * tx - ux * tz),
            vz + qw * tz + (ux * ty - uy * tx))


def odom_values(t: Any, px: Any, py: Any, pz: Any, vx: Any, vy: Any, vz: Any, qw: Any, qx: Any, qy: Any, qz: Any,
                wx: Any, wy: Any, wz: Any) -> tuple:
    """:data:`ODOM` fields of a truth sample (the simulator's order: t, p, v world, q wxyz, w body)."""
    return (t, px, py, pz, qw, qx, qy, qz, *body_velocity(qw, qx, qy, qz, vx, vy, vz), wx, wy, wz)


def _setter(name: str) -> Callable[[Any, Any], None]:
    if name == 'header.stamp':
        return lambda msg, value: set_stamp(msg.header.stamp, value)
    path, _, attr = name.rpartition('.')
    parent = attrgetter(path) if path else (lambda msg: msg)
    if attr.endswith(']'):
        attr, _, index = attr[:-1].partition('[')
        i = int(index)
        return lambda msg, value: getattr(parent(msg), attr).__setitem__(i, value)
    return lambda msg, value: setattr(parent(msg), attr, value)


class MessageFiller:
    """Writes values into an rclpy (or any attribute-style) message by :class:`MessageMap` field names."""

    def __init__(self, fields: Sequence[str]) -> None:
        self._setters = [_setter(name) for name in fields]

    def __call__(self, msg: Any, values: Sequence[Any]) -> Any:
        """Fill ``msg`` with ``values`` (one per field, stamps in seconds); returns ``msg``."""
        for set_field, value in zip(self._setters, values, strict=True):
            set_field(msg, value)
        return msg


class ConstantFields:
    """Writes a ``*_constants`` dict into rclpy messages (arrays as lists of floats), compiled once."""

    def __init__(self, constants: dict[str, Any]) -> None:
        self._fill = MessageFiller(list(constants))
        self._values = [[float(v) for v in value] if isinstance(value, (list, np.ndarray)) else value
                        for value in constants.values()]

    def __call__(self, msg: Any) -> Any:
        """``msg`` with the constant fields written; returns ``msg``."""
        return self._fill(msg, self._values)


def set_constants(msg: Any, constants: dict[str, Any]) -> Any:
    """Write a ``*_constants`` dict into an rclpy message once (see :class:`ConstantFields`); returns ``msg``."""
    return ConstantFields(constants)(msg)
