"""Least-squares fit of eq 11 to the harmonic frequency response measured from MRFT oscillations.

A relay oscillation is a square-ish input u with fundamental omega0 and odd (plus, with bias,
even) harmonics; the plant output y holds the same harmonics, each Y_k = G(j k omega0) U_k.
The fit minimises sum_k |Y_k - G(j k omega0; p) U_k|^2 / sigma^2 over p = log(K_eq, T1, T_prop, tau)
(output-error form: the measurement noise on y is white, so every Y_k has about the same noise),
with Levenberg-Marquardt on a numerical Jacobian (no scipy in the venv). Several experiments (e.g.
MRFT at two betas) are fitted jointly by passing all their harmonics.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hdi_detector.sysid.least_squares import levenberg_marquardt
from hdi_detector.sysid.plant_model import PlantParams, frequency_response


@dataclass(frozen=True)
class HarmonicPoint:
    """One measured harmonic: omega [rad/s], input coefficient U, output coefficient Y."""

    omega_rad_s: float
    u: complex
    y: complex


def _residuals(logp: np.ndarray, w: np.ndarray, u: np.ndarray, y: np.ndarray, scale: np.ndarray) -> np.ndarray:
    k, t1, tp, tau = np.exp(logp)
    r = (y - frequency_response(w, k, t1, tp, tau) * u) / scale
    return np.concatenate([r.real, r.imag])


def fit_harmonics(points: list[HarmonicPoint], initial: PlantParams, max_iter: int = 60,
                  bounds: dict[str, tuple[float, float]] | None = None, weighting: str = 'white') -> tuple[PlantParams, float]:
    """Fit eq 11 to harmonic points from ``initial``; return (params, normalised rms residual).

    weighting 'white' (maximum likelihood under white output noise: every |Y_k| has the same noise, so
    residuals are scaled by one constant) or 'relative' (each residual scaled by |Y_k| + 1% of the
    largest, which over-weights the noisy small harmonics; kept for comparison).
    bounds clip each parameter (name -> (lo, hi)).
    """
    if len(points) < 2:
        raise ValueError('need at least two harmonic points to fit four parameters')
    w = np.array([p.omega_rad_s for p in points])
    u = np.array([p.u for p in points])
    y = np.array([p.y for p in points])
    fund = np.max(np.abs(y))
    scale = np.full(y.shape, fund) if weighting == 'white' else np.abs(y) + 0.01 * fund
    names = ('k_eq', 't1_s', 't_prop_s', 'tau_s')
    p = np.log([initial.k_eq, initial.t1_s, initial.t_prop_s, max(initial.tau_s, 1e-4)])
    lo = np.full(4, -np.inf)
    hi = np.full(4, np.inf)
    if bounds:
        for i, n in enumerate(names):
            if n in bounds:
                lo[i], hi[i] = np.log(bounds[n][0]), np.log(bounds[n][1])
    p = levenberg_marquardt(lambda q: _residuals(q, w, u, y, scale), p, lo, hi, max_iter)
    r = _residuals(p, w, u, y, scale)
    cost = float(r @ r)
    k, t1, tp, tau = np.exp(p)
    return PlantParams(float(k), float(t1), float(tp), float(tau)), float(np.sqrt(cost / r.size))
