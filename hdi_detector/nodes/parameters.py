"""The one way every node declares its ROS parameters: frozen dataclasses whose fields carry the metadata.

A field's type gives the ROS type (``bool``, ``int``, ``float``, ``str``, or ``tuple[...]`` of one of them for
the arrays), its default the ROS default, and its ``metadata`` (made by :func:`param`, or by hand in the
rclpy-free logic, as :class:`hdi_detector.estimation.EstimatorParams` does) the descriptor:

  ``'doc'``           the description (``ros2 param describe``, ``--help``, doc/parameters.md)
  ``'range'``         ``(lo, hi)``, inclusive: a FloatingPointRange on a float field, an IntegerRange (step 1) on
                      an int field
  ``'read_only'``     settable at start-up only (absent: False, as in ROS)
  ``'choices'``       the allowed strings: in ``additional_constraints``, and checked at start-up (ValueError)
  ``'default_from'``  the default is only known at run time (sim_node's gains: the platform profile's); the
                      node passes it to :func:`declare_parameters`, and the field's own default is a placeholder

A default is stated once: where the rclpy-free logic has a config dataclass (``HandoverParams``,
``DynamixelConfig``, ``BridgeConfig``, ``SessionLimits`` ...), the field's default is that class's attribute,
and :func:`config_from` builds that class from the like-named parameters.

    @dataclass(frozen=True)
    class FeatureNodeParams(StampGuardParams, IoLoopParams, ParameterLockParams):
        normalisation_g: float = param(1.0, 'normalising factor G (eq 23) ...', (1e-3, 1e3))

    p = declare_parameters(node, FeatureNodeParams)   # declared with descriptors, read back typed

Groups that several nodes share (the stamp limits, ``io_loop``, ``parameters_locked``) are dataclasses of their
own that a node's dataclass derives from. A node names its dataclasses in ``parameter_types`` (a class
attribute); ``test/test_node_parameters.py`` checks that what each node declares is exactly their fields.
"""
from __future__ import annotations

import dataclasses
import typing
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

T = TypeVar('T')

# rcl_interfaces ParameterType values (repeated so this module loads without ROS; test_node_parameters checks them).
_SCALARS = {bool: 1, int: 2, float: 3, str: 4}
_ARRAYS = {bool: 6, int: 7, float: 8, str: 9}


def param(default: Any, doc: str, range: tuple[float, float] | None = None, *,  # "range": the ROS word
          read_only: bool = False, choices: Iterable[str] | None = None, default_from: str = '') -> Any:
    """A dataclass field that is a ROS parameter: ``default``, description ``doc``, inclusive ``range``."""
    metadata: dict[str, Any] = {'doc': doc, 'read_only': read_only}
    if range is not None:
        metadata['range'] = (range[0], range[1])
    if choices is not None:
        metadata['choices'] = tuple(choices)
    if default_from:
        metadata['default_from'] = default_from
    return dataclasses.field(default=default, metadata=metadata)


def parameter_fields(cls: type) -> list[tuple[dataclasses.Field, int]]:
    """(field, ROS ParameterType value) of every field of the dataclass ``cls``, in declaration order."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        out.append((f, ros_type(hints[f.name], f'{cls.__name__}.{f.name}')))
    return out


def ros_type(hint: Any, what: str = 'field') -> int:
    """The ROS ParameterType value of a field type (``float``, ``tuple[str, ...]``, ...)."""
    if hint in _SCALARS:
        return _SCALARS[hint]
    if typing.get_origin(hint) in (tuple, list):
        args = [a for a in typing.get_args(hint) if a is not Ellipsis]
        if args and all(a == args[0] for a in args) and args[0] in _ARRAYS:
            return _ARRAYS[args[0]]
    raise TypeError(f'{what}: type {hint!r} is not a ROS parameter type')


def _element(kind: int) -> type:
    return next(t for t, k in (*_SCALARS.items(), *_ARRAYS.items()) if k == kind)


def to_ros(kind: int, value: Any) -> Any:
    """``value`` as the ROS parameter of type ``kind`` takes it (float for double, list for arrays)."""
    if kind in _ARRAYS.values():
        convert = _element(kind)
        return [convert(v) for v in value]
    return _element(kind)(value)


def from_ros(kind: int, value: Any) -> Any:
    """A parameter's value as the dataclass field holds it (arrays as tuples)."""
    if kind in _ARRAYS.values():
        convert = _element(kind)
        return tuple(convert(v) for v in value)
    return _element(kind)(value)


def descriptor(f: dataclasses.Field, kind: int):
    """The ROS ParameterDescriptor of field ``f`` of type ``kind``."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    meta = f.metadata
    d = ParameterDescriptor(type=kind, description=str(meta.get('doc', '')), read_only=bool(meta.get('read_only')))
    if 'range' in meta:
        lo, hi = meta['range']
        if kind == _SCALARS[int]:
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        elif kind == _SCALARS[float]:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi))]
        else:
            raise TypeError(f'parameter {f.name}: a range needs an int or float field')
    if 'choices' in meta:
        d.additional_constraints = 'one of: ' + ', '.join(meta['choices'])
    return d


def default_value(f: dataclasses.Field) -> Any:
    """The field's default (its default_factory called)."""
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    raise TypeError(f'parameter {f.name} has no default')


def declare_parameters(node: Any, cls: type[T], defaults: Mapping[str, Any] | None = None) -> T:
    """Declare one ROS parameter per field of the dataclass ``cls`` on ``node`` (with its descriptor; overrides
    from the command line or a parameter file apply, out-of-range ones raise rclpy's ParameterException) and
    return the values as a ``cls``. ``defaults`` gives the defaults known only at run time (fields with
    ``default_from``); a value outside ``choices`` raises ValueError, as may ``cls`` itself (its checks)."""
    defaults = dict(defaults or {})
    pending = []
    for f, kind in parameter_fields(cls):
        if 'default_from' in f.metadata:
            if f.name not in defaults:
                raise TypeError(f'parameter {f.name}: its default ({f.metadata["default_from"]}) must be given')
            value = defaults.pop(f.name)
        else:
            value = default_value(f)
        pending.append((f.name, to_ros(kind, value), descriptor(f, kind)))
    if defaults:
        raise TypeError(f'defaults for parameters {sorted(defaults)} that {cls.__name__} does not take')
    # One call: every parameter is declared before any set-parameters callback of the node sees one.
    node.declare_parameters('', pending)
    return read_parameters(node, cls)


def read_parameters(node: Any, cls: type[T], overrides: Mapping[str, Any] | None = None) -> T:
    """The node's current values of ``cls``'s fields as a ``cls`` (``overrides``: values about to be set, from
    a set-parameters callback), after the ``choices`` check."""
    overrides = overrides or {}
    values = {}
    for f, kind in parameter_fields(cls):
        raw = overrides[f.name] if f.name in overrides else node.get_parameter(f.name).value
        value = from_ros(kind, raw)
        choices = f.metadata.get('choices')
        if choices is not None and value not in choices:
            raise ValueError(f'parameter {f.name} must be one of {choices}, got {value!r}')
        values[f.name] = value
    return cls(**values)


def config_from(cls: type[T], p: Any, prefix: str = '', **values: Any) -> T:
    """A ``cls`` (a config dataclass of the rclpy-free logic) from the fields of the parameters ``p`` named like
    its own (with ``prefix``: ``mavlink_connection`` -> ``connection``); ``values`` given here win, and fields
    ``p`` has no parameter for keep their defaults."""
    for f in dataclasses.fields(cls):
        if f.name not in values and hasattr(p, prefix + f.name):
            values[f.name] = getattr(p, prefix + f.name)
    return cls(**values)


@dataclass(frozen=True)
class LogThrottleParams:
    """``log_throttle_s`` of the nodes that warn about rejected inputs (settable at run time)."""

    log_throttle_s: float = param(2.0, 'Minimum interval between two rejection warnings [s] (wall time)',
                                  (0.0, 3600.0))
