"""Every node declares its parameters one way (hdi_detector.nodes.parameters): exactly the fields of its parameter
dataclasses, with their types, defaults, ranges, read-only flags and descriptions, and nothing else."""
from __future__ import annotations

import dataclasses
import importlib
import math

import pytest
from rclpy.exceptions import ParameterException
from rclpy.parameter import Parameter

from hdi_detector.nodes.parameters import (declare_parameters, default_value, descriptor, from_ros, param,
                                           parameter_fields, read_parameters)
from hdi_detector.system import param_doc

# rclpy's own parameters; every node has them.
RCLPY_PARAMETERS = {'use_sim_time', 'start_type_description_service'}


def _ranges(d) -> tuple:
    return ([(r.from_value, r.to_value, r.step) for r in d.floating_point_range],
            [(r.from_value, r.to_value, r.step) for r in d.integer_range])


def mismatches(node, types, overridden=()) -> list[str]:
    """What differs between what ``node`` declares and the fields of ``types``; empty when they agree."""
    expected: dict[str, tuple] = {}
    problems = []
    for cls in types:
        for f, kind in parameter_fields(cls):
            if f.name in expected:
                problems.append(f'{f.name} is a field of two of {[t.__name__ for t in types]}')
            expected[f.name] = (f, kind)
    declared = set(node._parameters) - RCLPY_PARAMETERS   # rclpy has no public list
    problems += [f'declared outside the dataclasses: {n}' for n in sorted(declared - set(expected))]
    problems += [f'not declared: {n}' for n in sorted(set(expected) - declared)]
    for name in sorted(declared & set(expected)):
        f, kind = expected[name]
        want, got = descriptor(f, kind), node.describe_parameter(name)
        for attr in ('type', 'description', 'read_only', 'additional_constraints', 'dynamic_typing'):
            if getattr(want, attr) != getattr(got, attr):
                problems.append(f'{name}.{attr}: declared {getattr(got, attr)!r}, dataclass {getattr(want, attr)!r}')
        if _ranges(want) != _ranges(got):
            problems.append(f'{name} range: declared {_ranges(got)}, dataclass {_ranges(want)}')
        if got.type != kind:
            problems.append(f'{name} type: declared {got.type}, field {kind}')
        if name in overridden or 'default_from' in f.metadata:
            continue
        value, default = from_ros(kind, node.get_parameter(name).value), from_ros(kind, default_value(f))
        if value != default:
            problems.append(f'{name} default: declared {value!r}, dataclass {default!r}')
    return problems


@pytest.mark.parametrize('executable', list(param_doc.NODES))
def test_node_declares_exactly_its_dataclass_fields(rclpy_context, executable: str) -> None:
    from hdi_detector.nodes.lockstep import Participant, ParticipantParams

    module, cls_name, overrides = param_doc.NODES[executable]
    overrides = dict(overrides)
    if executable == 'mavlink_bridge_node':
        overrides['connection'] = f'udpin:127.0.0.1:{param_doc._free_udp_port()}'
    cls = getattr(importlib.import_module(module), cls_name)
    node = cls(context=rclpy_context, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
    try:
        types = tuple(cls.parameter_types)
        own_lockstep = any(f.name == 'lockstep' for t in types for f in dataclasses.fields(t))
        Participant(node, publish_acks=False)   # what node_main adds: 'lockstep' where the node has none
        problems = mismatches(node, types + (() if own_lockstep else (ParticipantParams,)), overridden=overrides)
        assert not problems, (executable, problems)
    finally:
        node.destroy_node()


def test_bag_player_and_recorder_declare_their_dataclasses(rclpy_context) -> None:
    import rclpy

    from hdi_detector.system.bag_player import BagPlayer
    from hdi_detector.system.recorder import RecorderParams

    player = BagPlayer(context=rclpy_context)
    recorder = rclpy.create_node('recorder', context=rclpy_context)
    try:
        assert not mismatches(player, BagPlayer.parameter_types)
        assert declare_parameters(recorder, RecorderParams) == RecorderParams()
        assert not mismatches(recorder, (RecorderParams,))
    finally:
        player.destroy_node()
        recorder.destroy_node()


def test_param_doc_lists_every_parameter_with_its_description_and_range() -> None:
    text = (param_doc.Path(__file__).resolve().parents[1] / 'doc' / 'parameters.md').read_text()
    for executable, (module, cls_name, _) in param_doc.NODES.items():
        section = text.split(f'## {executable}\n', 1)[1].split('\n## ', 1)[0]
        for cls in getattr(importlib.import_module(module), cls_name).parameter_types:
            for f, _ in parameter_fields(cls):
                row = next((r for r in section.splitlines() if r.startswith(f'| `{f.name}` |')), None)
                assert row is not None, (executable, f.name)
                assert ' '.join(f.metadata['doc'].split()).replace('|', '\\|') in row, (executable, f.name)
                if 'range' in f.metadata:
                    lo, hi = f.metadata['range']
                    assert (f'{lo:g} .. {hi:g}' if isinstance(lo, float) or isinstance(hi, float)
                            else f'{lo} .. {hi}') in row, (executable, f.name)


def _config_pairs():
    from hdi_detector.gripper.config import DynamixelConfig, MavlinkGripperConfig
    from hdi_detector.gripper.handover import HandoverParams
    from hdi_detector.mavlink.bridge import BridgeConfig
    from hdi_detector.nodes.gripper_node import GripperNodeParams
    from hdi_detector.nodes.mavlink_bridge_node import MavlinkBridgeNodeParams
    from hdi_detector.nodes.sysid_params import SysidNodeParams
    from hdi_detector.sysid.mrft import MrftConfig
    from hdi_detector.sysid.session import SessionLimits

    return [(GripperNodeParams, HandoverParams, ''), (GripperNodeParams, DynamixelConfig, ''),
            (GripperNodeParams, MavlinkGripperConfig, 'mavlink_'), (SysidNodeParams, SessionLimits, ''),
            (SysidNodeParams, MrftConfig, ''), (MavlinkBridgeNodeParams, BridgeConfig, '')]


# A node default that differs from the config dataclass's field of the same name, on purpose:
DIFFERENT_ON_PURPOSE = {
    ('GripperNodeParams', 'confirmation_steps'),   # 0 = the shipped model's n (HandoverParams needs >= 1)
    ('GripperNodeParams', 'accepted_model_id'),    # '' = the shipped model's id (HandoverParams: '' = any model)
    ('SysidNodeParams', 'h'),                      # the QDrone's relay amplitude, not MrftConfig's generic 1.0
}


def test_node_defaults_are_the_config_dataclasses_own() -> None:
    """Where the rclpy-free logic has a config dataclass, the node's default is its default (stated once)."""
    checked = 0
    for node_cls, config_cls, prefix in _config_pairs():
        config_defaults = {f.name: default_value(f) for f in dataclasses.fields(config_cls)
                           if f.default is not dataclasses.MISSING}
        for f in dataclasses.fields(node_cls):
            name = f.name[len(prefix):] if f.name.startswith(prefix) else None
            if name not in config_defaults or (node_cls.__name__, f.name) in DIFFERENT_ON_PURPOSE:
                continue
            assert f.default == config_defaults[name], (node_cls.__name__, f.name, config_cls.__name__)
            checked += 1
    assert checked > 40


def test_ros_type_values_are_rcl_interfaces_own() -> None:
    from rcl_interfaces.msg import ParameterType

    from hdi_detector.nodes.parameters import ros_type

    for hint, name in ((bool, 'BOOL'), (int, 'INTEGER'), (float, 'DOUBLE'), (str, 'STRING'),
                       (tuple[bool, ...], 'BOOL_ARRAY'), (tuple[int, ...], 'INTEGER_ARRAY'),
                       (tuple[float, ...], 'DOUBLE_ARRAY'), (tuple[str, ...], 'STRING_ARRAY')):
        assert ros_type(hint) == getattr(ParameterType, f'PARAMETER_{name}'), hint
    with pytest.raises(TypeError):
        ros_type(dict)


@dataclasses.dataclass(frozen=True)
class _Example:
    ratio: float = param(1, 'a double, given an int default', (0.0, 2.0))
    count: int = param(3, 'an int', (1, 10), read_only=True)
    name: str = param('a', 'one of two', choices=('a', 'b'))
    window: tuple[float, ...] = param((0.0, 1.0), 'a double array')
    gain: float = param(math.nan, 'known at run time only', default_from='the platform')


def test_helper_declares_typed_values_and_checks_choices_ranges_and_runtime_defaults(rclpy_context) -> None:
    import rclpy

    def make(*overrides: Parameter):
        return rclpy.create_node('example', context=rclpy_context, parameter_overrides=list(overrides))

    node = make()
    try:
        with pytest.raises(TypeError, match='gain'):
            declare_parameters(node, _Example)   # its default must be given
    finally:
        node.destroy_node()
    node = make(Parameter('window', value=[2.0, 3.0]))
    try:
        p = declare_parameters(node, _Example, defaults={'gain': 4.0})
        assert p == _Example(ratio=1.0, count=3, name='a', window=(2.0, 3.0), gain=4.0)
        assert isinstance(p.ratio, float) and isinstance(p.window, tuple)
        assert node.describe_parameter('count').read_only and not node.describe_parameter('ratio').read_only
        assert node.describe_parameter('name').additional_constraints == 'one of: a, b'
        assert not mismatches(node, (_Example,), overridden={'window'})
        assert read_parameters(node, _Example, {'ratio': 2.0}).ratio == 2.0
        assert not node.set_parameters([Parameter('ratio', value=5.0)])[0].successful   # out of range
    finally:
        node.destroy_node()
    node = make(Parameter('name', value='c'))
    try:
        with pytest.raises(ValueError, match="name must be one of"):
            declare_parameters(node, _Example, defaults={'gain': 0.0})
    finally:
        node.destroy_node()
    node = make(Parameter('count', value=11))
    try:
        with pytest.raises(ParameterException):
            declare_parameters(node, _Example, defaults={'gain': 0.0})
    finally:
        node.destroy_node()
