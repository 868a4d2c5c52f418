"""Conventions every layer shares: ZYX yaw of a quaternion, angle wrap, gravity. Written once, here.

Quaternions are [w, x, y, z], body FLU -> world ENU (REP-103). Each helper comes as a scalar version (plain
floats and ``math``: the per-sample paths, where numpy's call overhead costs more than the arithmetic) and,
where an array path needs one, a numpy version of the same formula.

Gravity has two values on purpose. ``STANDARD_GRAVITY_MPS2`` (9.80665, the SI standard) is what MAVLink's
milli-g IMU units and the features' thrust trim use. ``GRAVITY_MPS2`` (9.81) is the model gravity of the
simulator, the estimator's default and the synthetic test flights: every simulated flight, trained model and
test figure was made with it, so it is kept rather than changed to the standard value.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

STANDARD_GRAVITY_MPS2 = 9.80665
"""SI standard gravity (MAVLink SCALED_IMU milli-g, the features' trim)."""
GRAVITY_MPS2 = 9.81
"""The simulator's gravity and the estimator's default (see the module docstring)."""

_TWO_PI = 2.0 * math.pi


def wrap_angle(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle_rad + math.pi) % _TWO_PI - math.pi


def wrap_angle_array(angle_rad: np.ndarray) -> np.ndarray:
    """Wrap angles to [-pi, pi), elementwise (numpy)."""
    return (np.asarray(angle_rad) + np.pi) % (2.0 * np.pi) - np.pi


def yaw_of(q_wxyz: Sequence[float]) -> float:
    """ZYX yaw [rad] of q [w, x, y, z]: heading of the body x axis in the world xy-plane (ENU: 0 = east)."""
    qw, qx, qy, qz = q_wxyz
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def yaw_of_array(q_wxyz: np.ndarray) -> np.ndarray:
    """ZYX yaw [rad] of quaternions (N, 4) or (4,) -> (N,) (numpy)."""
    q = np.atleast_2d(np.asarray(q_wxyz, dtype=np.float64))
    w, x, y, z = q.T
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
