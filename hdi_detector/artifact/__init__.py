"""Torch-free model files: the detector artifact's metadata and its weights as plain numpy arrays (.npz).

This package sits below ``detection`` and ``learning``: the vehicle's nodes read models through it without
importing torch. Two modules add the torch side and import torch, so this ``__init__`` never imports them:
``network`` (the LSTM classifier, HdiLstm / HdiEnsemble) and ``pt`` (the ``.pt`` training writes, loading it
as a torch model, its ``.npz`` export). The ``export-npz`` command is ``hdi_detector.learning.artifact``.
"""
from hdi_detector.artifact.meta import (ARTIFACT_FORMAT, DEFAULT_ARTIFACT_PATH, DEFAULT_NPZ_PATH, FORMAT_VERSION,
                                        ArtifactError, ArtifactMeta, read_meta)
from hdi_detector.artifact.npz import (NumpyArtifact, load_numpy_artifact, npz_path_for, resolve_npz,
                                       save_numpy_artifact)

__all__ = ['ARTIFACT_FORMAT', 'DEFAULT_ARTIFACT_PATH', 'DEFAULT_NPZ_PATH', 'FORMAT_VERSION', 'ArtifactError',
           'ArtifactMeta', 'NumpyArtifact', 'load_numpy_artifact', 'npz_path_for', 'read_meta', 'resolve_npz',
           'save_numpy_artifact']
