"""The peer of the streaming detector that recomputes the LSTM over a sliding window: a test reference.

With a window at least as long as the sequence it equals streaming (tests); the benchmark measures how its
cost per step grows with the window. It lived in ``detection.streaming``; it is no part of the vehicle's
detector, so it lives here (torch, through the artifact's network).
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hdi_detector.artifact.meta import ArtifactInfo
from hdi_detector.detection.streaming import DetectorConfigError, _ArtifactInference


class WindowedDetector(_ArtifactInference):
    """The peer of :class:`StreamingDetector`: recompute the LSTM over the last ``window_steps`` every step.

    No recurrent state is carried; each step runs the window from the zero state and takes the last
    output. Used by the benchmark (cost per step grows with the window) and as a test reference (with a
    window at least as long as the sequence it equals streaming).
    """

    def __init__(self, artifact: ArtifactInfo, window_steps: int, num_threads: int | None = 1) -> None:
        """``window_steps`` >= 1 steps kept (the torch model: this peer needs torch)."""
        super().__init__(artifact, None)
        self._use_torch(num_threads)
        if int(window_steps) < 1:
            raise DetectorConfigError(f'window_steps must be >= 1, got {window_steps!r}')
        self.window_steps = int(window_steps)
        self._buf = np.zeros((self.window_steps, len(self.feature_names)), dtype=np.float32)
        self._count = 0

    def reset(self) -> None:
        """Empty the window."""
        self._count = 0

    def step(self, values: Sequence[float] | np.ndarray) -> np.ndarray:
        """Append one step of raw values; returns the class probabilities at it (float32, artifact order)."""
        x = self._normalise(np.asarray(values, dtype=np.float64))
        if self._count < self.window_steps:
            self._buf[self._count] = x
            self._count += 1
        else:
            self._buf[:-1] = self._buf[1:]
            self._buf[-1] = x
        torch = self._torch
        window = torch.from_numpy(self._buf[: self._count])[None]
        with torch.inference_mode():
            logits, _ = self.model(window)
        return self._probabilities(logits)
