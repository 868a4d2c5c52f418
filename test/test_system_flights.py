"""Closed-loop simulated flights through the real node graph: separate processes, real DDS on
loopback, sim time (issue 10), in lock-step (issue 17).

sim_node runs lock-step with the onboard nodes (hdi_detector.nodes.lockstep): sim time advances one
feature step at a time, once the estimator, feature, detector and gripper nodes have consumed the last,
so the outcome does not depend on how loaded this machine is (a busy machine flies slower, not
differently): no assertion here has a wall-clock margin. Actions (stop a node, restart one, call a
service) run with sim time held at their instant. REAL_TIME_FACTOR is only the fastest pace. The
servo link to the simulated AX-12A stays in wall time (it is hardware in the loop), so how much sim time
a servo transaction takes does depend on the pace; nothing here asserts on it. The demo
(`bash .ci/hdi demo`) flies the same graph in real time and reports its latencies.
"""
from __future__ import annotations

import numpy as np
import pytest

from conftest import TEST_DOMAIN_ID
from flight_pool import FlightPool
from hdi_detector.rosio.bag import read_bag
from hdi_detector.interactions import Interaction
from hdi_detector.system.demo import run_flight
from hdi_detector.system.timeline import build_timeline, handover_verdict

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]   # a flight waits for its turn in the pool

GRIPPER_FAULT = 5


REAL_TIME_FACTOR = 2.0   # the fastest lock-step pace
FEATURE_STEP_S = 0.01
# demo_handover's pull is 8.5 to 10.0 s: a flight asserting on the handover ends 0.5 s after it (the scenario's last
# 3 s hold nothing to assert on; after the release only a reload could open the gripper again).
HANDOVER_END_S = 10.5
MAX_STATE_AGE_S = 0.05   # feature_node's default


def fly(tmp_path, scenario, platform='qdrone_payload', domain_id=TEST_DOMAIN_ID, **kwargs):
    summary = run_flight(tmp_path / scenario, platform, scenario, REAL_TIME_FACTOR, domain_id=domain_id,
                         progress=False, lockstep=True, wall_timeout_s=900.0, **kwargs)
    data = read_bag(summary['bag'])
    # The recorder lost nothing it was sent (messages sent before it matched a writer are not "sent to it").
    lost = {t: r for t, r in summary['messages']['per_topic'].items() if r['lost']}
    assert summary['messages']['recorder_reported'] and not lost, lost
    return summary, data, build_timeline(data)


def node_summary(tmp_path, scenario, node, key):
    """The dict after ``key`` in the node's summary line (e.g. the estimator's ``events: {...}``)."""
    import ast
    line = [ln for ln in (tmp_path / scenario / 'logs' / f'{node}.log').read_text().splitlines() if key in ln][-1]
    text = line[line.index(key) + len(key):]
    return ast.literal_eval(text[:text.index('}') + 1])


def unplug_servo(group, node):
    return group.stop('ax12_sim')


def stop_detector(group, node):
    return group.stop('detector_node')


def start_detector(group, node):
    return group.restart('detector_node').pid


# The module's flights, flown two at a time (test/flight_pool.py) in this order, one per test below (the payload
# identification flight serves two): name -> (scenario, run_flight keyword arguments).
FLIGHTS = {
    'handover': ('demo_handover', {'end_s': HANDOVER_END_S}),
    'disturbances': ('disturbances', {'end_s': 13.0}),   # the last touch (a twist) ends at 12 s; the scenario 14 s
    'servo_unplugged': ('demo_handover', {'actions': [(6.0, unplug_servo)]}),
    'detector_restart': ('demo_handover', {'actions': [(1.0, stop_detector), (2.0, start_detector)],
                                           'end_s': HANDOVER_END_S}),
    'outages': ('demo_handover', {'overrides': {'sim_node': {'imu_outage_s': [5.5, 6.5],
                                                             'mocap_outage_s': [6.8, 7.8]}},
                                  'end_s': HANDOVER_END_S}),
}


@pytest.fixture(scope='module')
def flights(tmp_path_factory):
    """``flights(name) -> (flight folder, summary, data, timeline)``, each flight on a domain of its own."""
    pool = FlightPool()

    def add(name, scenario, kwargs):
        out = tmp_path_factory.mktemp(name)
        pool.add(name, lambda domain: (out, *fly(out, scenario, domain_id=domain, **kwargs)))
    add('payload_sysid', *payload_sysid_args())
    for name, (scenario, kwargs) in FLIGHTS.items():
        add(name, scenario, kwargs)
    yield pool.result
    pool.close()


def test_handover_flight_releases_once_within_500_ms(flights):
    _, summary, data, tl = flights('handover')
    ok, why = handover_verdict(tl, max_latency_s=0.5)
    assert ok, f'{why}\n{summary["timeline"]}'
    assert len(tl.releases_s) == 1
    # The twist before the pull released nothing.
    twist = next(s for s in tl.true_events if s.interaction == Interaction.TWIST)
    assert tl.releases_s[0] > twist.end_s


def test_wind_twist_push_tap_never_release(flights):
    _, summary, data, tl = flights('disturbances')
    assert tl.releases_s == [], summary['timeline']
    assert not [c for _, c in tl.confirmed if c == Interaction.PULL], summary['timeline']
    states = np.asarray(data['gripper/state']['state'])
    carrying = np.flatnonzero(states == 0)
    assert len(carrying), 'the gripper closed on the payload'
    assert set(states[carrying[0]:].tolist()) == {0}, 'once carrying, the gripper stays CARRYING throughout'


def test_servo_port_disappears_is_a_fault_and_never_releases(flights):
    _, summary, data, tl = flights('servo_unplugged')
    assert tl.releases_s == [], summary['timeline']
    gs = data['gripper/state']
    states = np.asarray(gs['state'])
    assert GRIPPER_FAULT in states.tolist(), 'the lost servo is reported as FAULT'
    faults = [f for f, s in zip(gs['fault'], states) if s == GRIPPER_FAULT]
    assert faults and all(f for f in faults), 'FAULT carries a readable reason'
    # The pull after the unplug was still detected: the fault is the gripper's, not the detector's.
    assert [c for t, c in tl.confirmed if c == Interaction.PULL and t > 8.5], summary['timeline']


@pytest.mark.xfail(strict=False, reason=(
    'intermittent, open (issue 17): on the merged main of 18 Dec it failed 2 of 12 runs when run alone '
    '(1 of them under /tmp/stress.sh 2) and passed in the full suite; the failure output was not kept. '
    'Before the merge relpath saw the restarted detector register with sim_node 1.3 to 2.8 s after it was '
    'built, after the harness had resumed sim time (first detection 2.05 to 3.03 s, not 2.01 s); the '
    'suite helper saw the batch after the stop treated as done before the detector was forgotten'))
def test_detector_restart_mid_flight_recovers(flights):
    _, summary, data, tl = flights('detector_restart')
    det = data['detection']
    # Sim time holds at 1.0 s while the detector is stopped and at 2.0 s until the restarted one is connected:
    # the detections end with the step at 1.00 s and start again with the first step after 2.00 s.
    (t_stop, _, _), (t_start, _, _) = summary['actions']
    assert t_stop == pytest.approx(1.001) and t_start == pytest.approx(2.001)
    gaps = np.diff(det.stamp_s)
    i = int(np.argmax(gaps))
    silent_from_s, silent_to_s = det.stamp_s[i], det.stamp_s[i + 1]
    assert silent_from_s == pytest.approx(1.0), f'detections until {silent_from_s:.3f} s, stop at {t_stop:.3f} s'
    assert silent_to_s == pytest.approx(2.0 + FEATURE_STEP_S), f'first detection after restart: {silent_to_s:.3f} s'
    # Apart from the outage the stream is continuous: one detection per feature step.
    other = np.flatnonzero(gaps > 1.5 * FEATURE_STEP_S)
    assert other.tolist() == [i], f'other gaps in the detections at {det.stamp_s[other].tolist()} s'
    ok, why = handover_verdict(tl, max_latency_s=0.5)
    assert ok, f'{why}\n{summary["timeline"]}'


def test_imu_stops_and_mocap_drops_out_then_recovers(flights):
    out, summary, data, tl = flights('outages')
    det = data['detection']
    # The feature node closes steps with the last state until it is max_state_age_s old, then none until the IMU
    # is back at 6.5 s.
    during = det.stamp_s[(det.stamp_s >= 5.5) & (det.stamp_s < 6.5)]
    assert during.size and np.all(during <= 5.5 + MAX_STATE_AGE_S + 1e-9), f'detections without an IMU: {during}'
    assert np.any((det.stamp_s > 6.5) & (det.stamp_s < 6.8)), 'detections again once the IMU is back'
    assert not [t for t in tl.releases_s if t < 8.5], 'no release before the pull'
    ok, why = handover_verdict(tl, max_latency_s=0.5)
    assert ok, f'after both outages the pull still hands over: {why}\n{summary["timeline"]}'
    # The estimator handled both faults, as its summary's event counters say: the 1 s IMU gap, and the mocap
    # timeout 0.1 s into the mocap outage (its start-up line names 'mocap' too, so the counters, not the text).
    events = node_summary(out, 'demo_handover', 'estimator_node', 'events: ')
    assert events['imu_gap'] == 1 and events['mocap_timeout'] >= 1, events


# G of eq 23 for qdrone_payload against the trained qdrone (default model's platform_params) with the gains the
# payload profile flies (K_P 40, K_d 18): Table 2 gives 0.7913.
TABLE2_PAYLOAD_G = 0.7913
PAYLOAD_LINEAR = {'k_eq': 0.2337, 't1_s': 0.5794}   # the profile's z channel linearised at hover (= Table 2)


def payload_sysid_args():
    """qdrone_payload carrying the cup: sysid_node runs MRFT in the flight (the relay on the vehicle), sets G on
    feature_node through its parameter service; a 4 N pull follows at 17 s. One flight for the two tests below
    (the identification, and the hand-over on the pull). ``(scenario, run_flight keyword arguments)``; the
    sysid/start replies are in ``PAYLOAD_REPLIES``."""
    from hdi_detector.testing.flight_actions import start_action

    return 'payload_sysid_pull', {
        'extra_nodes': ('sysid_node',),
        'overrides': {'sysid_node': {'measurement': 'mocap', 'platform_kp': 40.0, 'platform_kd': 18.0,
                                     'services_locked': False},
                      # the vehicle config locks G; an identification flight unlocks it
                      'feature_node': {'parameters_locked': False}},
        'actions': [(t, start_action(PAYLOAD_REPLIES)) for t in (1.5, 2.0, 2.5, 3.0)],
        'end_s': 19.0}   # the pull is 17 to 18.5 s (the scenario runs 21 s)


PAYLOAD_REPLIES: list = []


@pytest.fixture(scope='module')
def payload_sysid_flight(flights):
    """``(flight folder, sysid/start replies, summary, data, timeline)`` of the payload identification flight."""
    out, summary, data, tl = flights('payload_sysid')
    return out, PAYLOAD_REPLIES, summary, data, tl


def test_payload_identified_in_flight_sets_g(payload_sysid_flight):
    """The identification (K_eq, T1 within 10 % of the profile's linearisation, G within 5 % of Table 2's) and G
    reaching the feature node after the run and before the pull; the relay's oscillation looks like pulls to the
    detector, and gripper_node refuses every release while control/override is active (and override_grace_s
    after)."""
    from hdi_detector_msgs.msg import ControllerOverride

    tmp_path, replies, summary, data, tl = payload_sysid_flight
    assert any(r.success for r in replies), replies
    ov = data['control/override']
    assert len(ov) > 100, 'the relay was requested throughout the run'
    assert set(np.asarray(ov['mode']).tolist()) == {ControllerOverride.MODE_MRFT}
    res = data['sysid/result'].messages
    assert len(res) == 1 and res[0].success, [r.message for r in res]
    r = res[0]
    for name, truth in PAYLOAD_LINEAR.items():
        assert abs(getattr(r, name) / truth - 1) < 0.10, (name, r)
    assert abs(r.normalisation_g / TABLE2_PAYLOAD_G - 1) < 0.05, r
    # G reached the feature node through its parameter service, after the run and before the pull.
    feats = data['features']
    g = np.asarray(feats['normalisation_g'])
    assert g[0] == 1.0
    changed = feats.stamp_s[np.flatnonzero(g != 1.0)]
    assert changed.size and 10.0 < changed[0] < 17.0, changed[:3]
    np.testing.assert_allclose(g[feats.stamp_s > changed[0]], r.normalisation_g)
    assert not [t for t in tl.releases_s if t < 17.0], 'no release during the relay or before the pull'
    log = (tmp_path / 'payload_sysid_pull' / 'logs' / 'gripper_node.log').read_text()
    assert 'refused (controller_override)' in log or not [t for t, c in tl.confirmed if c == Interaction.PULL
                                                          and t < 17.0]


@pytest.mark.xfail(strict=False, reason="the shipped default-sim-v3 network (trained on the old simulator) "
                   "confirms this pull 660 ms after its onset with eq 23's G (identified 0.78; "
                   "replay_eval on the flight's bag: 660 ms with Table 2's 0.7913 too, 450 ms with G = 1): the "
                   "detector's, not identification's (test above), open until the retrained model ships")
def test_payload_pull_after_identification_hands_over(payload_sysid_flight):
    """The real pull after the run is detected with the identified G and hands the cup over within 500 ms."""
    _tmp_path, _replies, summary, data, tl = payload_sysid_flight
    g = data['sysid/result'].messages[0].normalisation_g
    ok, why = handover_verdict(tl, max_latency_s=0.5)
    assert ok, f'with identified G={g:.4f}: {why}\n{summary["timeline"]}'
    assert tl.releases_s[0] > 17.0
