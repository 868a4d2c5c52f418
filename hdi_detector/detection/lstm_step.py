"""One HdiLstm time step in numpy: the detector's hot path, batch 1, float32.

torch's per-call overhead dominates a batch-1, one-step LSTM (measured here: ~150 us through nn.LSTM for a
1 x 100 network, of which the arithmetic is a few microseconds); the same step as a few numpy matrix-vector
products costs ~30 us. The weights are copied from the torch model, so the numbers equal the model's to
float32 rounding (tested against ``HdiLstm.forward`` over whole sequences).
"""
from __future__ import annotations

import numpy as np

from hdi_detector.learning.model import HdiLstm

NumpyLstmState = list[tuple[np.ndarray, np.ndarray]]
"""[(h, c)] per layer, each (units,) float32."""


_HALF, _ONE, _ZERO = np.float32(0.5), np.float32(1.0), np.float32(0.0)
"""float32 constants: a Python float operand costs numpy ~2 us per call to convert; the result is the same."""


def _sigmoid(z: np.ndarray, out: np.ndarray) -> np.ndarray:
    """0.5 * (1 + tanh(0.5 z)) (no overflow warning for large |z|), into ``out``."""
    out = np.multiply(z, _HALF, out=out)
    np.tanh(out, out=out)
    out += _ONE
    out *= _HALF
    return out


def supports(model: object) -> str | None:
    """None when ``model`` is a plain HdiLstm this module reproduces exactly; else why not."""
    if type(model) is not HdiLstm:
        return f'model is {type(model).__name__}, not HdiLstm'
    lstm = model.lstm
    if lstm.bidirectional or getattr(lstm, 'proj_size', 0) or not lstm.bias or not lstm.batch_first:
        return 'LSTM options (bidirectional / projection / no bias) not reproduced'
    if {name for name, _ in model.named_children()} != {'lstm', 'dense', 'relu', 'head'}:
        return f'unexpected modules {[n for n, _ in model.named_children()]}'
    return None


class NumpyLstmStep:
    """HdiLstm's forward for one time step: stacked LSTM cells -> dense + ReLU -> logits."""

    def __init__(self, model: HdiLstm) -> None:
        """Copy the weights (gate order i, f, g, o as torch stores them); ValueError if not reproducible."""
        problem = supports(model)
        if problem is not None:
            raise ValueError(problem)
        self.units = model.units
        self.layers: list[tuple[np.ndarray, np.ndarray, int]] = []
        for k in range(model.layers):
            w_ih = getattr(model.lstm, f'weight_ih_l{k}').detach().numpy()
            w_hh = getattr(model.lstm, f'weight_hh_l{k}').detach().numpy()
            b = (getattr(model.lstm, f'bias_ih_l{k}') + getattr(model.lstm, f'bias_hh_l{k}')).detach().numpy()
            # [W_ih | W_hh] @ [x; h]: one matrix-vector product per layer.
            self.layers.append((np.ascontiguousarray(np.concatenate([w_ih, w_hh], axis=1), dtype=np.float32),
                                b.astype(np.float32), w_ih.shape[1]))
        self.dense_w = model.dense.weight.detach().numpy().astype(np.float32)
        self.dense_b = model.dense.bias.detach().numpy().astype(np.float32)
        self.head_w = model.head.weight.detach().numpy().astype(np.float32)
        self.head_b = model.head.bias.detach().numpy().astype(np.float32)
        # Preallocated [x; h] input buffers and gate-sigmoid buffers, one per layer.
        self._xh = [np.zeros(w.shape[1], dtype=np.float32) for w, _, _ in self.layers]
        self._sig = [np.zeros(w.shape[0], dtype=np.float32) for w, _, _ in self.layers]

    def zero_state(self) -> NumpyLstmState:
        """All-zero (h, c) per layer (what the torch model starts from)."""
        return [(np.zeros(self.units, np.float32), np.zeros(self.units, np.float32)) for _ in self.layers]

    def __call__(self, x: np.ndarray, state: NumpyLstmState | None) -> tuple[np.ndarray, NumpyLstmState]:
        """Logits (n_classes,) float32 for one z-scored input (n_features,), and the new state."""
        if state is None:
            state = self.zero_state()
        u = self.units
        new_state: NumpyLstmState = []
        inp = x
        for (w, b, n_in), xh, sig, (h, c) in zip(self.layers, self._xh, self._sig, state):
            xh[:n_in] = inp
            xh[n_in:] = h
            g = w @ xh
            g += b
            # The sigmoid of all four gates in one pass (elementwise: the same numbers as gate by gate); the
            # cell candidate (gate g) takes tanh instead.
            _sigmoid(g, out=sig)
            i, f, o = sig[:u], sig[u:2 * u], sig[3 * u:]
            cand = np.tanh(g[2 * u:3 * u])
            c = f * c + i * cand
            h = o * np.tanh(c)
            new_state.append((h, c))
            inp = h
        z = self.dense_w @ inp
        z += self.dense_b
        np.maximum(z, _ZERO, out=z)
        logits = self.head_w @ z
        logits += self.head_b
        return logits, new_state
