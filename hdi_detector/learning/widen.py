"""A trained network given inputs it ignores, so a release rule can read them from the same feature stream.

    python -m hdi_detector.learning.widen IN.pt OUT.pt --feature-set six_ezf [--model-id ID]

The detector reads a release rule's physics channel (``pull_accel_mps2``) from the model's own feature
vector (``hdi_detector.detection.release_rule``). A network trained without that feature gets it as an
extra input whose weights into the first LSTM layer are zero (z-scored with mean 0, std 1): its outputs
are the trained network's, to float rounding, and the feature node now computes the channel for the
rule. Nothing is retrained; the artifact's training record says so.
"""
from __future__ import annotations

import argparse
import copy
import dataclasses
import sys

import torch

from hdi_detector.features.definitions import feature_names
from hdi_detector.artifact.pt import Artifact
from hdi_detector.artifact.meta import ArtifactMeta
from hdi_detector.artifact.network import HdiEnsemble, HdiLstm


def _widen_lstm(model: HdiLstm, index: list[int], n_new: int) -> HdiLstm:
    out = HdiLstm(n_new, model.n_classes, model.layers, model.units, model.dense_units, model.dropout)
    state = copy.deepcopy(model.state_dict())
    w = state['lstm.weight_ih_l0']
    wide = torch.zeros(w.shape[0], n_new, dtype=w.dtype)
    wide[:, index] = w
    state['lstm.weight_ih_l0'] = wide
    out.load_state_dict(state)
    return out.eval()


def widen(artifact: Artifact, feature_set: str, model_id: str = '') -> tuple[HdiLstm | HdiEnsemble, ArtifactMeta]:
    """(model, meta) taking ``feature_set``'s features; those the artifact lacks are ignored by the network."""
    old = tuple(artifact.feature_names)
    new = feature_names(feature_set)
    missing = [n for n in old if n not in new]
    if missing:
        raise ValueError(f'feature set {feature_set!r} lacks the model\'s features {missing}')
    index = [new.index(n) for n in old]
    model = artifact.model
    if isinstance(model, HdiEnsemble):
        wide = HdiEnsemble([_widen_lstm(m, index, len(new)) for m in model.members]).eval()
    else:
        wide = _widen_lstm(model, index, len(new))
    mean = [0.0] * len(new)
    std = [1.0] * len(new)
    for i, k in enumerate(index):
        mean[k], std[k] = float(artifact.norm_mean[i]), float(artifact.norm_std[i])
    meta = artifact.meta
    training = dict(meta.training)
    training['widened_from'] = {'model_id': meta.model_id, 'feature_set': meta.feature_set,
                                'note': 'inputs added with zero weights: the network is the original one'}
    return wide, dataclasses.replace(meta, feature_names=new, feature_set=feature_set, norm_mean=tuple(mean),
                                     norm_std=tuple(std), model_id=model_id or f'{meta.model_id}-{feature_set}',
                                     training=training)


def main(argv: list[str] | None = None) -> int:
    """Command line."""
    from hdi_detector.artifact.pt import load_artifact, save_artifact
    ap = argparse.ArgumentParser(prog='python -m hdi_detector.learning.widen', description=__doc__.split('\n')[0])
    ap.add_argument('src')
    ap.add_argument('dst')
    ap.add_argument('--feature-set', default='six_ezf')
    ap.add_argument('--model-id', default='')
    ap.add_argument('--version', default='')
    args = ap.parse_args(argv)
    model, meta = widen(load_artifact(args.src), args.feature_set, args.model_id)
    if args.version:
        meta = dataclasses.replace(meta, version=args.version)
    save_artifact(args.dst, model, meta)
    print(f'{args.dst}: {meta.model_id}, features {list(meta.feature_names)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
