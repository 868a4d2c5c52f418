"""StreamingDetector: streaming equals batch, gap reset, rejected input, configuration errors."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from hdi_detector.detection import DetectorConfigError, StreamingDetector
from hdi_detector.testing.windowed_detector import WindowedDetector
from hdi_detector.testing.random_model import random_artifact
from hdi_detector.features.definitions import FEATURE_SETS
from hdi_detector.interactions import Interaction
from hdi_detector.artifact.pt import load_artifact

RATE_HZ = 250.0
DT_S = 1.0 / RATE_HZ
NAMES = list(FEATURE_SETS['six_ez'])


@pytest.fixture(scope='module')
def artifact(tmp_path_factory):
    path = random_artifact(tmp_path_factory.mktemp('art') / 'rand.pt', np.random.default_rng(42),
                           layers=2, units=24, dense_units=12, feature_rate_hz=RATE_HZ)
    return load_artifact(path)


def _features(n_steps: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.normal(0.0, 1.0, (n_steps, len(NAMES))).cumsum(axis=0) * 0.1


def _stream(det: StreamingDetector, values: np.ndarray, t0_s: float = 0.0):
    return [det.step(t0_s + k * DT_S, NAMES, v) for k, v in enumerate(values)]


@pytest.mark.parametrize('backend', ['numpy', 'torch'])
def test_streaming_equals_batch_and_full_window(artifact, backend):
    values = _features(120)
    det = StreamingDetector(artifact, confirmation_steps=5, max_gap_s=0.1, feature_names=NAMES, backend=backend)
    assert det.backend == backend
    streamed = np.array([r.probabilities for r in _stream(det, values)])
    batch = artifact.predict_proba(values)  # the model run once over the whole sequence
    np.testing.assert_allclose(streamed, batch, atol=1e-5)
    np.testing.assert_allclose(streamed.sum(axis=1), 1.0, atol=1e-5)
    # Recomputing a window that holds the whole history every step gives the same numbers too.
    win = WindowedDetector(artifact, window_steps=len(values))
    windowed = np.array([win.step(v) for v in values])
    np.testing.assert_allclose(streamed, windowed, atol=1e-5)
    # A shorter window forgets the start, so it differs once the window is full: streaming is not a window.
    short = WindowedDetector(artifact, window_steps=10)
    short_out = np.array([short.step(v) for v in values])
    np.testing.assert_allclose(short_out[:10], streamed[:10], atol=1e-5)
    assert not np.allclose(short_out[40:], streamed[40:], atol=1e-5)


def test_results_carry_class_and_confirmation(artifact):
    det = StreamingDetector(artifact, confirmation_steps=3, max_gap_s=0.1)
    results = _stream(det, _features(60))
    assert det.steps == 60
    for r in results:
        assert r.interaction == Interaction.from_label(r.class_names[int(np.argmax(r.probabilities))])
        assert r.confirmed == (r.interaction != Interaction.NONE and r.consecutive_steps >= 3)
        assert r.probabilities.dtype == np.float32
    # Consecutive counts follow the per-step argmax exactly as the pure filter defines them.
    cls = [int(r.interaction) for r in results]
    for k in range(1, len(cls)):
        expected = results[k - 1].consecutive_steps + 1 if cls[k] == cls[k - 1] else 1
        assert results[k].consecutive_steps == expected
    assert sum(r.newly_confirmed for r in results) == sum(
        1 for k, r in enumerate(results) if r.confirmed and (k == 0 or not results[k - 1].confirmed))


def test_gap_resets_state_and_says_why(artifact):
    values = _features(80)
    det = StreamingDetector(artifact, confirmation_steps=2, max_gap_s=0.05)
    first = _stream(det, values[:40])
    assert all(r.reset_reason is None for r in first)
    # 0.2 s of silence, then the second half: it must equal a fresh detector on the second half.
    second = _stream(det, values[40:], t0_s=40 * DT_S + 0.2)
    assert second[0].reset_reason is not None and 'gap' in second[0].reset_reason
    assert second[0].consecutive_steps == 1
    assert all(r.reset_reason is None for r in second[1:])
    assert det.resets['gap'] == 1
    fresh = _stream(StreamingDetector(artifact, confirmation_steps=2, max_gap_s=0.05), values[40:])
    np.testing.assert_allclose([r.probabilities for r in second], [r.probabilities for r in fresh], atol=1e-6)
    # A gap shorter than max_gap_s (a few dropped steps) carries on without a reset.
    r = det.step(det.last_stamp_s + 5 * DT_S, NAMES, values[0])
    assert r.reset_reason is None


def test_time_backwards_resets_and_manual_reset(artifact):
    det = StreamingDetector(artifact, confirmation_steps=2, max_gap_s=0.05)
    _stream(det, _features(10), t0_s=100.0)
    r = det.step(1.0, NAMES, _features(1)[0])
    assert r is not None and 'back' in r.reset_reason
    det.reset('new flight')
    assert det.step(2.0, NAMES, _features(1)[0]).reset_reason == 'new flight'


def test_bad_steps_rejected_counted_and_leave_state_alone(artifact):
    values = _features(30)
    det = StreamingDetector(artifact, confirmation_steps=2, max_gap_s=0.1)
    ref = StreamingDetector(artifact, confirmation_steps=2, max_gap_s=0.1)
    kept = []
    for k, v in enumerate(values):
        t = k * DT_S
        if k == 10:
            nan = v.copy()
            nan[3] = math.nan
            assert det.step(t - 0.5 * DT_S, NAMES, nan) is None
            inf = v.copy()
            inf[0] = math.inf
            assert det.step(t - 0.5 * DT_S, NAMES, inf) is None
            assert det.step(t - 0.5 * DT_S, NAMES[::-1], v) is None       # names out of order
            assert det.step(t - 0.5 * DT_S, NAMES[:-1], v[:-1]) is None   # a feature missing
            assert det.step(t - 0.5 * DT_S, NAMES, v[:-1]) is None        # values too short
            assert det.step(t - DT_S, NAMES, v) is None                   # duplicate stamp
            assert det.step(math.nan, NAMES, v) is None
        kept.append(det.step(t, NAMES, v))
    expected = _stream(ref, values)
    np.testing.assert_array_equal([r.probabilities for r in kept], [r.probabilities for r in expected])
    assert [r.consecutive_steps for r in kept] == [r.consecutive_steps for r in expected]
    assert det.rejections == {'non_finite': 3, 'names_mismatch': 2, 'wrong_length': 1,
                              'stamp_not_increasing': 1}
    assert det.steps == 30


def test_configuration_errors_are_clear(artifact):
    with pytest.raises(DetectorConfigError, match='feature order differs'):
        StreamingDetector(artifact, 3, 0.1, feature_names=NAMES[::-1])
    with pytest.raises(DetectorConfigError, match=r"missing \['z_error_m'\]"):
        StreamingDetector(artifact, 3, 0.1, feature_names=NAMES[:-1])
    with pytest.raises(DetectorConfigError, match='max_gap_s must exceed one feature step'):
        StreamingDetector(artifact, 3, DT_S / 2)
    with pytest.raises(ValueError, match='confirmation steps'):
        StreamingDetector(artifact, 0, 0.1)
    det = StreamingDetector(artifact, 3, 0.1)
    assert det.check_stream(NAMES, 'six_ez', RATE_HZ) is None
    assert 'rate' in det.check_stream(NAMES, 'six_ez', 100.0)
    assert 'feature set' in det.check_stream(NAMES, 'six', RATE_HZ)
    assert 'differ' in det.check_stream(NAMES[:6], 'six', RATE_HZ)


def test_one_thread_and_backend_choice(artifact):
    assert StreamingDetector(artifact, 3, 0.1).backend == 'numpy'  # auto: a plain HdiLstm
    torch.set_num_threads(2)
    assert StreamingDetector(artifact, 3, 0.1, backend='torch').backend == 'torch'
    assert torch.get_num_threads() == 1  # the torch step runs on one thread
    with pytest.raises(DetectorConfigError, match='backend'):
        StreamingDetector(artifact, 3, 0.1, backend='onnx')


def test_numpy_step_equals_torch_for_stacked_layers(tmp_path):
    from hdi_detector.detection.lstm_step import NumpyLstmStep
    from hdi_detector.artifact.pt import numpy_weights

    art = load_artifact(random_artifact(tmp_path / 'deep.pt', np.random.default_rng(9), layers=3, units=40,
                                        dense_units=20))
    step = NumpyLstmStep(numpy_weights(art.model), art.model.architecture())
    values = art.normalise(_features(50)).astype(np.float32)
    state, logits = None, []
    for v in values:
        out, state = step(v, state)
        logits.append(out)
    with torch.no_grad():
        ref, (h, c) = art.model(torch.from_numpy(values)[None])
    np.testing.assert_allclose(np.array(logits), ref[0].numpy(), atol=1e-5)
    np.testing.assert_allclose(np.array([s[0] for s in state]), h[:, 0].numpy(), atol=1e-5)
    np.testing.assert_allclose(np.array([s[1] for s in state]), c[:, 0].numpy(), atol=1e-5)
    with pytest.raises(ValueError, match='not HdiLstm'):
        numpy_weights(torch.nn.Linear(2, 2))
