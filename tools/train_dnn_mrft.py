"""Reproducible training of the shipped DNN-MRFT classifier (hdi_detector/sysid/models/dnn_mrft_z.pt).

    nice .venv/bin/python tools/train_dnn_mrft.py [--samples 12000] [--seed 0] [--out PATH]

1. Draw plants log-uniformly from the ParameterSpace ranges (K_eq = 1, h = 1: the shape is
   invariant to both), simulate a 10 s MRFT (beta fixed) of each, vectorised, at 500 Hz.
2. Measure the steady oscillation and compute the cycle features; add measurement-noise copies
   (noise std 0-8% of the amplitude, seeded Generator) before averaging the cycle.
3. Label = nearest grid cell; train the MLP classifier (Adam, cross-entropy), 1 torch thread.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

# Run from a checkout (``python tools/train_dnn_mrft.py``): the package beside this folder.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from hdi_detector.sysid.dnn_mrft import DEFAULT_MODEL, N_CYCLE_POINTS, DnnMrftModel, ParameterSpace, cycle_features
from hdi_detector.sysid.mrft import MrftConfig, simulate_mrft
from hdi_detector.sysid.oscillation import measure_oscillation

DEFAULT_BETA = -0.5
SIM_DT_S = 0.002
DURATION_S = 10.0


def draw_plants(space: ParameterSpace, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) log-uniform (T1, T_prop, tau) inside the space."""
    cols = [np.exp(rng.uniform(np.log(lo), np.log(hi), n))
            for lo, hi in (space.t1_range_s, space.t_prop_range_s, space.tau_range_s)]
    return np.stack(cols, axis=1)


def simulate_features(params: np.ndarray, beta: float, rng: np.random.Generator, noise_copies: int = 2,
                      batch: int = 2000) -> tuple[np.ndarray, np.ndarray]:
    """Features (M, 66) and the row of params each came from (M,), for converged runs only."""
    cfg = MrftConfig(h=1.0, beta=beta, noise_band=0.0, min_switch_interval_s=0.02, smoothing_tau_s=0.004)
    feats, rows = [], []
    for b0 in range(0, len(params), batch):
        p = params[b0:b0 + batch]
        t, e, u = simulate_mrft(np.ones(len(p)), p[:, 0], p[:, 1], p[:, 2], cfg, DURATION_S, dt_s=SIM_DT_S)
        for i in range(len(p)):
            osc = measure_oscillation(t, e[i], u[i], harmonics=(1,))
            if not osc.converged:
                continue
            feats.append(cycle_features(t, e[i], u[i], osc))
            rows.append(b0 + i)
            for _ in range(noise_copies):
                en = e[i] + rng.normal(0.0, rng.uniform(0.0, 0.08) * osc.a0, e.shape[1])
                feats.append(cycle_features(t, en, u[i], osc))
                rows.append(b0 + i)
    return np.array(feats, dtype=np.float32), np.array(rows)


def train(samples: int = 12000, seed: int = 0, epochs: int = 60, beta: float = DEFAULT_BETA,
          space: ParameterSpace = ParameterSpace(), out: Path = DEFAULT_MODEL) -> DnnMrftModel:
    """Simulate, train and save; returns the model. Prints progress and held-out accuracy."""
    import torch

    torch.set_num_threads(1)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    t0 = time.time()
    params = draw_plants(space, samples, rng)
    x, rows = simulate_features(params, beta, rng)
    y = space.nearest_class(params[rows, 0], params[rows, 1], params[rows, 2])
    print(f'simulated {samples} plants -> {len(x)} feature rows in {time.time() - t0:.0f} s')
    # Hold out 10% of the plants (all copies of a plant on the same side).
    held = rng.random(samples) < 0.1
    te = held[rows]
    mean, std = x[~te].mean(axis=0), x[~te].std(axis=0) + 1e-6
    xn = torch.from_numpy((x - mean) / std)
    yt = torch.from_numpy(y.astype(np.int64))
    net = DnnMrftModel.build_net(N_CYCLE_POINTS + 2, space.n_classes)
    opt = torch.optim.Adam(net.parameters(), lr=2e-3, weight_decay=1e-5)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, epochs)
    tr_idx = np.nonzero(~te)[0]
    loss_fn = torch.nn.CrossEntropyLoss(label_smoothing=0.05)
    for ep in range(epochs):
        net.train()
        perm = torch.from_numpy(rng.permutation(tr_idx))
        for i in range(0, len(perm), 256):
            bi = perm[i:i + 256]
            opt.zero_grad()
            loss = loss_fn(net(xn[bi]), yt[bi])
            loss.backward()
            opt.step()
        sched.step()
        if ep % 10 == 9 or ep == epochs - 1:
            net.eval()
            with torch.no_grad():
                pred = net(xn[te]).argmax(dim=-1).numpy()
            print(f'epoch {ep + 1}: loss {loss.item():.3f} held-out cell accuracy {np.mean(pred == y[te]):.3f}')
    net.eval()
    meta = {'samples': samples, 'seed': seed, 'epochs': epochs, 'sim_dt_s': SIM_DT_S, 'duration_s': DURATION_S,
            'train_s': round(time.time() - t0, 1)}
    model = DnnMrftModel(net, space, beta, mean, std, meta)
    model.save(out)
    print(f'saved {out} ({out.stat().st_size / 1024:.0f} KiB) in {time.time() - t0:.0f} s')
    return model


def main() -> None:
    """CLI entry (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--samples', type=int, default=12000)
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--epochs', type=int, default=60)
    ap.add_argument('--out', type=Path, default=DEFAULT_MODEL)
    a = ap.parse_args()
    train(a.samples, a.seed, a.epochs, out=a.out)


if __name__ == '__main__':
    main()
