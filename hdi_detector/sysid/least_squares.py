"""A small bounded Levenberg-Marquardt on log-parameters (no scipy in the venv), shared by the fits."""
from __future__ import annotations

from collections.abc import Callable

import numpy as np


def levenberg_marquardt(residuals: Callable[[np.ndarray], np.ndarray], p0: np.ndarray, lo: np.ndarray,
                        hi: np.ndarray, max_iter: int = 60, dp: float = 1e-6, tol: float = 1e-7) -> np.ndarray:
    """Minimise ||residuals(p)||^2 from p0 with p clipped to [lo, hi] (numerical forward-difference Jacobian)."""
    p = np.clip(np.asarray(p0, dtype=float), lo, hi)
    n = p.size
    r = residuals(p)
    cost = float(r @ r)
    lam = 1e-2
    for _ in range(max_iter):
        jac = np.empty((r.size, n))
        for i in range(n):
            d = np.zeros(n)
            d[i] = dp
            jac[:, i] = (residuals(p + d) - r) / dp
        jtj, g = jac.T @ jac, jac.T @ r
        improved = False
        step = np.zeros(n)
        for _ in range(10):
            step = -np.linalg.solve(jtj + lam * np.diag(np.diag(jtj) + 1e-12), g)
            p_new = np.clip(p + step, lo, hi)
            r_new = residuals(p_new)
            c_new = float(r_new @ r_new)
            if c_new < cost:
                improved, p, r, cost = True, p_new, r_new, c_new
                lam = max(lam / 3.0, 1e-9)
                break
            lam *= 4.0
        if not improved or np.max(np.abs(step)) < tol:
            break
    return p
