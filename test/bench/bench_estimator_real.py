"""Benchmark: the project's ``Estimator`` on the real QDrone IMU and motion capture (issue 15 item 4).

    python test/bench/bench_estimator_real.py [--recording PATH ...] [--mocap-lag-s auto|SECONDS] [--dropout-s 0.5]

Both recordings of ../shared/real_handover (IMU and motion capture logged in one 1 kHz stream; see their
README) go through ``estimate_arrays``, the estimator node's logic: the IMU row by row, a motion-capture
fix each time the logged pose changes. The fix's capture stamp is its arrival row minus the measured
latency (``--mocap-lag-s auto``: the lag that best aligns the gyro's roll and pitch rates with the
motion capture's, in the airborne part), so the estimator's lag compensation gets what a driver's
header stamp would give.

Reported per recording and segment (ground with motors off, hover, the pulls around the authors' flag,
the free fall and crash that end ``14-30-03``):

- roll, pitch, yaw and tilt (the angle between the two body z axes) of the estimate against the motion
  capture, RMS and max, at every fix's capture stamp; roll and pitch after removing the constant
  rigid-body alignment offset measured on the ground (motors off: the accelerometer reads gravity only);
- position against the fix, before the estimator has fused it (a 10 to 20 ms IMU-propagated prediction);
- the same after ``--dropout-s`` of withheld motion capture every 2 s (IMU-only propagation);
- what the data needed: IMU rate and repeated rows, sensor resolution, gyro and accelerometer bias at
  rest, vibration, motion-capture rate, jitter and latency, the estimator's rejections and events.

Column meanings are inferred (the recordings' README); the frame checks printed here are what confirms
them: the IMU is body FLU (REP-103), the motion capture world z-up and right-handed, its Euler angles ZYX.
Prints figures; asserts nothing (``test/test_estimation_real.py`` holds the bounds).
"""
from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_real_pulls import flag_windows, load_recording, quat_from_euler

REPO = Path(__file__).resolve().parents[2]
HANDOVER = REPO.parent / 'shared' / 'real_handover'
RECORDINGS = ('qdrone_handover_2021-04-04_22-18-28.csv.gz', 'qdrone_handover_2021-04-04_14-30-03.csv.gz')
G_MPS2 = 9.80665
PULL_LEAD_S = 1.0   # the height error shows each pull about 0.7 s before the authors' flag rises
PULL_TAIL_S = 0.5


@dataclass
class Streams:
    """One recording as the estimator's inputs (body FLU IMU; fixes at their arrival rows)."""

    t_s: np.ndarray
    gyro_rps: np.ndarray
    accel_mps2: np.ndarray
    fix_arrival_s: np.ndarray
    fix_position_m: np.ndarray
    fix_euler_rad: np.ndarray
    flag: np.ndarray


def streams_of(rec: dict[str, np.ndarray]) -> Streams:
    """IMU rows and the motion-capture fixes (a row whose pose differs from the row before)."""
    pos = np.stack([rec['pos_x_m'], rec['pos_y_m'], rec['pos_z_m']], axis=1)
    att = np.stack([rec['att_a_rad'], rec['att_b_rad'], rec['att_c_rad']], axis=1)
    changed = np.r_[True, np.any(np.diff(np.hstack([pos, att]), axis=0) != 0, axis=1)]
    return Streams(rec['t_s'], np.stack([rec[f'gyro_{a}_radps'] for a in 'xyz'], axis=1),
                   np.stack([rec[f'acc_{a}_mps2'] for a in 'xyz'], axis=1),
                   rec['t_s'][changed], pos[changed], att[changed], rec['flag'])


@dataclass
class Segments:
    """Time windows of one recording [s], found from the data (``find_segments``)."""

    ground: tuple[float, float]
    takeoff_s: float
    airborne: tuple[float, float]
    pulls: list[tuple[float, float]]
    free_fall: tuple[float, float] | None = None
    crash_s: float | None = None

    def masks(self, t: np.ndarray) -> dict[str, np.ndarray]:
        """{segment name: boolean mask over ``t``}; hover is airborne outside the pull windows."""
        in_pull = np.zeros(len(t), bool)
        for a, b in self.pulls:
            in_pull |= (t >= a) & (t <= b)
        air = (t >= self.airborne[0]) & (t < self.airborne[1])
        out = {'ground (motors off)': (t >= self.ground[0]) & (t < self.ground[1]),
               'hover': air & ~in_pull, 'pulls': air & in_pull}
        if self.free_fall is not None:
            out['free fall (motors cut)'] = (t >= self.free_fall[0]) & (t < self.free_fall[1])
        if self.crash_s is not None:
            out['crash and after'] = t >= self.crash_s
        return out


def find_segments(s: Streams) -> Segments:
    """Ground (before the motors start), take-off, airborne, pulls, free fall and crash, from the data."""
    t, z = s.t_s, np.interp(s.t_s, s.fix_arrival_s, s.fix_position_m[:, 2])
    a_norm = np.linalg.norm(s.accel_mps2, axis=1)
    takeoff_s = float(t[np.argmax(z > z[0] + 0.05)])
    # Motors start: the accelerometer's 100 ms spread leaves its at-rest level (0.01 m/s^2) for good.
    sd = np.array([a_norm[k:k + 100].std() for k in range(0, len(t) - 100, 100)])
    motors_s = float(t[100 * int(np.argmax(sd > 0.1))])
    start = takeoff_s + 1.5   # the climb to the hover height is over
    after = t >= start
    hover_z = float(np.median(z[after & (t < start + 2.0)]))
    # The flight ends at the first motor cut (|a| < 0.3 g for 20 ms) or when it sinks 20 % below hover height.
    cut = np.convolve(a_norm < 0.3 * G_MPS2, np.ones(20), 'same') >= 20
    end_idx = np.flatnonzero(after & (cut | (z < 0.8 * hover_z)))
    end_s = float(t[end_idx[0]]) if len(end_idx) else float(t[-1])
    free_fall = crash_s = None
    if len(end_idx) and cut[end_idx[0]]:
        hit = np.flatnonzero((t > end_s) & (a_norm > 3.0 * G_MPS2))
        crash_s = float(t[hit[0]]) if len(hit) else None
        free_fall = (end_s, crash_s if crash_s is not None else float(t[-1]))
    pulls = [(a - PULL_LEAD_S, b + PULL_TAIL_S) for a, b in flag_windows(t, s.flag) if a >= start]
    return Segments((0.5, motors_s - 0.5), takeoff_s, (start, end_s - 0.1), pulls, free_fall, crash_s)


def _smooth(x: np.ndarray, n: int) -> np.ndarray:
    """Twice a box of ``n`` samples along axis 0 (a triangle filter, zero phase)."""
    k = np.ones(n) / n
    return np.apply_along_axis(lambda c: np.convolve(np.convolve(c, k, 'same'), k, 'same'), 0, x)


def rate_alignment(s: Streams, window: tuple[float, float],
                   max_lag_ms: int = 40) -> tuple[float, np.ndarray, np.ndarray]:
    """(mocap latency [s], per-axis correlation and gain at it) aligning gyro roll/pitch/yaw rates with the
    mocap Euler rates (10 Hz smoothing; gain: least-squares mocap rate per gyro rate). Small angles: the
    Euler rates are the body rates; a positive correlation near 1 with gain 1 on each axis is what says the
    IMU is body FLU like the motion capture's body."""
    m = (s.t_s >= window[0]) & (s.t_s < window[1])
    t = s.t_s[m]
    euler = np.stack([np.interp(t, s.fix_arrival_s, np.unwrap(s.fix_euler_rad[:, i])) for i in range(3)], axis=1)
    d_euler = np.gradient(_smooth(euler, 40), t, axis=0)[200:-200]
    gyro = _smooth(s.gyro_rps[m], 40)

    def corr(lag: int) -> np.ndarray:
        g = gyro[200 - lag:len(gyro) - 200 - lag]
        return np.array([np.corrcoef(g[:, i], d_euler[:, i])[0, 1] for i in range(3)])

    best = max(range(0, max_lag_ms + 1), key=lambda lag: corr(lag)[:2].sum())
    g = gyro[200 - best:len(gyro) - 200 - best]
    gain = np.array([np.dot(g[:, i], d_euler[:, i]) / np.dot(g[:, i], g[:, i]) for i in range(3)])
    return best / 1000.0, corr(best), gain


def accel_alignment(s: Streams, est, window: tuple[float, float], lag_s: float) -> np.ndarray:
    """Per-axis correlation of the estimator's world acceleration (gravity removed) with the motion capture
    position's second derivative (both smoothed to about 5 Hz), over ``window``: positive on x, y and z is
    what says the motion capture's world is right-handed z-up like the estimator's ENU."""
    m = (est.stamp_s >= window[0]) & (est.stamp_s < window[1])
    t = est.stamp_s[m]
    pos = np.stack([np.interp(t, s.fix_arrival_s - lag_s, s.fix_position_m[:, i]) for i in range(3)], axis=1)
    acc_mocap = np.gradient(np.gradient(_smooth(pos, 80), t, axis=0), t, axis=0)[200:-200]
    acc_est = _smooth(est.accel_world_mps2[m], 80)[200:-200]
    return np.array([np.corrcoef(acc_est[:, i], acc_mocap[:, i])[0, 1] for i in range(3)])


@dataclass
class Run:
    """Estimator outputs and the fixes they are compared with (capture stamps)."""

    est: object
    counters: dict[str, int]
    fix_capture_s: np.ndarray
    fix_arrival_s: np.ndarray
    fix_position_m: np.ndarray
    fix_euler_rad: np.ndarray
    dropped: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))


def run_estimator(s: Streams, lag_s: float, drop: np.ndarray | None = None) -> Run:
    """``estimate_arrays`` over the recording; fixes where ``drop`` is True are withheld."""
    from hdi_detector.estimation import Estimator, estimate_arrays
    keep = np.ones(len(s.fix_arrival_s), bool) if drop is None else ~drop
    q = quat_from_euler(*s.fix_euler_rad.T)
    estimator = Estimator()
    arr = estimate_arrays(s.t_s, s.gyro_rps, s.accel_mps2, s.fix_arrival_s[keep] - lag_s, s.fix_position_m[keep],
                          q[keep], estimator=estimator, mocap_arrival_s=s.fix_arrival_s[keep])
    counters = {k: v for k, v in {**estimator.rejections, **estimator.events}.items() if v}
    return Run(arr, counters, s.fix_arrival_s - lag_s, s.fix_arrival_s, s.fix_position_m, s.fix_euler_rad,
               np.zeros(len(keep), bool) if drop is None else drop)


def _body_z(euler: np.ndarray) -> np.ndarray:
    """World direction of the body z axis for ZYX Euler angles (N, 3)."""
    r, p, y = euler.T
    return np.stack([np.cos(y) * np.sin(p) * np.cos(r) + np.sin(y) * np.sin(r),
                     np.sin(y) * np.sin(p) * np.cos(r) - np.cos(y) * np.sin(r), np.cos(p) * np.cos(r)], axis=1)


def errors_at_fixes(run: Run) -> dict[str, np.ndarray]:
    """Estimate minus motion capture at each fix's capture stamp (the last IMU state at or before it, and
    before that fix arrived: never the fix echoed back): roll, pitch, yaw, tilt [rad], position norm and z
    [m]; ``t_s`` the stamps."""
    from hdi_detector.estimation.quaternion import euler_zyx_from_q
    est = run.est
    idx = np.minimum(np.searchsorted(est.stamp_s, run.fix_capture_s, side='right'),
                     np.searchsorted(est.stamp_s, run.fix_arrival_s, side='left')) - 1
    ok = idx >= 0
    idx = idx[ok]
    e_est = euler_zyx_from_q(est.q_wxyz[idx])
    e_ref = run.fix_euler_rad[ok]
    d = e_est - e_ref
    d = (d + np.pi) % (2 * np.pi) - np.pi
    cos_tilt = np.clip(np.sum(_body_z(e_est) * _body_z(e_ref), axis=1), -1.0, 1.0)
    dp = est.position_m[idx] - run.fix_position_m[ok]
    return {'t_s': run.fix_capture_s[ok], 'roll': d[:, 0], 'pitch': d[:, 1], 'yaw': d[:, 2],
            'tilt': np.arccos(cos_tilt), 'pos': np.linalg.norm(dp, axis=1), 'pos_z': dp[:, 2]}


def _rms_max(x: np.ndarray) -> tuple[float, float]:
    return (float(np.sqrt(np.mean(x * x))), float(np.max(np.abs(x)))) if len(x) else (math.nan, math.nan)


@dataclass
class Result:
    """Everything the bench prints for one recording (the test reads the same)."""

    name: str
    segments: Segments
    lag_s: float
    rate_corr: np.ndarray
    rate_gain: np.ndarray
    accel_corr: np.ndarray                # world acceleration against the mocap's, x / y / z
    gyro_only_rad: tuple[float, float]    # roll, pitch RMS of the gyro alone against the motion capture
    facts: dict[str, str]
    alignment_rad: tuple[float, float]
    table: dict[str, dict[str, tuple[float, float]]]       # segment -> quantity -> (RMS, max)
    dropout: dict[str, dict[str, tuple[float, float]]]     # segment -> quantity -> (median, max)
    dropout_count: dict[str, int]
    yaw_drift_dps: float
    counters: dict[str, int]


def evaluate(path: Path, lag_s: float | None = None, dropout_s: float = 0.5) -> Result:
    """Run the estimator over one recording and gather the figures."""
    s = streams_of(load_recording(path))
    seg = find_segments(s)
    lag_auto, corr, gain = rate_alignment(s, seg.airborne)
    lag = lag_auto if lag_s is None else lag_s
    run = run_estimator(s, lag)
    err = errors_at_fixes(run)
    masks = seg.masks(err['t_s'])
    g = masks['ground (motors off)']
    align = (float(np.median(err['roll'][g])), float(np.median(err['pitch'][g])))
    table = {}
    for name, m in masks.items():
        if m.sum() < 5:
            continue
        table[name] = {'roll': _rms_max(err['roll'][m] - align[0]), 'pitch': _rms_max(err['pitch'][m] - align[1]),
                       'yaw': _rms_max(err['yaw'][m]), 'tilt': _rms_max(err['tilt'][m]),
                       'pos': _rms_max(err['pos'][m]), 'pos_z': _rms_max(err['pos_z'][m])}
    # Withheld motion capture: dropout_s every 2 s through the airborne part; error at the first fix after.
    starts = np.arange(seg.airborne[0] + 0.5, seg.airborne[1] - dropout_s - 0.2, 2.0)
    drop = np.zeros(len(s.fix_arrival_s), bool)
    for a in starts:
        drop |= (s.fix_arrival_s >= a) & (s.fix_arrival_s < a + dropout_s)
    drun = run_estimator(s, lag, drop)
    derr = errors_at_fixes(drun)
    first_after = np.searchsorted(derr['t_s'], starts + dropout_s - lag)
    dropout, count = {}, {}
    for name in ('hover', 'pulls'):
        in_pull = np.array([any(a - 0.1 < st + dropout_s and st < b for a, b in seg.pulls) for st in starts], bool)
        sel = first_after[in_pull if name == 'pulls' else ~in_pull]
        sel = sel[sel < len(derr['t_s'])]
        count[name] = len(sel)
        if len(sel):
            dropout[name] = {k: (float(np.median(np.abs(derr[k][sel]))), float(np.max(np.abs(derr[k][sel]))))
                             for k in ('pos', 'pos_z', 'yaw', 'tilt')}
    # IMU-only yaw: pure Madgwick (no fix at all) against the motion capture's yaw change over the airborne part.
    from hdi_detector.estimation import estimate_arrays
    from hdi_detector.estimation.quaternion import euler_zyx_from_q
    imu_only = estimate_arrays(s.t_s, s.gyro_rps, s.accel_mps2)
    a, b = seg.airborne
    yaw_imu = np.unwrap(euler_zyx_from_q(imu_only.q_wxyz)[:, 2])
    yaw_ref = np.interp(imu_only.stamp_s, s.fix_arrival_s - lag, np.unwrap(s.fix_euler_rad[:, 2]))
    m = (imu_only.stamp_s >= a) & (imu_only.stamp_s < b)
    drift = np.polyfit(imu_only.stamp_s[m], yaw_imu[m] - yaw_ref[m], 1)[0]
    return Result(path.name.split('.')[0], seg, lag, corr, gain, accel_alignment(s, run.est, seg.airborne, lag),
                  gyro_only(s, seg, lag), data_facts(s, seg), align,
                  table, dropout, count, math.degrees(drift), run.counters)


def gyro_only(s: Streams, seg: Segments, lag_s: float, span_s: float = 1.5) -> tuple[float, float]:
    """Roll and pitch RMS [rad] against the motion capture of the gyro integrated alone (no accelerometer)
    for ``span_s`` from the motion capture's attitude at the airborne start: what the gyro and the motion
    capture say about each other, with no filter in between."""
    from hdi_detector.estimation.madgwick import madgwick_update_imu, quat_from_euler_zyx
    from hdi_detector.estimation.quaternion import euler_zyx_from_q
    t0, t1 = seg.airborne[0], min(seg.airborne[0] + span_s, seg.airborne[1])
    ref_t = s.fix_arrival_s - lag_s
    q = quat_from_euler_zyx(*(float(np.interp(t0, ref_t, s.fix_euler_rad[:, k])) for k in range(3)))
    ks = np.flatnonzero((s.t_s >= t0) & (s.t_s < t1))
    qs = []
    for k in ks:
        q = madgwick_update_imu(q, *s.gyro_rps[k].tolist(), *s.accel_mps2[k].tolist(), 0.0, 0.001, False)
        qs.append(q)
    e = euler_zyx_from_q(np.array(qs))
    ref = np.stack([np.interp(s.t_s[ks], ref_t, s.fix_euler_rad[:, k]) for k in range(2)], axis=1)
    d = e[:, :2] - ref
    return float(np.sqrt(np.mean(d[:, 0] ** 2))), float(np.sqrt(np.mean(d[:, 1] ** 2)))


def data_facts(s: Streams, seg: Segments) -> dict[str, str]:
    """What the estimator is given: rates, resolution, biases at rest, vibration, motion-capture timing."""
    t = s.t_s
    g = (t >= seg.ground[0]) & (t < seg.ground[1])
    hov = (t >= seg.airborne[0]) & (t < seg.airborne[1])
    imu = np.hstack([s.gyro_rps, s.accel_mps2])
    repeated = np.all(np.diff(imu, axis=0) == 0, axis=1)
    lsb_g = float(np.min(np.diff(np.unique(s.gyro_rps[:, 0]))))
    lsb_a = float(np.min(np.diff(np.unique(s.accel_mps2[:, 0]))))
    dt_fix = np.diff(s.fix_arrival_s) * 1000
    gb = s.gyro_rps[g].mean(axis=0)
    a_rest = s.accel_mps2[g].mean(axis=0)
    return {
        'IMU rows': f'{len(t)} at {1 / np.median(np.diff(t)):.0f} Hz; {100 * repeated.mean():.1f} % repeat the row '
                    'before exactly (a held sample: about 750 new samples/s)',
        'resolution': f'gyro {lsb_g:.6f} rad/s, accel {lsb_a:.5f} m/s^2 (BMI160 at +-2000 deg/s, +-16 g); '
                      f'|gyro| max {np.abs(s.gyro_rps).max():.1f} rad/s, |accel| max '
                      f'{np.linalg.norm(s.accel_mps2, axis=1).max():.0f} m/s^2',
        'gyro bias at rest': ', '.join(f'{v:+.5f}' for v in gb) + f' rad/s ({math.degrees(np.linalg.norm(gb)):.3f} deg/s)',
        'accel at rest': ', '.join(f'{v:+.3f}' for v in a_rest) + f' m/s^2, norm {np.linalg.norm(a_rest):.3f} '
                         f'(g here about 9.80)',
        'vibration (std per axis)': 'ground ' + ', '.join(f'{v:.3f}' for v in s.accel_mps2[g].std(axis=0))
                                    + ' m/s^2; airborne ' + ', '.join(f'{v:.2f}' for v in s.accel_mps2[hov].std(axis=0))
                                    + ' m/s^2, gyro ' + ', '.join(f'{v:.3f}' for v in s.gyro_rps[hov].std(axis=0))
                                    + ' rad/s',
        'motion capture': f'{len(s.fix_arrival_s)} fixes, {1000 / np.median(dt_fix):.0f} Hz (median interval '
                          f'{np.median(dt_fix):.0f} ms, p1 to p99 {np.percentile(dt_fix, 1):.0f} to '
                          f'{np.percentile(dt_fix, 99):.0f} ms, max {dt_fix.max():.0f} ms)',
        'segments': f'ground {seg.ground[0]:.1f}-{seg.ground[1]:.1f} s, take-off {seg.takeoff_s:.2f} s, airborne '
                    f'{seg.airborne[0]:.2f}-{seg.airborne[1]:.2f} s, pulls '
                    + (', '.join(f'{a:.2f}-{b:.2f}' for a, b in seg.pulls) or 'none')
                    + (f', free fall {seg.free_fall[0]:.2f}-{seg.free_fall[1]:.2f} s' if seg.free_fall else '')
                    + (f', crash {seg.crash_s:.2f} s' if seg.crash_s else ''),
    }


def print_result(r: Result, dropout_s: float) -> None:
    """Markdown for one recording."""
    print(f'## {r.name}\n')
    for k, v in r.facts.items():
        print(f'- {k}: {v}')
    print(f'- frames: gyro against motion-capture Euler rates, correlation roll {r.rate_corr[0]:.3f}, pitch '
          f'{r.rate_corr[1]:.3f}, yaw {r.rate_corr[2]:.3f}, gain ' + ', '.join(f'{v:.2f}' for v in r.rate_gain)
          + f' (positive: body FLU on both); gyro alone over the first 1.5 s airborne against the motion capture: '
          f'roll {math.degrees(r.gyro_only_rad[0]):.2f}, pitch {math.degrees(r.gyro_only_rad[1]):.2f} deg RMS; '
          f'motion-capture latency '
          f'behind the IMU {1000 * r.lag_s:.0f} ms (used as the fixes\' capture stamps)')
    print('- world frame: estimated world acceleration against the motion capture\'s second derivative, correlation '
          + ' / '.join(f'{v:.2f}' for v in r.accel_corr) + ' on x / y / z (positive: right-handed, z up)')
    print(f'- rigid-body alignment (estimate minus motion capture on the ground): roll '
          f'{math.degrees(r.alignment_rad[0]):+.3f} deg, pitch {math.degrees(r.alignment_rad[1]):+.3f} deg '
          '(removed from roll and pitch below; tilt is raw)')
    print(f'- IMU-only yaw drift (no motion capture) while airborne: {r.yaw_drift_dps:+.3f} deg/s')
    print(f'- estimator counters: {r.counters or "none"}\n')
    print('| segment | roll RMS / max deg | pitch RMS / max deg | yaw RMS / max deg | tilt RMS / max deg '
          '| position RMS / max mm | z RMS / max mm |')
    print('|---|---|---|---|---|---|---|')
    for name, q in r.table.items():
        cells = [f'{math.degrees(q[k][0]):.2f} / {math.degrees(q[k][1]):.2f}' for k in ('roll', 'pitch', 'yaw', 'tilt')]
        cells += [f'{1000 * q[k][0]:.1f} / {1000 * q[k][1]:.1f}' for k in ('pos', 'pos_z')]
        print(f'| {name} | ' + ' | '.join(cells) + ' |')
    print(f'\nMotion capture withheld for {dropout_s:g} s every 2 s while airborne (error at the first fix after):\n')
    print('| dropouts ending in | count | position median / max mm | z median / max mm | yaw median / max deg '
          '| tilt median / max deg |\n|---|---|---|---|---|---|')
    for name, q in r.dropout.items():
        print(f'| {name} | {r.dropout_count[name]} | {1000 * q["pos"][0]:.1f} / {1000 * q["pos"][1]:.1f} | '
              f'{1000 * q["pos_z"][0]:.1f} / {1000 * q["pos_z"][1]:.1f} | {math.degrees(q["yaw"][0]):.2f} / '
              f'{math.degrees(q["yaw"][1]):.2f} | {math.degrees(q["tilt"][0]):.2f} / {math.degrees(q["tilt"][1]):.2f} |')
    print()


def main(argv: list[str] | None = None) -> int:
    """Command line."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--recording', type=Path, nargs='*', default=[HANDOVER / n for n in RECORDINGS])
    ap.add_argument('--mocap-lag-s', default='auto', help="'auto' (measured per recording) or seconds")
    ap.add_argument('--dropout-s', type=float, default=0.5)
    args = ap.parse_args(argv)
    missing = [p for p in args.recording if not p.exists()]
    if missing:
        print(f'bench_estimator_real: {missing[0]} not found (the real data live in ../shared)', file=sys.stderr)
        return 2
    lag = None if args.mocap_lag_s == 'auto' else float(args.mocap_lag_s)
    print('# The estimator on the real QDrone IMU and motion capture\n')
    for p in args.recording:
        print_result(evaluate(p, lag, args.dropout_s), args.dropout_s)
    return 0


if __name__ == '__main__':
    sys.exit(main())
