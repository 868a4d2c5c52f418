"""DNN-MRFT (Ayyad, Chehadeh, Awad, Zweiri 2020) for the model of eq 11: space, features, classifier.

The parameter space is a log-spaced grid of (T1, T_prop, tau); every grid cell is one class. The
MRFT oscillation shape does not depend on K_eq or h (the relay thresholds scale with the
amplitude), so the classifier sees the shape only: the phase-averaged steady error cycle starting
at a rising relay edge, divided by its amplitude, plus log(period) and the relay duty. K_eq then
follows from the measured fundamental, K_eq = |Y_1 / U_1| / |G(j omega0; K=1, T1, T_prop, tau)|.
"""
from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hdi_detector.sysid.oscillation import Oscillation, average_cycle

N_CYCLE_POINTS = 64
MODEL_DIR = Path(__file__).resolve().parent / 'models'
DEFAULT_MODEL = MODEL_DIR / 'dnn_mrft_z.npz'
"""The shipped classifier as numpy weights (sysid_node's default; no torch needed)."""
DEFAULT_TORCH_MODEL = MODEL_DIR / 'dnn_mrft_z.pt'
"""The same classifier as training wrote it (torch)."""


@dataclass(frozen=True)
class ParameterSpace:
    """Log-spaced grid over (T1, T_prop, tau); ranges in seconds, counts per axis.

    Default ranges widen the DNN-MRFT authors' (T 0.015-0.3 s for the fast lag, 0.2-2 s for the slow one,
    tau 0.0005-0.1 s) around both Table 2 platforms (T1 0.28/0.58 s, T_prop 0.022/0.018 s, tau 0.066/0.053 s).
    """

    t1_range_s: tuple[float, float] = (0.15, 1.5)
    t_prop_range_s: tuple[float, float] = (0.008, 0.06)
    tau_range_s: tuple[float, float] = (0.01, 0.12)
    n_t1: int = 12
    n_t_prop: int = 8
    n_tau: int = 10

    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Grid points of each axis (log-spaced)."""
        return (np.geomspace(*self.t1_range_s, self.n_t1), np.geomspace(*self.t_prop_range_s, self.n_t_prop),
                np.geomspace(*self.tau_range_s, self.n_tau))

    @property
    def n_classes(self) -> int:
        """Number of grid cells."""
        return self.n_t1 * self.n_t_prop * self.n_tau

    def grid(self) -> np.ndarray:
        """(n_classes, 3) array of (T1, T_prop, tau), class index = row."""
        a, b, c = self.axes()
        g = np.stack(np.meshgrid(a, b, c, indexing='ij'), axis=-1)
        return g.reshape(-1, 3)

    def nearest_class(self, t1_s: np.ndarray, t_prop_s: np.ndarray, tau_s: np.ndarray) -> np.ndarray:
        """Index of the nearest grid cell (in log space) for each plant."""
        idx = []
        for axis, v in zip(self.axes(), (t1_s, t_prop_s, tau_s)):
            d = np.abs(np.log(np.asarray(v, dtype=float))[..., None] - np.log(axis))
            idx.append(np.argmin(d, axis=-1))
        return (idx[0] * self.n_t_prop + idx[1]) * self.n_tau + idx[2]

    def contains(self, t1_s: float, t_prop_s: float, tau_s: float) -> bool:
        """True when the parameters lie inside the ranges."""
        return (self.t1_range_s[0] <= t1_s <= self.t1_range_s[1] and self.t_prop_range_s[0] <= t_prop_s
                <= self.t_prop_range_s[1] and self.tau_range_s[0] <= tau_s <= self.tau_range_s[1])

    def as_dict(self) -> dict:
        """JSON-able definition."""
        return {'t1_range_s': list(self.t1_range_s), 't_prop_range_s': list(self.t_prop_range_s),
                'tau_range_s': list(self.tau_range_s), 'n_t1': self.n_t1, 'n_t_prop': self.n_t_prop,
                'n_tau': self.n_tau}

    @classmethod
    def from_dict(cls, d: dict) -> 'ParameterSpace':
        """Inverse of as_dict."""
        return cls(tuple(d['t1_range_s']), tuple(d['t_prop_range_s']), tuple(d['tau_range_s']), int(d['n_t1']),
                   int(d['n_t_prop']), int(d['n_tau']))


def cycle_features(t_s: np.ndarray, e: np.ndarray, u: np.ndarray, osc: Oscillation) -> np.ndarray:
    """Classifier input: averaged cycle / amplitude (64), log(period), duty of the upper relay level."""
    cyc = average_cycle(t_s, e, osc, N_CYCLE_POINTS)
    cyc = cyc - cyc.mean()
    amp = 0.5 * (cyc.max() - cyc.min())
    cyc = cyc / max(amp, 1e-12)
    sel = (t_s >= osc.t_start_s) & (t_s < osc.t_end_s)
    uu = u[sel]
    duty = float(np.mean(uu > np.median([uu.max(), uu.min()])))
    return np.concatenate([cyc, [np.log(osc.period_s), duty]]).astype(np.float32)


DNN_FORMAT = 'hdi_detector.dnn_mrft'
DNN_FORMAT_VERSION = 1
DNN_HEADER_KEY = '__dnn_mrft__'
MAX_HIDDEN = 4096
MAX_CLASSES = 100_000
LINEAR_NAMES = ('0', '2', '4')
"""The Linear layers' indices in build_net's nn.Sequential (ReLU between them): the state-dict names."""


def _layers_of(net) -> list[tuple[np.ndarray, np.ndarray]]:
    """[(weight (out, in), bias (out,))] float32 from a list of pairs or the torch nn.Sequential of build_net."""
    if isinstance(net, (list, tuple)):
        return [(np.ascontiguousarray(w, dtype=np.float32), np.asarray(b, dtype=np.float32)) for w, b in net]
    state = net.state_dict()
    return [(state[f'{i}.weight'].detach().cpu().float().numpy().copy(),
             state[f'{i}.bias'].detach().cpu().float().numpy().copy()) for i in LINEAR_NAMES]


class DnnMrftModel:
    """The trained classifier with its space, beta and feature normalisation.

    The network (n_in -> hidden -> hidden -> n_classes, ReLU) runs in numpy (float32, as torch's Linear), so
    the vehicle's sysid_node needs no torch: ``load`` reads the ``.npz`` (``save`` writes it beside the
    ``.pt`` that training with torch also writes). ``net`` is a list of (weight, bias) arrays or, from
    training, the torch ``nn.Sequential`` of ``build_net`` (its weights are copied).
    """

    def __init__(self, net, space: ParameterSpace, beta: float, feat_mean: np.ndarray, feat_std: np.ndarray,
                 meta: dict | None = None) -> None:
        self.layers = _layers_of(net)
        self.space = space
        self.beta = float(beta)
        self.feat_mean = np.asarray(feat_mean, dtype=np.float32)
        self.feat_std = np.asarray(feat_std, dtype=np.float32)
        self.meta = meta or {}
        self._grid = space.grid()

    @property
    def hidden(self) -> int:
        """Width of the hidden layers."""
        return int(self.layers[0][0].shape[0])

    @staticmethod
    def build_net(n_in: int, n_classes: int, hidden: int = 128):
        """The MLP as a torch module (training): n_in -> hidden -> hidden -> n_classes (ReLU)."""
        import torch.nn as nn

        return nn.Sequential(nn.Linear(n_in, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                             nn.Linear(hidden, n_classes))

    def torch_net(self):
        """The network as a torch module with these weights (tests, tools; needs torch)."""
        import torch

        net = self.build_net(N_CYCLE_POINTS + 2, self.space.n_classes, self.hidden)
        net.load_state_dict({f'{i}.{k}': torch.from_numpy(a.copy()) for i, (w, b) in zip(LINEAR_NAMES, self.layers)
                             for k, a in (('weight', w), ('bias', b))})
        return net.eval()

    def _definition(self) -> dict:
        return {'space': self.space.as_dict(), 'beta': self.beta, 'feat_mean': self.feat_mean.tolist(),
                'feat_std': self.feat_std.tolist(), 'meta': self.meta, 'hidden': self.hidden}

    def save(self, path: Path, write_torch: bool = True) -> None:
        """Write ``<stem>.npz`` (numpy weights + definition: what sysid_node loads), a ``.json`` side-car with
        the definition, and (``write_torch``, where torch is installed) the ``.pt`` (state dict + definition)."""
        path = Path(path)
        d = self._definition()
        header = {'format': DNN_FORMAT, 'format_version': DNN_FORMAT_VERSION, **d}
        arrays = {f'{i}.{k}': a for i, (w, b) in zip(LINEAR_NAMES, self.layers)
                  for k, a in (('weight', w), ('bias', b))}
        blob = np.frombuffer(json.dumps(header, sort_keys=True).encode('utf-8'), dtype=np.uint8)
        tmp = path.with_name(path.stem + '.npz.tmp')
        with open(tmp, 'wb') as f:
            np.savez(f, **{DNN_HEADER_KEY: blob}, **arrays)
        tmp.replace(path.with_suffix('.npz'))
        try:
            import torch
        except ImportError:
            write_torch = False
        if write_torch:
            torch.save({'state_dict': self.torch_net().state_dict(), **d}, path.with_suffix('.pt'))
        path.with_suffix('.json').write_text(json.dumps({k: v for k, v in d.items()
                                                         if k not in ('feat_mean', 'feat_std')}, indent=1))

    @classmethod
    def load(cls, path: Path | str = DEFAULT_MODEL) -> 'DnnMrftModel':
        """Load a model written by save(): an ``.npz`` with numpy alone, a ``.pt`` with torch; ValueError
        naming the file when it is missing, corrupt or inconsistent (shapes checked before reading weights)."""
        path = Path(path)
        if path.suffix != '.npz':
            return cls.load_torch(path)
        from hdi_detector.artifact.npz import npy_member_header, read_npy_member

        try:
            with zipfile.ZipFile(path) as zf:
                if npy_member_header(zf, f'{DNN_HEADER_KEY}.npy')[1] != np.uint8:
                    raise ValueError('header is not a JSON byte string')
                d = json.loads(read_npy_member(zf, f'{DNN_HEADER_KEY}.npy').tobytes().decode('utf-8'))
                if d.get('format') != DNN_FORMAT or d.get('format_version') != DNN_FORMAT_VERSION:
                    raise ValueError(f'format {d.get("format")!r} version {d.get("format_version")!r}, expected '
                                     f'{DNN_FORMAT!r} version {DNN_FORMAT_VERSION}')
                space = ParameterSpace.from_dict(d['space'])
                hidden, n_in = int(d['hidden']), N_CYCLE_POINTS + 2
                if not (1 <= hidden <= MAX_HIDDEN and 2 <= space.n_classes <= MAX_CLASSES):
                    raise ValueError(f'hidden {hidden} / {space.n_classes} classes out of range (refused before '
                                     'allocating)')
                dims = [(hidden, n_in), (hidden, hidden), (space.n_classes, hidden)]
                for i, (o, k) in zip(LINEAR_NAMES, dims):
                    for name, want in ((f'{i}.weight', (o, k)), (f'{i}.bias', (o,))):
                        shape, dtype = npy_member_header(zf, f'{name}.npy')
                        if shape != want or dtype != np.float32:
                            raise ValueError(f'{name} is {dtype} {shape}, expected float32 {want}')
                layers = [(read_npy_member(zf, f'{i}.weight.npy'), read_npy_member(zf, f'{i}.bias.npy'))
                          for i in LINEAR_NAMES]
            mean, std = np.asarray(d['feat_mean'], np.float32), np.asarray(d['feat_std'], np.float32)
            if mean.shape != (n_in,) or std.shape != (n_in,) or not (np.isfinite(mean).all() and (std > 0).all()):
                raise ValueError('feature normalisation must be finite, std > 0, one value per input')
            if not all(np.isfinite(a).all() for pair in layers for a in pair):
                raise ValueError('weights contain NaN or inf')
        except FileNotFoundError:
            raise ValueError(f'cannot load DNN-MRFT model {path}: file not found') from None
        except Exception as exc:  # noqa: BLE001 - any corruption becomes one clear error naming the file
            raise ValueError(f'cannot load DNN-MRFT model {path}: {type(exc).__name__}: {exc}') from None
        return cls(layers, space, d['beta'], mean, std, d.get('meta'))

    @classmethod
    def load_torch(cls, path: Path) -> 'DnnMrftModel':
        """Load the ``.pt`` written by save() (needs torch); ValueError naming the file on a bad one."""
        import torch

        try:
            d = torch.load(path, map_location='cpu', weights_only=True)
            space = ParameterSpace.from_dict(d['space'])
            net = cls.build_net(N_CYCLE_POINTS + 2, space.n_classes, int(d['hidden']))
            net.load_state_dict(d['state_dict'])
        except Exception as exc:  # any corruption becomes one clear error
            raise ValueError(f'cannot load DNN-MRFT model {path}: {exc}') from exc
        net.eval()
        return cls(net, space, d['beta'], np.array(d['feat_mean']), np.array(d['feat_std']), d.get('meta'))

    def probabilities(self, features: np.ndarray) -> np.ndarray:
        """Class probabilities (batch, n_classes) for feature rows (batch or one row), float64."""
        x = ((np.atleast_2d(features) - self.feat_mean) / self.feat_std).astype(np.float32)
        for k, (w, b) in enumerate(self.layers):
            x = x @ w.T + b  # float32, as torch's Linear
            if k < len(self.layers) - 1:
                np.maximum(x, np.float32(0.0), out=x)
        z = x.astype(np.float64)
        e = np.exp(z - z.max(axis=-1, keepdims=True))
        return e / e.sum(axis=-1, keepdims=True)

    def predict(self, features: np.ndarray, top_k: int = 3) -> list[tuple[np.ndarray, float]]:
        """Top-k candidates: [(array (T1, T_prop, tau), probability)], best first."""
        p = self.probabilities(features)[0]
        order = np.argsort(p)[::-1][:top_k]
        return [(self._grid[i].copy(), float(p[i])) for i in order]
