"""The simulator's honest wind, trim imperfections, coloured noise and windy draws (issues 14, 15; no rclpy)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from hdi_detector.geometry import yaw_of_array
from hdi_detector.sim import GRAVITY_MPS2, Simulator, load_platform, run_scenario
from hdi_detector.sim.disturbances import dryden_defaults, w20_of
from hdi_detector.sim.draw import RANGES, random_flight, ranges_with
from hdi_detector.sim.noise import Ar1
from hdi_detector.sim.scenario import Wind

QUIET = {'sensor_noise': False, 'ideal_vehicle': True}


@pytest.mark.parametrize('a', [0.97, complex(math.exp(-math.pi * 8e-3) * np.exp(2j * math.pi * 0.195))])
def test_ar1_blocks_equal_the_recursion_and_have_the_stated_std(a):
    rng = np.random.default_rng(0)
    cx = isinstance(a, complex)
    std = np.array([0.5, 2.0])
    proc = Ar1(a, std, 2)
    white = [rng.standard_normal((1000, 4 if cx else 2)) for _ in range(40)]
    out = np.concatenate([proc.block(w) for w in white])
    assert np.allclose(np.std(out, axis=0), std, rtol=0.1)
    ref = Ar1(a, std, 2)
    w = np.concatenate(white)
    w = (w[:, :2] + 1j * w[:, 2:]) / math.sqrt(2.0) if cx else w
    y = ref.b * w[0] / math.sqrt(1.0 - abs(a) ** 2)
    rec = [y]
    for k in range(1, 3000):
        y = a * y + ref.b * w[k]
        rec.append(y)
    rec = np.array(rec)
    assert np.allclose(rec.real if cx else rec, out[:3000], atol=1e-9)


@pytest.mark.parametrize('name, air_drag', [('qdrone', 0.70), ('qdrone_payload', 0.80)])
def test_vertical_gust_pushes_through_air_drag_only(name, air_drag):
    """A 1 m/s updraught switched on at once: the specific force jumps by the aerodynamic drag (0.75 to 0.86 N),
    not by the 4 N per m/s of Table 2's lumped damping, which is now the flight controller's (ground-relative)."""
    p = load_platform(name)
    assert p.drag_linear_n_per_mps[2] == air_drag
    assert p.vertical_damping_n_per_mps > 3.0 * air_drag
    sc = {'duration_s': 2.0, 'platform': name, **QUIET,
          'wind': {'mean_mps': [0.0, 0.0, 1.0], 'gusts': False, 'start_s': 1.0, 'ramp_s': 0.0}}
    log = run_scenario(sc, seed=0)
    az = log.imu.accel_mps2[:, 2]
    i = int(np.searchsorted(log.imu.stamp_s, 1.0))
    jump = (az[i] - az[i - 1]) * p.total_mass_kg
    assert jump == pytest.approx(air_drag + p.drag_quadratic_n_per_m2ps2[2] * 1.0 ** 2, rel=0.01)


def test_dryden_defaults_follow_the_handbook_for_the_mean_wind():
    sigma, scale = dryden_defaults(Wind(mean_mps=(3.0, 0.0, 0.0)))
    w20 = w20_of(3.0, 1.0)
    assert w20 == pytest.approx(3.0 * math.log(20 / 0.15) / math.log(1.0 * 3.28084 / 0.15))
    assert sigma[2] == pytest.approx(0.1 * w20)
    assert sigma[0] == sigma[1] == pytest.approx(sigma[2] / (0.177 + 0.000823 * 10.0) ** 0.4)
    assert scale[2] == pytest.approx(10.0 / 3.28084) and scale[0] == pytest.approx(10.0 / 0.18523 ** 1.2 / 3.28084,
                                                                                   rel=1e-3)
    doubled, _ = dryden_defaults(Wind(mean_mps=(3.0, 0.0, 0.0), gust_scale=2.0))
    assert np.allclose(doubled, 2.0 * np.array(sigma))
    assert not Wind().active and Wind(mean_mps=(0.0, 0.0, 0.5)).active


def test_yaw_trim_gives_a_constant_split_and_yaw_error():
    """The calibrated trim torque is held by the yaw PD: split 2 uy, yaw error uy / kp_yaw (as the real QDrone)."""
    p = load_platform('qdrone')
    log = run_scenario({'duration_s': 6.0, 'sensor_noise': False}, seed=0)
    late = log.motors.stamp_s > 4.0
    u = log.motors.commands[late]
    split = np.mean(u[:, 1] + u[:, 3] - u[:, 0] - u[:, 2]) / 2.0
    uc = np.mean(u)
    uy = p.yaw_trim_torque_nm / (8.0 * p.max_thrust_per_motor_n * uc * p.yaw_torque_per_thrust_m)
    assert split == pytest.approx(2.0 * uy, rel=0.05)
    q = log.truth.q_wxyz[log.truth.stamp_s > 4.0]
    yaw = yaw_of_array(q)
    assert np.mean(yaw) == pytest.approx(uy / p.controller.kp_yaw, rel=0.1)   # yaw error = -yaw (setpoint 0)
    assert 0.03 < 2.0 * uy < 0.05                                              # the real 0.035 to 0.048
    ideal = run_scenario({'duration_s': 2.0, **QUIET}, seed=0)
    assert np.allclose(ideal.motors.commands, ideal.motors.commands[:, :1])


def test_imu_misalignment_tilts_the_measured_gravity():
    p = load_platform('qdrone')
    roll, pitch, _ = p.imu.mounting_rpy_rad
    log = run_scenario({'duration_s': 1.0, 'sensor_noise': False}, seed=0)
    f = log.imu.accel_mps2[0]          # at rest in the body: specific force (0, 0, thrust / m)
    # IMU = body rotated by (roll, pitch): that vector seen in the IMU's axes.
    assert f[0] / f[2] == pytest.approx(-math.sin(pitch) / (math.cos(pitch) * math.cos(roll)), rel=1e-9)
    assert f[1] / f[2] == pytest.approx(math.tan(roll), rel=1e-9)
    assert f[2] == pytest.approx(GRAVITY_MPS2, rel=0.1)
    assert np.array_equal(run_scenario({'duration_s': 0.1, **QUIET}, seed=0).imu.accel_mps2[0, :2], [0.0, 0.0])


def test_thrust_fluctuation_shakes_the_hover_and_ideal_vehicle_does_not():
    shake = run_scenario({'duration_s': 6.0, 'sensor_noise': False}, seed=1)
    still = run_scenario({'duration_s': 6.0, **QUIET}, seed=1)
    w = shake.truth.angular_velocity_rps[shake.truth.stamp_s > 1.0]
    assert 0.005 < np.std(w[:, 0]) < 0.2
    assert np.max(np.abs(still.truth.angular_velocity_rps)) < 1e-12
    a, b = run_scenario({'duration_s': 2.0}, seed=5), run_scenario({'duration_s': 2.0}, seed=5)
    assert np.array_equal(a.imu.accel_mps2, b.imu.accel_mps2) and np.array_equal(a.motors.commands, b.motors.commands)


def test_windy_handover_draws():
    r = ranges_with({'handover_probability': 1.0, 'pre_pull_touches': [1, 2], 'platforms': {'qdrone_payload': 1},
                     'wind_probability': 1.0, 'wind_speed_mps': [0.0, 3.5], 'wind_vertical_probability': 1.0,
                     'wind_gust_scale': [0.0, 2.0], 'pull_off_vertical_probability': 1.0,
                     'release_after_pull_probability': 1.0, 'duration_s': [30.0, 40.0]})
    for i in range(20):
        platform, sc = random_flight(3, i, r)
        person = [e for e in sc.events if e.type != 'release_payload']
        assert person[-1].type == 'pull' and all(e.type != 'pull' for e in person[:-1])
        assert 1 <= len(person) - 1 <= 2
        assert sc.events[-1].type == 'release_payload' and sc.events[-1].t_s > person[-1].end_s
        d = person[-1].unit_direction
        assert 5.0 - 1e-6 <= math.degrees(math.acos(-d[2])) <= 25.0 + 1e-6
        assert 0.1 <= person[-1].ramp_s <= 0.8
        assert math.hypot(*sc.wind.mean_mps[:2]) <= 3.5 + 1e-9 and abs(sc.wind.mean_mps[2]) <= 0.5
        assert 0.0 <= sc.wind.gust_scale <= 2.0
        assert platform.payload_mass_kg > 0.0
    assert random_flight(3, 7, r) == random_flight(3, 7, r)
    quiet = ranges_with({'events_probability': 0.0})
    assert all(random_flight(0, i, quiet)[1].events == () for i in range(5))
    with pytest.raises(ValueError, match='handover_probability'):
        ranges_with({'handover_probability': 2.0})
    assert set(RANGES) >= {'wind_vertical_mps', 'pull_ramp_s', 'pull_off_vertical_deg', 'yaw_trim_scale'}


def test_drawn_platforms_vary_trims_and_reload(tmp_path):
    from hdi_detector.sim.generate import generate, scenario_with_overrides
    trims = {round(random_flight(0, i)[0].yaw_trim_torque_nm, 6) for i in range(10)}
    assert len(trims) == 10
    generate(tmp_path / 'g', 2, seed=2, workers=1, duration_s=(3.0, 3.0), progress=False)
    for yml in sorted((tmp_path / 'g').glob('*/flight_*.yaml')):
        platform, scenario = scenario_with_overrides(yml)
        drawn = random_flight(2, int(yml.stem.split('_')[1]), duration_s=(3.0, 3.0))
        assert platform == drawn[0] and scenario == drawn[1]
        Simulator(platform, scenario, np.random.default_rng(0))


def test_platform_family_spans_the_study_ranges_and_flies(tmp_path):
    """Issue 16's family: mass 0.8-2.0 kg, payload 0-0.3 kg, motor lag x0.7-1.5; each hovers and holds a pull."""
    from hdi_detector.sim.family import describe, family, family_platform, save_platform
    from hdi_detector.sim.platform import z_channel_linearisation
    base = load_platform('qdrone')
    members = family(11, 24)
    assert family_platform(11, 5) == members[5]
    mass = [p.mass_kg for p in members]
    assert 0.8 <= min(mass) and max(mass) <= 2.0 and max(mass) - min(mass) > 0.8
    assert all(0.0 <= p.payload_mass_kg <= 0.3 for p in members)
    lag = [p.motor_time_constant_s / base.motor_time_constant_s for p in members]
    assert 0.7 <= min(lag) and max(lag) <= 1.5
    t1 = [z_channel_linearisation(p).t1_s for p in members]
    assert max(t1) / min(t1) > 1.5
    for p in (min(members, key=lambda q: q.total_mass_kg), max(members, key=lambda q: q.total_mass_kg)):
        assert 0.5 <= p.hover_command(p.total_mass_kg) <= 0.7 and describe(p).startswith(p.name)
        sc = {'duration_s': 6.0, 'events': [{'type': 'pull', 't_s': 2.0, 'duration_s': 2.0, 'magnitude_n': 3.0}]}
        sim = Simulator(p, sc, np.random.default_rng(0))
        sim.set_z_gains(40.0, 18.0)
        sim.run()
        log = sim.flight_log()
        dz = 1.0 - log.truth.position_m[:, 2]
        assert 0.03 < np.max(dz) < 0.4 and abs(dz[-1]) < 0.06           # pulled down, then back (integral overshoot)
        assert np.max(np.abs(log.truth.position_m[:, :2])) < 0.1
    path = save_platform(members[3], tmp_path / 'member.yaml')
    assert load_platform(str(path)) == members[3]


def test_battery_sag_raises_the_hover_command():
    """Thrust lost at 0.25 %/s: the altitude integral raises the commands by about half that (f ~ u^2)."""
    p = load_platform('qdrone')
    assert p.battery_sag_per_s == pytest.approx(0.0025)
    log = run_scenario({'duration_s': 30.0, 'sensor_noise': False}, seed=0)
    t, u = log.motors.stamp_s, np.mean(log.motors.commands, axis=1)
    early, late = np.mean(u[(t > 4.0) & (t < 6.0)]), np.mean(u[(t > 26.0) & (t < 28.0)])
    expected = math.sqrt(1.0 / (1.0 - p.battery_sag_per_s * 27.0)) / math.sqrt(1.0 / (1.0 - p.battery_sag_per_s * 5.0))
    assert late / early == pytest.approx(expected, rel=0.01)
