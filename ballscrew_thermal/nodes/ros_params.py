# Copyright 2026 The ballscrew_thermal authors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
ROS parameters declared from a parameter dataclass, one per field.

:func:`declare_params` declares a parameter per field of a frozen
dataclass (``core.params`` style: fields carry ``unit``, ``lo``, ``hi`` and
``doc`` metadata), read-only but for the fields named ``dynamic``, with a
descriptor that states the unit and, for numbers, a ``FloatingPointRange``;
it then builds the dataclass with
:func:`~ballscrew_thermal.core.params.from_mapping`, so every value is
checked once, and a bad value raises
:class:`~ballscrew_thermal.core.errors.ParameterError` naming the node and
the parameter. :func:`updated_params` checks values set while the node runs
the same way. A value given for a parameter the node does not have (a
typo in a params file) is logged as a warning, since ROS ignores it. A
text parameter given a bare YAML word that ROS reads as a boolean
(``-p joint_name:=y``) is an error that says how to quote it.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any, Collection, Iterable, TypeVar

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, ParameterType
from rclpy.exceptions import (
    InvalidParameterTypeException, InvalidParameterValueException,
    ParameterUninitializedException)
from rclpy.node import Node
from rclpy.parameter import Parameter

from ballscrew_thermal.core.errors import ParameterError
from ballscrew_thermal.core.params import from_mapping

T = TypeVar('T')

_TYPES = {
    float: ParameterType.PARAMETER_DOUBLE,
    str: ParameterType.PARAMETER_STRING,
    bool: ParameterType.PARAMETER_BOOL,
    int: ParameterType.PARAMETER_INTEGER,
}


def _ros_type(hint: Any) -> int:
    if typing.get_origin(hint) in (tuple, list):
        return ParameterType.PARAMETER_STRING_ARRAY
    return _TYPES[hint]


def descriptor(fld: dataclasses.Field, hint: Any, read_only: bool = True
               ) -> ParameterDescriptor:
    """Descriptor of the parameter of a dataclass field: unit, range, read-only."""
    meta = fld.metadata
    unit = meta.get('unit')
    text = meta.get('doc', fld.name) + (f' [{unit}]' if unit else '')
    desc = ParameterDescriptor(name=fld.name, type=_ros_type(hint), description=text,
                               read_only=read_only)
    if hint is str:  # names like condition '2' may come typed as integers
        desc.type = ParameterType.PARAMETER_NOT_SET
        desc.dynamic_typing = True
    if unit:
        desc.additional_constraints = f'unit: {unit}'
        desc.floating_point_range = [FloatingPointRange(
            from_value=float(meta['lo']), to_value=float(meta['hi']), step=0.0)]
    return desc


def _ros_default(value: Any) -> Any:
    if isinstance(value, tuple):  # rclpy takes an empty list for a byte array: name the type
        return list(value) if value else Parameter.Type.STRING_ARRAY
    return value


def declare_params(node: Node, cls: type[T], dynamic: Collection[str] = (), *,
                   warn_unknown: bool = True) -> T:
    """
    Declare one parameter per field of ``cls`` and build it.

    Parameters
    ----------
    node
        The node that owns the parameters.
    cls
        A frozen parameter dataclass whose fields all have defaults.
    dynamic
        Fields that may be set while the node runs; the others are read-only.
    warn_unknown
        Warn about values given for parameters the node has not declared
        (False when more parameter classes follow; then call
        :func:`warn_unknown_overrides` after the last).

    Returns
    -------
    T
        The validated parameter object.

    Raises
    ------
    ParameterError
        A parameter has the wrong type or an implausible value; the message
        names the node and the parameter.

    """
    hints = typing.get_type_hints(cls)
    where = f'node {node.get_fully_qualified_name()} parameters: '
    values: dict[str, Any] = {}
    for fld in dataclasses.fields(cls):
        try:
            param = node.declare_parameter(fld.name, _ros_default(fld.default),
                                           descriptor(fld, hints[fld.name],
                                                      fld.name not in dynamic))
            value = param.value
        except (InvalidParameterTypeException, InvalidParameterValueException,
                ParameterUninitializedException) as err:
            hint = (' (a floating-point value needs a decimal point, e.g. 1.0)'
                    if hints[fld.name] is float
                    and isinstance(err, InvalidParameterTypeException) else '')
            raise ParameterError(f'{where}{fld.name}: {err}{hint}') from None
        if value is False and 'false_is' in fld.metadata:
            value = fld.metadata['false_is']
        if hints[fld.name] is str and isinstance(value, bool):
            raise ParameterError(
                f'{where}{fld.name}: expected text, got the boolean {value}: ROS reads a bare '
                'y/n/yes/no/on/off/true/false as a boolean; quote the text, e.g. '
                f'-p {fld.name}:="\'y\'" on the command line, {fld.name}: \'y\' in a params '
                'file') from None
        values[fld.name] = _field_value(hints[fld.name], value)
    if warn_unknown:
        warn_unknown_overrides(node)
    return from_mapping(cls, values, where)


def warn_unknown_overrides(node: Node) -> None:
    """Log a warning for every value given for a parameter ``node`` has not declared."""
    where = f'node {node.get_fully_qualified_name()} parameters: '
    for name in unknown_overrides(node):
        node.get_logger().warning(
            f'{where}{name} is set (params file or -p) but is not a parameter of this '
            'node: ignored. A typo?')


def unknown_overrides(node: Node) -> list[str]:
    """Names given values for ``node`` (params files, ``-p``) that it has not declared."""
    overrides = getattr(node, '_parameter_overrides', {})  # rclpy keeps them there
    return sorted(name for name in overrides
                  if not node.has_parameter(name) and not name.startswith('qos_overrides.'))


def _field_value(hint: Any, value: Any) -> Any:
    """Return a ROS parameter value as its dataclass field takes it."""
    if value is None and typing.get_origin(hint) in (tuple, list):
        return ()  # an empty list, declared by type
    if isinstance(value, (list, tuple)):
        return tuple(value)
    if hint is str and isinstance(value, (int, float)) and not isinstance(value, bool):
        return str(value)
    return value


def updated_params(current: T, changes: Iterable[Parameter], where: str) -> T:
    """
    Return ``current`` with the values of ``changes`` (set while the node runs), checked.

    Raises
    ------
    ParameterError
        A value is implausible or contradicts another field; the message
        names ``where`` and the parameter.

    """
    hints = typing.get_type_hints(type(current))
    values = {f.name: getattr(current, f.name) for f in dataclasses.fields(current)}
    for param in changes:
        if param.name in values:
            values[param.name] = _field_value(hints[param.name], param.value)
    return from_mapping(type(current), values, where)
