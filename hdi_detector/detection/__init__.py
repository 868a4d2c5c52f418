"""Touch detection: streaming LSTM inference and the paper's n-consecutive-steps confirmation.

``ConfirmationFilter`` / ``confirm_sequence`` are torch-free (evaluation metrics import them alone);
``StreamingDetector`` is imported lazily through this package's attributes (its torch step imports torch).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from hdi_detector.detection.confirmation import (
    ConfirmationFilter,
    ConfirmationState,
    confirm_sequence,
    confirmed_events,
)

if TYPE_CHECKING:  # pragma: no cover
    from hdi_detector.detection.streaming import (  # noqa: F401 - for type checkers; __getattr__ provides them
        DetectionResult, DetectorConfigError, StreamingDetector)

_STREAMING = ('DetectionResult', 'DetectorConfigError', 'StreamingDetector',
              'names_mismatch', 'class_interactions', 'default_confirmation_steps', 'DEFAULT_CONFIRMATION_S')

__all__ = ['ConfirmationFilter', 'ConfirmationState', 'confirm_sequence', 'confirmed_events', *_STREAMING]


def __getattr__(name: str):
    """Import the torch-based part only when asked for, so ``ConfirmationFilter`` stays light."""
    if name in _STREAMING:
        from hdi_detector.detection import streaming

        return getattr(streaming, name)
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
