"""identify(): MRFT record(s) -> eq 11 parameters, PD tuning and the harmonic-balance figures.

Steps, per experiment (one MRFT run at one beta): measure the steady oscillation (convergence test
in ``oscillation``), describing-function harmonic balance, PD tuning. Then across experiments:
DNN-MRFT classification of the cycle shape (first experiment whose beta matches the model's) ->
top-k grid candidates -> K_eq from the measured fundamental -> least-squares refinement of all four
parameters on every measured harmonic of every experiment, started from each candidate; the fit
with the smallest residual wins. With no model, the refinement starts from the space's centre.
Last (``time_domain``, the default), the fit of eq 11 on the whole record in the time domain, started
from the best of the harmonic fit, the DNN cells and a few fixed points; it uses the transient and the
non-steady parts too, so the run need not be steady everywhere. By default (``disturbance_model``) the
prediction-error fit of ``pem_fit`` (exact response to the recorded input plus a coloured input
disturbance: consistent on a closed-loop record with the thrust fluctuation, climb-rate-estimate noise
and battery sag of a real airframe); ``disturbance_model=False``: the output-error fit of ``time_fit``
(maximum likelihood under white measurement noise only, 60 to 80 % low on K_eq and T1 with those).

The shipped run (sysid_node) is one continuous test in two experiments: beta -0.5 (the DNN's) for
the first half, then beta -0.8 with 1.4 times the amplitude (a higher frequency, where T_prop and tau
separate) for the second; the time-domain fit takes both at once. See the benchmark for the figures.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from hdi_detector.sysid.dnn_mrft import DnnMrftModel, ParameterSpace, cycle_features
from hdi_detector.sysid.harmonic_fit import HarmonicPoint, fit_harmonics
from hdi_detector.sysid.oscillation import (ConvergenceTest, Oscillation, harmonic_balance, measure_oscillation,
                                            rising_edges)
from hdi_detector.sysid.mrft import MrftConfig, simulate_mrft
from hdi_detector.sysid.pem_fit import DisturbanceModel, fit_prediction_error, prediction_error_cost
from hdi_detector.sysid.plant_model import PlantParams, frequency_response
from hdi_detector.sysid.time_fit import fit_time_domain, time_domain_cost
from hdi_detector.sysid.tuning import PdGains, tune_pd

HARMONICS = (1, 2, 3, 4, 5, 6, 7)


@dataclass(frozen=True)
class MrftRecord:
    """One MRFT run: time [s], error = setpoint - measurement, relay command (held), h, beta."""

    t_s: np.ndarray
    e: np.ndarray
    u: np.ndarray
    h: float
    beta: float


@dataclass
class ExperimentResult:
    """Per-experiment figures."""

    beta: float
    h: float
    oscillation: Oscillation
    g_magnitude_df: float = float('nan')
    g_phase_df_rad: float = float('nan')
    pd: PdGains | None = None


@dataclass
class IdentificationResult:
    """Result of identify(). ``params`` is the refined estimate; ``dnn_params`` the classifier's cell."""

    success: bool
    message: str
    params: PlantParams | None = None
    dnn_params: PlantParams | None = None
    dnn_probability: float = 0.0
    harmonic_params: PlantParams | None = None
    fit_residual: float = float('nan')
    experiments: list[ExperimentResult] = field(default_factory=list)
    compute_time_s: float = 0.0
    disturbance: DisturbanceModel | None = None

    @property
    def pd(self) -> PdGains | None:
        """PD tuning of the first experiment."""
        return self.experiments[0].pd if self.experiments else None

    @property
    def oscillation(self) -> Oscillation | None:
        """Oscillation of the first experiment."""
        return self.experiments[0].oscillation if self.experiments else None


def _points(osc: Oscillation, min_rel: float = 0.03) -> list[HarmonicPoint]:
    """Harmonics whose input coefficient is large enough to carry information."""
    u1 = abs(osc.u_harmonics.get(1, 0j))
    return [HarmonicPoint(k * osc.omega0_rad_s, osc.u_harmonics[k], osc.y_harmonics[k])
            for k in sorted(osc.u_harmonics) if abs(osc.u_harmonics[k]) > min_rel * u1]


FIXED_STARTS = ((0.3, 0.02, 0.03), (0.8, 0.012, 0.06), (0.4, 0.04, 0.1), (1.2, 0.03, 0.02))
MIN_RELAY_PERIODS = 4


def predicted_oscillation(params: PlantParams, h: float, beta: float, duration_s: float = 8.0) -> tuple[float, float]:
    """(a0, omega0) of the MRFT oscillation of eq 11 with ``params`` at (h, beta), by simulating the relay on the
    model (the describing function's harmonic balance is 10 to 20 % off on these plants). Raises ValueError
    when the simulated relay does not settle."""
    t, e, u = simulate_mrft(params.k_eq, params.t1_s, params.t_prop_s, params.tau_s, MrftConfig(h=h, beta=beta),
                            duration_s, dt_s=0.002)
    osc = measure_oscillation(t, e[0], u[0])
    if not osc.converged:
        raise ValueError(f'the relay on the identified model did not settle: {osc.reason}')
    return float(osc.a0), float(osc.omega0_rad_s)


def _contiguous(records: list[MrftRecord]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The longest run of records that follow each other in time, concatenated (one continuous test whose
    relay settings changed), as (t, e, u)."""
    groups: list[list[MrftRecord]] = []
    for rec in records:
        if groups and rec.t_s.size and groups[-1][-1].t_s.size:
            prev = groups[-1][-1].t_s
            gap = rec.t_s[0] - prev[-1]
            if 0 < gap <= 3.0 * float(np.median(np.diff(prev))):
                groups[-1].append(rec)
                continue
        groups.append([rec])
    best = max(groups, key=lambda g: g[-1].t_s[-1] - g[0].t_s[0])
    return tuple(np.concatenate([getattr(r, n) for r in best]) for n in ('t_s', 'e', 'u'))


def identify(records: list[MrftRecord], model: DnnMrftModel | None = None,
             test: ConvergenceTest = ConvergenceTest(), top_k: int = 3,
             phase_margin_rad: float = np.deg2rad(45.0), space: ParameterSpace | None = None,
             time_domain: bool = True, disturbance_model: bool = True) -> IdentificationResult:
    """Identify eq 11 from one or more MRFT records (see the module docstring). Never raises on bad data.

    time_domain: finish with the output-error fit on the whole (contiguous) record (``time_fit``); the
    experiments then need not each reach a steady oscillation (the PD tuning of one that did not uses
    the oscillation the identified model predicts). False: the harmonic refinement only, every
    experiment must converge.
    """
    t_start = time.perf_counter()
    res = IdentificationResult(False, '')
    points: list[HarmonicPoint] = []
    feats = None
    for rec in records:
        t_s, e, u = (np.asarray(a, dtype=float) for a in (rec.t_s, rec.e, rec.u))
        if not (t_s.ndim == 1 and t_s.shape == e.shape == u.shape and np.all(np.isfinite(e))
                and np.all(np.isfinite(u)) and np.all(np.diff(t_s) > 0)):
            res.message = 'record must be finite 1-D arrays of equal length with increasing time'
            return res
        osc = measure_oscillation(t_s, e, u, test, HARMONICS)
        ex = ExperimentResult(rec.beta, rec.h, osc)
        res.experiments.append(ex)
        if not osc.converged:
            if not time_domain and rec is records[0]:
                res.message = f'beta={rec.beta}: {osc.reason}'
                res.compute_time_s = time.perf_counter() - t_start
                return res
            continue   # a later experiment that did not settle adds nothing to the harmonic fit
        ex.g_magnitude_df, ex.g_phase_df_rad = harmonic_balance(osc.a0, osc.omega0_rad_s, rec.h, rec.beta)
        try:
            ex.pd = tune_pd(osc.a0, osc.omega0_rad_s, rec.h, rec.beta, phase_margin_rad)
        except ValueError:
            ex.pd = None  # beta without derivative action at this phase margin: tuning not reported
        points += _points(osc)
        if model is not None and feats is None and abs(rec.beta - model.beta) < 1e-6:
            feats = (cycle_features(t_s, e, u, osc), osc)
    space = space or (model.space if model is not None else ParameterSpace())
    starts: list[tuple[np.ndarray, float]] = []
    if feats is not None:
        starts = model.predict(feats[0], top_k)
    if not starts:
        starts = [(np.array([np.sqrt(np.prod(r)) for r in (space.t1_range_s, space.t_prop_range_s,
                                                         space.tau_range_s)]), 0.0)]
    bounds = {'t1_s': (space.t1_range_s[0] / 2, space.t1_range_s[1] * 2),
              't_prop_s': (space.t_prop_range_s[0] / 2, space.t_prop_range_s[1] * 2),
              'tau_s': (space.tau_range_s[0] / 4, space.tau_range_s[1] * 2)}
    converged = [x for x in res.experiments if x.oscillation.converged]
    best = None
    if converged and len(points) >= 2:
        osc0 = converged[0].oscillation
        g1 = osc0.harmonics[1]
        for i, (cand, prob) in enumerate(starts):
            k_eq = abs(g1) / abs(frequency_response(osc0.omega0_rad_s, 1.0, *cand))
            p0 = PlantParams(float(k_eq), float(cand[0]), float(cand[1]), float(cand[2]))
            if i == 0 and feats is not None:
                res.dnn_params, res.dnn_probability = p0, prob
            fit, r = fit_harmonics(points, p0, bounds=bounds)
            if best is None or r < best[1]:
                best = (fit, r)
        res.harmonic_params = best[0]
    method = 'harmonic refinement'
    if time_domain:
        t_all, e_all, u_all = _contiguous(records)
        if rising_edges(t_all, u_all).size < MIN_RELAY_PERIODS + 1:
            res.message = f'the relay did not oscillate (fewer than {MIN_RELAY_PERIODS} periods)'
            res.compute_time_s = time.perf_counter() - t_start
            return res
        cands = ([best[0]] if best is not None else []) + [PlantParams(1.0, *c) for c, _ in starts] + \
            [PlantParams(1.0, *c) for c in FIXED_STARTS]
        # Rank the starts by their cost (one linear solve each), run the search from the best two.
        if disturbance_model:
            ranked = sorted(cands, key=lambda c: prediction_error_cost(t_all, e_all, u_all, c))
        else:
            ranked = sorted(cands, key=lambda c: time_domain_cost(t_all, e_all, u_all, c))
        tbest = None
        for c in ranked[:2]:
            try:
                if disturbance_model:
                    fit, dist = fit_prediction_error(t_all, e_all, u_all, c, bounds)
                    rms = dist.innovation_rms
                else:
                    fit, rms, _bias = fit_time_domain(t_all, e_all, u_all, c, bounds)
                    dist = None
            except ValueError:
                continue
            if tbest is None or rms < tbest[1]:
                tbest = (fit, rms)
                res.disturbance = dist
        if tbest is not None:
            best = tbest
            method = ('time-domain prediction-error fit' if disturbance_model else 'time-domain output-error fit')
    if best is None:
        res.message = '; '.join(f'beta={x.beta}: {x.oscillation.reason}' for x in res.experiments) or 'no records'
        res.compute_time_s = time.perf_counter() - t_start
        return res
    res.params, res.fit_residual = best
    for ex in res.experiments:
        if ex.pd is None and not ex.oscillation.converged:
            try:   # tuning from the oscillation the identified model predicts at this beta
                tune_pd(1.0, 1.0, ex.h, ex.beta, phase_margin_rad)   # a beta it cannot tune: no simulation (0.8 s)
                a0, w0 = predicted_oscillation(res.params, ex.h, ex.beta)
                ex.pd = tune_pd(a0, w0, ex.h, ex.beta, phase_margin_rad)
            except ValueError:
                ex.pd = None
    res.success = True
    res.message = (f'identified by {method} over {len(records)} experiment(s) '
                   f'({sum(x.oscillation.periods_used for x in converged)} steady periods), residual {best[1]:.2e}')
    res.compute_time_s = time.perf_counter() - t_start
    return res
