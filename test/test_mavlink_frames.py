"""NED/FRD <-> ENU/FLU conversions (hdi_detector.mavlink.frames) on known vectors, as MAVROS ftf does them."""
from __future__ import annotations

import math

import numpy as np
import pytest

from hdi_detector.geometry import wrap_angle, yaw_of
from hdi_detector.mavlink import frames


def _same_rotation(a_wxyz, b_wxyz) -> bool:
    return abs(abs(float(np.dot(a_wxyz, b_wxyz))) - 1.0) < 1e-12


def test_static_rotations_are_mavros_rpy_constants() -> None:
    # MAVROS: NED_ENU_Q = quaternion_from_rpy(M_PI, 0, M_PI_2), AIRCRAFT_BASELINK_Q = quaternion_from_rpy(M_PI, 0, 0)
    assert _same_rotation(frames.NED_ENU_Q_WXYZ, frames.q_wxyz_from_rpy(math.pi, 0.0, math.pi / 2))
    assert _same_rotation(frames.FRD_FLU_Q_WXYZ, frames.q_wxyz_from_rpy(math.pi, 0.0, 0.0))
    # and as matrices they are the vector maps used for positions and body vectors
    v = np.array([1.0, 2.0, 3.0])
    np.testing.assert_allclose(frames.rotate_vector(frames.NED_ENU_Q_WXYZ, v), frames.ned_to_enu(v), atol=1e-12)
    np.testing.assert_allclose(frames.rotate_vector(frames.FRD_FLU_Q_WXYZ, v), frames.frd_to_flu(v), atol=1e-12)


def test_vectors_known_values() -> None:
    np.testing.assert_array_equal(frames.ned_to_enu([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])  # north 1, east 2, down 3
    np.testing.assert_array_equal(frames.enu_to_ned([2.0, 1.0, -3.0]), [1.0, 2.0, 3.0])
    # accelerometer at rest: FRD specific force (0, 0, -9.81) -> FLU (0, 0, +9.81) (REP-145)
    np.testing.assert_array_equal(frames.frd_to_flu([0.0, 0.0, -9.81]), [0.0, 0.0, 9.81])
    # a right roll rate (FRD +x) is a +x rate in FLU too; a nose-up pitch rate FRD +y is FLU -y; yaw right is FLU -z
    np.testing.assert_array_equal(frames.frd_to_flu([0.1, 0.2, 0.3]), [0.1, -0.2, -0.3])
    batch = np.arange(12.0).reshape(4, 3)
    np.testing.assert_array_equal(frames.enu_to_ned(frames.ned_to_enu(batch)), batch)
    np.testing.assert_array_equal(frames.flu_to_frd(frames.frd_to_flu(batch)), batch)


def test_level_vehicle_facing_north() -> None:
    q_enu = frames.q_ned_frd_to_enu_flu([1.0, 0.0, 0.0, 0.0])  # NED yaw 0 = facing north
    assert yaw_of(q_enu) == pytest.approx(math.pi / 2)  # ENU: north is +90 deg from east
    np.testing.assert_allclose(q_enu, [math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)], atol=1e-12)
    np.testing.assert_allclose(frames.rotate_vector(q_enu, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=1e-12)


@pytest.mark.parametrize('yaw_ned_deg', [0.0, 30.0, 90.0, 180.0, -135.0])
def test_yaw_only_attitudes(yaw_ned_deg: float) -> None:
    yaw_ned = math.radians(yaw_ned_deg)
    q_enu = frames.q_ned_frd_to_enu_flu(frames.q_wxyz_from_rpy(0.0, 0.0, yaw_ned))
    expected = frames.yaw_ned_to_enu(yaw_ned)
    assert wrap_angle(yaw_of(q_enu) - expected) == pytest.approx(0.0, abs=1e-12)
    assert frames.yaw_enu_to_ned(expected) == pytest.approx(wrap_angle(yaw_ned), abs=1e-12)


def test_pitch_up_facing_north() -> None:
    # NED/FRD pitch +0.3 rad = nose up. The nose (body forward) must point north and up in ENU.
    q_enu = frames.q_ned_frd_to_enu_flu(frames.q_wxyz_from_rpy(0.0, 0.3, 0.0))
    np.testing.assert_allclose(frames.rotate_vector(q_enu, [1.0, 0.0, 0.0]), [0.0, math.cos(0.3), math.sin(0.3)],
                               atol=1e-12)
    # In FLU a nose-up attitude is a negative pitch (REP-103): relative to yaw +pi/2 the pitch is -0.3.
    q_rel = frames.quat_multiply(frames.q_wxyz_from_yaw(-math.pi / 2), q_enu)
    assert _same_rotation(q_rel, frames.q_wxyz_from_rpy(0.0, -0.3, 0.0))


def test_roll_right_facing_east() -> None:
    # NED: yaw +90 deg (east), roll +0.2 rad = right wing down. FLU left wing (+y) points north and up.
    q_enu = frames.q_ned_frd_to_enu_flu(frames.q_wxyz_from_rpy(0.2, 0.0, math.pi / 2))
    np.testing.assert_allclose(frames.rotate_vector(q_enu, [0.0, 1.0, 0.0]), [0.0, math.cos(0.2), math.sin(0.2)],
                               atol=1e-12)
    assert yaw_of(q_enu) == pytest.approx(0.0, abs=1e-12)  # facing east = ENU yaw 0


def test_attitude_conversion_commutes_with_vector_conversion() -> None:
    rng = np.random.default_rng(7)
    for _ in range(50):
        q_ned = frames.canonical_quat(rng.normal(size=4))
        v_flu = rng.normal(size=3)
        q_enu = frames.q_ned_frd_to_enu_flu(q_ned)
        # world ENU of a body vector, two ways: convert the attitude, or convert the vectors around the NED one
        via_ned = frames.ned_to_enu(frames.rotate_vector(q_ned, frames.flu_to_frd(v_flu)))
        np.testing.assert_allclose(frames.rotate_vector(q_enu, v_flu), via_ned, atol=1e-12)
        assert q_enu[0] >= 0.0 and np.linalg.norm(q_enu) == pytest.approx(1.0)
        np.testing.assert_allclose(frames.q_enu_flu_to_ned_frd(q_enu), frames.canonical_quat(q_ned), atol=1e-12)


def test_gravity_reading_at_rest_with_any_attitude() -> None:
    # The FRD accelerometer at rest reads R_ned_frd^T (0, 0, -g); after conversion the FLU one reads R_enu_flu^T (0, 0, +g).
    q_ned = frames.q_wxyz_from_rpy(0.1, -0.2, 1.0)
    conj = np.array([1.0, -1.0, -1.0, -1.0])
    accel_frd = frames.rotate_vector(q_ned * conj, [0.0, 0.0, -9.81])
    accel_flu = frames.frd_to_flu(accel_frd)
    q_enu = frames.q_ned_frd_to_enu_flu(q_ned)
    np.testing.assert_allclose(frames.rotate_vector(q_enu, accel_flu), [0.0, 0.0, 9.81], atol=1e-12)


@pytest.mark.parametrize('bad', [[0.0, 0.0, 0.0, 0.0], [math.nan, 0.0, 0.0, 1.0], [math.inf, 0, 0, 0]])
def test_bad_quaternions_raise(bad) -> None:
    with pytest.raises(ValueError):
        frames.q_ned_frd_to_enu_flu(bad)


def test_scalar_fast_path_equals_the_batched_products() -> None:
    rng = np.random.default_rng(11)
    q_batch = rng.normal(size=(20, 4))
    v_batch = rng.normal(size=(20, 3))
    batched_q = frames.q_ned_frd_to_enu_flu(q_batch)      # (N, 4): quaternion products with the constants
    for i in range(20):
        np.testing.assert_allclose(frames.q_ned_frd_to_enu_flu(q_batch[i]), batched_q[i], atol=1e-12)
        np.testing.assert_allclose(frames.q_ned_frd_to_enu_flu(tuple(q_batch[i])), batched_q[i], atol=1e-12)
        np.testing.assert_allclose(frames.frd_to_flu(tuple(v_batch[i])), frames.frd_to_flu(v_batch)[i])
        np.testing.assert_allclose(frames.ned_to_enu(list(v_batch[i])), frames.ned_to_enu(v_batch)[i])
