"""HdiLstm streaming equivalence and the artifact round trip / error paths."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from hdi_detector.features.definitions import FEATURE_SETS
from hdi_detector.artifact.meta import ArtifactError, ArtifactMeta
from hdi_detector.artifact.pt import load_artifact, save_artifact
from hdi_detector.artifact.network import HdiLstm

torch.set_num_threads(1)


def _meta(n_classes: int = 2, feature_set: str = 'six', **kw) -> ArtifactMeta:
    names = FEATURE_SETS[feature_set]
    d = dict(feature_names=names, feature_set=feature_set, feature_rate_hz=100.0,
             norm_mean=tuple(0.1 * i for i in range(len(names))), norm_std=tuple(1.0 + i for i in range(len(names))),
             class_names=('none', 'pull', 'twist', 'push', 'wind')[:n_classes] if n_classes != 2 else ('none', 'twist'),
             model_id='test-model', version='0.0.1', platform_params={'k_eq': 0.1415, 't1_s': 0.2776})
    d.update(kw)
    return ArtifactMeta(**d)


def test_streaming_equals_batch():
    torch.manual_seed(0)
    model = HdiLstm(6, 5, layers=2, units=16, dense_units=8).eval()
    x = torch.randn(1, 40, 6)
    with torch.no_grad():
        full, _ = model(x)
        state = None
        steps = []
        for t in range(40):
            out, state = model(x[:, t:t + 1], state)
            steps.append(out)
    assert torch.allclose(full, torch.cat(steps, dim=1), atol=1e-6)
    assert full.shape == (1, 40, 5)


def test_model_rejects_bad_shapes():
    model = HdiLstm(4, 2, units=8, dense_units=4)
    with pytest.raises(ValueError):
        model(torch.zeros(1, 3, 5))
    with pytest.raises(ValueError):
        HdiLstm(0, 2)


def test_artifact_round_trip(tmp_path):
    torch.manual_seed(1)
    model = HdiLstm(6, 2, layers=1, units=8, dense_units=4)
    path = save_artifact(tmp_path / 'm.pt', model, _meta())
    assert path.with_suffix('.json').is_file()
    art = load_artifact(path)
    assert art.feature_names == FEATURE_SETS['six'] and art.class_names == ('none', 'twist')
    assert art.feature_rate_hz == 100.0 and art.platform_params['k_eq'] == pytest.approx(0.1415)
    x = torch.randn(1, 10, 6)
    with torch.no_grad():
        assert torch.allclose(model(x)[0], art.model(x)[0])
    raw = np.ones((3, 6))
    np.testing.assert_allclose(art.normalise(raw)[0], (1.0 - art.norm_mean) / art.norm_std)
    assert art.predict_proba(raw).shape == (3, 2)


def test_artifact_errors(tmp_path):
    model = HdiLstm(6, 2, units=8, dense_units=4)
    with pytest.raises(ArtifactError, match='not found'):
        load_artifact(tmp_path / 'missing.pt')
    garbage = tmp_path / 'garbage.pt'
    garbage.write_bytes(b'not a torch file at all')
    with pytest.raises(ArtifactError, match='garbage.pt'):
        load_artifact(garbage)
    good = save_artifact(tmp_path / 'good.pt', model, _meta())
    truncated = tmp_path / 'trunc.pt'
    truncated.write_bytes(good.read_bytes()[:200])
    with pytest.raises(ArtifactError):
        load_artifact(truncated)
    with pytest.raises(ArtifactError, match='outputs'):
        save_artifact(tmp_path / 'x.pt', HdiLstm(6, 3, units=8, dense_units=4), _meta())
    with pytest.raises(ArtifactError, match='std'):
        _meta(norm_std=(1.0, 0.0, 1.0, 1.0, 1.0, 1.0)).validate()
    with pytest.raises(ArtifactError, match='unknown class'):
        _meta(class_names=('none', 'hug')).validate()
    # A well-formed file whose weights do not fit its architecture.
    blob = torch.load(good, weights_only=True)
    blob['architecture']['units'] = 9
    torch.save(blob, tmp_path / 'mismatch.pt')
    with pytest.raises(ArtifactError, match='weights do not match'):
        load_artifact(tmp_path / 'mismatch.pt')
    blob['format_version'] = 99
    torch.save(blob, tmp_path / 'future.pt')
    with pytest.raises(ArtifactError, match='version'):
        load_artifact(tmp_path / 'future.pt')
