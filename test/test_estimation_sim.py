"""Estimator accuracy on the simulator against its ground truth (accuracy bounds of issue 4, not timing).

Bounds: roll/pitch RMS < 1 deg in hover, < 3 deg during a pull, a twist, a push and 3 m/s wind; yaw RMS < 2 deg with
mocap (also through mocap dropouts). The first second (attitude initialisation transient) is left out.
"""
from __future__ import annotations

import numpy as np
import pytest

from hdi_detector.testing.estimator_accuracy import ACCURACY_SCENARIOS, SETTLE_S, flight_accuracy
from hdi_detector.sim import run_scenario

TILT_BOUND_DEG = {'hover': 1.0, 'hover_mocap_dropouts': 1.0}  # the others: 3 deg
YAW_BOUND_DEG = 2.0


@pytest.mark.parametrize('name', list(ACCURACY_SCENARIOS))
def test_attitude_accuracy_on_simulator(name: str) -> None:
    log = run_scenario(ACCURACY_SCENARIOS[name], seed=1)
    acc = flight_accuracy(log)
    print(f'{name}: roll/pitch/yaw RMS {acc.rpy_rms_deg.round(3)} deg, position {acc.position_rms_m * 1e3:.2f} mm, '
          f'velocity {acc.velocity_rms_mps * 1e2:.2f} cm/s')
    assert acc.n_compared > 0.9 * np.sum(log.truth.stamp_s >= SETTLE_S)  # truth stamps coincide with IMU stamps
    tilt_bound = TILT_BOUND_DEG.get(name, 3.0)
    assert acc.rpy_rms_deg[0] < tilt_bound and acc.rpy_rms_deg[1] < tilt_bound
    assert acc.rpy_rms_deg[2] < YAW_BOUND_DEG
    assert acc.position_rms_m < 0.005 and acc.velocity_rms_mps < 0.03
    assert sum(acc.estimator.rejections.values()) == 0  # clean sensor streams: nothing to reject
    if name == 'hover_mocap_dropouts':
        # 50 ms dropouts (up to 0.1 s where two overlap): the output reports how stale mocap got.
        assert acc.estimates.mocap_age_s.max() > 0.045


def test_accuracy_holds_over_seeds() -> None:
    """Hover tilt error is mostly the accelerometer's turn-on bias (unobservable to Madgwick): check other draws."""
    worst = max(flight_accuracy(run_scenario(ACCURACY_SCENARIOS['hover'], seed=s)).rpy_rms_deg[:2].max()
                for s in (2, 3, 4))
    assert worst < 1.0
