"""Output-error fit of eq 11 on the whole MRFT record in the time domain (the refinement after the harmonics).

Why: a steady MRFT oscillation at one beta measures G at omega0 and its odd harmonics, all well above
1/T1 on a slow plant, where K_eq / T1 is well determined but K_eq and T1 apart are not, and T_prop
trades against tau. The record holds more than its steady tail: the start of the run and the relay's
bias compensation move the mean of the input, and the mean position answers through the slow closed
loop mode of the integrating plant, whose decay rate is about 1 / (2 T1). Fitting the model's response
to the *recorded* input over the whole record uses that information too, and needs no steady state.

Model (exact for a piecewise-constant input): the input u is a sum of steps (its jumps at the record's
stamps, the first one from 0, the level held before the run); each passes the dead time tau and the
plant's step response

    S(t) = K_eq [t - (T1 + Tp) + (T1^2 exp(-t/T1) - Tp^2 exp(-t/Tp)) / (T1 - Tp)],  t >= 0,

so y(t) = y0 + c (1 - exp(-(t - t0)/T1)) + K_eq (b S1(t - t0 - tau) + sum_i du_i S1(t - t_i - tau)
+ kappa sum_i d(u^2)_i S1(t - t_i - tau)) with S1 = S / K_eq, an initial offset y0, an initial velocity
term c, an input bias b (the hover command not exactly cancelling the weight) and a quadratic input
term kappa u^2: thrust grows with the square of the motor speed, so a relay of amplitude h adds a mean
thrust proportional to h^2 (on the simulator a run's second experiment at 2 h shifts the balance by
four times the first's); without it a two-amplitude run is not fitted at all. y is linear in
(y0, c, K_eq, K_eq b, K_eq kappa) for given (T1, Tp, tau): those are solved by linear least squares
inside a Levenberg-Marquardt search over log(T1, Tp, tau) (variable projection).
"""
from __future__ import annotations

import numpy as np

from hdi_detector.sysid.least_squares import levenberg_marquardt
from hdi_detector.sysid.plant_model import PlantParams


def _step_response_unit(t: np.ndarray, t1: float, tp: float) -> np.ndarray:
    """S1(t) = S(t) / K_eq for eq 11 without dead time, 0 for t < 0."""
    tc = np.maximum(t, 0.0)
    if abs(t1 - tp) < 1e-9 * t1:
        tp = t1 * (1.0 - 1e-6)
    s = tc - (t1 + tp) + (t1 * t1 * np.exp(-tc / t1) - tp * tp * np.exp(-tc / tp)) / (t1 - tp)
    return np.where(t > 0.0, s, 0.0)


def _basis(t_s: np.ndarray, steps_t: np.ndarray, steps_du: np.ndarray, t0: float, t1: float, tp: float,
           tau: float) -> np.ndarray:
    """Columns: 1, 1 - exp(-(t - t0)/T1), sum_i du_i S1(t - t_i - tau), S1(t - t0 - tau),
    sum_i d(u^2)_i S1(t - t_i - tau) (steps_du holds the jumps of u and of u^2 as two columns)."""
    resp = np.zeros((t_s.size, 2))
    # Chunks keep the (samples x steps) matrix small on long records.
    for a in range(0, steps_t.size, 64):
        st, du = steps_t[a:a + 64], steps_du[a:a + 64]
        resp += _step_response_unit(t_s[:, None] - st[None, :] - tau, t1, tp) @ du
    return np.stack([np.ones_like(t_s), 1.0 - np.exp(-np.maximum(t_s - t0, 0.0) / t1), resp[:, 0],
                     _step_response_unit(t_s - t0 - tau, t1, tp), resp[:, 1]], axis=1)


def _input_steps(t_s: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Jump times and sizes of the held input and of its square, (n,) and (n, 2) (the first sample jumps from 0)."""
    du = np.diff(u, prepend=0.0)
    du2 = np.diff(u * u, prepend=0.0)
    idx = np.flatnonzero(du != 0.0)
    return t_s[idx], np.stack([du[idx], du2[idx]], axis=1)


def _solve(t_s, y, steps_t, steps_du, t0, logp):
    t1, tp, tau = np.exp(logp)
    a = _basis(t_s, steps_t, steps_du, t0, t1, tp, tau)
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    return coef, y - a @ coef


def time_domain_cost(t_s: np.ndarray, e: np.ndarray, u: np.ndarray, params: PlantParams, rate_hz: float = 250.0) -> float:
    """Mean squared residual of the best (y0, c, K_eq, b) for the time constants and dead time of ``params``."""
    t_s, e, u = (np.asarray(a, dtype=float) for a in (t_s, e, u))
    steps_t, steps_du = _input_steps(t_s, u)
    stride = _stride(t_s, rate_hz)
    _, r = _solve(t_s[::stride], -e[::stride], steps_t, steps_du, float(t_s[0]),
                  np.log([params.t1_s, params.t_prop_s, max(params.tau_s, 1e-4)]))
    return float(np.mean(r * r))


def _stride(t_s: np.ndarray, rate_hz: float) -> int:
    return max(1, int(round((t_s.size - 1) / max(t_s[-1] - t_s[0], 1e-9) / rate_hz)))


def fit_time_domain(t_s: np.ndarray, e: np.ndarray, u: np.ndarray, initial: PlantParams,
                    bounds: dict[str, tuple[float, float]] | None = None, max_iter: int = 40,
                    rate_hz: float = 250.0) -> tuple[PlantParams, float, float]:
    """Fit eq 11 to a whole record (y = -e, u held between samples); return (params, rms residual, bias b).

    The record is thinned to about ``rate_hz`` for the residual (the input steps stay exact).
    bounds clip T1, T_prop and tau (name -> (lo, hi)). Raises ValueError on a record too short or a
    fit whose gain comes out non-positive.
    """
    t_s, e, u = (np.asarray(a, dtype=float) for a in (t_s, e, u))
    if t_s.size < 20:
        raise ValueError('record too short for a time-domain fit')
    steps_t, steps_du = _input_steps(t_s, u)
    t0 = float(t_s[0])
    stride = _stride(t_s, rate_hz)
    ts, y = t_s[::stride], -e[::stride]
    names = ('t1_s', 't_prop_s', 'tau_s')
    p = np.log([initial.t1_s, initial.t_prop_s, max(initial.tau_s, 1e-4)])
    lo, hi = np.full(3, -np.inf), np.full(3, np.inf)
    for i, n in enumerate(names):
        if bounds and n in bounds:
            lo[i], hi[i] = np.log(bounds[n][0]), np.log(bounds[n][1])
    p = levenberg_marquardt(lambda q: _solve(ts, y, steps_t, steps_du, t0, q)[1], p, lo, hi, max_iter, dp=1e-5,
                            tol=1e-6)
    coef, r = _solve(ts, y, steps_t, steps_du, t0, p)
    k_eq = float(coef[2])
    if not k_eq > 0:
        raise ValueError(f'time-domain fit gave a non-positive gain {k_eq:g}')
    t1, tp, tau = (float(v) for v in np.exp(p))
    return PlantParams(k_eq, t1, tp, tau), float(np.sqrt(np.mean(r * r))), float(coef[3] / k_eq)
