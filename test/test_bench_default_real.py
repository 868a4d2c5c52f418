"""The evaluation path of the shipped default on the real flights (test/bench/bench_default_real.py,
train_sibling.py; issue 15 item 7): what is held, what a sibling is, and the evaluation on the flights."""
from __future__ import annotations

import sys

import numpy as np
import pytest

from conftest import REAL_FLIGHTS, REPO_ROOT, needs_real_flights

sys.path.insert(0, str(REPO_ROOT / 'test' / 'bench'))

SIX = ('accel_norm_xy', 'tilt_norm', 'accel_tilt_angle_rad', 'yaw_rad', 'motor_cw', 'motor_ccw')


def _table(names=SIX, n=50):
    from hdi_detector.features.table import FeatureTable
    t = np.arange(n) / 100.0
    return FeatureTable(t, names, np.ones((n, len(names))), np.zeros(n), ('none', 'twist'), 'synthetic')


def test_missing_features_are_held_at_their_hover_value_and_nothing_else_is_invented():
    from bench_default_real import with_held, HOVER_VALUE
    names = SIX + ('z_error_m', 'pull_accel_mps2')
    held = with_held(_table(), names, HOVER_VALUE)
    assert held.select(SIX).tolist() == _table().select(SIX).tolist()   # the flights' own columns untouched
    assert np.all(held.select(['z_error_m', 'pull_accel_mps2']) == 0.0)
    with pytest.raises(KeyError):
        with_held(_table(), SIX + ('motor_cw_scaled',), HOVER_VALUE)   # no honest constant: refused


def test_sibling_drops_exactly_what_the_real_flights_lack():
    from bench_default_real import HOVER_VALUE
    from hdi_detector.features.definitions import FEATURE_SETS
    from train_sibling import NOT_IN_REAL_FLIGHTS, sibling_set
    assert set(NOT_IN_REAL_FLIGHTS) == set(HOVER_VALUE)
    assert sibling_set(FEATURE_SETS['six_ez']) == 'six'
    assert sibling_set(FEATURE_SETS['six_rel_ezf']) == 'six_rel'
    assert sibling_set(FEATURE_SETS['six_rel']) == 'six_rel'
    with pytest.raises(ValueError):
        sibling_set(('tilt_norm', 'z_error_m'))


def test_sibling_command_carries_the_shipped_recipe(tmp_path):
    import json
    from train_sibling import sibling_command
    model = REPO_ROOT / 'hdi_detector' / 'models' / 'default.pt'
    cfg = json.loads(model.with_suffix('.json').read_text())['meta']['training']['config']
    cmd = sibling_command(model, tmp_path / 's.pt', ['train/'], ['val/'])
    args = dict(zip(cmd, cmd[1:]))
    from hdi_detector.features.definitions import FEATURE_SETS
    from train_sibling import NOT_IN_REAL_FLIGHTS
    sib = FEATURE_SETS[args['--feature-sets']]
    assert set(sib) == set(FEATURE_SETS[cfg['feature_set']]) - set(NOT_IN_REAL_FLIGHTS) and args['--trials'] == '0'
    assert args['--units'] == str(cfg['units']) and args['--layers'] == str(cfg['layers'])
    assert args['--epochs'] == str(cfg['epochs']) and args['--lr'] == str(cfg['lr'])
    assert args['--optimizers'] == cfg['optimizer'] and args['--objective'] == cfg['objective']
    assert '--no-mirror' not in cmd and args['--out'] == str(tmp_path / 's.pt')


@needs_real_flights
def test_default_on_the_real_flights_runs_with_held_inputs():
    """The shipped default evaluated on the five real flights: every flight, every twist accounted for."""
    import torch
    torch.set_num_threads(1)
    from bench_default_real import HOVER_VALUE, missing_features, with_held
    from bench_sim_to_real import evaluate_real, real_tables
    from hdi_detector.artifact.pt import load_artifact
    art = load_artifact(REPO_ROOT / 'hdi_detector' / 'models' / 'default.pt')
    real = real_tables(REAL_FLIGHTS, art.feature_rate_hz)
    missing = missing_features(art, real)
    assert missing and set(missing) <= set(HOVER_VALUE)   # the hover-relative columns are computed, not held
    evals = evaluate_real(art, [with_held(t, art.feature_names, HOVER_VALUE) for t in real],
                          art.meta.confirmation_steps)
    assert len(evals) == 5
    assert sum(1 for e in evals for ev in e.events.true_events if ev.interaction == 2) == 12


@needs_real_flights
def test_kept_sibling_needs_nothing_held():
    """The kept v3 sibling reads every input from the real flights (figures in doc/simulator.md)."""
    from bench_default_real import missing_features
    from bench_sim_to_real import real_tables
    from hdi_detector.artifact.pt import load_artifact
    art = load_artifact(REPO_ROOT / 'test' / 'bench' / 'real_siblings' / 'default-sim-v3-sibling.pt')
    assert art.feature_set == 'six'
    assert missing_features(art, real_tables(REAL_FLIGHTS, art.feature_rate_hz)) == []
