"""The LSTM classifier of the paper's section 4.3 (figure 6): stacked LSTM, a ReLU dense layer, class logits.

The network is batch-first and returns its recurrent state so it can run on a whole window in training
and one feature step at a time on the vehicle (the detector carries ``state`` between calls).
"""
from __future__ import annotations

import torch
from torch import nn

LstmState = tuple[torch.Tensor, torch.Tensor]
"""(h, c), each (layers, batch, units), as ``torch.nn.LSTM`` uses them."""


class HdiLstm(nn.Module):
    """LSTM layers -> Linear(units, dense_units) + ReLU -> Linear(dense_units, n_classes).

    ``forward(x, state=None) -> (logits, state)`` with x (batch, time, n_features) of z-scored features and
    logits (batch, time, n_classes): a class score for every time step, as the paper's per-step detection.
    """

    def __init__(self, n_features: int, n_classes: int, layers: int = 1, units: int = 100,
                 dense_units: int = 64, dropout: float = 0.0) -> None:
        super().__init__()
        if n_features < 1 or n_classes < 2 or layers < 1 or units < 1 or dense_units < 1:
            raise ValueError(f'bad HdiLstm size: n_features={n_features} n_classes={n_classes} '
                             f'layers={layers} units={units} dense_units={dense_units}')
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f'dropout must be in [0, 1), got {dropout}')
        self.n_features = int(n_features)
        self.n_classes = int(n_classes)
        self.layers = int(layers)
        self.units = int(units)
        self.dense_units = int(dense_units)
        self.dropout = float(dropout)
        # Dropout only between stacked LSTM layers (torch ignores it, with a warning, for one layer).
        self.lstm = nn.LSTM(self.n_features, self.units, num_layers=self.layers, batch_first=True,
                            dropout=self.dropout if self.layers > 1 else 0.0)
        self.dense = nn.Linear(self.units, self.dense_units)
        self.relu = nn.ReLU()
        self.head = nn.Linear(self.dense_units, self.n_classes)

    def architecture(self) -> dict[str, int | float]:
        """Constructor arguments, enough to rebuild this network (stored in the artifact)."""
        return {'n_features': self.n_features, 'n_classes': self.n_classes, 'layers': self.layers,
                'units': self.units, 'dense_units': self.dense_units, 'dropout': self.dropout}

    def forward(self, x: torch.Tensor, state: LstmState | None = None) -> tuple[torch.Tensor, LstmState]:
        """Per-step logits (batch, time, n_classes) and the final LSTM state for streaming."""
        if x.dim() != 3 or x.shape[-1] != self.n_features:
            raise ValueError(f'expected input (batch, time, {self.n_features}), got {tuple(x.shape)}')
        out, state = self.lstm(x, state)
        return self.head(self.relu(self.dense(out))), state

    def zero_state(self, batch: int = 1) -> LstmState:
        """An all-zero state (what ``forward(x, None)`` starts from)."""
        shape = (self.layers, batch, self.units)
        p = next(self.parameters())
        return torch.zeros(shape, dtype=p.dtype, device=p.device), torch.zeros(shape, dtype=p.dtype, device=p.device)


EnsembleState = tuple[LstmState, ...]
"""One (h, c) per member."""


class HdiEnsemble(nn.Module):
    """Several HdiLstm (same inputs and classes, e.g. seeds) run side by side; their probabilities averaged.

    ``forward(x, state=None) -> (logits, state)`` like HdiLstm, so it streams the same way (the state is a
    tuple of the members' states); the logits are log(mean of the members' softmax), so softmax(logits)
    is the averaged probability. Averaging seeds cuts the variance of a network trained on few flights.
    """

    def __init__(self, members: list[HdiLstm]) -> None:
        super().__init__()
        if not members:
            raise ValueError('an ensemble needs at least one member')
        if len({(m.n_features, m.n_classes) for m in members}) != 1:
            raise ValueError('ensemble members must share n_features and n_classes')
        self.members = nn.ModuleList(members)
        self.n_features = members[0].n_features
        self.n_classes = members[0].n_classes

    def architecture(self) -> dict[str, list[dict[str, int | float]]]:
        """{'ensemble': [each member's HdiLstm.architecture()]} (stored in the artifact)."""
        return {'ensemble': [m.architecture() for m in self.members]}

    def forward(self, x: torch.Tensor, state: EnsembleState | None = None) -> tuple[torch.Tensor, EnsembleState]:
        """Log of the mean member probability per step (batch, time, n_classes) and the members' states."""
        states = state if state is not None else (None,) * len(self.members)
        if len(states) != len(self.members):
            raise ValueError(f'ensemble state has {len(states)} entries for {len(self.members)} members')
        probs, new = None, []
        for m, s in zip(self.members, states):
            logits, s2 = m(x, s)
            p = torch.softmax(logits, dim=-1)
            probs = p if probs is None else probs + p
            new.append(s2)
        return torch.log((probs / len(self.members)).clamp_min(1e-12)), tuple(new)
