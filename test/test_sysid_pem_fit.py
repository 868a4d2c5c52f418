"""Prediction-error fit of eq 11 with a coloured input-disturbance model (sysid.pem_fit): why the output-error fit
is biased on a closed-loop MRFT record with input disturbances, and that this one is not."""
from __future__ import annotations

import numpy as np
import pytest

from hdi_detector.sysid import MrftConfig, PlantParams
from hdi_detector.sysid.mrft import MrftRelayBank
from hdi_detector.sysid.pem_fit import (_Problem, fit_prediction_error, held_input_response,
                                        prediction_error_cost, whitening_filter)
from hdi_detector.sysid.plant_model import LinearPlantBank
from hdi_detector.sysid.time_fit import _basis, fit_time_domain

PAYLOAD = PlantParams(0.2337, 0.5794, 0.0177, 0.0536)   # qdrone_payload's z channel (Table 2 with payload)


def relay_with_input_disturbance(p: PlantParams, d_std: float, d_tau_s: float, seed: int, duration_s: float = 10.0,
                                 h: float = 7.0, noise_m: float = 2e-5, dt_s: float = 0.004):
    """MRFT (beta -0.5) on eq 11 with a first-order coloured input disturbance of std ``d_std`` [command units]
    and time constant ``d_tau_s`` (the calibrated simulator's thrust fluctuation / climb-rate-estimate noise), white
    measurement noise ``noise_m``; returns (t, e, u)."""
    rng = np.random.default_rng(seed)
    plant = LinearPlantBank(p.k_eq, p.t1_s, p.t_prop_s, p.tau_s, dt_s)
    relay = MrftRelayBank(1, MrftConfig(h=h, beta=-0.5, noise_band=0.0015))
    a = np.exp(-dt_s / d_tau_s)
    d, y, rows = rng.normal(0.0, d_std), np.zeros(1), []
    for k in range(int(round(duration_s / dt_s))):
        t = k * dt_s
        e = -y + rng.normal(0.0, noise_m, 1)
        u = relay.update(t, e)
        rows.append((t, e[0], u[0]))
        d = a * d + np.sqrt(1.0 - a * a) * d_std * rng.normal()
        y = plant.step(u + d).copy()
    return tuple(np.array(c) for c in zip(*rows))


def test_whitening_filter_is_monic_and_the_identity_without_process_noise():
    ir = whitening_filter(0.5, 0.1, 1e6, 0.008, 400)
    assert ir[0] == 1.0 and np.any(np.abs(ir[1:]) > 0.1)
    ident = whitening_filter(0.5, 0.1, 1e-12, 0.008, 400)
    assert np.max(np.abs(ident[1:])) < 1e-6


def test_held_input_response_equals_the_step_sum():
    t, e, u = relay_with_input_disturbance(PAYLOAD, 0.0, 0.1, 0, duration_s=3.0)
    prob = _Problem(t, e, u, 125.0)
    for t1, tp, tau in ((0.58, 0.018, 0.05), (0.08, 0.004, 0.12), (1.5, 0.06, 0.0)):
        exact = _basis(prob.tg, prob.steps_t, prob.steps_du, prob.t0, t1, tp, tau)[:, [2, 4]]
        fast = held_input_response(prob.tg, prob.steps_t, prob.steps_du, t1, tp, tau)
        assert np.max(np.abs(fast - exact)) < 1e-12 * np.max(np.abs(exact))


@pytest.mark.parametrize('seed', [1, 2])
def test_closed_loop_input_disturbance_biases_the_output_error_fit_not_the_prediction_error_fit(seed):
    # The relay cancels the disturbance's slow part with its duty cycle: slow input, no slow output. The output-error
    # fit reads that as a low DC gain (K_eq and T1 both far low, K_eq / T1 kept); the noise model explains it.
    t, e, u = relay_with_input_disturbance(PAYLOAD, 0.25, 0.1, seed)
    start = PlantParams(1.0, 0.3, 0.02, 0.03)
    oe, _rms, _b = fit_time_domain(t, e, u, start)
    assert oe.k_eq < 0.7 * PAYLOAD.k_eq and oe.t1_s < 0.7 * PAYLOAD.t1_s, oe
    fit, dist = fit_prediction_error(t, e, u, start)
    err = fit.relative_errors(PAYLOAD)
    assert err['k_eq'] < 0.06 and err['t1_s'] < 0.06, (err, fit)
    assert err['tau_s'] < 0.06, (err, fit)
    assert 0.05 < dist.tau_d_s < 0.2, dist   # the disturbance's own time constant and size, roughly
    assert dist.input_std == pytest.approx(0.25, rel=0.3), dist
    assert dist.measurement_std == pytest.approx(2e-5, rel=0.3), dist
    assert prediction_error_cost(t, e, u, fit) < prediction_error_cost(t, e, u, oe)


def test_without_input_disturbance_it_is_the_output_error_fit():
    t, e, u = relay_with_input_disturbance(PAYLOAD, 0.0, 0.1, 3, noise_m=3e-4)
    start = PlantParams(1.0, 0.3, 0.02, 0.03)
    oe, _rms, _b = fit_time_domain(t, e, u, start)
    fit, _dist = fit_prediction_error(t, e, u, start)
    for k, v in fit.relative_errors(PAYLOAD).items():
        assert v < 0.05, (k, fit)
        assert abs(getattr(fit, k) / getattr(oe, k) - 1) < 0.03, (k, fit, oe)
    with pytest.raises(ValueError):
        fit_prediction_error(t[:5], e[:5], u[:5], start)


def test_calibrated_simulator_identified_within_10_percent_where_output_error_is_not():
    # The node's run in process (relay on the vehicle, the node's defaults h 7 / 9.8, beta -0.5 / -0.8, 10 s) on
    # qdrone_payload with its calibrated thrust fluctuation, climb-rate-estimate noise and battery sag.
    import torch

    from hdi_detector.sim import load_platform, z_channel_linearisation
    from hdi_detector.sysid.dnn_mrft import DnnMrftModel
    from hdi_detector.sysid.identify import identify
    from hdi_detector.sim.mrft_flight import run_session_on_sim
    torch.set_num_threads(1)
    plat = load_platform('qdrone_payload')
    z = z_channel_linearisation(plat)
    recs = run_session_on_sim(plat, MrftConfig(h=7.0, beta=-0.5, noise_band=0.0015),
                              MrftConfig(h=9.8, beta=-0.8, noise_band=0.0015), 10.0, np.random.default_rng(1))
    model = DnnMrftModel.load()
    r = identify(recs, model)
    assert r.success and 'prediction-error' in r.message, r.message
    assert abs(r.params.k_eq / z.k_eq - 1) < 0.10 and abs(r.params.t1_s / z.t1_s - 1) < 0.10, r.params
    # The profile's input disturbances in z command units: climb-rate noise 0.06 m/s x 1.84 / 0.617 = 0.18 (60 ms),
    # thrust fluctuation 1 % / 2 of 15.5 N / 0.617 = 0.13 (150 ms); one first-order model reads 0.33 at 42 ms here.
    assert 0.2 < r.disturbance.input_std < 0.5, r.disturbance
    oe = identify(recs, model, disturbance_model=False)
    assert oe.params.k_eq < 0.6 * z.k_eq and oe.params.t1_s < 0.6 * z.t1_s, oe.params
