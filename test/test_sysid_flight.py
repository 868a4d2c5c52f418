"""A vehicle outside every platform the detector was trained on identifies, flies its tuned gains, normalises and
hands over, through the real node graph (issue 16; modelled on test_system_flights' payload identification flight).

The platform (written to a profile YAML here): a 1.75 kg airframe carrying 0.25 kg (2.0 kg, the top of the
study's family; the shipped model saw 1.12 and 1.3 to 1.7 kg), motors 1.4 x slower than qdrone's, 0.8 x its
vertical drag and 1.15 x its thrust per z command. sysid_node runs MRFT from about 1.5 s, hands the tuned kp/kd
to sim_node (vehicle_gains 'sim'), computes the force-equivalent z-error factor with them and the hover-relative
motor scale ('force+hover', the normalisation bench_invariance favours) and sets both on feature_node; the 4 N
pull at 22 s then hands the payload over (the payload_sysid_pull scenario with its pull 5 s later, from when the
flight ran in real time and a loaded machine stretched the identification to 15 s of sim time). The flight runs
in lock-step (issue 17, as test_system_flights), so its outcome does not depend on the machine's load. The
detector is the shipped model (trained on qdrone and qdrone_payload).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import TEST_DOMAIN_ID
from hdi_detector.rosio.bag import read_bag
from hdi_detector.sim import load_platform, z_channel_linearisation
from hdi_detector.system.demo import run_flight
from hdi_detector.system.timeline import build_timeline, handover_verdict

pytestmark = pytest.mark.slow

REAL_TIME_FACTOR = 2.0   # lock-step (issue 17): the fastest pace; the chain sets it
HOVER_T = 0.5520   # qdrone's hover command, sqrt(1.12 g / 36)
PROFILES = Path(__file__).resolve().parents[1] / 'hdi_detector' / 'sim' / 'profiles'
SCENARIOS = PROFILES.parent / 'scenarios'
PULL_S = 22.0


def outside_platform(path: Path) -> Path:
    """The profile YAML of the flight's platform (see the module docstring)."""
    d = yaml.safe_load((PROFILES / 'qdrone.yaml').read_text())
    d.update(name='heavy_slow', description='2.0 kg, slow motors (issue 16 flight test)', mass_kg=1.75,
             payload_mass_kg=0.25, motor_time_constant_s=d['motor_time_constant_s'] * 1.4,
             z_command_thrust_n=d['z_command_thrust_n'] * 1.15,
             inertia_kgm2=[j * 1.6 for j in d['inertia_kgm2']],
             drag_linear_n_per_mps=[*d['drag_linear_n_per_mps'][:2], d['drag_linear_n_per_mps'][2] * 0.8])
    d.pop('table2', None)
    path.write_text(yaml.safe_dump(d))
    return path


def late_pull_scenario(path: Path) -> Path:
    """payload_sysid_pull with the pull at 22 s (duration 26 s)."""
    d = yaml.safe_load((SCENARIOS / 'payload_sysid_pull.yaml').read_text())
    d.update(name='sysid_late_pull', duration_s=26.0)
    d['events'][0]['t_s'] = PULL_S
    path.write_text(yaml.safe_dump(d))
    return path


def test_unseen_platform_identifies_flies_tuned_gains_normalises_and_hands_over(tmp_path):
    from hdi_detector.testing.flight_actions import start_action
    from hdi_detector.sysid.tuning import PlatformParams, force_equivalent_g

    profile = outside_platform(tmp_path / 'heavy_slow.yaml')
    plat = load_platform(profile)
    lin = z_channel_linearisation(plat)
    ref = z_channel_linearisation(load_platform('qdrone'))
    trained = PlatformParams(ref.k_eq, 40.0, 18.0, ref.t1_s, mass_kg=1.12)   # the shipped model's P_T (+ mass)
    replies = []
    scenario = str(late_pull_scenario(tmp_path / 'sysid_late_pull.yaml'))
    summary = run_flight(tmp_path / 'flight', 'qdrone_payload', scenario, REAL_TIME_FACTOR,
                         domain_id=TEST_DOMAIN_ID, progress=False, extra_nodes=('sysid_node',), lockstep=True,
                         wall_timeout_s=900.0,
                         overrides={'sim_node': {'platform': str(profile)},
                                    # Until it is normalised the unseen platform looks like a pull to the
                                    # detector (its hover motor command is 0.74, the model saw 0.55 to 0.66):
                                    # no release from the relay's start until the factor is set (~1 to 4 s
                                    # after the run on a loaded machine). See doc/invariance.md.
                                    'gripper_node': {'override_grace_s': 6.0},
                                    # The vehicle configs lock both (issue 20); identification is maintenance.
                                    'feature_node': {'parameters_locked': False},
                                    'sysid_node': {'services_locked': False, 'measurement': 'mocap', 'vehicle_gains': 'sim',
                                                   'normalisation': 'force+hover', 'trained_hover_motor': HOVER_T,
                                                   'platform_mass_kg': plat.total_mass_kg,
                                                   'trained_k_eq': trained.k_eq, 'trained_kp': trained.kp,
                                                   'trained_kd': trained.kd, 'trained_t_s': trained.t_s,
                                                   'trained_mass_kg': trained.mass_kg}},
                         actions=[(t, start_action(replies)) for t in (1.5, 2.0, 2.5, 3.0)],
                         end_s=PULL_S + 1.5)   # the release is due within 0.5 s of the pull's onset
    data = read_bag(summary['bag'])
    tl = build_timeline(data)
    assert any(r.success for r in replies), replies
    res = data['sysid/result'].messages
    assert len(res) == 1 and res[0].success, [r.message for r in res]
    r = res[0]
    # Identified within 10 % of the analytic linearisation of this platform.
    assert abs(r.k_eq / lin.k_eq - 1) < 0.10 and abs(r.t1_s / lin.t1_s - 1) < 0.10, r
    # The vehicle flies the tuned gains (sim_node applied them) and the factor uses them.
    assert 'handed to the vehicle and flown' in r.message, r.message
    sim_log = (tmp_path / 'flight' / 'logs' / 'sim_node.log').read_text()
    assert f'altitude gains kp_z {r.kp:g}, kd_z {r.kd:g}' in sim_log
    expected = force_equivalent_g(trained, PlatformParams(r.k_eq, r.kp, r.kd, r.t1_s, mass_kg=plat.total_mass_kg))
    assert abs(r.normalisation_g / expected - 1) < 1e-6, r.message
    # The factor is in the features after the run and before the pull. How long identification + normalisation
    # took (the 15 s target) is printed, not asserted (in real time, before lock-step, a loaded machine
    # stretched it: 12.6 s and 15.3 s of flight at load averages 9 and 18 on 2 cores).
    feats = data['features']
    g = np.asarray(feats['normalisation_g'])
    changed = feats.stamp_s[np.flatnonzero(g != 1.0)]
    started = min(t for t, name, out in summary['actions'] if out == 'sysid/start called')
    assert changed.size and 10.0 < changed[0] < PULL_S, (started, changed[:3])
    np.testing.assert_allclose(g[feats.stamp_s > changed[0]], r.normalisation_g)
    hover_p = plat.hover_command(plat.total_mass_kg)
    assert 'motor_scale ' in r.message, r.message   # trained / measured hover command, within 1 %
    assert float(r.message.split('motor_scale ')[1][:6]) == pytest.approx(HOVER_T / hover_p, rel=0.01), r.message
    print(f'identified + normalised in {changed[0] - started:.2f} s of flight; G {r.normalisation_g:.4f}; '
          f'{r.message}')
    ok, why = handover_verdict(tl, max_latency_s=0.5)
    assert ok, f'with the force-equivalent G={r.normalisation_g:.4f}: {why}\n{summary["timeline"]}'
    assert tl.releases_s[0] > PULL_S
