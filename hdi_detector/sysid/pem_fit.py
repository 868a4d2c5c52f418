"""Prediction-error fit of eq 11 with a coloured input-disturbance model: the closed-loop-consistent time fit.

Why: an MRFT record is a closed-loop record, and a real airframe (and the calibrated simulator) has input
disturbances: each rotor's thrust fluctuation, the noise of the flight controller's climb-rate estimate acting
through its damping loop, the battery's sag. They are coloured (time constants 0.06 to 0.15 s and a drift),
and the relay answers them: its duty cycle moves to cancel them, so the recorded input u holds about minus the
disturbance's slow part while the height stays put. An output-error fit (``time_fit``: the response to the
recorded u against white measurement noise) then sees slow input with no slow output and explains it with a
low DC gain: K_eq and T1 both come out 60 to 80 % low with K_eq / T1, which the oscillation fixes, about right
(doc/sysid.md has the figures). That is the textbook closed-loop bias of an output-error model whose noise model
is wrong; the direct prediction-error method is consistent in closed loop when the noise model can describe the
true disturbance (Forssell & Ljung, "Closed-loop identification revisited", Automatica 35, 1999; Ljung,
System Identification, 2nd ed., ch. 13).

Model: y = G(s) (u + d) + n with G eq 11, n white (mocap), d an input disturbance entering the velocity
dynamics, d' = -d / tau_d + w (first-order coloured noise, w white with intensity q relative to n's variance).
The deterministic part is exactly ``time_fit``'s (the response to the held input, initial offset and velocity,
input bias, square-law thrust term) plus an input ramp (a battery losing thrust at a constant rate over the
run). The stochastic part's steady-state Kalman predictor (states: position, velocity, d; innovations form) is a
linear time-invariant filter L; the one-step prediction errors are L (y - A coef), so for given (T1, T_prop,
tau, tau_d, q) the coefficients (offset, velocity, K_eq, bias, square-law, ramp) are still one linear least
squares on the filtered columns (variable projection), and Levenberg-Marquardt searches the five log-parameters.
With the measurement-noise variance concentrated out, the Gaussian likelihood is the mean squared innovation of
the monic filter, so the search is a plain least squares. With q -> 0 (white measurement noise only) L is the
identity and the fit is the output-error one.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hdi_detector.sysid.least_squares import levenberg_marquardt
from hdi_detector.sysid.plant_model import PlantParams, expm
from hdi_detector.sysid.time_fit import _input_steps
from hdi_detector.sysid.time_fit import _step_response_unit as _step_unit

DEFAULT_RATE_HZ = 125.0
# Starting noise model: tau_d between the climb-rate estimate's and the thrust fluctuation's time constants;
# q for d of ~0.05 m/s against ~0.1 mm of measurement noise (the search moves both by decades if needed).
TAU_D0_S = 0.1
Q0 = 1e6
TAU_D_BOUNDS_S = (0.005, 5.0)
Q_BOUNDS = (1e-8, 1e14)


@dataclass(frozen=True)
class DisturbanceModel:
    """The fitted noise model: tau_d_s, q (w's intensity over the measurement-noise variance per sample, 1/s^3),
    innovation_rms (of the monic predictor, in the output's units), the input ramp (command units per s), and
    the sizes they imply: input_std (the disturbance's stationary std in command units, comparable with the relay
    amplitude h) and measurement_std (the white measurement noise, in the output's units)."""

    tau_d_s: float
    q: float
    innovation_rms: float
    ramp_per_s: float
    input_std: float = float('nan')
    measurement_std: float = float('nan')


def _ramp_unit(t: np.ndarray, t1: float, tp: float) -> np.ndarray:
    """Response of eq 11 without dead time (K_eq = 1) to a unit input ramp from t = 0: the integral of the step
    response S1 of ``time_fit``, 0 for t < 0."""
    tc = np.maximum(t, 0.0)
    if abs(t1 - tp) < 1e-9 * t1:
        tp = t1 * (1.0 - 1e-6)
    r = (0.5 * tc * tc - (t1 + tp) * tc
         + (t1 ** 3 * -np.expm1(-tc / t1) - tp ** 3 * -np.expm1(-tc / tp)) / (t1 - tp))
    return np.where(t > 0.0, r, 0.0)


def held_input_response(tg: np.ndarray, steps_t: np.ndarray, steps_du: np.ndarray, t1: float, tp: float,
                        tau: float) -> np.ndarray:
    """sum_i du_i S1(t - t_i - tau) on the uniform grid ``tg`` for each column of ``steps_du`` (``time_fit``'s
    step sum, in O(grid + steps) instead of O(grid x steps)).

    S1(t) = t - (T1 + Tp) + a exp(-t / T1) - b exp(-t / Tp) for t > 0 (a = T1^2 / (T1 - Tp), b = Tp^2 / (T1 - Tp)):
    the polynomial part is a cumulative sum over the steps already passed; each exponential part is the steps'
    contributions at the next grid point convolved with the geometric decay over the grid (exact; FFT).
    """
    if abs(t1 - tp) < 1e-9 * t1:
        tp = t1 * (1.0 - 1e-6)
    n = tg.size
    dt = float(tg[1] - tg[0]) if n > 1 else 1.0
    s = steps_t + tau
    k = np.maximum(np.ceil((s - tg[0]) / dt - 1e-9).astype(int), 0)
    keep = k < n
    k, s, du = k[keep], s[keep], steps_du[keep]
    lag = tg[k] - s                                          # >= 0: from the step to its first grid point
    c0 = np.cumsum(np.stack([np.bincount(k, du[:, j], n) for j in range(du.shape[1])], 1), axis=0)
    c1 = np.cumsum(np.stack([np.bincount(k, du[:, j] * s, n) for j in range(du.shape[1])], 1), axis=0)
    out = (tg - (t1 + tp))[:, None] * c0 - c1
    nf = 1 << int(np.ceil(np.log2(2 * n)))
    for tc, w in ((t1, t1 * t1 / (t1 - tp)), (tp, -tp * tp / (t1 - tp))):
        inj = np.stack([np.bincount(k, du[:, j] * np.exp(-lag / tc), n) for j in range(du.shape[1])], 1)
        kern = np.exp(-dt * np.arange(n) / tc)
        out += w * np.fft.irfft(np.fft.rfft(kern, nf)[:, None] * np.fft.rfft(inj, nf, axis=0), nf, axis=0)[:n]
    return out


def _dare_filter(f: np.ndarray, qd: np.ndarray, h: np.ndarray, r: float, iters: int = 60) -> np.ndarray:
    """Steady-state one-step prediction covariance P of the Kalman filter (x+ = F x + w, cov Qd; y = H x + n, var
    r) by the structure-preserving doubling algorithm (Chu, Fan and Lin 2005) on the dual control-form DARE."""
    n = f.shape[0]
    a, g, x = f.T.copy(), (h.T @ h) / r, qd.copy()
    eye = np.eye(n)
    for _ in range(iters):
        w = np.linalg.solve(eye + g @ x, eye)
        a_w = a @ w
        x_new = x + a.T @ x @ w @ a
        g = g + a_w @ g @ a.T
        a = a_w @ a
        done = np.max(np.abs(x_new - x)) <= 1e-13 * max(1.0, float(np.max(np.abs(x_new))))
        x = 0.5 * (x_new + x_new.T)
        if done:
            break
    return x


def _predictor(t1_s: float, tau_d_s: float, q: float, dt_s: float) -> tuple[np.ndarray, np.ndarray, float]:
    """(F, steady predictor gain K, innovation variance) of y = p + n (var 1), p' = v, v' = (d - v) / T1,
    d' = -d / tau_d + w (w intensity q), discretised exactly over dt (Van Loan for the process noise)."""
    a = np.array([[0.0, 1.0, 0.0], [0.0, -1.0 / t1_s, 1.0 / t1_s], [0.0, 0.0, -1.0 / tau_d_s]])
    m = np.zeros((6, 6))
    m[:3, :3] = -a
    m[2, 5] = q
    m[3:, 3:] = a.T
    e = expm(m * dt_s)
    f = e[3:, 3:].T
    qd = f @ e[:3, 3:]
    qd = 0.5 * (qd + qd.T)
    p = _dare_filter(f, qd, np.array([[1.0, 0.0, 0.0]]), 1.0)
    s = float(p[0, 0]) + 1.0
    return f, f @ p[:, :1] / s, s                 # predictor gain F P H' / (H P H' + R)


def whitening_filter(t1_s: float, tau_d_s: float, q: float, dt_s: float, n: int) -> np.ndarray:
    """Impulse response (n,) of the steady-state innovations filter (monic: the first tap is 1) of
    ``_predictor``'s model."""
    f, k, _s = _predictor(t1_s, tau_d_s, q, dt_s)
    h = np.array([[1.0, 0.0, 0.0]])
    acl = f - k @ h
    ir = np.zeros(n)
    ir[0] = 1.0
    if n == 1:
        return ir
    # ir[j] = -H acl^(j-1) K for j >= 1, by blocks of powers.
    block = 64
    powers = np.empty((block, 3))
    x = k[:, 0].copy()
    for i in range(block):
        powers[i] = x
        x = acl @ x
    step = np.linalg.matrix_power(acl, block)
    out = []
    cur = powers
    for _ in range((n - 1 + block - 1) // block):
        out.append(-cur[:, 0])
        cur = cur @ step.T
        if np.max(np.abs(cur)) < 1e-16:
            break
    taps = np.concatenate(out)[:n - 1]
    ir[1:1 + taps.size] = taps
    return ir


def _filter(ir: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Causal filtering of each column by the impulse response (exact over the record, FFT convolution)."""
    n = cols.shape[0]
    nf = 1 << int(np.ceil(np.log2(2 * n)))
    return np.fft.irfft(np.fft.rfft(ir, nf)[:, None] * np.fft.rfft(cols, nf, axis=0), nf, axis=0)[:n]


class _Problem:
    """The record on a uniform grid and the variable-projection residual of the five log-parameters."""

    def __init__(self, t_s: np.ndarray, e: np.ndarray, u: np.ndarray, rate_hz: float) -> None:
        self.steps_t, self.steps_du = _input_steps(t_s, u)
        self.t0 = float(t_s[0])
        self.dt = 1.0 / rate_hz
        self.tg = self.t0 + self.dt * np.arange(int(np.floor((t_s[-1] - self.t0) / self.dt)) + 1)
        self.y = np.interp(self.tg, t_s, -e)

    def solve(self, logp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t1, tp, tau, tau_d, q = np.exp(logp)
        tg, t0 = self.tg, self.t0
        resp = held_input_response(tg, self.steps_t, self.steps_du, t1, tp, tau)
        a = np.stack([np.ones_like(tg), -np.expm1(-(tg - t0) / t1), resp[:, 0], _step_unit(tg - t0 - tau, t1, tp),
                      resp[:, 1], _ramp_unit(tg - t0 - tau, t1, tp)], axis=1)
        fa = _filter(whitening_filter(t1, tau_d, q, self.dt, self.tg.size), np.concatenate([self.y[:, None], a], 1))
        coef, *_ = np.linalg.lstsq(fa[:, 1:], fa[:, 0], rcond=None)
        return coef, fa[:, 0] - fa[:, 1:] @ coef


def _check(t_s, e, u) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t_s, e, u = (np.asarray(a, dtype=float) for a in (t_s, e, u))
    if t_s.size < 20 or t_s[-1] - t_s[0] <= 0:
        raise ValueError('record too short for a time-domain fit')
    return t_s, e, u


def prediction_error_cost(t_s: np.ndarray, e: np.ndarray, u: np.ndarray, params: PlantParams,
                          tau_d_s: float = TAU_D0_S, q: float = Q0, rate_hz: float = DEFAULT_RATE_HZ) -> float:
    """Mean squared innovation for the time constants and dead time of ``params`` at a given noise model (one
    linear solve: used to rank starting points)."""
    prob = _Problem(*_check(t_s, e, u), rate_hz)
    _, r = prob.solve(np.log([params.t1_s, params.t_prop_s, max(params.tau_s, 1e-4), tau_d_s, q]))
    return float(np.mean(r * r))


def fit_prediction_error(t_s: np.ndarray, e: np.ndarray, u: np.ndarray, initial: PlantParams,
                         bounds: dict[str, tuple[float, float]] | None = None, max_iter: int = 40,
                         rate_hz: float = DEFAULT_RATE_HZ, tau_d0_s: float = TAU_D0_S,
                         q0: float = Q0) -> tuple[PlantParams, DisturbanceModel]:
    """Fit eq 11 and the disturbance model to a whole record (y = -e, u held between samples); see the module
    docstring. The record is resampled to ``rate_hz`` (the input steps stay exact). bounds clip T1, T_prop and
    tau (name -> (lo, hi)). Raises ValueError on a record too short or a fit whose gain comes out non-positive."""
    prob = _Problem(*_check(t_s, e, u), rate_hz)
    names = ('t1_s', 't_prop_s', 'tau_s')
    p = np.log([initial.t1_s, initial.t_prop_s, max(initial.tau_s, 1e-4), tau_d0_s, q0])
    lo = np.log([1e-4, 1e-4, 1e-5, TAU_D_BOUNDS_S[0], Q_BOUNDS[0]])
    hi = np.log([1e3, 1e3, 1e3, TAU_D_BOUNDS_S[1], Q_BOUNDS[1]])
    for i, n in enumerate(names):
        if bounds and n in bounds:
            lo[i], hi[i] = np.log(bounds[n][0]), np.log(bounds[n][1])
    p = levenberg_marquardt(lambda x: prob.solve(x)[1], p, lo, hi, max_iter, dp=1e-5, tol=1e-6)
    coef, r = prob.solve(p)
    k_eq = float(coef[2])
    if not k_eq > 0:
        raise ValueError(f'prediction-error fit gave a non-positive gain {k_eq:g}')
    t1, tp, tau, tau_d, q = (float(v) for v in np.exp(p))
    rms = float(np.sqrt(np.mean(r * r)))
    # The innovation variance is sigma_n^2 times the model's (measurement variance 1): that scales both noises.
    sigma_n = rms / np.sqrt(_predictor(t1, tau_d, q, prob.dt)[2])
    d_std = sigma_n * np.sqrt(q * tau_d / 2.0) / k_eq   # d is in m/s (K_eq times the input disturbance)
    return (PlantParams(k_eq, t1, tp, tau),
            DisturbanceModel(tau_d, q, rms, float(coef[5] / k_eq), float(d_std), float(sigma_n)))
