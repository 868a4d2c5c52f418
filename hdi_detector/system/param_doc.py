"""``param_doc``: the parameter reference (doc/parameters.md) generated from the nodes' own descriptors.

Each node is built in this process (its own rclpy context, no DDS traffic that matters: the nodes only
declare, and the MAVLink bridge listens on a port of its own choosing here), and every declared parameter is
listed with its type, default, range, read-only flag and description, as ``ros2 param describe`` shows them.

    python -m hdi_detector.system.param_doc --out doc/parameters.md
"""
from __future__ import annotations

import argparse
import importlib
import socket
import sys
from pathlib import Path

from hdi_detector import cli

# executable -> (module, class, parameter overrides that let it start without hardware)
NODES = {
    'estimator_node': ('hdi_detector.nodes.estimator_node', 'EstimatorNode', {}),
    'feature_node': ('hdi_detector.nodes.feature_node', 'FeatureNode', {}),
    'detector_node': ('hdi_detector.nodes.detector_node', 'DetectorNode', {}),
    'gripper_node': ('hdi_detector.nodes.gripper_node', 'GripperNode', {'backend': 'none'}),
    'sysid_node': ('hdi_detector.nodes.sysid_node', 'SysidNode', {}),
    'mavlink_bridge_node': ('hdi_detector.nodes.mavlink_bridge_node', 'MavlinkBridgeNode', {}),
    'sim_node': ('hdi_detector.nodes.sim_node', 'SimNode', {}),
}
# overrides given only so the node starts here; the reference shows the node's own default instead
STARTUP_ONLY = {'gripper_node': {'backend': 'dynamixel'}}
TYPES = {1: 'bool', 2: 'integer', 3: 'double', 4: 'string', 5: 'byte[]', 6: 'bool[]', 7: 'integer[]',
         8: 'double[]', 9: 'string[]'}


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _cell(text: object) -> str:
    return ' '.join(str(text).split()).replace('|', '\\|')


def describe(executable: str) -> list[tuple[str, str, str, str, str]]:
    """(name, type, default, range / read-only, description) of every parameter ``executable`` declares."""
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter
    module, cls_name, overrides = NODES[executable]
    overrides = dict(overrides)
    if executable == 'mavlink_bridge_node':
        overrides['connection'] = f'udpin:127.0.0.1:{_free_udp_port()}'
    ctx = Context()
    rclpy.init(context=ctx)
    node = None
    try:
        cls = getattr(importlib.import_module(module), cls_name)
        node = cls(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
        rows = []
        for name in sorted(node._parameters):
            if name == 'use_sim_time':
                continue
            d = node.describe_parameter(name)
            value = node.get_parameter(name).value
            if executable == 'mavlink_bridge_node' and name == 'connection':
                value = 'udpin:0.0.0.0:14540'
            value = STARTUP_ONLY.get(executable, {}).get(name, value)
            limits = []
            for r in d.floating_point_range:
                limits.append(f'{r.from_value:g} .. {r.to_value:g}')
            for r in d.integer_range:
                limits.append(f'{r.from_value} .. {r.to_value}')
            if d.read_only:
                limits.append('read-only')
            rows.append((name, TYPES.get(d.type, str(d.type)), repr(value), ', '.join(limits),
                         d.description or d.additional_constraints))
        return rows
    finally:
        if node is not None:
            node.destroy_node()
        ctx.try_shutdown()


def markdown(executables: list[str]) -> str:
    """The reference page for ``executables``."""
    out = ['# Parameters', '',
           'Generated from the nodes\' parameter descriptors by `python -m hdi_detector.system.param_doc '
           '--out doc/parameters.md` (do not edit by hand; `test/test_param_doc.py` checks it is current).',
           'Set them with `--ros-args -p name:=value` or a parameter file (`config/<platform>.yaml`); read-only '
           'ones only at start-up. Every node also takes `use_sim_time`, and `lockstep` (take part in a lock-step '
           'simulation: `hdi_detector.nodes.lockstep.ParticipantParams`) where it lists none of its own.',
           'Each node declares them from the dataclasses its class names in `parameter_types`, one field per '
           'parameter (`hdi_detector/nodes/parameters.py`; `test/test_node_parameters.py` checks they agree).', '']
    for exe in executables:
        out += [f'## {exe}', '', '| parameter | type | default | range | description |', '|---|---|---|---|---|']
        out += [f'| `{n}` | {t} | `{_cell(v)}` | {_cell(r)} | {_cell(d)} |' for n, t, v, r, d in describe(exe)]
        out.append('')
    return '\n'.join(out)


def build_parser() -> argparse.ArgumentParser:
    """Command-line options of ``param_doc``."""
    p = cli.ArgumentParser(prog='param_doc', description=__doc__)
    p.add_argument('--out', type=Path, default=None, help='file to write (default: print to stdout)')
    p.add_argument('--nodes', default=','.join(NODES), help='comma list of executables')
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    parser = build_parser()
    args = parser.parse_args(argv)
    unknown = [n for n in args.nodes.split(',') if n not in NODES]
    if unknown:
        return cli.report(parser.prog, cli.choices_error('node', unknown[0], list(NODES)))
    text = markdown(args.nodes.split(','))
    if args.out is None:
        sys.stdout.write(text)
    else:
        args.out.write_text(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
