"""The command that trains a model's sibling on the real flights' features (issue 15 item 7).

    python test/bench/train_sibling.py MODEL.pt --out SIBLING.pt DATA... --val VAL... [--run]

A sibling has the model's recipe, read from its artifact (``meta.training.config``: architecture,
optimiser, learning rate, epochs, patience, loss weights, windows, augmentation, seed; its platform and
version), and the feature set that is the model's minus what the real flights lack (``z_error_m``,
``pull_accel_mps2``, ``accel_z_mps2``): ``six_ez`` -> ``six``, ``six_rel_ezf`` -> ``six_rel``. It is trained
with ``--trials 0`` (the recipe's one network) on the DATA given (feature tables with every feature, e.g.
``retrain_default.sh``'s ``csv/train csvw/train`` and ``--val csv/val``): the same kind of flights as the
model, its own flights where they still exist. Prints the command; ``--run`` runs it.
"""
from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
from pathlib import Path

NOT_IN_REAL_FLIGHTS = ('z_error_m', 'pull_accel_mps2', 'accel_z_mps2')
# TrainConfig field -> train_cli flag (every field the CLI sets; the others must be at their defaults).
FLAGS = {'layers': '--layers', 'units': '--units', 'optimizer': '--optimizers', 'lr': '--lr', 'epochs': '--epochs',
         'patience': '--patience', 'objective': '--objective', 'onset_s': '--onset-s', 'onset_boost': '--onset-boost',
         'max_gap_s': '--max-gap-s', 'weight_power': '--weight-power', 'window_s': '--window-s',
         'stride_s': '--stride-s', 'batch_size': '--batch-size', 'noise_std': '--noise-std',
         'scale_jitter': '--scale-jitter', 'time_warp': '--time-warp', 'ignore_onset_s': '--ignore-onset-s',
         'ignore_offset_s': '--ignore-offset-s', 'weight_decay': '--weight-decay', 'dropout': '--dropout',
         'warmup_s': '--warmup-s', 'seed': '--seed', 'rate_hz': '--rate-hz'}


def sibling_set(names: tuple[str, ...]) -> str:
    """The named feature set equal to ``names`` without the features the real flights lack."""
    from hdi_detector.features.definitions import FEATURE_SETS
    want = tuple(n for n in names if n not in NOT_IN_REAL_FLIGHTS)
    for set_name, set_names in FEATURE_SETS.items():
        if set_names == want:
            return set_name
    raise ValueError(f'no named feature set holds exactly {want}')


def sibling_command(model: Path, out: Path, data: list[str], val: list[str]) -> list[str]:
    """The train_cli argument list of ``model``'s sibling."""
    from hdi_detector.artifact.pt import load_artifact
    from hdi_detector.learning.train import TrainConfig
    art = load_artifact(model)
    cfg = dict(art.meta.training.get('config', {}))
    default = TrainConfig()
    for key, value in cfg.items():   # a recipe the CLI cannot express is refused, not silently changed
        if key not in FLAGS and key not in ('feature_set', 'mirror') and getattr(default, key, value) != value:
            raise ValueError(f'{model}: training config {key} = {value!r} has no train_cli flag')
    cmd = [sys.executable, '-m', 'hdi_detector.learning.train_cli', *data, '--val', *val, '--trials', '0',
           '--feature-sets', sibling_set(art.feature_names), '--threads', '1', '--quiet']
    for key, flag in FLAGS.items():
        if key in cfg:
            cmd += [flag, str(cfg[key])]
    if not cfg.get('mirror', True):
        cmd.append('--no-mirror')
    cmd += ['--platform', art.meta.platform_name or 'qdrone', '--model-id', f'{art.model_id}-sibling',
            '--version', str(art.meta.version), '--out', str(out)]
    return cmd


def main(argv: list[str] | None = None) -> int:
    """Command line."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('model', type=Path)
    ap.add_argument('data', nargs='+')
    ap.add_argument('--val', nargs='+', required=True)
    ap.add_argument('--out', type=Path, required=True)
    ap.add_argument('--run', action='store_true')
    args = ap.parse_args(argv)
    cmd = sibling_command(args.model, args.out, args.data, args.val)
    print(shlex.join(cmd))
    return subprocess.call(cmd) if args.run else 0


if __name__ == '__main__':
    sys.exit(main())
