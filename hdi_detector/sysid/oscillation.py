"""Steady MRFT oscillation: amplitude a0, frequency omega0, harmonic frequency response, harmonic balance.

Periods are delimited by the relay's switches to its upper level (rising edges of u). The
convergence test: the last ``min_periods`` complete periods have a relative spread
(max - min) / mean below ``period_tol`` for the period and below ``amplitude_tol`` for the
amplitude (peak-to-peak / 2 of the lightly smoothed error within each period), and the per-period
mean of the error moves by less than ``mean_tol`` times the amplitude (a drifting mean is the plant's
free response still decaying, which would leak into every harmonic). Only those periods (the longest
converged tail, at most ``max_periods``) are averaged, and never the first ``skip_periods``
periods after the relay starts (its first switch is a plain relay's, the free response of the plant
from hover is still decaying; the spread tolerances are wide enough for noise, so they alone would
accept these).

Harmonics: u is known exactly (held between samples), so U_k is its exact Fourier integral; Y_k comes
from a least-squares fit of y = -e on a constant, a ramp (a residual relay bias makes an integrating
plant drift) and the harmonics 1..K of omega0 over the window.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class ConvergenceTest:
    """Steady-state criterion (see the module docstring)."""

    min_periods: int = 3
    max_periods: int = 30
    period_tol: float = 0.05
    amplitude_tol: float = 0.15
    mean_tol: float = 0.20
    skip_periods: int = 2


@dataclass
class Oscillation:
    """A measured steady oscillation.

    a0: amplitude of the error [error units]; omega0_rad_s; t_start_s / t_end_s: the averaged window
    (whole periods, from one rising relay edge to another); periods_used; converged; harmonics: dict
    k -> complex G(j k omega0) estimated from the Fourier coefficients of y = -e and u over the window;
    u_mean / e_mean: means over the window (bias diagnostics).
    """

    a0: float
    omega0_rad_s: float
    t_start_s: float
    t_end_s: float
    periods_used: int
    converged: bool
    harmonics: dict[int, complex] = field(default_factory=dict)
    u_harmonics: dict[int, complex] = field(default_factory=dict)
    y_harmonics: dict[int, complex] = field(default_factory=dict)
    y_noise_std: float = 0.0
    u_mean: float = 0.0
    e_mean: float = 0.0
    reason: str = ''

    @property
    def period_s(self) -> float:
        """Oscillation period 2 pi / omega0."""
        return 2.0 * np.pi / self.omega0_rad_s


def rising_edges(t_s: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Times at which u steps up (relay switches to its upper level), at the first sample after the step."""
    du = np.diff(u)
    step = np.max(np.abs(du)) if du.size else 0.0
    idx = np.nonzero(du > 0.5 * step)[0] + 1 if step > 0 else np.array([], dtype=int)
    return idx


def fourier_coefficient(t_s: np.ndarray, x: np.ndarray, omega: float, t0: float, t1: float) -> complex:
    """(2 / T) * integral_t0^t1 x(t) exp(-j omega t) dt by the rectangle rule over the samples in [t0, t1).

    x is treated as held over each sample interval (matches a relay command held between updates).
    """
    sel = (t_s >= t0) & (t_s < t1)
    ts, xs = t_s[sel], x[sel]
    if ts.size < 2:
        return 0j
    dt = np.diff(np.append(ts, t1))
    # Exact integral of exp(-j w t) over each hold interval, so a held square wave is not smeared.
    w = omega
    seg = (np.exp(-1j * w * (ts + dt)) - np.exp(-1j * w * ts)) / (-1j * w)
    return complex(2.0 / (t1 - t0) * np.sum(xs * seg))


def measure_oscillation(t_s: np.ndarray, e: np.ndarray, u: np.ndarray, test: ConvergenceTest = ConvergenceTest(),
                        harmonics: tuple[int, ...] = (1, 2, 3, 4, 5), e_is_sample_hold: bool = False) -> Oscillation:
    """Find the steady tail of an MRFT record and measure it (see the module docstring).

    t_s (M,), e (M,) measured error = setpoint - output, u (M,) relay command (held until the next sample).
    Never raises on a bad record: returns converged=False with a reason.
    """
    t_s = np.asarray(t_s, dtype=float)
    e = np.asarray(e, dtype=float)
    u = np.asarray(u, dtype=float)
    if not (t_s.shape == e.shape == u.shape) or t_s.ndim != 1:
        raise ValueError('t_s, e and u must be 1-D arrays of the same length')
    edges = rising_edges(t_s, u)
    bad = Oscillation(np.nan, np.nan, np.nan, np.nan, 0, False)
    if edges.size < test.min_periods + test.skip_periods + 1:
        bad.reason = (f'only {max(edges.size - 1, 0)} complete periods (need {test.min_periods} after '
                      f'{test.skip_periods} settling)')
        return bad
    te = t_s[edges]
    periods = np.diff(te)
    # Amplitude per period on a moving average over ~1/40 of a period (noise peaks would bias it).
    width = max(1, int(round(np.median(np.diff(edges)) / 40)))
    e_s = np.convolve(e, np.ones(width) / width, mode='same') if width > 1 else e
    amps = np.array([0.5 * (e_s[a:b].max() - e_s[a:b].min()) for a, b in zip(edges[:-1], edges[1:])])
    # Time-weighted (trapezoid) means: a record received over a lossy link has gaps and uneven stamps,
    # which would bias a plain sample mean by where the samples happen to be.
    means = np.array([np.trapezoid(e[a:b + 1], t_s[a:b + 1]) / (t_s[b] - t_s[a]) for a, b in zip(edges[:-1], edges[1:])])
    # Longest converged tail: grow backwards while the spread stays inside the tolerances.
    n_ok = 0
    for n in range(test.min_periods, min(len(periods) - test.skip_periods, test.max_periods) + 1):
        p, a, m = periods[-n:], amps[-n:], means[-n:]
        if ((p.max() - p.min()) / p.mean() <= test.period_tol and (a.max() - a.min()) / a.mean() <= test.amplitude_tol
                and (m.max() - m.min()) / a.mean() <= test.mean_tol):
            n_ok = n
        elif n_ok:
            break
    if n_ok == 0:
        p, a = periods[-test.min_periods:], amps[-test.min_periods:]
        m = means[-test.min_periods:]
        bad.reason = (f'not converged: last {test.min_periods} periods spread '
                      f'{(p.max() - p.min()) / p.mean():.3f} (tol {test.period_tol}), amplitude spread '
                      f'{(a.max() - a.min()) / a.mean():.3f} (tol {test.amplitude_tol}), mean drift '
                      f'{(m.max() - m.min()) / a.mean():.3f} (tol {test.mean_tol})')
        bad.periods_used = test.min_periods
        return bad
    i0, i1 = edges[-n_ok - 1], edges[-1]
    t0, t1 = t_s[i0], t_s[i1]
    omega0 = 2.0 * np.pi * n_ok / (t1 - t0)
    y = -e
    sel = slice(i0, i1)
    osc = Oscillation(a0=float(amps[-n_ok:].mean()), omega0_rad_s=float(omega0), t_start_s=float(t0),
                      t_end_s=float(t1), periods_used=int(n_ok), converged=True,
                      u_mean=float(np.mean(u[sel])), e_mean=float(np.mean(e[sel])))
    y_coeffs = _harmonic_regression(t_s[sel], y[sel], omega0, max(harmonics), t0, t1)
    for k in harmonics:
        uk = fourier_coefficient(t_s, u, k * omega0, t0, t1)
        yk = y_coeffs[k]
        osc.u_harmonics[k] = uk
        osc.y_harmonics[k] = yk
        if abs(uk) > 1e-12:
            osc.harmonics[k] = yk / uk
    # Noise level of y from the residual after the periodic mean (phase-averaged cycle) is removed.
    osc.y_noise_std = float(_periodic_residual_std(t_s[sel], y[sel], t0, t1 - t0, n_ok))
    return osc


def _harmonic_regression(ts: np.ndarray, ys: np.ndarray, omega: float, k_max: int, t0: float,
                         t1: float) -> dict[int, complex]:
    """Least-squares y ~ c + d (t - tm) + sum_k Re(Y_k exp(j k omega t)); returns {k: Y_k} (Y_k = a - j b form).

    Y_k is defined like the Fourier coefficient (2/T) int y exp(-j k omega t) dt of the periodic part.
    """
    tm = 0.5 * (t0 + t1)
    cols = [np.ones_like(ts), ts - tm]
    for k in range(1, k_max + 1):
        cols += [np.cos(k * omega * ts), np.sin(k * omega * ts)]
    a = np.stack(cols, axis=1)
    coef, *_ = np.linalg.lstsq(a, ys, rcond=None)
    # y = A cos + B sin = Re((A - jB) exp(j w t)), and (2/T) int y exp(-jwt) = A - jB.
    return {k: complex(coef[2 * k], -coef[2 * k + 1]) for k in range(1, k_max + 1)}


def _periodic_residual_std(ts: np.ndarray, ys: np.ndarray, t0: float, span: float, n_periods: int,
                           bins: int = 64) -> float:
    """Std of y about its phase-averaged cycle (a noise estimate for weighting the harmonic fit)."""
    if ts.size < bins * 2:
        return 0.0
    phase = ((ts - t0) / (span / n_periods)) % 1.0
    idx = np.minimum((phase * bins).astype(int), bins - 1)
    cnt = np.bincount(idx, minlength=bins)
    mean = np.bincount(idx, weights=ys, minlength=bins) / np.maximum(cnt, 1)
    return float(np.std(ys - mean[idx]))


def average_cycle(t_s: np.ndarray, e: np.ndarray, osc: Oscillation, n_points: int = 64) -> np.ndarray:
    """The phase-averaged error cycle over the steady window, from a rising relay edge, resampled to n_points.

    Bin-averaging over all averaged periods suppresses the noise by sqrt(periods).
    """
    sel = (t_s >= osc.t_start_s) & (t_s < osc.t_end_s)
    ts, es = t_s[sel], e[sel]
    period = osc.period_s
    phase = ((ts - osc.t_start_s) / period) % 1.0
    idx = np.minimum((phase * n_points).astype(int), n_points - 1)
    cnt = np.bincount(idx, minlength=n_points)
    mean = np.bincount(idx, weights=es, minlength=n_points) / np.maximum(cnt, 1)
    if np.any(cnt == 0):
        # Fewer samples than bins in a period: fill the gaps by periodic interpolation.
        good = np.nonzero(cnt)[0]
        mean = np.interp(np.arange(n_points), good, mean[good], period=n_points)
    return mean


def harmonic_balance(a0: float, omega0_rad_s: float, h: float, beta: float) -> tuple[float, float]:
    """Describing-function estimate (eqs 16-17): (|G(j omega0)|, arg G(j omega0)) = (pi a0 / (4 h), -pi + arcsin beta)."""
    if not (a0 > 0 and h > 0 and -1 < beta < 1 and omega0_rad_s > 0):
        raise ValueError('harmonic_balance needs a0 > 0, h > 0, omega0 > 0, beta in (-1, 1)')
    return float(np.pi * a0 / (4.0 * h)), float(-np.pi + np.arcsin(beta))
