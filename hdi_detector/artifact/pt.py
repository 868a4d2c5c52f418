"""The trained-model artifact on the torch side: the ``.pt`` training writes, and its torch-free exports.

This module and ``network`` import torch; the rest of ``hdi_detector.artifact`` does not, and the package's
``__init__`` imports neither, so the vehicle's nodes never load torch through it. Training writes with
``save_artifact``; the detector's torch step builds its network with ``torch_artifact``.

Format (``FORMAT_VERSION`` 1): ``torch.save`` of a plain dict, loadable with ``weights_only=True``
(no pickled code runs on load)::

    {'format': 'hdi_detector.lstm_artifact', 'format_version': 1,
     'architecture': {n_features, n_classes, layers, units, dense_units, dropout},
                     # or {'ensemble': [such dicts]} for an HdiEnsemble (probabilities of seeds averaged)
     'state_dict': {name: tensor},                      # HdiLstm (or HdiEnsemble) weights
     'meta': {feature_names: [str], feature_set: str, feature_rate_hz: float,
              norm_mean: [float], norm_std: [float],    # z-score statistics of the training set
              class_names: [str],                       # index -> Interaction label ("none", "pull", ...)
              platform_name: str, platform_params: {str: float},   # identified P_T of eq 23, for G
              model_id: str, version: str, confirmation_steps: int, window_steps: int,
              training: {...}}}                         # JSON-safe provenance: search, data, metrics

``save_artifact`` also writes, beside the ``.pt``, a human-readable JSON side-car (same stem, ``.json``:
format, architecture, meta and the weights' SHA-256) and the same weights as plain arrays (``.npz``,
``hdi_detector.artifact.npz``), which is what the vehicle's nodes load, without torch. To convert an
existing ``.pt`` (the command is ``hdi_detector.learning.artifact``, which converts DNN-MRFT classifiers too)::

    python -m hdi_detector.learning.artifact export-npz hdi_detector/models/default.pt
    python -m hdi_detector.learning.artifact check hdi_detector/models/default.pt   # exit 1 if stale
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from hdi_detector.artifact.meta import (ARTIFACT_FORMAT, DEFAULT_ARTIFACT_PATH, FORMAT_VERSION, NORMALISATIONS,
                                        ArtifactError, ArtifactInfo, ArtifactMeta, expected_shapes, lstm_members, parse_header)
from hdi_detector.artifact.npz import (NumpyArtifact, load_numpy_artifact, npz_path_for, read_npz_header,
                                       save_numpy_artifact, weights_digest)
from hdi_detector.artifact.network import HdiEnsemble, HdiLstm

__all__ = ['ARTIFACT_FORMAT', 'DEFAULT_ARTIFACT_PATH', 'FORMAT_VERSION', 'NORMALISATIONS', 'Artifact', 'ArtifactError',
           'ArtifactMeta',
           'check_npz', 'export_npz', 'load_artifact', 'numpy_weights', 'save_artifact', 'torch_artifact']


@dataclass
class Artifact(ArtifactInfo):
    """A loaded model (eval mode, CPU, float32) with its metadata; ``path`` is where it came from."""

    model: HdiLstm | HdiEnsemble
    meta: ArtifactMeta
    path: Path | None = None

    def predict_proba(self, values: np.ndarray) -> np.ndarray:
        """Class probabilities (T, n_classes) for one raw feature sequence (T, n_features), from a zero state."""
        x = torch.as_tensor(self.normalise(values), dtype=torch.float32).unsqueeze(0)
        with torch.no_grad():
            logits, _ = self.model(x)
        return torch.softmax(logits[0], dim=-1).numpy().astype(np.float64)


def _standard_lstm_problem(m: object) -> str | None:
    if type(m) is not HdiLstm:
        return f'model is {type(m).__name__}, not HdiLstm'
    lstm = m.lstm
    if lstm.bidirectional or getattr(lstm, 'proj_size', 0) or not lstm.bias or not lstm.batch_first:
        return 'LSTM options (bidirectional / projection / no bias) not reproduced'
    if {name for name, _ in m.named_children()} != {'lstm', 'dense', 'relu', 'head'}:
        return f'unexpected modules {[n for n, _ in m.named_children()]}'
    return None


def numpy_weights(model: HdiLstm | HdiEnsemble) -> dict[str, np.ndarray]:
    """The model's state dict as float32 numpy arrays (the ``.npz`` layout); ValueError when the numpy step
    would not reproduce the model (an HdiLstm with non-standard LSTM options, another module)."""
    members = list(model.members) if type(model) is HdiEnsemble else [model]
    for m in members:
        problem = _standard_lstm_problem(m)
        if problem is not None:
            raise ValueError(problem)
    return {k: v.detach().cpu().float().numpy().copy() for k, v in model.state_dict().items()}


def save_artifact(path: str | Path, model: HdiLstm | HdiEnsemble, meta: ArtifactMeta, write_json: bool = True,
                  write_npz: bool | None = None) -> Path:
    """Write ``model`` + ``meta`` to ``path`` (``.pt``), its JSON side-car and (``write_npz``, default: as
    ``write_json``) its ``.npz`` for the vehicle; returns the ``.pt`` path."""
    meta.validate()
    if model.n_features != len(meta.feature_names) or model.n_classes != len(meta.class_names):
        raise ArtifactError(f'model has {model.n_features} inputs/{model.n_classes} outputs but meta lists '
                            f'{len(meta.feature_names)} features/{len(meta.class_names)} classes')
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().float().clone() for k, v in model.state_dict().items()}
    digest = weights_digest({k: v.numpy() for k, v in state.items()})
    blob = {'format': ARTIFACT_FORMAT, 'format_version': FORMAT_VERSION, 'architecture': model.architecture(),
            'state_dict': state, 'meta': meta.to_dict()}
    tmp = path.with_suffix(path.suffix + '.tmp')
    torch.save(blob, tmp)
    tmp.replace(path)  # atomic: a reader never sees a half-written artifact
    if write_npz if write_npz is not None else write_json:
        save_numpy_artifact(npz_path_for(path), numpy_weights(model), model.architecture(), meta)
    if write_json:
        side = {'format': ARTIFACT_FORMAT, 'format_version': FORMAT_VERSION, 'architecture': model.architecture(),
                'meta': meta.to_dict(), 'weights_sha256': digest}
        path.with_suffix('.json').write_text(json.dumps(side, indent=2, sort_keys=True) + '\n')
    return path


def _lstm_from(arch: dict) -> HdiLstm:
    """An (untrained) HdiLstm of the stored architecture."""
    return HdiLstm(n_features=int(arch['n_features']), n_classes=int(arch['n_classes']),
                   layers=int(arch['layers']), units=int(arch['units']),
                   dense_units=int(arch['dense_units']), dropout=float(arch.get('dropout', 0.0)))


def _model_from(arch: dict, state: dict, path: Path) -> HdiLstm | HdiEnsemble:
    """Build the network only after every weight's shape matched the (bounded) architecture."""
    try:
        expected = expected_shapes(arch)
    except ArtifactError as exc:
        raise ArtifactError(f'{path}: {exc}') from None
    if not isinstance(state, dict):
        raise ArtifactError(f'{path}: weights are not a state dict')
    shapes = {k: tuple(getattr(v, 'shape', ())) for k, v in state.items()}
    if shapes != expected:
        bad = sorted(k for k in set(shapes) | set(expected) if shapes.get(k) != expected.get(k))
        raise ArtifactError(f'{path}: weights do not match the architecture (differ: {bad[:6]})')
    members = [_lstm_from(a) for a in lstm_members(arch)]
    model = HdiEnsemble(members) if 'ensemble' in arch else members[0]
    try:
        model.load_state_dict({k: torch.as_tensor(v) for k, v in state.items()}, strict=True)
    except (KeyError, RuntimeError, TypeError) as exc:
        raise ArtifactError(f'{path}: weights do not match the architecture ({exc})') from None
    if not all(torch.isfinite(t).all() for t in model.state_dict().values()):
        raise ArtifactError(f'{path}: weights contain NaN or inf')
    return model.eval()


def torch_artifact(art: NumpyArtifact) -> Artifact:
    """The torch model of a numpy artifact (the detector's torch step reads the vehicle's .npz too)."""
    return Artifact(model=_model_from(art.architecture, art.weights, art.path or Path('<arrays>')), meta=art.meta,
                    path=art.path)


def load_artifact(path: str | Path | None = None) -> Artifact:
    """Load and validate an artifact as a torch model (``None`` or ``''``: the shipped default ``.pt``;
    an ``.npz`` is read as arrays and built into the network); ArtifactError on any problem."""
    path = DEFAULT_ARTIFACT_PATH if path in (None, '') else Path(path)
    if path.suffix == '.npz':
        return torch_artifact(load_numpy_artifact(path))
    if not path.is_file():
        raise ArtifactError(f'{path}: model artifact not found')
    try:
        blob = torch.load(path, map_location='cpu', weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises several types for truncated/garbage files
        raise ArtifactError(f'{path}: not a readable model artifact ({type(exc).__name__}: {exc})') from None
    header = parse_header(blob, path)
    model = _model_from(header.architecture, blob.get('state_dict'), path)
    return Artifact(model=model, meta=header.meta, path=path)


def export_npz(pt_path: str | Path, out: str | Path | None = None) -> Path:
    """Write the ``.npz`` (and refresh the JSON side-car, with the weights' digest) of a ``.pt`` artifact."""
    art = load_artifact(pt_path)
    out = npz_path_for(pt_path) if out is None else Path(out)
    weights = numpy_weights(art.model)
    save_numpy_artifact(out, weights, art.model.architecture(), art.meta)
    side = {'format': ARTIFACT_FORMAT, 'format_version': FORMAT_VERSION, 'architecture': art.model.architecture(),
            'meta': art.meta.to_dict(), 'weights_sha256': weights_digest(weights)}
    Path(pt_path).with_suffix('.json').write_text(json.dumps(side, indent=2, sort_keys=True) + '\n')
    return out


def check_npz(pt_path: str | Path) -> str | None:
    """None when the ``.npz`` beside ``pt_path`` holds the same weights and metadata as the ``.pt``; else why not."""
    art = load_artifact(pt_path)
    npz = npz_path_for(pt_path)
    if not npz.is_file():
        return f'{npz} is missing'
    header = read_npz_header(npz)
    if header.weights_sha256 != weights_digest(numpy_weights(art.model)):
        return f'{npz} holds other weights than {pt_path}'
    if header.meta != art.meta or header.architecture != art.model.architecture():
        return f'{npz} holds other metadata than {pt_path}'
    return None

