"""The force-equivalent normalisation (issue 16): its derivation on the simulator, and the value computed from
identified parameters against the analytic one on the shipped profiles; the autopilot gain mapping."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from hdi_detector.sim import Event, Scenario, Simulator, Waypoint, load_platform, z_channel_linearisation
from hdi_detector.sysid.tuning import (PlatformParams, force_equivalent_g, normalisation_factor,
                                       normalising_factor_g)
from hdi_detector.sysid.vehicle_gains import autopilot_parameters, cascade_equivalent, refusal


def analytic_params(name: str, kp: float, kd: float) -> PlatformParams:
    """P of a profile from its analytic z-channel linearisation, flying (kp, kd)."""
    plat = load_platform(name)
    z = z_channel_linearisation(plat)
    return PlatformParams(z.k_eq, kp, kd, z.t1_s, mass_kg=plat.total_mass_kg)


def ideal_platform(name: str):
    """A profile without the imperfections calibrated to the real hover (issue 15: battery sag, rotor thrust
    noise, climb-rate estimate noise): the plant eq 11 linearises. Battery sag alone sinks qdrone by ~4 mm in
    4.5 s without the integral (10 % of a 1 N pull's depth)."""
    return replace(load_platform(name), battery_sag_per_s=0.0, thrust_noise_std=0.0, climb_rate_noise_std_mps=0.0)


def motor_lag_mass_factor(name: str) -> float:
    """m / (m - c_v (tau_m + T_prop)): how much m K_eq / T1 over-states the thrust per command when the flight
    controller's climb-rate damping c_v acts through the motors (see ``PlatformParams``)."""
    plat = load_platform(name)
    m = plat.total_mass_kg
    return m / (m - plat.z_velocity_damping_n_per_mps * (plat.motor_dead_time_s + plat.motor_time_constant_s))


def steady_pull_depth(name: str, kp: float, kd: float, force_n: float = 1.0) -> float:
    """z error over the last second of a 4.5 s constant pull (no integral, ideal plant) minus the same window
    without the pull; a small force, because the square-law thrust adds about Delta u / (2 u_hover) to the linear
    thrust (~2 % at 1 N)."""
    plat = ideal_platform(name)
    plat = replace(plat, controller=replace(plat.controller, kp_z=kp, kd_z=kd, ki_z=0.0))
    depth = []
    for events in ((Event('pull', 1.0, 4.5, 0.2, magnitude_n=force_n),), ()):
        sc = Scenario(duration_s=6.0, name='depth', setpoints=(Waypoint(0.0, (0.0, 0.0, 1.0), 0.0),),
                      events=events, sensor_noise=False)
        sim = Simulator(plat, sc, np.random.default_rng(0))
        sim.run()
        log = sim.flight_log()
        sel = (log.truth.stamp_s > 4.0) & (log.truth.stamp_s < 5.0)
        depth.append(float(1.0 - log.truth.position_m[sel, 2].mean()))
    return depth[0] - depth[1]


def test_thrust_per_command_estimate_and_its_motor_lag_bias():
    # The thrust per unit z command is z_command_thrust_n. m K_eq / T1 (PlatformParams.thrust_per_command_n) is it
    # exactly only when all vertical damping acts on the body; the flight controller's climb-rate damping c_v acts
    # through the motors (dead time + lag), which takes c_v (tau_m + T_prop) off T1's mass, so
    # m K_eq / T1 = z_command_thrust_n m / (m - c_v (tau_m + T_prop)): +9.5 % on qdrone, +3.3 % with the payload.
    for name, bias in (('qdrone', 1.0946), ('qdrone_payload', 1.0333)):
        p = analytic_params(name, 40.0, 18.0)
        c = load_platform(name).z_command_thrust_n
        assert p.thrust_per_command_n == pytest.approx(c * motor_lag_mass_factor(name), rel=1e-6)
        assert motor_lag_mass_factor(name) == pytest.approx(bias, abs=5e-4)


def test_force_equivalent_g_maps_steady_pull_depths_onto_the_trained_platform():
    # Derivation check on the simulator itself: the same force, different platforms and gains. The steady depth is
    # F / (c K_P) with c the true thrust per command (the climb-rate damping and the drag act on a zero velocity in
    # steady state and drop out). With the true c the platform's depth x G equals the trained platform's depth (to
    # the square-law thrust's second order: 2.2 % on qdrone, 1.6 % with the payload, so 1.5 % between them).
    # force_equivalent_g takes c = m K_eq / T1, which carries each platform's motor-lag factor (previous test), so
    # it maps the payload's depth onto qdrone's 1.0333 / 1.0946 = 0.944 times, i.e. 5.6 % short: that is the
    # factor's bias on these profiles, asserted as such.
    trained = analytic_params('qdrone', 48.0, 19.0)
    c_t = load_platform('qdrone').z_command_thrust_n
    e_t = steady_pull_depth('qdrone', 48.0, 19.0)
    assert e_t == pytest.approx(1.0 / (c_t * 48.0), rel=0.03)   # square law: ~ -2 %
    bias = motor_lag_mass_factor('qdrone_payload') / motor_lag_mass_factor('qdrone')
    assert bias == pytest.approx(0.944, abs=0.001)
    for kp, kd in ((52.0, 22.0), (35.0, 15.0)):
        platform = analytic_params('qdrone_payload', kp, kd)
        c_p = load_platform('qdrone_payload').z_command_thrust_n
        e_p = steady_pull_depth('qdrone_payload', kp, kd)
        assert e_p * (c_p * kp) / (c_t * 48.0) == pytest.approx(e_t, rel=0.015), (kp, kd, e_p, e_t)
        g = force_equivalent_g(trained, platform)
        assert g == pytest.approx(bias * (c_p * kp) / (c_t * 48.0), rel=1e-6)
        assert e_p * g == pytest.approx(bias * e_t, rel=0.015), (kp, kd, e_p, g, e_t)
        # Eq 23 (the paper's) is not the ratio of depths once the mass differs.
        assert abs(e_p * normalising_factor_g(trained, platform) / e_t - 1) > 0.1


@pytest.mark.parametrize('name', ['qdrone', 'qdrone_payload'])
def test_normalisation_from_identified_parameters_matches_the_analytic_one(name):
    # The node's path: MRFT on the simulator, DNN-MRFT + fit, PD tuned; the factor computed from the
    # identified K_eq and T1 (and the tuned gains, which the vehicle flies) against the analytic one with the
    # same gains. Identification errors are ~1 % on these profiles (bench_sysid); allow 4 %. On the ideal plant
    # (ideal_platform), so that the check is the normalisation's and not the identification's scatter under the
    # profiles' calibrated thrust noise, climb-rate noise and battery sag (K_eq / T1 within 2 % there:
    # test_sysid_pem_fit, doc/sysid.md).
    import torch

    from hdi_detector.sysid.dnn_mrft import DnnMrftModel
    from hdi_detector.sysid.identify import identify
    from hdi_detector.sysid.mrft import MrftConfig
    from hdi_detector.sim.mrft_flight import run_session_on_sim
    torch.set_num_threads(1)
    recs = run_session_on_sim(ideal_platform(name), MrftConfig(h=5.0, beta=-0.5, noise_band=0.0015),
                              MrftConfig(h=7.0, beta=-0.8, noise_band=0.0015), 10.0, np.random.default_rng(3))
    r = identify(recs, DnnMrftModel.load())
    assert r.success, r.message
    trained = analytic_params('qdrone', 48.0, 19.0)
    mass = load_platform(name).total_mass_kg
    identified = PlatformParams(r.params.k_eq, r.pd.kp, r.pd.kd, r.params.t1_s, mass_kg=mass)
    analytic = analytic_params(name, r.pd.kp, r.pd.kd)
    for kind in ('eq23', 'force'):
        assert normalisation_factor(kind, trained, identified) == pytest.approx(
            normalisation_factor(kind, trained, analytic), rel=0.04), kind


def test_normalisation_factor_kinds_and_errors():
    t = PlatformParams(0.14, 48.0, 19.0, 0.28, mass_kg=1.12)
    assert normalisation_factor('none', t, t) == 1.0
    assert normalisation_factor('eq23', t, t) == pytest.approx(1.0)
    assert normalisation_factor('force', t, t) == pytest.approx(1.0)
    with pytest.raises(ValueError, match='mass'):
        force_equivalent_g(t, PlatformParams(0.2, 50.0, 20.0, 0.5))   # the platform's mass unknown
    with pytest.raises(ValueError, match='unknown normalisation'):
        normalisation_factor('best', t, t)
    assert PlatformParams.from_mapping(t.as_dict()) == t
    assert 'mass_kg' not in PlatformParams(0.14, 48.0, 19.0, 0.28).as_dict()
    assert math.isnan(PlatformParams.from_mapping({'k_eq': 1, 'kp': 1, 'kd': 1, 't1_s': 1}).mass_kg)


def test_autopilot_cascade_equals_the_pd():
    # a = (K_eq/T1)(K_P e - K_d v) equals P_v (P_p e - v) for any e, v.
    kp, kd, k_eq, t1 = 48.0, 19.0, 0.14, 0.28
    p_pos, p_vel = cascade_equivalent(kp, kd, k_eq, t1)
    for e, v in ((0.1, 0.0), (0.0, 0.3), (-0.05, 0.2)):
        assert p_vel * (p_pos * e - v) == pytest.approx(k_eq / t1 * (kp * e - kd * v))
    assert set(autopilot_parameters('px4', kp, kd, k_eq, t1)) == {'MPC_Z_P', 'MPC_Z_VEL_P_ACC', 'MPC_Z_VEL_D_ACC'}
    assert set(autopilot_parameters('ardupilot', kp, kd, k_eq, t1)) == {'PSC_POSZ_P', 'PSC_VELZ_P', 'PSC_VELZ_D'}
    assert 'PSC_D_POS_P' in autopilot_parameters('ardupilot', kp, kd, k_eq, t1, ardupilot_4_7=True)
    msg = refusal('px4', kp, kd, k_eq, t1)
    assert 'not handed' in msg and f'MPC_Z_P = {p_pos:.4g}' in msg
    with pytest.raises(ValueError):
        autopilot_parameters('betaflight', kp, kd, k_eq, t1)


def test_artifact_states_its_normalisation_and_sysid_node_reads_it(tmp_path):
    # The artifact's normalisation and P_T (mass included) reach sysid_node's start-up; older artifacts
    # without the field mean eq 23; an unknown one is refused.
    import json

    from hdi_detector.features.definitions import FEATURE_SETS
    from hdi_detector.artifact.meta import NORMALISATIONS as ARTIFACT_NORMALISATIONS
    from hdi_detector.artifact.meta import ArtifactError, ArtifactMeta
    from hdi_detector.artifact.pt import save_artifact
    from hdi_detector.artifact.network import HdiLstm
    from hdi_detector.nodes.sysid_node import trained_platform_from_artifact
    from hdi_detector.sysid.tuning import MODEL_NORMALISATIONS as NORMALISATIONS
    assert ARTIFACT_NORMALISATIONS == NORMALISATIONS
    names = FEATURE_SETS['six_ez']
    pp = {'k_eq': 0.1408, 'kp': 48.96, 'kd': 19.66, 't_s': 0.2754, 'mass_kg': 1.12, 'hover_motor': 0.5526}
    meta = ArtifactMeta(feature_names=names, feature_set='six_ez', feature_rate_hz=100.0,
                        norm_mean=(0.0,) * len(names), norm_std=(1.0,) * len(names), class_names=('none', 'pull'),
                        model_id='t', version='0', platform_name='qdrone', platform_params=pp, normalisation='force')
    path = save_artifact(tmp_path / 'm.pt', HdiLstm(len(names), 2, layers=1, units=4, dense_units=4), meta)
    assert json.loads(path.with_suffix('.json').read_text())['meta']['normalisation'] == 'force'
    params, hover, norm = trained_platform_from_artifact(str(path))
    assert norm == 'force' and hover == pytest.approx(0.5526)
    assert params == PlatformParams(0.1408, 48.96, 19.66, 0.2754, mass_kg=1.12)
    old = meta.to_dict()
    del old['normalisation']
    assert ArtifactMeta.from_dict(old).normalisation == 'eq23'
    with pytest.raises(ArtifactError, match='normalisation'):
        ArtifactMeta.from_dict({**old, 'normalisation': 'magic'})


def test_model_normalisations_split_and_the_extractor_scales_motors():
    from hdi_detector.features.extractor import FeatureExtractor
    from hdi_detector.sysid.tuning import split_normalisation
    assert split_normalisation('force+hover') == ('force', True)
    assert split_normalisation('hover') == ('none', True)
    assert split_normalisation('eq23') == ('eq23', False)
    with pytest.raises(ValueError):
        split_normalisation('force+wind')
    # motor_scale multiplies motor_cw / motor_ccw and nothing else.
    steps = {}
    for scale in (1.0, 0.8):
        ext = FeatureExtractor('six_ez', 100.0, 1.0)
        ext.motor_scale = scale
        ext.update_setpoint(0.0, (0.0, 0.0, 1.0), 0.0)
        ext.update_motors(0.0, (0.6, 0.62, 0.64, 0.66))
        out = []
        for k in range(1, 30):
            out += ext.update_state_arrays(k * 0.001, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.98), (0.1, 0.0, 0.0))
        steps[scale] = out[0].values
    names = list(FeatureExtractor('six_ez').names)
    for i, n in enumerate(names):
        factor = 0.8 if n in ('motor_cw', 'motor_ccw') else 1.0
        assert steps[0.8][i] == pytest.approx(factor * steps[1.0][i]), n
    with pytest.raises(ValueError):
        FeatureExtractor('six_ez').motor_scale = 0.0
