"""Time-domain output-error fit of eq 11 (sysid.time_fit) and the two-experiment run it serves."""
from __future__ import annotations

import numpy as np
import pytest

from hdi_detector.sysid import MrftConfig, MrftRecord, PlantParams, identify, simulate_mrft
from hdi_detector.sysid.identify import predicted_oscillation
from hdi_detector.sysid.oscillation import measure_oscillation
from hdi_detector.sysid.session import SessionLimits, SysidSession
from hdi_detector.sysid.time_fit import fit_time_domain, time_domain_cost

SLOW = PlantParams(0.075, 1.08, 0.0086, 0.0613)   # slow, with the smallest T_prop / tau of the benchmark
SLOW4 = PlantParams(0.132, 1.095, 0.0238, 0.0211)  # slow: one steady MRFT leaves K_eq and T1 loose


def test_exact_response_recovers_the_plant_and_the_input_bias():
    cfg = MrftConfig(h=20.0, beta=-0.5)
    t, e, u = simulate_mrft(SLOW.k_eq, SLOW.t1_s, SLOW.t_prop_s, SLOW.tau_s, cfg, 6.0, input_bias=0.8)
    fit, rms, bias = fit_time_domain(t, e[0], u[0], PlantParams(1.0, 0.4, 0.03, 0.03))
    err = fit.relative_errors(SLOW)
    assert max(err.values()) < 0.01, fit
    assert bias == pytest.approx(0.8, rel=0.02)
    assert rms < 1e-5
    assert time_domain_cost(t, e[0], u[0], SLOW) < time_domain_cost(t, e[0], u[0], PlantParams(1.0, 0.5, 0.02, 0.05))
    with pytest.raises(ValueError):
        fit_time_domain(t[:5], e[0, :5], u[0, :5], SLOW)


def test_predicted_oscillation_matches_the_measured_one():
    cfg = MrftConfig(h=20.0, beta=-0.5)
    t, e, u = simulate_mrft(SLOW.k_eq, SLOW.t1_s, SLOW.t_prop_s, SLOW.tau_s, cfg, 10.0)
    osc = measure_oscillation(t, e[0], u[0])
    a0, w0 = predicted_oscillation(SLOW, cfg.h, cfg.beta)
    assert w0 == pytest.approx(osc.omega0_rad_s, rel=0.01)
    assert a0 == pytest.approx(osc.a0, rel=0.02)


def test_two_contiguous_experiments_identify_a_slow_plant_with_noise():
    """At 250 Hz with 1 mm noise: one steady beta -0.5 MRFT put K_eq and T1 16 % off on this plant (the
    benchmark's 'drawn 4'); the two experiments fitted in the time domain get every parameter within 10 %."""
    rng = np.random.default_rng(7)
    from hdi_detector.sysid.mrft import MrftRelayBank
    from hdi_detector.sysid.plant_model import LinearPlantBank

    p = SLOW4
    plant = LinearPlantBank(p.k_eq, p.t1_s, p.t_prop_s, p.tau_s, 0.004)
    recs, y, k = [], np.zeros(1), 0
    for cfg in (MrftConfig(h=30.7, beta=-0.5, noise_band=0.004), MrftConfig(h=61.4, beta=-0.8, noise_band=0.004)):
        relay, rows = MrftRelayBank(1, cfg), []
        for _ in range(1250):
            t = k * 0.004
            e = -y + rng.normal(0.0, 1e-3, 1)
            u = relay.update(t, e)
            rows.append((t, e[0], u[0]))
            y = plant.step(u).copy()
            k += 1
        a = np.array(rows)
        recs.append(MrftRecord(a[:, 0], a[:, 1], a[:, 2], cfg.h, cfg.beta))
    res = identify(recs)
    assert res.success, res.message
    assert 'time-domain' in res.message
    err = res.params.relative_errors(p)
    assert max(err.values()) < 0.10, (err, res.params)
    assert res.pd is not None and res.pd.kp > 0


def test_session_splits_the_run_at_the_vehicles_first_report_of_the_second_relay():
    first, second = MrftConfig(h=5.0, beta=-0.5), MrftConfig(h=10.0, beta=-0.8)
    s = SysidSession(first, SessionLimits(max_duration_s=1.0), relay_on_vehicle=True, second_config=second)
    s.start(0.0)
    s.applied(0.001, True, 5.0, -0.5)
    for k in range(1, 250):
        t = k * 0.004
        out = s.update(t, 0.01 * np.sin(20 * t))
        if t >= 0.5:
            assert out.command == 10.0 and s.current_config == second
        if k == 130:   # 0.52 s: an old-relay report after the change, then the restarted relay's first one
            s.applied(t + 0.001, True, -5.0, -0.5)
        if k == 135:
            s.applied(t + 0.001, True, 10.0, -0.8)
        if out.ended:
            break
    r1, r2 = s.records()
    assert (r1.beta, r1.h, r2.beta, r2.h) == (-0.5, 5.0, -0.8, 10.0)
    assert r2.t_s[0] == pytest.approx(0.541) and r1.t_s[-1] < r2.t_s[0]
    assert r2.u[0] == 10.0 and r1.u[-1] == -5.0
