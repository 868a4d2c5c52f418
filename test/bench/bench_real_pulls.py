"""Benchmark: does a model that never saw a real pull confirm the three real ones? (issue 15 item 6)

    python test/bench/bench_real_pulls.py --model imu_mocap.pt [--recording ../shared/real_handover/...csv.gz]

The recording ``qdrone_handover_2021-04-04_22-18-28`` (../shared/real_handover, IMU and motion capture at
1 kHz, three pulls by a person; no motor commands, no setpoints) goes through the project's
``Estimator`` (IMU at 1 kHz; motion capture fed when its values change, at its own rate) and the
``FeatureExtractor`` with the ``imu_mocap`` feature set (what IMU and motion capture alone give), the
setpoint being the hover position and yaw held before the first pull (the median over ``--hover-s``), as
the vehicle's position hold had it. The model (trained on simulated flights only, with the same set)
then runs as the detector node runs it (``StreamingDetector``, the artifact's n, the release rule).

Reported: per pull (a rising edge of the authors' onboard ``flag``), whether a pull is confirmed within
[flag rise - ``--lead-s``, flag fall + 0.5 s] and how long after the flag's rise (negative: before it; the
height error shows each pull about 0.7 s before the flag rises); every other confirmed pull in
the hover (take-off excluded: from ``--hover-s``'s start to the end) is a false event. Target (issue 15):
3/3 confirmed, none later than 300 ms after the flag, no false event.

Column meanings are inferred (see the recording's README): acc_* is the IMU specific force in the body
frame (z reads +9.8 at rest), gyro_* the body rates, att_a/b/c roll/pitch/yaw (ZYX) of the motion
capture, pos_* its ENU position.
"""
from __future__ import annotations

import argparse
import gzip
import math
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
RECORDING = REPO.parent / 'shared' / 'real_handover' / 'qdrone_handover_2021-04-04_22-18-28.csv.gz'


def load_recording(path: Path) -> dict[str, np.ndarray]:
    """Columns of one recording as float arrays."""
    with gzip.open(path, 'rt') as f:
        header = f.readline().strip().split(',')
        data = np.loadtxt(f, delimiter=',')
    return {name: data[:, i] for i, name in enumerate(header)}


def quat_from_euler(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """ZYX Euler angles -> [w, x, y, z] (N, 4)."""
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy], axis=1)


def features_of_recording(rec: dict[str, np.ndarray], feature_set: str, rate_hz: float,
                          hover_s: tuple[float, float]):
    """(stamps, names, values) of the recording through Estimator + FeatureExtractor."""
    from hdi_detector.estimation import Estimator
    from hdi_detector.features.extractor import FeatureExtractor
    t = rec['t_s']
    pos = np.stack([rec['pos_x_m'], rec['pos_y_m'], rec['pos_z_m']], axis=1)
    q = quat_from_euler(rec['att_a_rad'], rec['att_b_rad'], rec['att_c_rad'])
    hov = (t >= hover_s[0]) & (t < hover_s[1])
    sp_pos = tuple(float(v) for v in np.median(pos[hov], axis=0))
    sp_yaw = float(np.median(rec['att_c_rad'][hov]))
    est = Estimator()
    ext = FeatureExtractor(feature_set, rate_hz)
    changed = np.r_[True, np.any(np.diff(pos, axis=0) != 0, axis=1)]  # a new motion-capture sample
    gyro = np.stack([rec['gyro_x_radps'], rec['gyro_y_radps'], rec['gyro_z_radps']], axis=1).tolist()
    acc = np.stack([rec['acc_x_mps2'], rec['acc_y_mps2'], rec['acc_z_mps2']], axis=1).tolist()
    steps = []
    started = False
    for k in range(len(t)):
        tk = float(t[k])
        if tk < hover_s[0] - 2.0:
            continue  # on the ground / taking off: nothing to detect
        ext.update_setpoint(tk, sp_pos, sp_yaw)
        ext.update_motors(tk, (0.0, 0.0, 0.0, 0.0))  # none recorded; the imu_mocap set does not use them
        if changed[k]:
            est.update_mocap(tk, pos[k].tolist(), q[k].tolist())
            started = True
        state = est.update_imu_floats(tk, *gyro[k], *acc[k])
        if started and state is not None and math.isfinite(state[3]):
            steps += ext.update_state_floats(tk, state[0], state[1], state[2])
    return (np.array([s.stamp_s for s in steps]), ext.names, np.stack([s.values for s in steps]))


def flag_windows(t: np.ndarray, flag: np.ndarray) -> list[tuple[float, float]]:
    """(rise, fall) of every run of flag == 1 [s]."""
    f = (flag > 0.5).astype(np.int8)
    edges = np.flatnonzero(np.diff(np.r_[0, f, 0]))
    return [(float(t[a]), float(t[min(b, len(t)) - 1])) for a, b in zip(edges[::2], edges[1::2])]


def main(argv: list[str] | None = None) -> int:
    """Command line."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--model', required=True, help='artifact trained on simulated flights with the imu_mocap set')
    ap.add_argument('--recording', type=Path, default=RECORDING)
    ap.add_argument('--hover-s', type=float, nargs=2, default=(15.0, 19.5), help='hover before the first pull')
    ap.add_argument('--release-rule', default='auto')
    ap.add_argument('--lead-s', type=float, default=1.0,
                    help='a confirmation this long before the flag rises still answers that pull (the vehicle is '
                         'visibly pulled down about 0.7 s before the authors\' flag rises)')
    args = ap.parse_args(argv)
    if not args.recording.exists():
        print(f'bench_real_pulls: {args.recording} not found (the real data live in ../shared)', file=sys.stderr)
        return 2
    import torch
    torch.set_num_threads(1)
    from hdi_detector.detection import StreamingDetector
    from hdi_detector.interactions import Interaction
    from hdi_detector.artifact.pt import load_artifact
    art = load_artifact(args.model)
    rec = load_recording(args.recording)
    t, names, values = features_of_recording(rec, art.feature_set, art.feature_rate_hz, tuple(args.hover_s))
    det = StreamingDetector(art, art.meta.confirmation_steps, 0.1, release_rule=args.release_rule)
    results = [det.step(tk, names, v) for tk, v in zip(t.tolist(), values)]
    # Flag windows in the hover only (the recording also raises it for 50 ms on the ground, at 0.07 s).
    pulls = [w for w in flag_windows(rec['t_s'], rec['flag']) if w[0] >= args.hover_s[0]]
    confirmed = [(r.stamp_s, r.interaction) for r in results if r is not None and r.newly_confirmed]
    print(f'# Real pulls ({args.recording.name}) with {art.model_id} ({art.feature_set}, n = {det.confirmation_steps}, '
          f'rule {det.release_rule})\n')
    print('| pull | flag rises s | flag falls s | confirmed | after the flag ms |\n|---|---|---|---|---|')
    used = set()
    hits = 0
    for i, (rise, fall) in enumerate(pulls):
        inside = [(k, s) for k, (s, c) in enumerate(confirmed) if c == Interaction.PULL and rise - args.lead_s <= s <= fall + 0.5]
        if inside:
            k, s = inside[0]
            used.add(k)
            hits += 1
            print(f'| {i + 1} | {rise:.3f} | {fall:.3f} | yes | {1000 * (s - rise):.0f} |')
        else:
            print(f'| {i + 1} | {rise:.3f} | {fall:.3f} | no | - |')
    false = [(s, c) for k, (s, c) in enumerate(confirmed) if k not in used and s >= args.hover_s[0]
             and not any(rise - args.lead_s <= s <= fall + 0.5 for rise, fall in pulls if c == Interaction.PULL)]
    minutes = (t[-1] - args.hover_s[0]) / 60.0
    print(f'\n{hits}/{len(pulls)} pulls confirmed; false events in the hover ({minutes:.2f} min): {len(false)} '
          + (f'({", ".join(f"{Interaction(c).label} at {s:.2f} s" for s, c in false)})' if false else ''))
    hover = (t >= args.hover_s[0]) & (t < args.hover_s[1])
    print('\nhover features (mean / std): ' + ', '.join(f'{n} {values[hover, i].mean():.3f} / {values[hover, i].std():.3f}'
                                                     for i, n in enumerate(names)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
