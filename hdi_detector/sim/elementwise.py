"""The few math functions the simulator's step uses, on Python floats (one flight) or numpy arrays (a batch).

Every part of the step (vehicle dynamics, actuators, controller, sensors) is written once on plain
numbers and receives one of these two namespaces: :class:`ScalarMath` (``math`` on floats, tens of
microseconds per step in CPython) for :class:`~hdi_detector.sim.simulator.Simulator`, :class:`ArrayMath`
(numpy ufuncs, one element per flight) for :class:`~hdi_detector.sim.simulator.BatchSimulator`.
"""
from __future__ import annotations

import math

import numpy as np


class ScalarMath:
    """Math on Python floats (one flight)."""

    atan2 = staticmethod(math.atan2)
    sin = staticmethod(math.sin)
    cos = staticmethod(math.cos)
    sqrt = staticmethod(math.sqrt)
    asin = staticmethod(math.asin)

    @staticmethod
    def clip(x: float, lo: float, hi: float) -> float:
        """``x`` limited to [lo, hi]."""
        return lo if x < lo else hi if x > hi else x

    @staticmethod
    def at_least(x: float, lo: float) -> float:
        """``max(x, lo)``."""
        return x if x > lo else lo


class ArrayMath:
    """The same operations elementwise on numpy arrays (a batch of flights)."""

    atan2, sin, cos, sqrt, asin = map(staticmethod, (np.arctan2, np.sin, np.cos, np.sqrt, np.arcsin))

    @staticmethod
    def clip(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
        """``x`` limited to [lo, hi] elementwise."""
        return np.minimum(np.maximum(x, lo), hi)

    @staticmethod
    def at_least(x: np.ndarray, lo: float) -> np.ndarray:
        """Elementwise ``max(x, lo)``."""
        return np.maximum(x, lo)
