"""Input checks of the release path, without rclpy: stamps both ways, plausibility limits, the LSTM state."""
from __future__ import annotations

import math

import numpy as np
import pytest

from hdi_detector.detection import StreamingDetector
from hdi_detector.testing.random_model import random_artifact
from hdi_detector.features.definitions import FEATURE_SETS
from hdi_detector.input_checks import (FUTURE, NONFINITE, NONFINITE_STAMP, OUT_OF_RANGE, STALE, WRONG_LENGTH,
                                       CheckedInput, Limits, StampGuard, check_features, check_motors,
                                       check_quaternion, check_vector, feature_bounds)
from hdi_detector.artifact.pt import load_artifact

NAMES = list(FEATURE_SETS['six_ez'])


@pytest.mark.parametrize('stamp_s, reason', [
    (100.0, ''), (100.05, ''), (99.5, ''),           # within the tolerance / age
    (100.2, FUTURE), (1100.0, FUTURE),               # a jump ahead, far future
    (98.0, STALE), (0.0, STALE), (-5.0, STALE),      # old, zero, negative
    (math.nan, NONFINITE_STAMP), (math.inf, NONFINITE_STAMP)])
def test_stamp_guard_both_ways(stamp_s: float, reason: str) -> None:
    assert StampGuard(max_future_s=0.1, max_age_s=1.0).check(stamp_s, now_s=100.0) == reason


def test_stamp_guard_follows_the_clock_and_counts() -> None:
    """A clock that jumps: what was fresh becomes stale, what was future becomes fresh; counted per input."""
    check = CheckedInput('odom', StampGuard(0.1, 1.0))
    assert not check.stamp_ok(10.0, now_s=5.0) and check.stamp_ok(10.0, now_s=10.0)
    assert not check.stamp_ok(10.0, now_s=20.0)
    assert dict(check.rejections) == {'odom.future_stamp': 1, 'odom.stale_stamp': 1}
    assert check.last_reason == 'odom.stale_stamp'
    with pytest.raises(ValueError, match='max_future_s'):
        StampGuard(max_future_s=0.0)
    with pytest.raises(ValueError, match='max_age_s'):
        StampGuard(max_age_s=math.nan)


@pytest.mark.parametrize('u, reason', [
    ([0.0, 0.5, 1.0, 0.2], ''), ([1e30, 0.5, 0.5, 0.5], OUT_OF_RANGE), ([-0.01, 0.5, 0.5, 0.5], OUT_OF_RANGE),
    ([1.01, 0.5, 0.5, 0.5], OUT_OF_RANGE), ([math.nan, 0.5, 0.5, 0.5], NONFINITE),
    ([math.inf, 0.5, 0.5, 0.5], NONFINITE), ([1e308, 1e308, 0.5, 0.5], NONFINITE), ([0.5] * 3, WRONG_LENGTH)])
def test_motor_commands_in_zero_one(u, reason: str) -> None:
    assert check_motors(u, Limits()) == reason


def test_vectors_quaternions_features() -> None:
    lim = Limits()
    assert check_vector((0.0, 0.0, 1.0), lim.position_abs_m) == ''
    assert check_vector((0.0, 0.0, 1e300), lim.position_abs_m) == OUT_OF_RANGE
    assert check_vector((0.0, -3e38, 0.0), lim.position_abs_m) == OUT_OF_RANGE
    assert check_vector((0.0, math.nan, 0.0), lim.position_abs_m) == NONFINITE
    assert check_quaternion((1.0, 0.0, 0.0, 0.0), lim) == ''
    assert check_quaternion((0.0, 0.0, 0.0, 0.0), lim) == OUT_OF_RANGE
    lo, hi = feature_bounds([0.0, 1.0], [1.0, 0.1], lim)
    assert lo == [-1000.0, -99.0] and hi == [1000.0, 101.0]
    assert check_features([5.0, 1.0], lo, hi) == ''
    assert check_features([5.0, 1e300], lo, hi) == OUT_OF_RANGE
    assert check_features([5.0], lo, hi) == WRONG_LENGTH
    with pytest.raises(ValueError, match='motor range'):
        Limits(motor_min=1.0, motor_max=0.0)


@pytest.fixture(scope='module')
def artifact(tmp_path_factory):
    return load_artifact(random_artifact(tmp_path_factory.mktemp('art') / 'r.pt', np.random.default_rng(4),
                                         units=8, dense_units=4))


@pytest.mark.parametrize('backend', ['numpy', 'torch'])
def test_detector_state_never_nan(artifact, backend: str) -> None:
    """A 1e300 feature is rejected before the LSTM; a state that became NaN anyway is caught on the very step,
    reset and counted, and the next step runs from the zero state with finite probabilities."""
    rng = np.random.default_rng(1)
    det = StreamingDetector(artifact, confirmation_steps=3, max_gap_s=0.1, backend=backend)
    x = rng.normal(0.0, 1.0, (10, len(NAMES)))
    for k in range(5):
        assert det.step(k * 0.004, NAMES, x[k]) is not None
    huge = x[5].copy()
    huge[2] = 1e300
    assert det.step(5 * 0.004, NAMES, huge) is None and det.rejections['out_of_range'] == 1
    # Corrupt the carried state directly (as a NaN would, had it got in).
    if backend == 'numpy':
        det._state = [(np.full_like(h, np.nan), c) for h, c in det._state]
    else:
        h, c = det._state
        det._state = (h * math.nan, c)
    assert det.step(6 * 0.004, NAMES, x[6]) is None
    assert det.rejections['non_finite_state'] == 1 and det.resets['non_finite_state'] == 1
    r = det.step(7 * 0.004, NAMES, x[7])
    assert r is not None and np.isfinite(r.probabilities).all() and 'not finite' in r.reset_reason
    ref = StreamingDetector(artifact, confirmation_steps=3, max_gap_s=0.1, backend=backend)
    np.testing.assert_allclose(r.probabilities, ref.step(0.0, NAMES, x[7]).probabilities, atol=1e-6)
