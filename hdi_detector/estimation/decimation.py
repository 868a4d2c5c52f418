"""Decimating the estimator's state output to the feature rate, without changing the features.

The feature extractor samples the latest state at each feature boundary and box-car averages the
world acceleration over the step. Publishing every 1 kHz state costs a Python subscriber more than
the extraction itself (two 1 kHz topics), and on a small computer the feature node then falls behind
and adds a queue's worth of latency. ``StateDecimator`` passes one state per output period, the first
at or after each grid point ``k / rate_hz``, carrying the mean world acceleration of the samples since
the previous output. With IMU stamps on the output grid (a 1 kHz IMU and a 100 Hz feature rate), the
extractor then computes exactly what it computes from every state.
"""
from __future__ import annotations

import math

from hdi_detector.rosio.stamps import stamp_ns


class StateDecimator:
    """Chooses which estimator states to publish and the mean acceleration each one carries."""

    def __init__(self, rate_hz: float) -> None:
        """``rate_hz`` <= 0 passes every state (no decimation)."""
        if not math.isfinite(rate_hz):
            raise ValueError(f'state rate must be finite, got {rate_hz}')
        self.period_ns = int(round(1e9 / rate_hz)) if rate_hz > 0 else 0
        self._next_ns: int | None = None
        self._sum = [0.0, 0.0, 0.0]
        self._n = 0

    def reset(self) -> None:
        """Forget the grid position and the running sum (after a clock jump)."""
        self._next_ns = None
        self._sum = [0.0, 0.0, 0.0]
        self._n = 0

    def push(self, stamp_s: float, accel_world_mps2) -> tuple[float, float, float] | None:
        """Add one state; returns the acceleration to publish with it, or None when it is not published."""
        ax, ay, az = (float(v) for v in accel_world_mps2)
        if self.period_ns == 0:
            return ax, ay, az
        ns = stamp_ns(stamp_s)
        if self._next_ns is not None and ns < self._next_ns - self.period_ns:
            self.reset()  # time went back (a restarted simulator, a looped bag)
        self._sum[0] += ax
        self._sum[1] += ay
        self._sum[2] += az
        self._n += 1
        if self._next_ns is None:
            self._next_ns = -(-ns // self.period_ns) * self.period_ns  # first grid point at or after ns
        if ns < self._next_ns:
            return None
        n = self._n
        mean = (self._sum[0] / n, self._sum[1] / n, self._sum[2] / n)
        self._sum = [0.0, 0.0, 0.0]
        self._n = 0
        self._next_ns = (ns // self.period_ns + 1) * self.period_ns
        return mean
