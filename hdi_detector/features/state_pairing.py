"""Pair the estimator's two state topics (odom and state/accel_world) by header stamp, in stamp order.

The estimator publishes both for every accepted IMU sample with the same stamp; the feature node needs
them together as one state. The two topics arrive through separate subscriptions, so one may run ahead of
the other: completed pairs are released in stamp order, and an incomplete pair (a lost message) is given
up, counted, once a later pair is ``max_wait_s`` newer than it. Pure logic, tested without rclpy.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hdi_detector.rosio.stamps import stamp_ns


@dataclass(frozen=True)
class PairedState:
    """One estimator state rebuilt from odom + accel_world (duck-types EstimatorOutput for the extractor)."""

    stamp_s: float
    q_wxyz: np.ndarray
    position_m: np.ndarray
    accel_world_mps2: np.ndarray


class StatePairer:
    """Matches odom and accel samples with equal stamps and releases complete states in stamp order."""

    def __init__(self, max_wait_s: float = 0.02, max_pending: int = 256) -> None:
        self.max_wait_ns = int(round(max_wait_s * 1e9))
        self.max_pending = max_pending
        self._pending: dict[int, dict] = {}
        self._released_ns = -1
        self.dropped = 0
        """Halves discarded without a partner (a lost message) or arriving after their turn."""

    def add_odom(self, stamp_s: float, position_m, q_wxyz) -> list[PairedState]:
        """Add the pose half (position ENU, q [w, x, y, z]); returns the states now complete, in order."""
        return self._add(stamp_s, 'odom', (np.asarray(position_m, float), np.asarray(q_wxyz, float)))

    def add_accel(self, stamp_s: float, accel_world_mps2) -> list[PairedState]:
        """Add the acceleration half (ENU, gravity removed); returns the states now complete, in order."""
        return self._add(stamp_s, 'accel', np.asarray(accel_world_mps2, float))

    def _add(self, stamp_s: float, kind: str, value) -> list[PairedState]:
        key = stamp_ns(stamp_s)
        if key <= self._released_ns:
            self.dropped += 1  # its turn has passed (its partner was given up on)
            return []
        self._pending.setdefault(key, {})[kind] = value
        return self._release()

    def _release(self) -> list[PairedState]:
        out = []
        keys = sorted(self._pending)
        complete = [k for k in keys if len(self._pending[k]) == 2]
        newest_complete = complete[-1] if complete else None
        for k in keys:
            entry = self._pending[k]
            if len(entry) == 2:
                p, q = entry['odom']
                out.append(PairedState(stamp_s=k * 1e-9, q_wxyz=q, position_m=p, accel_world_mps2=entry['accel']))
            elif (newest_complete is not None and newest_complete - k > self.max_wait_ns) or \
                    len(self._pending) > self.max_pending:
                self.dropped += 1  # give up on the missing half
            else:
                break
            del self._pending[k]
            self._released_ns = k
        return out
