"""The torch-free artifact (.npz + metadata): round trip, refusals naming the file, the bounds checked before
allocating, the shipped defaults in step with their .pt, and the metadata readers the onboard nodes use."""
from __future__ import annotations

import json
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest

from hdi_detector.artifact import (DEFAULT_NPZ_PATH, ArtifactError, ArtifactMeta, load_numpy_artifact, read_meta,
                                   save_numpy_artifact)
from hdi_detector.artifact.meta import MAX_UNITS, expected_shapes, read_header
from hdi_detector.artifact.npz import HEADER_KEY, weights_digest
from hdi_detector.features.definitions import FEATURE_SETS

NAMES = FEATURE_SETS['six_ez']
CLASSES = ('none', 'pull', 'twist', 'push', 'wind')


def _meta(**kw) -> ArtifactMeta:
    d = dict(feature_names=NAMES, feature_set='six_ez', feature_rate_hz=100.0,
             norm_mean=tuple(0.1 * i for i in range(len(NAMES))), norm_std=tuple(1.0 + i for i in range(len(NAMES))),
             class_names=CLASSES, model_id='npz-test', version='0.0.1', platform_params={'k_eq': 0.14, 't_s': 0.28})
    d.update(kw)
    return ArtifactMeta(**d)


def _arch(units: int = 8, layers: int = 1, dense_units: int = 4) -> dict:
    return {'n_features': len(NAMES), 'n_classes': len(CLASSES), 'layers': layers, 'units': units,
            'dense_units': dense_units, 'dropout': 0.0}


def _weights(arch: dict, rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {k: rng.uniform(-0.3, 0.3, s).astype(np.float32) for k, s in expected_shapes(arch).items()}


@pytest.fixture
def good(tmp_path) -> Path:
    arch = _arch()
    return save_numpy_artifact(tmp_path / 'good.npz', _weights(arch, np.random.default_rng(0)), arch, _meta())


def _rewrite(src: Path, dst: Path, header: dict | None = None, arrays: dict | None = None) -> Path:
    """A copy of ``src`` with its JSON header and/or some arrays replaced (written as np.savez writes)."""
    with np.load(src, allow_pickle=False) as z:
        members = {k: z[k] for k in z.files}
    if header is not None:
        members[HEADER_KEY] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    members.update(arrays or {})
    np.savez(dst, **members)
    return dst


def _header(path: Path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return json.loads(z[HEADER_KEY].tobytes())


def test_round_trip_and_metadata_without_weights(good):
    art = load_numpy_artifact(good)
    assert art.meta == _meta() and art.path == good
    assert set(art.weights) == set(expected_shapes(_arch()))
    assert all(a.dtype == np.float32 for a in art.weights.values())
    assert art.weights_sha256 == weights_digest(art.weights) == read_header(good).weights_sha256
    assert read_meta(good) == _meta()
    np.testing.assert_allclose(art.normalise(np.ones((2, len(NAMES))))[0], (1.0 - art.norm_mean) / art.norm_std)


def test_missing_garbage_and_truncated_files_name_the_file(tmp_path, good):
    with pytest.raises(ArtifactError, match='missing.npz: model artifact not found'):
        load_numpy_artifact(tmp_path / 'missing.npz')
    garbage = tmp_path / 'garbage.npz'
    garbage.write_bytes(b'not a zip file at all')
    with pytest.raises(ArtifactError, match='garbage.npz: not a readable model artifact'):
        load_numpy_artifact(garbage)
    with pytest.raises(ArtifactError, match='garbage.npz'):
        read_meta(garbage)
    data = good.read_bytes()
    for cut in (100, len(data) // 2, len(data) - 30):
        trunc = tmp_path / f'trunc{cut}.npz'
        trunc.write_bytes(data[:cut])
        with pytest.raises(ArtifactError, match=f'trunc{cut}.npz'):
            load_numpy_artifact(trunc)


def test_flipped_weight_bytes_are_caught(tmp_path, good):
    with zipfile.ZipFile(good) as zf:
        info = zf.getinfo('lstm.weight_hh_l0.npy')
    data = bytearray(good.read_bytes())
    # Inside the member's data: past its local header (30 bytes + name) and its .npy header (128 bytes).
    data[info.header_offset + 30 + len(info.filename) + 200] ^= 0xFF
    bad = tmp_path / 'flipped.npz'
    bad.write_bytes(bytes(data))
    with pytest.raises(ArtifactError, match='flipped.npz'):
        load_numpy_artifact(bad)


def test_mismatched_files_are_refused(tmp_path, good):
    h = _header(good)
    wrong_units = dict(h, architecture=dict(h['architecture'], units=9))
    with pytest.raises(ArtifactError, match=r'units9.npz: weight lstm\..* architecture needs'):
        load_numpy_artifact(_rewrite(good, tmp_path / 'units9.npz', wrong_units))
    missing = _rewrite(good, tmp_path / 'two_layers.npz', dict(h, architecture=dict(h['architecture'], layers=2)))
    with pytest.raises(ArtifactError, match='two_layers.npz: weights do not match the architecture'):
        load_numpy_artifact(missing)
    wrong_classes = dict(h, meta=dict(h['meta'], class_names=['none', 'pull']))
    with pytest.raises(ArtifactError, match='classes.npz: network has .* outputs'):
        read_meta(_rewrite(good, tmp_path / 'classes.npz', wrong_classes))
    with pytest.raises(ArtifactError, match='version.npz: artifact format version 7'):
        load_numpy_artifact(_rewrite(good, tmp_path / 'version.npz', dict(h, format_version=7)))
    with pytest.raises(ArtifactError, match='float64.npz: weight head.bias is float64'):
        load_numpy_artifact(_rewrite(good, tmp_path / 'float64.npz', arrays={'head.bias': np.zeros(5)}))
    nan = {'head.bias': np.array([0, 0, np.nan, 0, 0], dtype=np.float32)}
    with pytest.raises(ArtifactError, match='nan.npz: weights'):
        load_numpy_artifact(_rewrite(good, tmp_path / 'nan.npz', arrays=nan))
    other = {'head.bias': np.ones(5, dtype=np.float32)}  # well-formed, but not the weights the header's digest names
    with pytest.raises(ArtifactError, match='digest.npz: weights do not match the digest'):
        load_numpy_artifact(_rewrite(good, tmp_path / 'digest.npz', arrays=other))
    with pytest.raises(ArtifactError, match='std'):
        save_numpy_artifact(tmp_path / 'x.npz', _weights(_arch(), np.random.default_rng(1)), _arch(),
                            _meta(norm_std=(1.0,) * 6 + (0.0,)))


def test_a_huge_claimed_network_is_refused_before_allocating(tmp_path, good):
    h = _header(good)
    huge = _rewrite(good, tmp_path / 'huge.npz', dict(h, architecture=dict(h['architecture'], units=200000)))
    # Within the bounds, but .npy headers claiming a 16 GB array where the data is a few bytes.
    lying = tmp_path / 'lying.npz'
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(lying, 'w') as dst:
        for name in src.namelist():
            dst.writestr(name, _npy_header_bytes((32, 8), extra_rows=10**9 // 2) if name == 'lstm.weight_hh_l0.npy'
                         else src.read(name))
    tracemalloc.start()
    try:
        with pytest.raises(ArtifactError, match=f'huge.npz: architecture units=200000 is outside \\[1, {MAX_UNITS}\\]'):
            load_numpy_artifact(huge)
        with pytest.raises(ArtifactError, match='huge.npz'):
            read_meta(huge)
        with pytest.raises(ArtifactError, match='lying.npz'):
            load_numpy_artifact(lying)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 20 * 1024 * 1024, f'{peak / 1e6:.0f} MB allocated while refusing'


def _npy_header_bytes(shape: tuple[int, int], extra_rows: int) -> bytes:
    """A .npy header claiming (rows + extra_rows, cols) float32, followed by one row of data."""
    import io

    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {'descr': '<f4', 'fortran_order': False,
                                               'shape': (shape[0] + extra_rows, shape[1])})
    return buf.getvalue() + b'\0' * 4 * shape[1]


def test_pt_paths_resolve_to_the_npz_beside_them(tmp_path, good):
    pt = tmp_path / 'good.pt'
    pt.write_bytes(b'a torch file the vehicle never opens')
    assert load_numpy_artifact(pt).path == good  # the .npz beside it
    assert read_meta(pt) == _meta()
    # A side-car recording other weights: the .npz is a stale export.
    side = dict(_header(good), weights_sha256='0' * 64)
    pt.with_suffix('.json').write_text(json.dumps(side))
    with pytest.raises(ArtifactError, match='good.npz: its weights differ from those good.json records'):
        load_numpy_artifact(pt)
    alone = tmp_path / 'alone.pt'
    alone.write_bytes(b'x')
    with pytest.raises(ArtifactError, match='alone.pt: no numpy weights beside it .*export-npz'):
        load_numpy_artifact(alone)
    with pytest.raises(ArtifactError, match='alone.pt: no torch-free metadata beside it'):
        read_meta(alone)


def test_shipped_default_is_an_npz_readable_without_torch():
    art = load_numpy_artifact()
    assert art.path == DEFAULT_NPZ_PATH and art.model_id
    assert read_meta() == art.meta == read_header(DEFAULT_NPZ_PATH.with_suffix('.json')).meta
    assert read_header(DEFAULT_NPZ_PATH.with_suffix('.json')).weights_sha256 == art.weights_sha256


def test_shipped_npz_files_hold_the_weights_of_their_pt():
    """After a retrain, re-export: python -m hdi_detector.learning.artifact export-npz hdi_detector/models/default.pt
    (and python -m hdi_detector.learning.artifact export-npz hdi_detector/sysid/models/dnn_mrft_z.pt)."""
    torch = pytest.importorskip('torch')
    torch.set_num_threads(1)
    from hdi_detector.artifact.meta import DEFAULT_ARTIFACT_PATH
    from hdi_detector.artifact.pt import check_npz
    from hdi_detector.sysid.dnn_mrft import DEFAULT_MODEL, DEFAULT_TORCH_MODEL, DnnMrftModel

    assert check_npz(DEFAULT_ARTIFACT_PATH) is None
    a, b = DnnMrftModel.load(DEFAULT_MODEL), DnnMrftModel.load_torch(DEFAULT_TORCH_MODEL)
    assert a.space == b.space and a.beta == b.beta and a.meta == b.meta
    for (wa, ba), (wb, bb) in zip(a.layers, b.layers):
        assert np.array_equal(wa, wb) and np.array_equal(ba, bb)
    assert np.array_equal(a.feat_mean, b.feat_mean) and np.array_equal(a.feat_std, b.feat_std)
