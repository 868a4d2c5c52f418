"""Randomly initialised (seeded) model artifacts for tests and benchmarks: no training, no shipped file.

Weights are drawn from a passed ``numpy.random.Generator`` (not torch's global RNG), with torch's own
LSTM/Linear initialisation ranges, so an artifact is reproducible from its seed.
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from hdi_detector.features.definitions import FEATURE_SETS
from hdi_detector.interactions import CLASS_NAMES
from hdi_detector.artifact.meta import ArtifactMeta
from hdi_detector.artifact.pt import save_artifact
from hdi_detector.artifact.network import HdiLstm


def random_model(n_features: int, n_classes: int, rng: np.random.Generator, layers: int = 1,
                 units: int = 32, dense_units: int = 16) -> HdiLstm:
    """An HdiLstm (eval mode) with weights uniform in +-1/sqrt(fan), drawn from ``rng``."""
    model = HdiLstm(n_features, n_classes, layers=layers, units=units, dense_units=dense_units).eval()
    with torch.no_grad():
        for name, p in model.named_parameters():
            fan = units if name.startswith('lstm') else p.shape[-1]
            bound = 1.0 / np.sqrt(fan)
            p.copy_(torch.from_numpy(rng.uniform(-bound, bound, size=tuple(p.shape)).astype(np.float32)))
    return model


def random_artifact(
    path: str | Path,
    rng: np.random.Generator,
    feature_set: str = 'six_ez',
    feature_rate_hz: float = 250.0,
    class_names: Sequence[str] = CLASS_NAMES,
    layers: int = 1,
    units: int = 32,
    dense_units: int = 16,
    model_id: str = 'random-test-model',
    confirmation_steps: int = 25,
) -> Path:
    """Save a random-weight artifact (z-score statistics drawn from ``rng`` too) to ``path``; returns it."""
    names = FEATURE_SETS[feature_set]
    model = random_model(len(names), len(class_names), rng, layers, units, dense_units)
    meta = ArtifactMeta(
        feature_names=names, feature_set=feature_set, feature_rate_hz=float(feature_rate_hz),
        norm_mean=tuple(float(v) for v in rng.normal(0.0, 0.5, len(names))),
        norm_std=tuple(float(v) for v in rng.uniform(0.5, 2.0, len(names))),
        class_names=tuple(class_names), model_id=model_id, version='0.0.0',
        confirmation_steps=int(confirmation_steps))
    return save_artifact(path, model, meta)
