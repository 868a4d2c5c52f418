"""NED/FRD <-> ENU/FLU conversions, as MAVROS's ``ftf`` does them (REP-103 on the ROS side).

MAVLink autopilots (PX4, ArduPilot) use a local world frame NED (x north, y east, z down) and the
aircraft body frame FRD (x forward, y right, z down). ROS uses ENU (``world``) and FLU (``base_link``).

MAVROS (``mavros/src/lib/ftf_frame_conversions.cpp``) defines two static rotations:

* ``NED_ENU_Q = quaternion_from_rpy(pi, 0, pi/2)``: a vector's NED coordinates become ENU ones by
  ``(x, y, z) -> (y, x, -z)`` (the matrix ``[[0,1,0],[1,0,0],[0,0,-1]]``, its own inverse);
* ``AIRCRAFT_BASELINK_Q = quaternion_from_rpy(pi, 0, 0)``: FRD -> FLU is ``(x, y, z) -> (x, -y, -z)``.

An attitude (a rotation body -> world) is converted on both sides:
``q_enu_flu = NED_ENU_Q * q_ned_frd * AIRCRAFT_BASELINK_Q`` (MAVROS's imu plugin:
``transform_orientation_aircraft_baselink(transform_orientation_ned_enu(q))``), and back with the same
two rotations (both are 180 degree rotations, hence self-inverse). Angular rates and specific force are
body vectors (FRD -> FLU); positions and velocities are world vectors (NED -> ENU).

Every quaternion here is a numpy array in the order [w, x, y, z] (``q_wxyz``); outputs are normalised
and sign-canonicalised to w >= 0 (the same rotation; it makes results reproducible).
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hdi_detector.geometry import wrap_angle

_S = math.sqrt(0.5)
#: NED -> ENU static rotation, [w, x, y, z] (MAVROS NED_ENU_Q = rpy(pi, 0, pi/2)).
NED_ENU_Q_WXYZ: NDArray[np.float64] = np.array([0.0, _S, _S, 0.0])
#: FRD (aircraft) -> FLU (base_link) static rotation, [w, x, y, z] (MAVROS AIRCRAFT_BASELINK_Q = rpy(pi, 0, 0)).
FRD_FLU_Q_WXYZ: NDArray[np.float64] = np.array([0.0, 1.0, 0.0, 0.0])


def quat_multiply(a_wxyz: ArrayLike, b_wxyz: ArrayLike) -> NDArray[np.float64]:
    """Hamilton product a * b of quaternions in [w, x, y, z] order (broadcasts over leading axes)."""
    a = np.asarray(a_wxyz, dtype=float)
    b = np.asarray(b_wxyz, dtype=float)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ], axis=-1)


def canonical_quat(q_wxyz: ArrayLike) -> NDArray[np.float64]:
    """Normalise a [w, x, y, z] quaternion and flip its sign so that w >= 0.

    Raises ValueError on a non-finite or (near) zero-norm quaternion: it encodes no rotation.
    """
    q = np.asarray(q_wxyz, dtype=float)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.all(np.isfinite(q)) or np.any(norm < 1e-6):
        raise ValueError(f'not a rotation quaternion: {q!r}')
    q = q / norm
    return np.where(q[..., :1] < 0.0, -q, q)


def _is_single(v: ArrayLike, n: int) -> bool:
    return isinstance(v, (tuple, list)) and len(v) == n or isinstance(v, np.ndarray) and v.shape == (n,)


def ned_to_enu(v_ned: ArrayLike) -> NDArray[np.float64]:
    """World vector(s) NED -> ENU: (x, y, z) -> (y, x, -z). Shape (..., 3)."""
    if _is_single(v_ned, 3):  # the bridge's per-message path: no numpy stacking overhead
        x, y, z = v_ned  # type: ignore[misc]
        return np.array((float(y), float(x), -float(z)))
    v = np.asarray(v_ned, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def enu_to_ned(v_enu: ArrayLike) -> NDArray[np.float64]:
    """World vector(s) ENU -> NED: (x, y, z) -> (y, x, -z) (the same swap: it is an involution)."""
    return ned_to_enu(v_enu)


def frd_to_flu(v_frd: ArrayLike) -> NDArray[np.float64]:
    """Body vector(s) FRD -> FLU: (x, y, z) -> (x, -y, -z). Also for angular rates and specific force."""
    if _is_single(v_frd, 3):
        x, y, z = v_frd  # type: ignore[misc]
        return np.array((float(x), -float(y), -float(z)))
    v = np.asarray(v_frd, dtype=float)
    return np.stack([v[..., 0], -v[..., 1], -v[..., 2]], axis=-1)


def flu_to_frd(v_flu: ArrayLike) -> NDArray[np.float64]:
    """Body vector(s) FLU -> FRD (an involution, like frd_to_flu)."""
    return frd_to_flu(v_flu)


def _swap_attitude(q_wxyz: ArrayLike) -> NDArray[np.float64]:
    """NED_ENU_Q * q * FRD_FLU_Q, normalised, w >= 0. Both static rotations are 180 degree turns (self-inverse
    up to sign), so the same map converts FRD->NED attitudes to FLU->ENU ones and back."""
    if _is_single(q_wxyz, 4):
        w, x, y, z = (float(c) for c in q_wxyz)  # type: ignore[union-attr]
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        if not math.isfinite(norm) or norm < 1e-6:
            raise ValueError(f'not a rotation quaternion: {q_wxyz!r}')
        # The two products written out (s = sqrt(1/2)); checked against quat_multiply in the tests.
        k = _S / norm
        out = np.array((k * (w + z), k * (x + y), k * (x - y), k * (w - z)))
        return -out if out[0] < 0.0 else out
    q = canonical_quat(q_wxyz)
    return canonical_quat(quat_multiply(quat_multiply(NED_ENU_Q_WXYZ, q), FRD_FLU_Q_WXYZ))


def q_ned_frd_to_enu_flu(q_ned_frd_wxyz: ArrayLike) -> NDArray[np.float64]:
    """Attitude FRD->NED (MAVLink ATTITUDE_QUATERNION q1..q4 = w, x, y, z) -> attitude FLU->ENU, [w, x, y, z]."""
    return _swap_attitude(q_ned_frd_wxyz)


def q_enu_flu_to_ned_frd(q_enu_flu_wxyz: ArrayLike) -> NDArray[np.float64]:
    """Attitude FLU->ENU -> attitude FRD->NED (for ATT_POS_MOCAP q, w, x, y, z), [w, x, y, z]."""
    return _swap_attitude(q_enu_flu_wxyz)


def yaw_ned_to_enu(yaw_ned_rad: float) -> float:
    """Heading NED (0 = north, positive clockwise seen from above) -> ENU yaw (0 = east, counter-clockwise)."""
    return wrap_angle(math.pi / 2.0 - yaw_ned_rad)


def yaw_enu_to_ned(yaw_enu_rad: float) -> float:
    """ENU yaw -> NED heading (the same map: it is an involution)."""
    return wrap_angle(math.pi / 2.0 - yaw_enu_rad)


def q_wxyz_from_yaw(yaw_rad: float) -> NDArray[np.float64]:
    """Rotation about z by yaw_rad as a [w, x, y, z] quaternion (w >= 0)."""
    q = np.array([math.cos(yaw_rad / 2.0), 0.0, 0.0, math.sin(yaw_rad / 2.0)])
    return canonical_quat(q)


def q_wxyz_from_rpy(roll_rad: float, pitch_rad: float, yaw_rad: float) -> NDArray[np.float64]:
    """[w, x, y, z] quaternion of R = Rz(yaw) Ry(pitch) Rx(roll) (tf2's setRPY / MAVROS quaternion_from_rpy)."""
    cr, sr = math.cos(roll_rad / 2.0), math.sin(roll_rad / 2.0)
    cp, sp = math.cos(pitch_rad / 2.0), math.sin(pitch_rad / 2.0)
    cy, sy = math.cos(yaw_rad / 2.0), math.sin(yaw_rad / 2.0)
    return np.array([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ])


def rotate_vector(q_wxyz: ArrayLike, v: ArrayLike) -> NDArray[np.float64]:
    """Rotate a 3-vector by a [w, x, y, z] quaternion (q v q*)."""
    q = np.asarray(q_wxyz, dtype=float)
    qv = np.concatenate([[0.0], np.asarray(v, dtype=float)])
    conj = q * np.array([1.0, -1.0, -1.0, -1.0])
    return quat_multiply(quat_multiply(q, qv), conj)[1:]
