"""Small scalar quaternion helpers for the estimator (quaternions as [w, x, y, z], body FLU -> world ENU).

Yaw and angle wrap, which every layer uses, are ``hdi_detector.geometry``.

Scalar on purpose: they run once per 1 kHz IMU sample, where numpy call overhead costs more than the arithmetic.
"""
from __future__ import annotations

import math

import numpy as np

from hdi_detector.estimation.madgwick import QuatTuple


def rotate_about_world_z(q: QuatTuple, angle_rad: float) -> QuatTuple:
    """qz(angle) (x) q: the same attitude turned about world z; roll and pitch (ZYX) are unchanged, yaw += angle."""
    return rotate_about_world_z_cs(q, math.cos(0.5 * angle_rad), math.sin(0.5 * angle_rad))


def rotate_about_world_z_cs(q: QuatTuple, c: float, s: float) -> QuatTuple:
    """``rotate_about_world_z`` with c, s = cos and sin of half the angle (computed once by a caller that turns
    many attitudes by one angle)."""
    qw, qx, qy, qz = q
    return c * qw - s * qz, c * qx - s * qy, c * qy + s * qx, c * qz + s * qw


def euler_zyx_from_q(q_wxyz: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw [rad] (ZYX, R = Rz Ry Rx) of quaternions [w, x, y, z], shape (..., 4) -> (..., 3)."""
    q = np.asarray(q_wxyz, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - x * z), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)
