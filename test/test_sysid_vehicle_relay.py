"""The relay on the vehicle (ControllerOverride MODE_MRFT) and the identification from the vehicle's reports.

Why it exists: a relay closed through a transport delay has that delay in its loop. These tests close
eq 11 plants at 250 Hz with a transport delay between the measurement and the applied command, and
show (1) the vehicle-side relay identifies the plant whatever the transport, (2) with the relay on the
node, building the input record from the vehicle's reports (applied stamps) takes the transport out of
the identified tau, while the node's own commands leave it in.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np
import pytest

from hdi_detector.sysid import MrftConfig, PlantParams
from hdi_detector.sysid.plant_model import LinearPlantBank
from hdi_detector.sysid.session import Phase, SessionLimits, SysidSession
from hdi_detector.sim.vehicle_relay import VehicleRelay

PAYLOAD = PlantParams(0.2337, 0.5794, 0.0177, 0.0526)
DT = 0.004
CFG = MrftConfig(h=5.0, beta=-0.5, noise_band=0.0015)


def test_vehicle_relay_request_life_cycle():
    v = VehicleRelay(request_timeout_s=0.5)
    assert not v.running and v.step(0.0, 0.01).command is None
    assert v.request(0.0, True, CFG, 0.2) == 'started'
    assert v.request(0.1, True, CFG, 0.2) == 'refreshed'
    first = v.step(0.1, -0.01)          # the first switch of a run: error below zero -> -h
    assert first.command == pytest.approx(-5.0)
    assert v.step(0.104, -0.011).command is None     # no change, nothing to apply
    assert v.step(0.108, math.nan).command is None   # a bad sample keeps the last command
    assert v.request(0.2, True, MrftConfig(h=4.0, beta=-0.5), 0.2) == 'started'   # other settings: restart
    assert v.runs_started == 2
    assert v.request(0.3, False) == 'stopped' and not v.running
    assert v.request(0.3, False) == ''
    with pytest.raises(ValueError):
        v.request(0.4, True, None)
    with pytest.raises(ValueError):
        v.request(0.4, True, CFG, -1.0)
    with pytest.raises(ValueError):
        VehicleRelay(0.0)


def test_vehicle_relay_ends_on_request_timeout_and_on_error_limit():
    v = VehicleRelay(request_timeout_s=0.5)
    v.request(0.0, True, CFG, 0.1)
    assert not v.step(0.49, None).ended
    out = v.step(0.51, None)
    assert out.ended and 'no MRFT request' in out.reason and not v.running
    v.request(1.0, True, CFG, 0.1)
    out = v.step(1.004, 0.15)
    assert out.ended and 'beyond' in out.reason and not v.running


def _close_loop(session: SysidSession, p: PlantParams, transport_s: float, on_vehicle: bool, seed: int,
                report: bool = True, n_steps: int = 2600):
    """250 Hz loop; measurements reach the node and commands reach the vehicle ``transport_s`` late each way."""
    rng = np.random.default_rng(seed)
    plant = LinearPlantBank(p.k_eq, p.t1_s, p.t_prop_s, p.tau_s, DT)
    lag = int(round(transport_s / DT))
    to_node: deque = deque()
    to_vehicle: deque = deque()
    vrelay = VehicleRelay()
    session.start(0.0)
    u = 0.0
    for k in range(1, n_steps + 1):
        t = k * DT
        y = float(plant.step(u)[0])
        e = -y + rng.normal(0.0, 3e-4)
        to_node.append((t + lag * DT, t, e))
        # The vehicle: requests and commands that have arrived, then its own relay on the fresh sample.
        while to_vehicle and to_vehicle[0][0] <= t + 1e-9:
            _, kind, value = to_vehicle.popleft()
            if kind == 'request':
                vrelay.request(t, value, CFG if value else None, 0.25)
            else:
                u = value
                if report:
                    session.applied(t, True, u)
        if vrelay.running:
            out = vrelay.step(t, e)
            if out.command is not None:
                u = out.command
                if report:
                    session.applied(t, True, u)
        # The node: measurements that have arrived.
        while to_node and to_node[0][0] <= t + 1e-9:
            _, stamp, em = to_node.popleft()
            out = session.update(stamp, em, received_s=t)
            if out.ended:
                to_vehicle.append((t + lag * DT, 'request', False))
                return out
            if on_vehicle:
                if k == 1 + lag or k % 10 == 0:
                    to_vehicle.append((t + lag * DT, 'request', True))
            else:
                to_vehicle.append((t + lag * DT, 'command', out.command))
    return None


def test_relay_on_the_vehicle_identifies_whatever_the_transport():
    for transport_s in (0.0, 0.1):
        s = SysidSession(CFG, SessionLimits(max_duration_s=10.0), relay_on_vehicle=True)
        out = _close_loop(s, PAYLOAD, transport_s, on_vehicle=True, seed=3)
        assert out is not None and out.ended and not out.abort_reason
        assert s.phase is Phase.DONE and s.vehicle_reports > 20
        res = s.finish()
        assert res.success, res.message
        err = res.params.relative_errors(PAYLOAD)
        assert err['k_eq'] < 0.05 and err['t1_s'] < 0.05 and err['tau_s'] < 0.1, (transport_s, res.params)


def test_vehicle_relay_without_reports_is_not_identified():
    s = SysidSession(CFG, SessionLimits(max_duration_s=4.0), relay_on_vehicle=True)
    _close_loop(s, PAYLOAD, 0.0, on_vehicle=True, seed=4, report=False)
    res = s.finish()
    assert not res.success and 'did not report' in res.message


def test_node_relay_reports_take_the_transport_out_of_tau():
    transport_s = 0.012   # each way: 24 ms more dead time in the loop
    taus = {}
    for report in (True, False):
        s = SysidSession(CFG, SessionLimits(max_duration_s=10.0), relay_on_vehicle=False)
        out = _close_loop(s, PAYLOAD, transport_s, on_vehicle=False, seed=5, report=report)
        assert out is not None and not out.abort_reason
        res = s.finish()
        assert res.success, res.message
        taus[report] = res.params.tau_s
        if report:
            delays = s.loop_delay_s()
            assert delays.size > 10 and np.median(delays) == pytest.approx(2 * transport_s, abs=DT)
    assert taus[True] == pytest.approx(PAYLOAD.tau_s, rel=0.1)
    assert taus[False] == pytest.approx(PAYLOAD.tau_s + 2 * transport_s, rel=0.1)


def test_record_puts_each_switch_at_its_applied_stamp():
    s = SysidSession(CFG, SessionLimits(), relay_on_vehicle=True)
    s.start(0.0)
    s.applied(0.002, True, 5.0)
    for k in range(1, 6):
        s.update(k * 0.004, 0.001 * k)
    s.applied(0.010, True, -5.0)
    assert s.applied(0.009, True, 1.0) is None and s.rejected_samples == 1   # out of order: counted
    r = s.record()
    np.testing.assert_allclose(r.t_s, [0.004, 0.008, 0.010, 0.012, 0.016, 0.020])
    np.testing.assert_allclose(r.u, [5, 5, -5, -5, -5, -5])
    assert r.e[2] == pytest.approx(0.0025)            # interpolated at the switch
    out = s.applied(0.03, False, 0.0)                 # the vehicle ended its relay: the run aborts
    assert out is not None and out.ended and 'vehicle ended' in out.abort_reason
