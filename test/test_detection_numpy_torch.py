"""The vehicle's numpy detector against the torch step on the sample bags (the shipped default from its .npz
against the .pt training wrote; an ensemble too): the same class on every step and probabilities within 1e-6.

What is compared: the detector as the vehicle runs it (``backend='numpy'``, which computes in float64:
``streaming.NUMPY_STEP_DTYPE``) against the detector with ``backend='torch'`` (torch's float32 forward, one step
per call, as ``detector_node backend:=torch`` runs it), step by step over each bag's feature table; and the
numpy step against torch's forward run in float64 over the whole sequence (the exact arithmetic: ~1e-15).

Why float64 in numpy: both float32 implementations sit 5e-7 to 1e-6 from the exact result, each by its own
rounding (a different summation order in the matrix-vector products), so numpy float32 against torch float32
reached 1.2e-6 on the wind bag (3.6e-6 with an earlier default model); numpy in float64 leaves only torch's own
rounding (at most 8.4e-7 on the four bags with the current default).
"""
from __future__ import annotations

import numpy as np
import pytest

from conftest import REPO_ROOT
from hdi_detector.artifact import load_numpy_artifact
from hdi_detector.detection import StreamingDetector
from hdi_detector.pipeline import features_from_bag

torch = pytest.importorskip('torch')
torch.set_num_threads(1)

BAGS = sorted(p.parent for p in (REPO_ROOT / 'bags').glob('*/metadata.yaml'))
TOLERANCE = 1e-6


def _run(detector: StreamingDetector, table) -> tuple[np.ndarray, np.ndarray]:
    names = list(detector.feature_names)
    results = [detector.step(t, names, v) for t, v in zip(table.t_s, table.select(names))]
    assert all(r is not None for r in results)
    return (np.array([int(r.interaction) for r in results]), np.stack([r.probabilities for r in results]))


def _compare(numpy_art, torch_art, bag) -> None:
    table = features_from_bag(bag, numpy_art.feature_set, numpy_art.feature_rate_hz)
    assert len(table.t_s) > 500
    fast = StreamingDetector(numpy_art, numpy_art.meta.confirmation_steps, 0.1, backend='numpy')
    ref = StreamingDetector(torch_art, torch_art.meta.confirmation_steps, 0.1, backend='torch')
    assert (fast.backend, ref.backend) == ('numpy', 'torch')
    cls_np, p_np = _run(fast, table)
    cls_t, p_t = _run(ref, table)
    assert (cls_np == cls_t).all(), f'{bag.name}: {int((cls_np != cls_t).sum())} steps classified differently'
    worst = float(np.abs(p_np - p_t).max())
    assert worst <= TOLERANCE, f'{bag.name}: probabilities differ by up to {worst:.2e}'


@pytest.mark.parametrize('bag', BAGS, ids=[b.name for b in BAGS])
def test_numpy_step_equals_torch_in_float64_on_sample_bags(bag):
    """The same arithmetic: numpy's step and torch's LSTM, both in float64, agree within 1e-6 (to ~1e-12)."""
    from hdi_detector.detection.lstm_step import numpy_step
    from hdi_detector.artifact.pt import torch_artifact

    art = load_numpy_artifact()
    model = torch_artifact(art).model.double()
    table = features_from_bag(bag, art.feature_set, art.feature_rate_hz)
    x = art.normalise(table.select(list(art.feature_names)))
    step, state, logits = numpy_step(art.weights, art.architecture, dtype=np.float64), None, []
    for row in x:
        out, state = step(row, state)
        logits.append(out)
    p_np = _softmax(np.array(logits))
    with torch.no_grad():
        p_t = torch.softmax(model(torch.from_numpy(x)[None])[0][0], dim=-1).numpy()
    assert (p_np.argmax(axis=1) == p_t.argmax(axis=1)).all()
    assert float(np.abs(p_np - p_t).max()) <= 1e-12   # the same arithmetic, to float64 rounding


def _softmax(z: np.ndarray) -> np.ndarray:
    e = np.exp(z - z.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)


@pytest.mark.parametrize('bag', BAGS, ids=[b.name for b in BAGS])
def test_shipped_default_numpy_equals_torch_on_sample_bags(bag):
    from hdi_detector.artifact.meta import DEFAULT_ARTIFACT_PATH
    from hdi_detector.artifact.pt import load_artifact

    _compare(load_numpy_artifact(), load_artifact(DEFAULT_ARTIFACT_PATH), bag)


def test_ensemble_numpy_equals_torch(tmp_path):
    """An ensemble of seeds (what ``train --ensemble`` writes) runs in numpy too, with the same numbers."""
    from hdi_detector.testing.random_model import random_model
    from hdi_detector.artifact.pt import load_artifact, save_artifact
    from hdi_detector.artifact.network import HdiEnsemble

    base = load_numpy_artifact()
    rng = np.random.default_rng(11)
    members = [random_model(len(base.feature_names), len(base.class_names), rng, layers=k, units=24, dense_units=12)
               for k in (1, 2)]
    path = save_artifact(tmp_path / 'ens.pt', HdiEnsemble(members).eval(), base.meta)
    _compare(load_numpy_artifact(path), load_artifact(path), REPO_ROOT / 'bags' / 'pull')
