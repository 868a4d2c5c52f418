"""``label_flights``: label the interactions of a real flight, so `train` can learn from your own vehicle.

Input: a bag recorded on the vehicle (imu/data_raw, mocap/pose, motor_commands, setpoint, and optionally a
button topic), or a feature-table CSV. Labels: time ranges given with --range / --ranges-file, or the
presses of a button recorded in flight (std_msgs/Bool, or one button of a sensor_msgs/Joy), or both.
Output: a new bag, the input's messages plus /ground_truth/interaction (hdi_detector_msgs/InteractionLabel
at each change of label, the topic `train`, `evaluate` and `replay_eval` read), or a new CSV with label_<class>
columns. Times are seconds from the flight's first imu/data_raw stamp (a CSV: its first t_s), as a plot of the
bag with that origin shows them; --absolute takes header-stamp seconds instead.

    label_flights flight.bag --out flight_labelled --range 12.5:14.0:pull --range 30:31.2:twist
    label_flights flight.bag --out flight_labelled --ranges-file flight.labels.yaml
    label_flights flight.bag --out flight_labelled --button /hdi/label_button=pull --button-lead-s 0.2
    label_flights flight.bag --out flight_labelled --button /joy#0=pull --button /joy#1=twist
    label_flights features.csv --out features_labelled.csv --range 3:4.5:twist
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

from hdi_detector import cli
from hdi_detector.rosio.bag import BagError
from hdi_detector.interactions import Interaction
from hdi_detector.labelling.ranges import (LabelError, LabelRange, check_ranges, label_timeline, labels_at,
                                           load_ranges_file, parse_range, ranges_from_button)

LABEL_TOPIC = '/ground_truth/interaction'
LABEL_TYPE = 'hdi_detector_msgs/msg/InteractionLabel'
TIME_TOPIC = 'imu/data_raw'


def build_parser() -> argparse.ArgumentParser:
    """Command-line options of ``label_flights``."""
    p = cli.ArgumentParser(prog='label_flights', description=__doc__)
    p.add_argument('input', type=cli.existing_path, help='the flight: a bag folder (or .mcap) or a feature-table CSV')
    p.add_argument('--out', type=Path, required=True, help='new bag folder, or new .csv for a CSV input (never overwritten)')
    p.add_argument('--range', action='append', default=[], metavar='START:END:CLASS', dest='ranges',
                   help='an interaction from START to END seconds, e.g. 12.5:14.0:pull (repeatable)')
    p.add_argument('--ranges-file', type=cli.existing_path, default=None,
                   help='YAML list of {start_s, end_s, class} (default: none)')
    p.add_argument('--button', action='append', default=[], metavar='TOPIC=CLASS or TOPIC#INDEX=CLASS',
                   help='a button recorded in the bag: std_msgs/Bool TOPIC, or button INDEX of sensor_msgs/Joy '
                        'TOPIC; held = CLASS (repeatable)')
    p.add_argument('--button-lead-s', type=float, default=0.0,
                   help='start each button range this much earlier (the press follows the touch)')
    p.add_argument('--button-debounce-s', type=float, default=0.1, help='presses closer than this are one')
    p.add_argument('--button-min-s', type=float, default=0.1, help='presses shorter than this are dropped')
    p.add_argument('--absolute', action='store_true', help='times are header-stamp seconds, not from the start')
    p.add_argument('--replace', action='store_true', help='drop labels the input already has (else refused)')
    p.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap', help='storage of the new bag')
    return p


def _button_spec(spec: str) -> tuple[str, int | None, Interaction]:
    topic, sep, name = spec.rpartition('=')
    if not sep or not topic:
        raise LabelError(f'--button {spec!r}: expected TOPIC=CLASS or TOPIC#INDEX=CLASS')
    index = None
    if '#' in topic:
        topic, _, idx = topic.partition('#')
        if not idx.isdigit():
            raise LabelError(f'--button {spec!r}: INDEX must be a button number')
        index = int(idx)
    try:
        return topic, index, Interaction.from_label(name)
    except ValueError as exc:
        raise LabelError(f'--button {spec!r}: {exc}') from None


def button_ranges(bag: Path, specs: list[str], args: argparse.Namespace, to_header_s: float) -> list[LabelRange]:
    """Ranges from the button topics of ``bag``, in header-stamp seconds."""
    from hdi_detector.rosio.bag import read_bag
    out: list[LabelRange] = []
    for spec in specs:
        topic, index, interaction = _button_spec(spec)
        arrays = read_bag(bag, topics=[topic])[topic.lstrip('/')]
        if arrays.msgtype == 'std_msgs/msg/Bool':
            if index is not None:
                raise LabelError(f'--button {spec!r}: {topic} is std_msgs/Bool, it has no button index')
            pressed, stamps = arrays['data'], arrays.recv_s + to_header_s   # Bool has no header: receive time
        elif arrays.msgtype == 'sensor_msgs/msg/Joy':
            buttons = arrays['buttons']
            if index is None or buttons.ndim != 2 or index >= buttons.shape[1]:
                raise LabelError(f'--button {spec!r}: give a button index below '
                                 f'{buttons.shape[1] if buttons.ndim == 2 else "?"} (TOPIC#INDEX=CLASS)')
            pressed, stamps = buttons[:, index], arrays.stamp_s
        else:
            raise LabelError(f'--button {spec!r}: {topic} is {arrays.msgtype}, not std_msgs/Bool or sensor_msgs/Joy')
        out += ranges_from_button(stamps, pressed, interaction, args.button_debounce_s, args.button_min_s,
                                  args.button_lead_s)
    return out


def _bag_times(bag: Path) -> tuple[float, float, float]:
    """(first and last imu/data_raw header stamp [s], header minus receive time [s]) of ``bag``."""
    from hdi_detector.rosio.bag import read_bag
    imu = read_bag(bag, topics=[TIME_TOPIC], fields=['header.stamp'])[TIME_TOPIC]
    if len(imu) == 0:
        raise LabelError(f'{bag}: {TIME_TOPIC} has no message; the flight time base comes from it')
    return float(imu.stamp_s[0]), float(imu.stamp_s[-1]), float(np.median(imu.stamp_s - imu.recv_s))


def label_bag(bag: Path, out: Path, ranges: list[LabelRange], args: argparse.Namespace) -> tuple[list[LabelRange], float]:
    """Write ``out``: every message of ``bag`` plus the label transitions; returns (ranges in header time, t0)."""
    from hdi_detector.rosio.bag import BagWriter, bag_topics, header_msg, iter_messages, typestore
    from hdi_detector.rosio.stamps import stamp_ns
    t0, t_end, to_header_s = _bag_times(bag)
    base = 0.0 if args.absolute else t0
    ranges = [r.shifted(base) for r in ranges] + button_ranges(bag, args.button, args, to_header_s)
    ranges = check_ranges(ranges)
    had_labels = LABEL_TOPIC.lstrip('/') in bag_topics(bag)
    if had_labels and not args.replace:
        raise LabelError(f'{bag} already has {LABEL_TOPIC}; pass --replace to drop those labels')
    store = typestore()
    types = store.types
    zero = types['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0)
    stamps, classes = label_timeline(ranges, min(t0, ranges[0].start_s) if ranges else t0)
    labels = []
    for s, c in zip(stamps.tolist(), classes.tolist()):
        msg = types[LABEL_TYPE](header=header_msg(s, 'map'), interaction=c, interaction_name=Interaction(c).label,
                                force_n=zero, torque_nm=zero, wind_mps=zero, payload_attached=False)
        labels.append((stamp_ns(s - to_header_s), msg))    # logged when the bag would have received it
    with BagWriter(out, storage=args.storage) as writer:
        k = 0
        for rec in iter_messages(bag):
            if rec.topic.lstrip('/') == LABEL_TOPIC.lstrip('/'):
                continue                                          # --replace: the old labels go
            while k < len(labels) and labels[k][0] <= rec.stamp_ns:
                writer.write(LABEL_TOPIC, LABEL_TYPE, labels[k][1], labels[k][0])
                k += 1
            writer.write(rec.topic, rec.msgtype, rec.data, rec.stamp_ns)
        for t_ns, msg in labels[k:]:
            writer.write(LABEL_TOPIC, LABEL_TYPE, msg, t_ns)
    outside = [r for r in ranges if r.end_s < t0 or r.start_s > t_end]
    if outside:
        print(f'label_flights: warning: {len(outside)} range(s) outside the flight ({t0 - base:.1f} to '
              f'{t_end - base:.1f} s)', file=sys.stderr)
    return ranges, base


def label_csv(path: Path, out: Path, ranges: list[LabelRange], args: argparse.Namespace) -> tuple[list[LabelRange], float]:
    """Write ``out``: the feature table of ``path`` with label columns from ``ranges``."""
    from hdi_detector.features.table import DatasetError, load_feature_csv, save_feature_csv
    if args.button:
        raise LabelError('--button needs a bag (a CSV has no button topic)')
    try:
        table = load_feature_csv(path)
    except DatasetError as exc:
        raise LabelError(str(exc)) from None
    if table.class_names != ('none',) and not args.replace:
        raise LabelError(f'{path} already has label columns {list(table.class_names)}; pass --replace to drop them')
    base = 0.0 if args.absolute else float(table.t_s[0])
    ranges = check_ranges(r.shifted(base) for r in ranges)
    labels = labels_at(table.t_s, ranges)
    classes = tuple(c for c in ('none', 'pull', 'twist', 'push', 'wind')
                    if c == 'none' or np.any(labels == int(Interaction.from_label(c))))
    save_feature_csv(dataclasses.replace(table, labels=labels, class_names=classes), out)
    return ranges, base


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``label_flights``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        ranges = [parse_range(text) for text in args.ranges]
        if args.ranges_file is not None:
            ranges += load_ranges_file(args.ranges_file)
        check_ranges(ranges)
        if not ranges and not args.button:
            return cli.report(parser.prog, 'no labels given: --range, --ranges-file or --button')
        if args.out.exists():
            return cli.report(parser.prog, f'{args.out} exists; the output is never overwritten')
        is_csv = args.input.suffix == '.csv'
        if is_csv and args.out.suffix != '.csv':
            return cli.report(parser.prog, f'--out {args.out}: a CSV input is labelled into a .csv')
        done, base = (label_csv if is_csv else label_bag)(args.input, args.out, ranges, args)
    except (LabelError, BagError) as exc:
        return cli.report(parser.prog, exc)
    for r in done:
        print(f'{r.interaction.label:6s} {r.start_s - base:9.3f} .. {r.end_s - base:9.3f} s  ({r.end_s - r.start_s:.2f} s)')
    print(f'label_flights: {len(done)} interaction(s) -> {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
