"""Training and the optuna search: learning works, two workers share one study, interrupted searches resume."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import optuna
import pytest
import torch

from hdi_detector.interactions import Interaction
from hdi_detector.artifact.pt import load_artifact
from hdi_detector.features.table import FeatureTable, save_feature_csv
from hdi_detector.learning.search import SearchSpace, finished_trials, run_search
from hdi_detector.learning.train import TrainConfig, fit

torch.set_num_threads(1)
NAMES = ('accel_norm_xy', 'tilt_norm', 'accel_tilt_angle_rad', 'yaw_rad', 'motor_cw', 'motor_ccw')
TINY = dict(rate_hz=50.0, epochs=3, window_s=2.0, stride_s=1.0, batch_size=8, patience=5)
SPACE = SearchSpace(layers=[1], units=[8], optimizers=['adam', 'rmsprop'], feature_sets=['four', 'six'],
                    lr_range=(3e-3, 1e-2))


def _flight(seed: int, duration_s: float = 12.0, rate: float = 50.0) -> FeatureTable:
    """Synthetic twist flight: yaw error and the CW/CCW split bump during twists, noise elsewhere."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(duration_s * rate)) / rate
    lab = np.zeros(len(t), int)
    v = rng.normal(0.0, 0.05, (len(t), 6)) + np.array([0.2, 0.02, 2.0, 0.0, 0.55, 0.55])
    for start in (2.0 + seed % 2, 7.0):
        on = (t >= start) & (t < start + 1.2)
        lab[on] = int(Interaction.TWIST)
        sign = 1.0 if seed % 2 else -1.0
        v[on, 3] += sign * 0.3
        v[on, 4] += sign * 0.15
        v[on, 5] -= sign * 0.15
    return FeatureTable(t, NAMES, v, lab, ('none', 'twist'), f'synthetic{seed}',
                        info={'resampled_hz': rate})


def test_fit_learns_synthetic_twists():
    cfg = TrainConfig(feature_set='six', units=16, layers=1, optimizer='adam', lr=1e-2, **{**TINY, 'epochs': 12})
    res = fit(cfg, [_flight(i) for i in range(4)], [_flight(10), _flight(11)], class_names=('none', 'twist'))
    assert res.val_balanced_accuracy > 0.8
    assert res.model.n_classes == 2 and res.history


def test_interrupted_search_resumes(tmp_path):
    storage = f'sqlite:///{tmp_path / "s.db"}'
    train, val = [_flight(i) for i in range(2)], [_flight(5)]
    calls = []

    def interrupt_second(res, path):
        calls.append(path)
        if len(calls) == 2:
            raise KeyboardInterrupt  # what Ctrl-C does mid-search

    with pytest.raises(KeyboardInterrupt):
        run_search(train, val, TrainConfig(**TINY), storage=storage, study_name='s', n_trials=4, space=SPACE,
                   trial_dir=tmp_path, save_trial=interrupt_second, show_progress=False)
    study = optuna.load_study(study_name='s', storage=storage)
    assert finished_trials(study) == 1
    study = run_search(train, val, TrainConfig(**TINY), storage=storage, study_name='s', n_trials=4, space=SPACE,
                       show_progress=False)
    assert finished_trials(study) == 4  # only the three missing trials ran
    assert study.trials[0].state == optuna.trial.TrialState.COMPLETE


def test_two_workers_share_one_study(tmp_path):
    for i in range(3):
        save_feature_csv(_flight(i), tmp_path / 'data' / f'f{i}.csv')
    save_feature_csv(_flight(7), tmp_path / 'val' / 'v.csv')
    storage = f'sqlite:///{tmp_path / "shared.db"}'
    cmd = [sys.executable, '-m', 'hdi_detector.learning.train_cli', str(tmp_path / 'data'), '--val', str(tmp_path / 'val'),
           '--trials', '6', '--storage', storage, '--study-name', 'shared', '--rate-hz', '50', '--epochs', '2',
           '--window-s', '2', '--units', '8', '--layers', '1', '--feature-sets', 'four,six', '--quiet']
    workers = [subprocess.Popen([*cmd, '--out', str(tmp_path / f'w{k}.pt'), '--seed', str(k)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for k in range(2)]
    for w in workers:
        out, err = w.communicate(timeout=120)
        assert w.returncode == 0, err
    study = optuna.load_study(study_name='shared', storage=storage)
    assert finished_trials(study) == 6  # together, not 6 each
    counted = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    workers_seen = {t.user_attrs.get('worker') for t in study.trials if t.state in counted}
    assert len(workers_seen) == 2
    art = load_artifact(tmp_path / 'w0.pt')
    assert art.class_names == ('none', 'twist') and art.feature_rate_hz == 50.0
    # The evaluation CLI on the same flights: Markdown metrics on stdout, report with PNG plots.
    from hdi_detector.learning import evaluate_cli
    assert evaluate_cli.main([str(tmp_path / 'val'), '--model', str(tmp_path / 'w0.pt'),
                              '--report', str(tmp_path / 'report')]) == 0
    md = (tmp_path / 'report' / 'report.md').read_text()
    assert 'per-step acc' in md and '| twist |' in md
    assert (tmp_path / 'report' / 'confusion.png').stat().st_size > 1000
    # Plots are named after each flight's file (issue 19), one per flight, linked from the report.
    plots = [f for f in (tmp_path / 'report').glob('*.png') if f.name != 'confusion.png']
    assert plots and all(f.stat().st_size > 1000 and f.name in md for f in plots)
    assert evaluate_cli.main([str(tmp_path / 'val'), '--model', str(tmp_path / 'missing.pt')]) == 2
