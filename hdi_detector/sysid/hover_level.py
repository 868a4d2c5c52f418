"""Hover motor command level: the rolling mean of the mean motor command while hovering.

The motor features (motor_cw, motor_ccw) of a platform carrying a payload sit at its own, higher hover
command (0.656 against 0.552 on the simulator profiles); tools/g_event_eval.py shows that a detector trained on
qdrone fails on qdrone_payload until those features are expressed relative to the hover level, and that
G on z_error_m alone does not change that. The node measures this level before each MRFT run.
"""
from __future__ import annotations

import math
from collections import deque


class HoverMotorLevel:
    """Mean over the last ``window_s`` of (u1 + u2 + u3 + u4) / 4, fed in stamp order."""

    def __init__(self, window_s: float = 1.0) -> None:
        if not window_s > 0:
            raise ValueError(f'window_s must be > 0, got {window_s}')
        self.window_s = float(window_s)
        self._samples: deque[tuple[float, float]] = deque()
        self._sum = 0.0
        self.rejected = 0

    def add(self, stamp_s: float, commands) -> None:
        """One MotorCommands sample; non-finite or out-of-order samples are counted and dropped."""
        vals = [float(c) for c in commands]
        m = sum(vals) / len(vals) if vals else math.nan
        if not (math.isfinite(stamp_s) and math.isfinite(m)) or (self._samples and stamp_s < self._samples[-1][0]):
            self.rejected += 1
            return
        self._samples.append((stamp_s, m))
        self._sum += m
        while self._samples and self._samples[0][0] < stamp_s - self.window_s:
            self._sum -= self._samples.popleft()[1]

    def reset(self) -> None:
        """Forget the window (e.g. while the relay drives the motors)."""
        self._samples.clear()
        self._sum = 0.0

    @property
    def level(self) -> float:
        """Mean command over the window (nan when empty)."""
        return self._sum / len(self._samples) if self._samples else math.nan

    @property
    def span_s(self) -> float:
        """Time covered by the window."""
        return self._samples[-1][0] - self._samples[0][0] if len(self._samples) > 1 else 0.0
