"""The real-flight recipe's pieces: loss masks, augmentation, seed ensembles, refit, the paper's split."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from hdi_detector.interactions import Interaction
from hdi_detector.artifact.pt import load_artifact, save_artifact
from hdi_detector.features.table import FeatureTable
from hdi_detector.learning.dataset import boundary_mask, jitter_windows, time_warp
from hdi_detector.artifact.network import HdiEnsemble, HdiLstm
from hdi_detector.learning.paper_protocol import paper_split, run_paper_protocol, window_tables
from hdi_detector.learning.train import TrainConfig, fit, fit_ensemble, refit

torch.set_num_threads(1)
NAMES = ('accel_norm_xy', 'tilt_norm', 'accel_tilt_angle_rad', 'yaw_rad', 'motor_cw', 'motor_ccw')
TINY = dict(feature_set='six', units=8, layers=1, optimizer='adam', lr=1e-2, rate_hz=50.0, epochs=3,
            window_s=2.0, stride_s=1.0, batch_size=8, patience=5)
TWIST = int(Interaction.TWIST)


def _flight(seed: int, duration_s: float = 8.0, rate: float = 50.0) -> FeatureTable:
    rng = np.random.default_rng(seed)
    t = np.arange(int(duration_s * rate)) / rate
    lab = np.zeros(len(t), int)
    v = rng.normal(0.0, 0.05, (len(t), 6)) + np.array([0.2, 0.02, 2.0, 0.0, 0.55, 0.55])
    on = (t >= 3.0) & (t < 4.2)
    lab[on] = TWIST
    v[on, 3] += 0.3
    v[on, 4] += 0.15
    v[on, 5] -= 0.15
    return FeatureTable(t, NAMES, v, lab, ('none', 'twist'), f'synthetic{seed}', info={'resampled_hz': rate})


def test_boundary_mask_blanks_onsets_and_ends():
    lab = np.array([0, 0, 2, 2, 2, 2, 0, 0, 0, 2, 2])
    assert boundary_mask(lab, 2, 1).tolist() == [1, 1, 0, 0, 1, 1, 0, 1, 1, 0, 0]
    assert boundary_mask(lab, 0, 0).tolist() == [1] * len(lab)
    # An event at the very start, and one class following another directly.
    assert boundary_mask(np.array([2, 2, 2, 1, 1, 0]), 1, 1).tolist() == [0, 1, 1, 0, 1, 0]


def test_time_warp_speeds_up_and_slows_down():
    x = np.arange(10, dtype=np.float64)[:, None]
    y = (np.arange(10) >= 5).astype(int)
    xf, yf = time_warp(x, y, 2.0)
    assert xf[:, 0].tolist() == [0, 2, 4, 6, 8] and yf.tolist() == [0, 0, 0, 1, 1]
    xs, ys = time_warp(x, y, 0.5)
    assert len(xs) == 19 and xs[1, 0] == pytest.approx(0.5) and xs[-1, 0] == 9.0 and ys[-1] == 1
    x1, y1 = time_warp(x, y, 1.0)
    assert np.array_equal(x1, x) and np.array_equal(y1, y)
    with pytest.raises(ValueError):
        time_warp(x, y, 0.0)


def test_jitter_windows_keeps_levels_and_is_seeded():
    xb = np.zeros((4, 10, 3), np.float32)
    xb[:, 5:, :] = 1.0
    assert jitter_windows(xb, np.random.default_rng(0)) is xb  # nothing asked: no copy
    g = jitter_windows(xb, np.random.default_rng(1), scale_jitter=0.5)
    med = np.median(xb, axis=1, keepdims=True)
    ratio = (g - med)[:, 5:, :] / (xb - med)[:, 5:, :]
    assert np.all((ratio > 0.5 - 1e-6) & (ratio < 1.5 + 1e-6)) and not np.allclose(g, xb)
    n1 = jitter_windows(xb, np.random.default_rng(2), noise_std=0.1)
    n2 = jitter_windows(xb, np.random.default_rng(2), noise_std=0.1)
    assert np.array_equal(n1, n2) and 0.05 < float(np.std(n1 - xb)) < 0.2


def test_ensemble_streams_and_averages_probabilities(tmp_path):
    torch.manual_seed(0)
    members = [HdiLstm(6, 2, layers=1, units=8, dense_units=4), HdiLstm(6, 2, layers=2, units=5, dense_units=4)]
    ens = HdiEnsemble(members).eval()
    x = torch.randn(1, 30, 6)
    with torch.no_grad():
        full, _ = ens(x)
        mean = sum(torch.softmax(m(x)[0], -1) for m in members) / 2
        assert torch.allclose(torch.softmax(full, -1), mean, atol=1e-6)
        state, steps = None, []
        for k in range(30):  # step by step, as the detector runs it
            out, state = ens(x[:, k:k + 1], state)
            steps.append(out)
        assert torch.allclose(torch.cat(steps, 1), full, atol=1e-5)
    with pytest.raises(ValueError):
        HdiEnsemble([HdiLstm(6, 2), HdiLstm(5, 2)])
    res = fit_ensemble(TrainConfig(**TINY), [_flight(0), _flight(1)], [_flight(2)], ('none', 'twist'), members=2)
    assert isinstance(res.model, HdiEnsemble) and len(res.members) == 2
    assert res.members[0].config.seed != res.members[1].config.seed
    path = save_artifact(tmp_path / 'ens.pt', res.model, res.meta('ens', '1.0.0', 3))
    art = load_artifact(path)
    assert isinstance(art.model, HdiEnsemble) and len(art.model.members) == 2
    xr = _flight(3).values
    assert np.allclose(art.predict_proba(xr), torch.softmax(res.model(
        torch.as_tensor((xr - res.norm_mean) / res.norm_std, dtype=torch.float32)[None])[0][0], -1).detach().numpy(),
        atol=1e-5)


def test_augmented_masked_training_and_refit_are_deterministic():
    cfg = TrainConfig(**TINY, noise_std=0.1, scale_jitter=0.2, time_warp=0.1, ignore_onset_s=0.1,
                      ignore_offset_s=0.1, weight_decay=1e-3)
    train, val = [_flight(0), _flight(1)], [_flight(2)]
    a = fit(cfg, train, val, ('none', 'twist'))
    b = fit(cfg, train, val, ('none', 'twist'))
    assert [h['loss'] for h in a.history] == [h['loss'] for h in b.history]
    r = refit(a, [*train, *val])
    assert r.best_epoch == a.best_epoch and len(r.history) == a.best_epoch + 1
    assert r.model.n_classes == 2 and np.isnan(r.val_accuracy)
    plain = fit(dataclasses.replace(cfg, noise_std=0.0, scale_jitter=0.0, time_warp=0.0), train, val, ('none', 'twist'))
    assert [h['loss'] for h in plain.history] != [h['loss'] for h in a.history]


def test_paper_split_shuffles_windows_of_all_flights():
    flights = [_flight(i, duration_s=10.0) for i in range(3)]
    wins = window_tables(flights, 0.5, 50.0)
    assert len(wins) == 60 and all(len(w) == 25 for w in wins)
    tr, va, te = paper_split(flights, 0.5, 50.0, np.random.default_rng(0))
    assert (len(tr), len(va), len(te)) == (30, 15, 15)
    assert {w.source for w in tr} | {w.source for w in va} | {w.source for w in te} == {w.source for w in wins}
    assert len({w.source.split('[')[0] for w in te}) == 3  # test windows come from every flight
    tr2, _, _ = paper_split(flights, 0.5, 50.0, np.random.default_rng(0))
    assert [w.source for w in tr2] == [w.source for w in tr]
    with pytest.raises(ValueError):
        paper_split(flights, 0.5, 50.0, np.random.default_rng(0), fractions=(0.5, 0.5, 0.5))
    res = run_paper_protocol(flights, TrainConfig(**TINY), ('none', 'twist'), window_s=0.5)
    assert res.windows == (30, 15, 15) and 0.0 <= res.accuracy <= 1.0 and res.confusion.sum() == 15 * 25


def _gappy(seed: int) -> FeatureTable:
    """A synthetic flight with a 1 s hole in its log (as the real flights have)."""
    f = _flight(seed, duration_s=9.0)
    keep = (f.t_s < 5.5) | (f.t_s >= 6.5)
    return FeatureTable(f.t_s[keep], f.names, f.values[keep], f.labels[keep], f.class_names, f.source, dict(f.info))


def test_gaps_split_training_and_restart_evaluation():
    from hdi_detector.learning.dataset import gap_starts, split_at_gaps
    from hdi_detector.learning.train import predict_proba
    f = _gappy(0)
    assert gap_starts(f.t_s, 0.1).tolist() == [0, int(np.sum(f.t_s < 5.5))] and gap_starts(f.t_s, 0.0).tolist() == [0]
    segs = split_at_gaps(f, 0.1)
    assert [len(s) for s in segs] == [int(np.sum(f.t_s < 5.5)), int(np.sum(f.t_s >= 6.5))]
    model = HdiLstm(6, 2, units=8, dense_units=4).eval()
    mean, std = np.zeros(6), np.ones(6)
    joined = predict_proba(model, mean, std, f.values, f.t_s, 0.1)
    apart = np.concatenate([predict_proba(model, mean, std, s.values) for s in segs])
    assert np.allclose(joined, apart) and not np.allclose(joined, predict_proba(model, mean, std, f.values))


def test_train_cli_loo_recipe_and_paper_split(tmp_path, capsys):
    from hdi_detector.features.table import save_feature_csv
    from hdi_detector.learning.train_cli import main
    paths = [str(save_feature_csv(_gappy(i), tmp_path / f'f{i}.csv')) for i in range(3)]
    tiny = ['--rate-hz', '50', '--epochs', '2', '--units', '8', '--layers', '1', '--optimizers', 'adam',
            '--lr', '1e-2', '--window-s', '2', '--stride-s', '1', '--feature-sets', 'six', '--quiet']
    assert main([*paths, '--loo', '--trials', '0', '--recipe', 'real-twist', '--ensemble', '2', '--refit',
                 '--max-gap-s', '0.1', '--noise-std', '0.05', '--calibrate', '--report', str(tmp_path / 'loo'), *tiny]) == 0
    report = (tmp_path / 'loo' / 'report.md').read_text()
    assert 'ensemble of 2 seeds' in report and 'refit on whole training flights' in report
    assert 'class prior calibrated' in report
    assert 'Pooled per-step accuracy' in capsys.readouterr().out
    assert main([*paths, '--paper-split', '--trials', '0', '--paper-window-s', '0.5', *tiny]) == 0
    assert 'Paper protocol' in capsys.readouterr().out


def test_recipe_artifact_is_an_ensemble_the_evaluate_cli_reads(tmp_path, capsys):
    from hdi_detector.learning import evaluate_cli, train_cli
    from hdi_detector.features.table import save_feature_csv
    paths = [str(save_feature_csv(_gappy(i), tmp_path / f'f{i}.csv')) for i in range(3)]
    out = tmp_path / 'twist.pt'
    assert train_cli.main([*paths[:2], '--val', paths[2], '--trials', '1', '--recipe', 'real-twist', '--rate-hz', '50',
                           '--epochs', '2', '--units', '8', '--window-s', '2', '--quiet', '--out', str(out)]) == 0
    art = load_artifact(out)
    assert isinstance(art.model, HdiEnsemble) and len(art.model.members) == 3
    assert art.meta.training['config']['max_gap_s'] == 0.1 and art.meta.training['config']['noise_std'] == 0.1
    assert evaluate_cli.main([paths[2], '--model', str(out), '--max-gap-s', '0.1']) == 0
    assert 'Pooled per-step accuracy' in capsys.readouterr().out


def test_train_cli_trials_0_trains_the_recipe_and_says_how_n_was_chosen(tmp_path):
    from hdi_detector.learning import train_cli
    from hdi_detector.features.table import save_feature_csv
    paths = [str(save_feature_csv(_gappy(i), tmp_path / f'f{i}.csv')) for i in range(3)]
    tiny = ['--rate-hz', '50', '--epochs', '1', '--units', '8', '--window-s', '2', '--ensemble', '1', '--quiet']
    out = tmp_path / 'm.pt'
    # No search (the optuna 'Record does not exist' of an empty study): the recipe's network is trained.
    assert train_cli.main([*paths[:2], '--val', paths[2], '--trials', '0', '--recipe', 'real-twist', *tiny,
                           '--out', str(out)]) == 0
    art = load_artifact(out)
    assert art.meta.training['trials'] == 0 and art.meta.training['config']['units'] == 8
    # Three short flights are little validation data: auto chooses n on leave-one-flight-out predictions.
    assert art.meta.training['confirmation_n_basis'].startswith('leave-one-flight-out over the 3')
    assert train_cli.main([*paths[:2], '--val', paths[2], '--trials', '0', '--recipe', 'real-twist', *tiny,
                           '--choose-n', 'val', '--out', str(out)]) == 0
    assert load_artifact(out).meta.training['confirmation_n_basis'].startswith('validation: 1 flights')
