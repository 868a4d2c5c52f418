"""``plot_layout``: Foxglove and PlotJuggler layouts that name every feature and class probability.

``Features`` and ``Detection`` carry parallel arrays (``names``/``values``, ``class_names``/``probabilities``):
a plotting tool shows ``values[4]``, not ``motor_cw``. The order is fixed by the model (its feature set and
classes), so a layout can name each element. This writes, for a model artifact (default: the shipped one):

* a Foxglove layout (JSON, import with Layouts > Import): Plot panels whose series carry the names as labels;
* a PlotJuggler layout (XML, File > Load layout): custom series named after the features and classes, each
  the array element it stands for.

    plot_layout --format foxglove --out hdi_foxglove.json
    plot_layout --format plotjuggler --model my_vehicle.pt --out hdi_plotjuggler.xml
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from xml.sax.saxutils import quoteattr

from hdi_detector import cli
from hdi_detector.features.definitions import feature_names

# (unit) of each feature, as the Features.msg comments state them
UNITS = {'accel_norm_xy': 'm/s^2', 'tilt_norm': '1', 'accel_tilt_angle_rad': 'rad', 'yaw_rad': 'rad',
         'motor_cw': '0..1', 'motor_ccw': '0..1', 'z_error_m': 'm'}
DEFAULT_CLASSES = ('none', 'pull', 'twist', 'push', 'wind')


def series(feature_set: str, class_names: tuple[str, ...]) -> dict[str, list[tuple[str, str, str]]]:
    """Panel title -> [(topic, message path inside it, label)] for the plots of the detection chain."""
    feats = [('/features', f'values[{k}]', f'{name} [{UNITS.get(name, "?")}]')
             for k, name in enumerate(feature_names(feature_set))]
    probs = [('/detection', f'probabilities[{k}]', f'p({name})') for k, name in enumerate(class_names)]
    return {
        'features (raw, before z-scoring)': feats,
        'class probabilities': probs,
        'detection': [('/detection', 'interaction', 'class (0 none, 1 pull, 2 twist, 3 push, 4 wind)'),
                      ('/detection', 'consecutive_steps', 'steps in a row'), ('/detection', 'confirmed', 'confirmed')],
        'estimate': [('/odom', 'pose.pose.position.z', 'z [m]'), ('/state/accel_world', 'vector.z', 'accel z [m/s^2]'),
                     ('/imu/data_raw', 'linear_acceleration.z', 'imu accel z [m/s^2]')],
    }


def foxglove(feature_set: str, class_names: tuple[str, ...]) -> dict:
    """A Foxglove layout: one Plot panel per group of ``series``, stacked."""
    panels, ids = {}, []
    for k, (title, items) in enumerate(series(feature_set, class_names).items()):
        pid = f'Plot!hdi{k}'
        ids.append(pid)
        panels[pid] = {'title': title, 'showLegend': True, 'legendDisplay': 'left', 'showXAxisLabels': True,
                       'showYAxisLabels': True, 'isSynced': True, 'xAxisVal': 'timestamp',
                       'paths': [{'value': f'{topic}.{path}', 'label': label, 'enabled': True,
                                  'timestampMethod': 'headerStamp'} for topic, path, label in items]}

    def split(rest: list[str]):
        if len(rest) == 1:
            return rest[0]
        return {'direction': 'column', 'first': rest[0], 'second': split(rest[1:]),
                'splitPercentage': 100.0 / len(rest)}
    return {'configById': panels, 'globalVariables': {}, 'userNodes': {}, 'layout': split(ids)}


def plotjuggler(feature_set: str, class_names: tuple[str, ...]) -> str:
    """A PlotJuggler layout: one plot per group, each curve a custom series named after its element."""
    groups = series(feature_set, class_names)
    docks, snippets = [], []
    for title, items in groups.items():
        curves = []
        for topic, path, label in items:
            source = f'{topic}/{path.replace(".", "/")}'
            curves.append(f'       <curve name={quoteattr(label)} color="#1f77b4"/>')
            snippets.append(f'  <snippet name={quoteattr(label)}>\n   <global></global>\n'
                            f'   <function>return value</function>\n'
                            f'   <linked_source>{source}</linked_source>\n  </snippet>')
        docks.append(f'     <DockArea name={quoteattr(title)}>\n      <plot style="Lines" mode="TimeSeries">\n'
                     + '\n'.join(curves) + '\n      </plot>\n     </DockArea>')
    sizes = ';'.join([f'{1.0 / len(groups):.4f}'] * len(groups))
    return ("<?xml version='1.0' encoding='UTF-8'?>\n<root>\n <tabbed_widget name=\"Main Window\" parent=\"main_window\">\n"
            '  <Tab containers="1" tab_name="hdi_detector">\n   <Container>\n'
            f'    <DockSplitter orientation="-" sizes="{sizes}" count="{len(groups)}">\n'
            + '\n'.join(docks) + '\n    </DockSplitter>\n   </Container>\n  </Tab>\n'
            '  <currentTabIndex index="0"/>\n </tabbed_widget>\n <use_relative_time_offset enabled="1"/>\n'
            ' <customMathEquations>\n' + '\n'.join(snippets) + '\n </customMathEquations>\n</root>\n')


def build_parser() -> argparse.ArgumentParser:
    """Command-line options of ``plot_layout``."""
    p = cli.ArgumentParser(prog='plot_layout', description=__doc__)
    p.add_argument('--format', choices=('foxglove', 'plotjuggler'), default='foxglove', help='which tool')
    p.add_argument('--model', default='', help='model artifact whose feature set and classes name the arrays '
                                               '(default: the shipped default model)')
    p.add_argument('--out', type=Path, default=None, help='file to write (default: print to stdout)')
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``plot_layout``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.model and (missing := cli.missing_path([args.model], 'model')):
        return cli.report(parser.prog, missing)
    from hdi_detector.artifact.meta import ArtifactError
    from hdi_detector.artifact.pt import load_artifact
    try:
        art = load_artifact(args.model or None)
    except ArtifactError as exc:
        return cli.report(parser.prog, exc)
    fs, classes = art.feature_set, tuple(art.class_names)
    text = json.dumps(foxglove(fs, classes), indent=1) if args.format == 'foxglove' else plotjuggler(fs, classes)
    if args.out is None:
        sys.stdout.write(text)
    else:
        args.out.write_text(text)
        print(f'plot_layout: {args.format} layout for {art.model_id} ({fs}, classes {list(classes)}) -> {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
