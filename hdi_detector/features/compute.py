"""The per-sample feature equations (the paper's eqs 18 to 22 as the authors computed them, plus e_z).

Vectorised over N samples so the live extractor (N = 1) and offline tools share one implementation.
Quaternions are [w, x, y, z] rotating body FLU -> world ENU.
"""
from __future__ import annotations

import math

import numpy as np

from hdi_detector.features.definitions import (ACCEL_NORM_XY, ACCEL_TILT_ANGLE, BASE_FEATURES, MOTOR_CCW, MOTOR_CW,
                                               TILT_NORM, YAW_ERROR, Z_ERROR)
from hdi_detector.geometry import wrap_angle, wrap_angle_array, yaw_of, yaw_of_array

# step_feature_values returns its values in this order.
assert BASE_FEATURES == (ACCEL_NORM_XY, TILT_NORM, ACCEL_TILT_ANGLE, YAW_ERROR, MOTOR_CW, MOTOR_CCW, Z_ERROR)


def world_z_in_body(q_wxyz: np.ndarray) -> np.ndarray:
    """The world's unit z axis expressed in the body frame, (N, 3): the third row of R(q) (body->world)."""
    q = np.atleast_2d(np.asarray(q_wxyz, dtype=np.float64))
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    # R^T e_z = [R20, R21, R22]
    return np.stack([2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)], axis=1)


def compute_features(accel_world_mps2: np.ndarray, q_wxyz: np.ndarray, position_m: np.ndarray,
                     setpoint_position_m: np.ndarray, setpoint_yaw_rad: np.ndarray,
                     commands: np.ndarray, normalisation_g: float = 1.0) -> dict[str, np.ndarray]:
    """All features of ``BASE_FEATURES`` for N samples, as {name: (N,) array}.

    - accel_norm_xy (eq 18): ||(a_x, a_y)|| of the gravity-free acceleration in the world (ENU) frame.
    - tilt_norm (eq 19): ||(eta_x, eta_y)|| with eta the world z axis expressed in the body frame
      (the authors' "orientation" norm: sin of the tilt angle).
    - accel_tilt_angle_rad (eq 20): |atan2(a_y, a_x) - atan2(eta_y, eta_x)| wrapped into [0, pi]
      (the authors compare a world-frame direction with a body-frame one; kept as they did it).
    - yaw_rad: yaw error, setpoint yaw minus estimated yaw, wrapped into [-pi, pi).
    - motor_cw / motor_ccw (eqs 21, 22): (u1 + u3) / 2 and (u2 + u4) / 2.
    - z_error_m: (z setpoint - z) * G (section 4.5, eq 23).
    """
    a = np.atleast_2d(np.asarray(accel_world_mps2, dtype=np.float64))
    eta = world_z_in_body(q_wxyz)
    p = np.atleast_2d(np.asarray(position_m, dtype=np.float64))
    sp = np.atleast_2d(np.asarray(setpoint_position_m, dtype=np.float64))
    u = np.atleast_2d(np.asarray(commands, dtype=np.float64))
    angle = np.abs(wrap_angle_array(np.arctan2(a[:, 1], a[:, 0]) - np.arctan2(eta[:, 1], eta[:, 0])))
    out = {
        ACCEL_NORM_XY: np.hypot(a[:, 0], a[:, 1]),
        TILT_NORM: np.hypot(eta[:, 0], eta[:, 1]),
        ACCEL_TILT_ANGLE: np.minimum(angle, np.pi),  # the wrap can give exactly -pi -> pi
        YAW_ERROR: wrap_angle_array(np.asarray(setpoint_yaw_rad, dtype=np.float64) - yaw_of_array(q_wxyz)),
        MOTOR_CW: 0.5 * (u[:, 0] + u[:, 2]),
        MOTOR_CCW: 0.5 * (u[:, 1] + u[:, 3]),
        Z_ERROR: (sp[:, 2] - p[:, 2]) * float(normalisation_g),
    }
    assert tuple(out) == BASE_FEATURES
    return out


def step_feature_values(accel_world_mps2, q_wxyz, position_m, setpoint_position_m, setpoint_yaw_rad: float,
                        commands, normalisation_g: float = 1.0) -> tuple[float, ...]:
    """``compute_features`` for one sample in plain Python floats, in ``BASE_FEATURES`` order (the
    extractor's per-step path: scalar numpy costs microseconds per call, a dict per step too). Same
    equations; tested equal to the vectorised version."""
    ax, ay = float(accel_world_mps2[0]), float(accel_world_mps2[1])
    w, x, y, z = (float(v) for v in q_wxyz)
    inv = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w * inv, x * inv, y * inv, z * inv
    ex, ey = 2.0 * (x * z - w * y), 2.0 * (y * z + w * x)
    d = math.atan2(ay, ax) - math.atan2(ey, ex)
    d = abs(wrap_angle(d))
    e_yaw = wrap_angle(float(setpoint_yaw_rad) - yaw_of((w, x, y, z)))
    return (math.hypot(ax, ay),                                    # accel_norm_xy
            math.hypot(ex, ey),                                    # tilt_norm
            min(d, math.pi),                                       # accel_tilt_angle_rad
            e_yaw,                                                 # yaw_rad
            0.5 * (float(commands[0]) + float(commands[2])),       # motor_cw
            0.5 * (float(commands[1]) + float(commands[3])),       # motor_ccw
            (float(setpoint_position_m[2]) - float(position_m[2])) * float(normalisation_g))  # z_error_m


def step_features(accel_world_mps2, q_wxyz, position_m, setpoint_position_m, setpoint_yaw_rad: float,
                  commands, normalisation_g: float = 1.0) -> dict[str, float]:
    """``step_feature_values`` as {name: value}."""
    return dict(zip(BASE_FEATURES, step_feature_values(accel_world_mps2, q_wxyz, position_m, setpoint_position_m,
                                                      setpoint_yaw_rad, commands, normalisation_g)))
