"""Physics, controller, sensor and determinism tests of the pure-Python simulator (no rclpy)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from hdi_detector.interactions import Interaction
from hdi_detector.geometry import yaw_of_array
from hdi_detector.sim import (CHANNEL_Z, GRAVITY_MPS2, ConfigError, Simulator, interaction_at, load_platform,
                              load_scenario, run_scenario, z_channel_linearisation)

QUIET = {'sensor_noise': False, 'ideal_vehicle': True}   # no sensor noise, no trim imperfections


def test_hover_equilibrium_thrust_equals_weight_no_drift():
    log = run_scenario({'duration_s': 6.0, **QUIET}, seed=0)
    p = load_platform('qdrone')
    thrust = p.max_thrust_per_motor_n * np.sum(log.motors.commands ** 2, axis=1)
    assert np.allclose(thrust, p.mass_kg * GRAVITY_MPS2, rtol=1e-9)
    assert np.max(np.abs(log.truth.position_m - [0.0, 0.0, 1.0])) < 1e-9
    assert np.allclose(log.imu.accel_mps2, [0.0, 0.0, GRAVITY_MPS2], atol=1e-9)   # REP-145: +g on z at rest
    assert np.max(np.abs(log.imu.gyro_rps)) < 1e-12


def test_hover_with_sensor_noise_stays_put():
    log = run_scenario({'duration_s': 8.0}, seed=3)
    err = log.truth.position_m - [0.0, 0.0, 1.0]
    assert np.max(np.abs(err)) < 0.05      # the rotors' thrust fluctuation shakes it by ~2 cm, as the real one
    assert abs(np.mean(log.imu.accel_mps2[:, 2]) - GRAVITY_MPS2) < 0.1
    assert 0.01 < np.std(log.imu.accel_mps2[:, 0]) < 0.5     # noise present, BMI160-like plus vibration


def test_free_fall():
    log = run_scenario({'duration_s': 0.5, 'armed': False, 'setpoints': [{'t_s': 0.0, 'position_m': [0, 0, 5.0]}],
                        **QUIET}, seed=0)
    t = log.truth.stamp_s
    drop = 5.0 - log.truth.position_m[:, 2]
    i = -1
    # Semi-implicit Euler: v then p, so the drop is g t (t + dt) / 2, reduced slightly by quadratic drag.
    expected = 0.5 * GRAVITY_MPS2 * t[i] * (t[i] + 0.001)
    assert 0.97 * expected < drop[i] <= expected
    # The accelerometer reads only the quadratic airframe drag (stopped rotors: no rotor drag), ~0 at first.
    plat = load_platform('qdrone')
    vz = np.interp(log.imu.stamp_s, t, log.truth.velocity_mps[:, 2])
    drag = plat.drag_quadratic_n_per_m2ps2[2] * vz ** 2 / plat.mass_kg
    assert np.max(np.abs(log.imu.accel_mps2[:, 2] - drag)) < 0.02
    assert np.max(np.abs(log.imu.accel_mps2[:, :2])) < 1e-9
    assert abs(log.imu.accel_mps2[0, 2]) < 1e-9
    assert np.all(log.motors.commands == 0.0)


def _z_pull(force_n: float, platform: str = 'qdrone') -> tuple[float, float]:
    sc = {'duration_s': 6.0, 'platform': platform, **QUIET,
          'events': [{'type': 'pull', 't_s': 2.0, 'duration_s': 2.0, 'ramp_s': 0.2, 'magnitude_n': force_n}]}
    log = run_scenario(sc, seed=0)
    ez = log.setpoint.position_m[:, 2] - log.truth.position_m[:, 2]
    p = load_platform(platform)
    static = force_n / (p.controller.kp_z * p.z_command_thrust_n)   # PD steady error
    return float(np.max(ez)), static


def test_pull_4n_gives_z_error_of_expected_sign_and_size():
    peak, static = _z_pull(4.0)
    assert peak > 0.0                       # pulled down: setpoint above the vehicle
    assert 0.5 * static < peak < 1.3 * static
    log = run_scenario({'duration_s': 5.0, 'events': [{'type': 'pull', 't_s': 1.0, 'duration_s': 1.0,
                                                       'magnitude_n': 4.0}]}, seed=1)
    assert interaction_at(log, 1.5) == Interaction.PULL
    assert interaction_at(log, 0.5) == Interaction.NONE
    assert interaction_at(log, 3.0) == Interaction.NONE
    i = np.searchsorted(log.label.stamp_s, 1.5)
    assert np.allclose(log.label.force_n[i], [0.0, 0.0, -4.0])


def test_twist_gives_yaw_error():
    log = run_scenario({'duration_s': 5.0, **QUIET,
                        'events': [{'type': 'twist', 't_s': 1.0, 'duration_s': 1.5, 'torque_nm': 0.08}]}, seed=0)
    yaw = yaw_of_array(log.truth.q_wxyz)
    assert 0.1 < np.max(yaw) < 0.8          # turned by the person (positive torque -> positive yaw)
    assert abs(yaw[-1]) < 0.05              # and back to the setpoint after the release
    assert np.all(log.label.interaction[(log.label.stamp_s >= 1.0) & (log.label.stamp_s < 2.5)] == Interaction.TWIST)
    cmd = log.motors.commands
    diff = (cmd[:, 0] + cmd[:, 2] - cmd[:, 1] - cmd[:, 3]) / 2.0   # CW - CCW (eqs 21, 22)
    during = (log.motors.stamp_s > 1.5) & (log.motors.stamp_s < 2.4)
    assert np.mean(diff[during]) < -0.05    # the CCW motors work against the positive twist


def test_wind_3mps_is_held_by_position_loop():
    log = run_scenario({'duration_s': 20.0, 'wind': {'mean_mps': [3.0, 0.0, 0.0]}}, seed=4)
    t = log.truth.stamp_s
    late = t > 12.0
    err = log.truth.position_m[late] - [0.0, 0.0, 1.0]
    assert np.max(np.linalg.norm(err[:, :2], axis=1)) < 0.25
    assert abs(np.mean(err[:, 0])) < 0.1
    assert np.mean(log.label.wind_mps[late, 0]) > 2.5
    assert np.all(log.label.interaction[late] == Interaction.WIND)
    # leaning into the wind: pitch towards -x (negative pitch) while holding
    q = log.truth.q_wxyz[late]
    pitch = np.arcsin(np.clip(2 * (q[:, 0] * q[:, 2] - q[:, 3] * q[:, 1]), -1, 1))
    assert np.mean(pitch) < -0.05


def test_payload_release_changes_hover_command():
    sim = Simulator(None, {'duration_s': 12.0, 'platform': 'qdrone_payload', **QUIET,
                           'events': [{'type': 'release_payload', 't_s': 2.0}]}, np.random.default_rng(0))
    before = sim.hover_command
    sim.run()
    log = sim.flight_log()
    after = sim.hover_command
    assert after < before
    p = load_platform('qdrone_payload')
    assert math.isclose(after, p.hover_command(p.mass_kg))
    t = log.motors.stamp_s
    mean_before = np.mean(log.motors.commands[(t > 1.0) & (t < 2.0)])
    mean_after = np.mean(log.motors.commands[t > 10.0])
    assert math.isclose(mean_before, before, rel_tol=1e-6)
    assert math.isclose(mean_after, after, rel_tol=0.01)          # the altitude integral took up the change
    assert log.payload_release_s == pytest.approx(2.0)
    assert log.label.payload_attached[0] and not log.label.payload_attached[-1]
    assert not sim.release_payload()                              # nothing left to drop
    assert sim.attach_payload() and math.isclose(sim.hover_command, before)   # a reload hangs a new one on
    assert not sim.attach_payload()


@pytest.mark.parametrize('name', ['qdrone', 'qdrone_payload'])
def test_z_channel_matches_table2(name):
    p = load_platform(name)
    lin = z_channel_linearisation(p)
    ref = p.table2
    for got, want in ((lin.k_eq, ref.k_eq), (lin.t_prop_s, ref.t_prop_s), (lin.t1_s, ref.t1_s),
                      (lin.tau_s, ref.tau_s), (lin.tau_measured_s, ref.tau_s)):
        assert abs(got - want) <= 0.05 * want


@pytest.mark.parametrize('name', ['qdrone', 'qdrone_payload'])
def test_simulated_z_step_matches_linearisation(name):
    """Override the altitude output with a small step and compare with the eq 11 step response."""
    p = load_platform(name)
    lin = z_channel_linearisation(p)
    sim = Simulator(p, {'duration_s': 3.0, 'platform': name, **QUIET}, np.random.default_rng(0))
    sim.set_override(CHANNEL_Z, True, 0.0)
    sim.run(0.5)
    step = 1.0
    sim.set_override(CHANNEL_Z, True, step)
    sim.run(1.5)
    log = sim.flight_log()
    t = log.truth.stamp_s
    sel = t >= 0.5
    tt = t[sel] - 0.5 - lin.tau_s
    t1, tp = lin.t1_s, lin.t_prop_s
    x = np.clip(tt, 0.0, None)
    model = step * lin.k_eq * (x - (t1 + tp) + (t1 ** 2 * np.exp(-x / t1) - tp ** 2 * np.exp(-x / tp)) / (t1 - tp))
    sim_dz = log.truth.position_m[sel, 2] - 1.0
    assert np.max(model) > 0.05
    assert np.max(np.abs(sim_dz - model)) < 0.02 * np.max(model)


def test_integrator_step_converged_at_1khz():
    sc = {'duration_s': 4.0, **QUIET, 'wind': {'mean_mps': [2.0, 0.0, 0.0]},
          'events': [{'type': 'pull', 't_s': 1.0, 'duration_s': 1.2, 'magnitude_n': 5.0},
                     {'type': 'twist', 't_s': 2.5, 'duration_s': 1.0, 'torque_nm': 0.08}]}
    a = run_scenario(sc, seed=0)
    b = run_scenario({**sc, 'physics_rate_hz': 4000.0}, seed=0)
    assert np.array_equal(a.truth.stamp_s, b.truth.stamp_s)
    peak = np.max(np.abs(a.truth.position_m[:, 2] - 1.0))
    assert np.max(np.abs(a.truth.position_m - b.truth.position_m)) < 0.01 * peak
    assert np.max(np.abs(yaw_of_array(a.truth.q_wxyz) - yaw_of_array(b.truth.q_wxyz))) < 0.01 * np.max(yaw_of_array(a.truth.q_wxyz))


def test_determinism_same_seed_identical_arrays():
    sc = {'duration_s': 4.0, 'wind': {'mean_mps': [1.0, 1.0, 0.0]},
          'platform': 'qdrone_payload', 'mocap_dropout_rate_hz': 2.0,
          'events': [{'type': 'tap', 't_s': 1.0, 'duration_s': 0.1, 'magnitude_n': 8.0, 'direction': [0, 1, 0]},
                     {'type': 'release_payload', 't_s': 2.0}]}
    a, b, c = run_scenario(sc, seed=7), run_scenario(sc, seed=7), run_scenario(sc, seed=8)
    for part in ('imu', 'mocap', 'motors', 'setpoint', 'truth', 'label'):
        for field, va in vars(getattr(a, part)).items():
            vb = getattr(getattr(b, part), field)
            assert va.shape == vb.shape and np.array_equal(va, vb), f'{part}.{field}'
    assert not np.array_equal(a.imu.accel_mps2, c.imu.accel_mps2)
    assert len(a.mocap.stamp_s) < 4.0 * 250          # dropouts removed some samples
    assert interaction_at(a, 1.05) == Interaction.PUSH


def test_sensor_rates_and_latency():
    log = run_scenario({'duration_s': 2.0}, seed=0)
    assert len(log.imu.stamp_s) == 2000 and np.allclose(np.diff(log.imu.stamp_s), 0.001)
    assert len(log.mocap.stamp_s) == 500 and np.allclose(np.diff(log.mocap.stamp_s), 0.004)
    assert np.allclose(log.mocap.arrival_s - log.mocap.stamp_s, 0.002)
    assert np.allclose(np.linalg.norm(log.mocap.q_wxyz, axis=1), 1.0)
    assert len(log.motors.stamp_s) == 2000 and len(log.truth.stamp_s) == 500


def test_hold_position_holds_the_current_position():
    sim = Simulator('qdrone', {'duration_s': 8.0, **QUIET, 'setpoints': [
        {'t_s': 0.0, 'position_m': [0, 0, 1.0]}, {'t_s': 8.0, 'position_m': [2.0, 0, 1.0]}]},
        np.random.default_rng(0))
    sim.run(3.0)
    sim.set_hold_position(True)
    held = sim.state()['position_m'].copy()
    sim.run(6.0)
    assert sim.holding_position
    assert np.linalg.norm(sim.state()['position_m'] - held) < 0.05
    sim.set_hold_position(False)
    sim.run(8.0)
    log = sim.flight_log()
    assert log.setpoint.position_m[-1, 0] > 1.9          # back to the scenario's moving setpoint


def test_override_rejects_bad_input():
    sim = Simulator('qdrone', {'duration_s': 1.0}, np.random.default_rng(0))
    with pytest.raises(ValueError, match='channel'):
        sim.set_override(7, True, 0.1)
    with pytest.raises(ValueError, match='finite'):
        sim.set_override(CHANNEL_Z, True, float('nan'))


@pytest.mark.parametrize('data, field', [
    ({'duration_s': -1.0}, 'scenario.duration_s'),
    ({'duration_s': 5.0, 'events': [{'type': 'pull', 't_s': 1.0, 'magnitude_n': 'four'}]},
     'scenario.events[0].magnitude_n'),
    ({'duration_s': 5.0, 'events': [{'type': 'shove', 't_s': 1.0}]}, 'scenario.events[0].type'),
    ({'duration_s': 5.0, 'events': [{'type': 'push', 't_s': 1.0, 'magnitude_n': 3.0}]},
     'scenario.events[0].direction'),
    ({'duration_s': 5.0, 'events': [{'type': 'pull', 't_s': 1.0, 'magnitude_n': 3.0},
                                    {'type': 'twist', 't_s': 1.5, 'torque_nm': 0.1}]}, 'scenario.events[1].t_s'),
    ({'duration_s': 5.0, 'wind': {'mean_mps': [1.0, 2.0]}}, 'scenario.wind.mean_mps'),
    ({'duration_s': 5.0, 'colour': 'red'}, 'scenario.colour'),
    ({'events': []}, 'scenario.duration_s'),
    ({'duration_s': 5.0, 'setpoints': [{'t_s': 0.0, 'position_m': [0, 0, 0.0]}]}, 'scenario.setpoints[0].position_m'),
])
def test_scenario_validation_names_the_field(data, field):
    with pytest.raises(ConfigError) as err:
        load_scenario(data)
    assert str(err.value).startswith(field + ':')


def test_shipped_scenarios_and_profile_paths(tmp_path):
    from hdi_detector.sim import available_scenarios
    for name in available_scenarios():
        load_scenario(name)
    prof = tmp_path / 'heavy.yaml'
    prof.write_text((load_platform.__globals__['PROFILE_DIR'] / 'qdrone.yaml').read_text()
                    .replace('name: qdrone', 'name: heavy').replace('mass_kg: 1.12', 'mass_kg: 1.30'))
    heavy = load_platform(str(prof))
    assert heavy.name == 'heavy' and heavy.mass_kg == 1.30
    bad = tmp_path / 'bad.yaml'
    bad.write_text('name: bad\nmass_kg: -1\n')
    with pytest.raises(ConfigError, match=r'platform\(bad.yaml\)'):
        load_platform(str(bad))
    with pytest.raises(ConfigError, match='unknown profile'):
        load_platform('no_such_drone')


def test_set_z_gains_changes_the_flown_altitude_loop():
    """Gains handed over at run time (MRFT tuning) are flown: a stiffer kp_z halves a pull's steady depth."""
    sc = {'duration_s': 6.0, **QUIET,
          'events': [{'type': 'pull', 't_s': 1.0, 'duration_s': 4.5, 'ramp_s': 0.2, 'magnitude_n': 3.0}]}
    depth = []
    for kp in (40.0, 80.0):
        sim = Simulator('qdrone', sc, np.random.default_rng(0))
        assert sim.z_gains == (40.0, 18.0, 8.0)
        sim.set_z_gains(kp, 18.0, ki_z=0.0)
        assert sim.z_gains == (kp, 18.0, 0.0)
        sim.run()
        log = sim.flight_log()
        late = (log.truth.stamp_s > 4.0) & (log.truth.stamp_s < 5.0)
        depth.append(float(np.mean(1.0 - log.truth.position_m[late, 2])))
    p = load_platform('qdrone')
    u_h = p.hover_command(p.mass_kg)   # e_ss = F / (kp K_F), with the thrust's square law (f = F_max u^2)
    du = math.sqrt(u_h ** 2 + 3.0 / (4.0 * p.max_thrust_per_motor_n)) - u_h
    for kp, got in zip((40.0, 80.0), depth):
        assert got == pytest.approx(du / (p.z_command_to_motor * kp), rel=0.02)
    sim = Simulator('qdrone', {'duration_s': 1.0}, np.random.default_rng(0))
    for bad in ((float('nan'), 18.0), (-1.0, 18.0), (40.0, 'x')):
        with pytest.raises(ValueError, match='set_z_gains'):
            sim.set_z_gains(*bad)
    assert sim.z_gains == (40.0, 18.0, 8.0)
