"""The inner-loop model of the paper's eq 11 and a fixed-step simulator of it.

    G(s) = K_eq * exp(-tau s) / (s (T1 s + 1) (T_prop s + 1))

For the altitude channel the input is the collective command offset from hover (normalised
command units) and the output the altitude [m]; K_eq is then in m / (command * s).
T1 is the body (velocity) time constant, T_prop the actuator (propeller) time constant, tau the
dead time (eq 9 actuator delay plus sensing and transport delay).

The simulator is vectorised: every array argument carries one plant per entry, so that thousands of
candidate plants of the DNN-MRFT parameter space are simulated in one loop.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class PlantParams:
    """Parameters of eq 11 (one plant)."""

    k_eq: float
    t1_s: float
    t_prop_s: float
    tau_s: float

    def as_dict(self) -> dict[str, float]:
        """Plain dict (for JSON / messages)."""
        return {k: float(v) for k, v in asdict(self).items()}

    def relative_errors(self, truth: 'PlantParams') -> dict[str, float]:
        """|self - truth| / truth for every parameter."""
        return {k: abs(getattr(self, k) - getattr(truth, k)) / abs(getattr(truth, k)) for k in asdict(self)}


def frequency_response(omega_rad_s: np.ndarray, k_eq: np.ndarray | float, t1_s: np.ndarray | float,
                       t_prop_s: np.ndarray | float, tau_s: np.ndarray | float) -> np.ndarray:
    """Complex G(j omega) of eq 11 (broadcasting over all arguments)."""
    jw = 1j * np.asarray(omega_rad_s, dtype=float)
    return k_eq * np.exp(-jw * tau_s) / (jw * (t1_s * jw + 1.0) * (t_prop_s * jw + 1.0))


def _expm_batch(m: np.ndarray, terms: int = 18) -> np.ndarray:
    """Matrix exponential of a batch (N, n, n) by scaling and squaring of the Taylor series."""
    norm = np.max(np.abs(m).sum(axis=2), axis=1).max()
    s = max(0, int(np.ceil(np.log2(max(norm, 1e-300) / 0.5)))) if norm > 0.5 else 0
    a = m / (2.0 ** s)
    eye = np.broadcast_to(np.eye(m.shape[1]), m.shape)
    result = eye.copy()
    term = eye.copy()
    for k in range(1, terms):
        term = term @ a / k
        result = result + term
    for _ in range(s):
        result = result @ result
    return result


def expm(m: np.ndarray) -> np.ndarray:
    """Matrix exponential of one square matrix (see ``_expm_batch``)."""
    return _expm_batch(np.asarray(m, dtype=float)[None])[0]


class LinearPlantBank:
    """N plants of eq 11 advanced together at a fixed step dt_s, discretised exactly.

    State x = [x_prop, v, y] with x_prop' = (u(t - tau) - x_prop) / T_prop, v' = (K x_prop - v) / T1,
    y' = v. The input is held over each step (zero-order hold) and the dead time may be any fraction
    of a step: over step k the delayed input is u[k - n - 1] for the first f dt and u[k - n] for the
    rest (tau = (n + f) dt), so x+ = Ad x + B1 u[k - n - 1] + B2 u[k - n] is exact.
    All states are zero at the start (hover at the setpoint).
    """

    def __init__(self, k_eq: np.ndarray, t1_s: np.ndarray, t_prop_s: np.ndarray, tau_s: np.ndarray,
                 dt_s: float) -> None:
        self.k_eq = np.atleast_1d(np.asarray(k_eq, dtype=float))
        n = self.k_eq.size
        self.t1_s = np.broadcast_to(np.asarray(t1_s, dtype=float), (n,)).copy()
        self.t_prop_s = np.broadcast_to(np.asarray(t_prop_s, dtype=float), (n,)).copy()
        self.tau_s = np.broadcast_to(np.asarray(tau_s, dtype=float), (n,)).copy()
        if dt_s <= 0 or np.any(self.t1_s <= 0) or np.any(self.t_prop_s <= 0) or np.any(self.tau_s < 0):
            raise ValueError('dt_s, T1 and T_prop must be > 0 and tau >= 0')
        self.dt_s = float(dt_s)
        steps = self.tau_s / dt_s
        self._n_delay = np.floor(steps + 1e-9).astype(int)
        frac = np.clip(steps - self._n_delay, 0.0, 1.0)
        self._buf_len = int(self._n_delay.max()) + 2
        self._buf = np.zeros((n, self._buf_len))
        self._k = 0
        self._rows = np.arange(n)
        aug = np.zeros((n, 4, 4))
        aug[:, 0, 0] = -1.0 / self.t_prop_s
        aug[:, 0, 3] = 1.0 / self.t_prop_s
        aug[:, 1, 0] = self.k_eq / self.t1_s
        aug[:, 1, 1] = -1.0 / self.t1_s
        aug[:, 2, 1] = 1.0
        full = _expm_batch(aug * dt_s)
        late = _expm_batch(aug * ((1.0 - frac) * dt_s)[:, None, None])
        early = _expm_batch(aug * (frac * dt_s)[:, None, None])
        self._ad = full[:, :3, :3]
        self._b2 = late[:, :3, 3]
        self._b1 = np.einsum('nij,nj->ni', late[:, :3, :3], early[:, :3, 3])
        self.x = np.zeros((n, 3))

    @property
    def n(self) -> int:
        """Number of plants."""
        return self.k_eq.size

    @property
    def y(self) -> np.ndarray:
        """Outputs (positions) now."""
        return self.x[:, 2]

    def step(self, u: np.ndarray | float) -> np.ndarray:
        """Advance one step with input u (held over the step); return the output y after the step."""
        self._buf[:, self._k % self._buf_len] = u
        u_new = self._buf[self._rows, (self._k - self._n_delay) % self._buf_len]
        u_old = self._buf[self._rows, (self._k - self._n_delay - 1) % self._buf_len]
        self._k += 1
        self.x = (np.einsum('nij,nj->ni', self._ad, self.x) + self._b1 * u_old[:, None]
                  + self._b2 * u_new[:, None])
        return self.x[:, 2].copy()
