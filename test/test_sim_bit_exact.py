"""The simulator's numbers, bit for bit, on seeded flights against a committed golden file (issue 18 point 5).

``test/data/sim_golden.npz`` was written by the simulator as it was before ``Simulator.step`` was split
into vehicle dynamics, controller, actuators and sensors (commit 7682aa2), with::

    PYTHONPATH=. .venv/bin/python test/test_sim_bit_exact.py --write

Each flight below exercises a part of the step (person forces and torques, setpoint moves, Dryden wind,
payload release and re-attach, battery sag, thrust and climb-rate noise, IMU noise and vibration, mocap
noise/latency/dropouts, ``set_z_gains``, hold-position, overrides, the unarmed branch, a 2 kHz physics
rate, dead times between physics steps, the batch step on arrays). Every array that a caller can see is compared: the live per-step outputs
(``imu_out``, ``motor_out``, ``mocap_out``, ``truth_out``, ``label_out``, ``setpoint_out``), periodic
``state()`` snapshots and every array of the flight log. The golden holds a SHA-256 digest of each
array's raw float64 bytes (and its shape), so equality is ``np.array_equal``, not closeness, plus every
100th row so that a failure says where the flight diverged.

Bit equality holds on one machine and numpy build (numpy's SIMD transcendental functions may differ in
the last bit between CPUs): where the environment differs from the one recorded in the golden, the test
compares the stored rows to 1e-6 instead and says so.
"""
from __future__ import annotations

import hashlib
import json
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hdi_detector.sim import CHANNEL_PITCH, CHANNEL_ROLL, CHANNEL_Z, Simulator, load_platform
from hdi_detector.sim.draw import random_flight
from hdi_detector.sim.simulator import BatchSimulator

GOLDEN = Path(__file__).parent / 'data' / 'sim_golden.npz'
EVERY = 100           # rows kept of each array to locate a divergence
SNAPSHOT_EVERY = 250  # steps between state() snapshots


def _environment() -> dict[str, Any]:
    """What bit equality depends on besides the code: numpy's version and the SIMD it dispatches to."""
    simd = {}
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as feats
        simd = sorted(k for k, v in feats.items() if v)
    except ImportError:   # pragma: no cover - older numpy layout
        pass
    import platform
    return {'numpy': np.__version__, 'machine': platform.machine(), 'python': platform.python_version(),
            'cpu_features': simd}


def _fly(sim: Simulator, actions: dict[float, Callable[[Simulator], Any]] | None = None,
         duration_s: float | None = None) -> dict[str, np.ndarray]:
    """Step ``sim`` to the end, calling ``actions[t]`` before the step at simulated time t; every live output."""
    actions = {int(round(t / sim.dt_s)): fn for t, fn in (actions or {}).items()}
    end = int(round((sim.scenario.duration_s if duration_s is None else duration_s) / sim.dt_s))
    rows: dict[str, list] = {n: [] for n in ('imu', 'motor', 'mocap', 'truth', 'label', 'setpoint', 'state',
                                             'action')}
    while sim.k < end:
        k = sim.k
        if k in actions:
            rows['action'].append((k, float(bool(actions[k](sim)))))
        if k % SNAPSHOT_EVERY == 0:
            st = sim.state()
            rows['state'].append((st['t_s'], *st['position_m'], *st['velocity_mps'], *st['q_wxyz'],
                                  *st['angular_velocity_rps'], *st['motor_speeds'], st['mass_kg'],
                                  float(st['payload_attached']), sim.hover_command, *sim.z_gains,
                                  float(sim.holding_position), sim.feedforward_command))
        sim.step()
        rows['imu'].append(sim.imu_out)
        rows['motor'].append(sim.motor_out)
        for s in sim.mocap_out:
            rows['mocap'].append((k, *s))
        if sim.truth_out is not None:
            rows['truth'].append(sim.truth_out)
            rows['label'].append(sim.label_out)
            rows['setpoint'].append(sim.setpoint_out)
    return {f'live_{n}': np.asarray(r, dtype=float).reshape(len(r), -1) for n, r in rows.items() if r}


def _log_arrays(log) -> dict[str, np.ndarray]:
    """Every array of a FlightLog (and its release time) under flat names."""
    out = {'log_t_s': log.t_s,
           'log_payload_release_s': np.array([np.nan if log.payload_release_s is None else log.payload_release_s])}
    for part in ('imu', 'mocap', 'motors', 'setpoint', 'truth', 'label'):
        obj = getattr(log, part)
        for name, value in vars(obj).items():
            out[f'log_{part}_{name}'] = np.asarray(value)
    return out


def _single(platform, scenario, seed, actions=None, record=True) -> dict[str, np.ndarray]:
    sim = Simulator(platform, scenario, np.random.default_rng(seed), record=record)
    out = _fly(sim, actions)
    if record:
        out.update(_log_arrays(sim.flight_log(seed=seed)))
    return out


def flight_mixed() -> dict[str, np.ndarray]:
    """qdrone: pull, twist, push, tap, a setpoint move, mocap dropouts, every sensor error and trim."""
    sc = {'name': 'mixed_12s', 'platform': 'qdrone', 'duration_s': 12.0, 'mocap_dropout_rate_hz': 3.0,
          'setpoints': [{'t_s': 0.0, 'position_m': [0.0, 0.0, 1.0], 'yaw_rad': 0.0},
                        {'t_s': 9.0, 'position_m': [0.5, 0.3, 1.1], 'yaw_rad': 0.3}],
          'wind': {'mean_mps': [1.0, 0.5, 0.0], 'start_s': 6.0},
          'events': [{'type': 'pull', 't_s': 1.0, 'duration_s': 1.2, 'magnitude_n': 4.5},
                     {'type': 'twist', 't_s': 3.0, 'duration_s': 1.3, 'torque_nm': 0.07},
                     {'type': 'push', 't_s': 5.0, 'duration_s': 1.0, 'magnitude_n': 3.0, 'direction': [0.0, 1.0, 0.0]},
                     {'type': 'tap', 't_s': 7.0, 'duration_s': 0.08, 'ramp_s': 0.0, 'magnitude_n': 10.0,
                      'direction': [1.0, 0.0, 0.0]}]}
    return _single(None, sc, 11)


def flight_windy_handover() -> dict[str, np.ndarray]:
    """qdrone_payload in 3 m/s Dryden wind (1.5x gusts), twist, tap, pull; new z gains twice mid-flight."""
    from hdi_detector.sim import load_scenario
    sc = replace(load_scenario('windy_handover'), duration_s=14.0)
    return _single(None, sc, 3, {6.0: lambda s: s.set_z_gains(30.0, 14.0, 5.0),
                                 9.5: lambda s: s.set_z_gains(46.0, 20.0)})


def flight_live_payload() -> dict[str, np.ndarray]:
    """payload_handover with record=False (as sim_node): hold, z/roll/pitch overrides, release, reload, release."""
    actions = {
        1.5: lambda s: s.set_hold_position(True), 2.7: lambda s: s.set_hold_position(False),
        5.0: lambda s: s.set_override(CHANNEL_Z, True, 0.3), 5.5: lambda s: s.set_override(CHANNEL_Z, False),
        6.0: lambda s: s.set_override(CHANNEL_ROLL, True, 0.004),
        6.2: lambda s: s.set_override(CHANNEL_PITCH, True, -0.003),
        6.4: lambda s: (s.set_override(CHANNEL_ROLL, False), s.set_override(CHANNEL_PITCH, False))[0],
        6.5: lambda s: s.release_payload(), 7.5: lambda s: s.attach_payload(),
        8.0: lambda s: s.set_z_gains(35.0, 16.0, 0.0), 8.5: lambda s: s.release_payload(),
        9.0: lambda s: s.attach_payload(0.15),
    }
    return _single(None, 'payload_handover', 5, actions, record=False)


def flight_hold_recorded() -> dict[str, np.ndarray]:
    """payload_handover recorded, hold-position during the pull, scheduled release."""
    return _single(None, 'payload_handover', 8, {2.9: lambda s: s.set_hold_position(True),
                                                 4.8: lambda s: s.set_hold_position(False)})


def flight_unarmed() -> dict[str, np.ndarray]:
    """Unarmed free fall with sensor noise (the zero-command branch)."""
    return _single('qdrone', {'name': 'fall', 'duration_s': 0.6, 'armed': False,
                              'setpoints': [{'t_s': 0.0, 'position_m': [0.0, 0.0, 5.0], 'yaw_rad': 0.4}]}, 2)


def flight_fast_no_tilt() -> dict[str, np.ndarray]:
    """2 kHz physics (other dead-time fractions), no tilt compensation, yawed start, a pull and a twist."""
    p = load_platform('qdrone')
    p = replace(p, controller=replace(p.controller, tilt_compensation=False))
    sc = {'name': 'fast', 'platform': 'qdrone', 'duration_s': 3.0, 'physics_rate_hz': 2000.0,
          'setpoints': [{'t_s': 0.0, 'position_m': [0.2, -0.1, 1.2], 'yaw_rad': 2.5}],
          'events': [{'type': 'pull', 't_s': 0.5, 'duration_s': 0.8, 'magnitude_n': 3.0},
                     {'type': 'twist', 't_s': 1.6, 'duration_s': 0.8, 'torque_nm': -0.06}]}
    return _single(p, sc, 4)


def flight_fractional_dead_times() -> dict[str, np.ndarray]:
    """Dead times between steps for the motors too (the profiles' 10 ms is a whole number of steps at 1 and 2 kHz)."""
    p = replace(load_platform('qdrone'), motor_dead_time_s=0.0103, z_command_delay_s=0.0503)
    return _single(p, {'name': 'fractional', 'platform': 'qdrone', 'duration_s': 2.5,
                       'events': [{'type': 'pull', 't_s': 0.5, 'duration_s': 1.0, 'magnitude_n': 4.0}]}, 9)


def flight_ideal() -> dict[str, np.ndarray]:
    """No sensor noise, ideal vehicle (the branches that switch the imperfections off)."""
    return _single('qdrone', {'name': 'ideal', 'duration_s': 3.0, 'sensor_noise': False, 'ideal_vehicle': True,
                              'events': [{'type': 'pull', 't_s': 1.0, 'duration_s': 1.0, 'magnitude_n': 4.0}]}, 0)


def _batch(base: str, seed: int) -> dict[str, np.ndarray]:
    drawn, i = [], 0
    while len(drawn) < 3:
        p, s = random_flight(seed, i, duration_s=(2.5, 4.0))
        if p.name == base:
            drawn.append((p, s))
        i += 1
    sim = BatchSimulator([p for p, _ in drawn], [s for _, s in drawn],
                         [np.random.default_rng([seed, j, 1]) for j in range(len(drawn))])
    sim.run()
    out = {}
    for j, log in enumerate(sim.flight_logs(seeds=[seed] * len(drawn))):
        out.update({f'f{j}_{k}': v for k, v in _log_arrays(log).items()})
    return out


def flight_batch_qdrone() -> dict[str, np.ndarray]:
    """BatchSimulator: three drawn qdrone flights of different lengths (the generator's path)."""
    return _batch('qdrone', 6)


def flight_batch_payload() -> dict[str, np.ndarray]:
    """BatchSimulator: three drawn qdrone_payload flights (scheduled releases among them)."""
    return _batch('qdrone_payload', 7)


FLIGHTS = {f.__name__[len('flight_'):]: f for f in (flight_mixed, flight_windy_handover, flight_live_payload,
                                                     flight_hold_recorded, flight_unarmed, flight_fast_no_tilt,
                                                     flight_fractional_dead_times, flight_ideal, flight_batch_qdrone,
                                                     flight_batch_payload)}


def _digest(a: np.ndarray) -> str:
    a = np.ascontiguousarray(a)
    if a.dtype != np.bool_:
        a = a.astype(np.float64) if a.dtype.kind == 'f' else a.astype(np.int64)
    h = hashlib.sha256(f'{a.dtype.str}{a.shape}'.encode())
    h.update(a.tobytes())
    return h.hexdigest()


def _rows(a: np.ndarray) -> np.ndarray:
    return np.asarray(a, dtype=float)[::EVERY]


def write_golden(path: Path = GOLDEN) -> None:
    """Run every flight and store digests and decimated rows (run on the reference commit only)."""
    arrays: dict[str, np.ndarray] = {}
    digests: dict[str, str] = {}
    for name, fn in FLIGHTS.items():
        for key, a in fn().items():
            digests[f'{name}/{key}'] = _digest(a)
            arrays[f'{name}/{key}'] = _rows(a)
    meta = {'digests': digests, 'environment': _environment(), 'every': EVERY}
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, __meta__=np.array(json.dumps(meta)), **arrays)


class _Golden(tuple):
    """(meta, rows) of the golden file; a short repr keeps a failure's report readable."""

    def __repr__(self) -> str:
        return f'<golden {GOLDEN.name}: {len(self[0]["digests"])} arrays>'


@pytest.fixture(scope='module')
def golden() -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    with np.load(GOLDEN) as z:
        meta = json.loads(str(z['__meta__']))
        return _Golden((meta, {k: z[k] for k in z.files if k != '__meta__'}))


def _where(expected: np.ndarray, got: np.ndarray) -> str:
    """First stored row that differs (row index in the full array) and the largest difference there."""
    rows = _rows(got)
    if rows.shape != expected.shape:
        return f'shape {got.shape}, stored rows {expected.shape} vs {rows.shape}'
    bad = ~((rows == expected) | (np.isnan(rows) & np.isnan(expected)))
    if not bad.any():
        return 'the stored rows agree; the difference lies between them'
    i = int(np.argwhere(bad.reshape(len(rows), -1).any(axis=1))[0, 0])
    diff = np.nanmax(np.abs(rows[i] - expected[i]))
    return f'first differing stored row {i * EVERY} of {len(got)}: max |diff| {diff:.3g}'


@pytest.mark.parametrize('name', list(FLIGHTS))
def test_flight_bit_for_bit(name, golden):
    meta, rows = golden
    got = FLIGHTS[name]()
    keys = sorted(k.split('/', 1)[1] for k in meta['digests'] if k.split('/', 1)[0] == name)
    assert sorted(got) == keys, 'the flight produces other arrays than the golden holds'
    exact = meta['environment'] == _environment()
    failures = []
    for key in keys:
        full = f'{name}/{key}'
        if exact:
            if _digest(got[key]) != meta['digests'][full]:
                failures.append(f'{key}: {_where(rows[full], got[key])}')
        elif not np.allclose(_rows(got[key]), rows[full], rtol=1e-6, atol=1e-6, equal_nan=True):
            failures.append(f'{key}: {_where(rows[full], got[key])}')
    if not exact:
        print(f'environment differs from the golden\'s ({meta["environment"]}): compared stored rows to 1e-6')
    assert not failures, f'{name} differs from the golden:\n' + '\n'.join(failures)


if __name__ == '__main__':
    if sys.argv[1:] == ['--write']:
        write_golden()
        print(f'wrote {GOLDEN}')
    else:
        sys.exit(pytest.main([__file__, '-q']))
