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
Output messages of the thermal twin, for rclpy and for rosbags alike.

One set of builders makes every output message; a :class:`MessageKit` says
how message objects of a type are made: :func:`rclpy_kit` with the rclpy
message classes (the live node), :func:`rosbags_kit` with the rosbags
typestore (offline replay into a bag). No rclpy import at module level.

Topics (under ``output_prefix``, default ``/axis/thermal/``):

=========================== ============================ ==========================
``temperature_profile``     std_msgs/Float64MultiArray   degC per cell
``growth_profile``          std_msgs/Float64MultiArray   m per cell centre
``cell_positions``          std_msgs/Float64MultiArray   m, cell centres (latched)
``offset``                  std_msgs/Float64             m at the current position
``offset_stamped``          sensor_msgs/JointState       the offset, stamped, validity
``linear_compensation``     std_msgs/Float64MultiArray   [m, m/m, m]
``linear_compensation_      sensor_msgs/JointState       the line, stamped, validity
stamped``
``predicted/<sensor>``      sensor_msgs/Temperature      degC
``observer/fluxes``         std_msgs/Float64MultiArray   W/m^2: x1..x3 and their sd
                                                         (observer state+fluxes)
=========================== ============================ ==========================

The stamped outputs carry the stamp of the JointState they answer (the
line: the model time, the stamp of the last sample the model advanced to),
``name`` (``[joint]``; for the line ``[joint/offset_at_reference_m,
joint/slope_m_per_m, joint/reference_position_m]``), the values in
``position`` (empty when withheld) and the validity word in
``header.frame_id`` (:data:`~ballscrew_thermal.nodes.ros_interface.VALIDITIES`).

The one dimension of the profiles is labelled ``cell``; the label of the
``cell_positions`` dimension is ``s_m`` and its data are the screw
coordinates of the cell centres, ``s = (i + 0.5) * dx`` from the fixed
(motor) end.
"""

from __future__ import annotations

import array
import importlib
import math
import struct
from typing import Any, Callable, Container, Iterable, Mapping, NamedTuple, TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ballscrew_thermal.twin.health import DiagStatus
    from ballscrew_thermal.twin.params import TwinParams
    from ballscrew_thermal.twin.twin import Outputs

FLOAT64 = 'std_msgs/msg/Float64'
FLOAT64_ARRAY = 'std_msgs/msg/Float64MultiArray'
TEMPERATURE = 'sensor_msgs/msg/Temperature'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'
CLOCK = 'rosgraph_msgs/msg/Clock'
JOINT_STATE = 'sensor_msgs/msg/JointState'

#: Output topic names (under the output prefix) and their types.
OUTPUT_TYPES = {
    'temperature_profile': FLOAT64_ARRAY,
    'growth_profile': FLOAT64_ARRAY,
    'cell_positions': FLOAT64_ARRAY,
    'offset': FLOAT64,
    'linear_compensation': FLOAT64_ARRAY,
}
COMPENSATION_LABELS = ('offset_at_reference_m', 'slope_m_per_m', 'reference_position_m')
#: The observer's estimates of the boundary fluxes and their standard deviations [W/m^2].
FLUX_LABELS = ('q_front_w_per_m2', 'q_rear_w_per_m2', 'q_nut_w_per_m2',
               'q_front_sd', 'q_rear_sd', 'q_nut_sd')
#: After them, when the machine file has effects that heat: the multiplier of that heat.
EXTRA_LABELS = ('effects_heat_multiplier', 'effects_heat_multiplier_sd')
FLUX_TOPIC = 'observer/fluxes'
#: The outputs of a value per cell, published at ``profile_rate_hz``.
PROFILE_TOPICS = ('temperature_profile', 'growth_profile')
#: The stamped outputs (under the output prefix), published beside the Float64 ones.
STAMPED_TYPES = {
    'offset_stamped': JOINT_STATE,
    'linear_compensation_stamped': JOINT_STATE,
}
_STAMP = struct.Struct('<iI')


class MessageKit(NamedTuple):
    """How to make message objects: by type name, float arrays and byte fields."""

    new: Callable[..., Any]               #: new(typename, **fields)
    floats: Callable[[Any], Any]          #: float64[] field value from an array
    byte: Callable[[int], Any]            #: byte field value from an int


def rclpy_type(typename: str) -> Any:
    """Return the rclpy message class of a type name such as ``std_msgs/msg/Float64``."""
    pkg, _, name = typename.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def rclpy_kit() -> MessageKit:
    """Kit of the rclpy message classes."""
    cache: dict[str, Any] = {}

    def new(typename: str, **fields: Any) -> Any:
        cls = cache.get(typename)
        if cls is None:
            cls = cache[typename] = rclpy_type(typename)
        return cls(**fields)

    def floats(values: Any) -> array.array:
        return array.array('d', np.ascontiguousarray(values, dtype=np.float64).tobytes())

    return MessageKit(new, floats, lambda value: bytes([value]))


def rosbags_kit(typestore: Any) -> MessageKit:
    """Kit of a rosbags typestore (messages for ``serialize_cdr`` and bags)."""
    def new(typename: str, **fields: Any) -> Any:
        return typestore.types[typename](**fields)

    def floats(values: Any) -> np.ndarray:
        return np.ascontiguousarray(values, dtype=np.float64)

    return MessageKit(new, floats, int)


def stamp_parts(t_s: float) -> tuple[int, int]:
    """Return (sec, nanosec) of seconds since the epoch."""
    sec = math.floor(t_s)
    return int(sec), min(int(round((t_s - sec) * 1e9)), 999_999_999)


def stamp(kit: MessageKit, t_s: float) -> Any:
    """builtin_interfaces/Time of seconds since the epoch."""
    sec, nanosec = stamp_parts(t_s)
    return kit.new('builtin_interfaces/msg/Time', sec=sec, nanosec=nanosec)


def header(kit: MessageKit, t_s: float, frame_id: str = '') -> Any:
    """std_msgs/Header."""
    return kit.new('std_msgs/msg/Header', stamp=stamp(kit, t_s), frame_id=frame_id)


def float_array(kit: MessageKit, values: Any, label: str) -> Any:
    """std_msgs/Float64MultiArray with one labelled dimension."""
    data = kit.floats(values)
    dim = kit.new('std_msgs/msg/MultiArrayDimension', label=label, size=len(data),
                  stride=len(data))
    layout = kit.new('std_msgs/msg/MultiArrayLayout', dim=[dim], data_offset=0)
    return kit.new(FLOAT64_ARRAY, layout=layout, data=data)


def float64(kit: MessageKit, value: float) -> Any:
    """std_msgs/Float64."""
    return kit.new(FLOAT64, data=float(value))


def temperature(kit: MessageKit, t_s: float, sensor: str, value_c: float,
                variance_c2: float = 0.0) -> Any:
    """sensor_msgs/Temperature with frame_id = sensor."""
    return kit.new(TEMPERATURE, header=header(kit, t_s, sensor), temperature=float(value_c),
                   variance=float(variance_c2))


def cdr_stamp(data: bytes | memoryview) -> tuple[int, int]:
    """Return ``header.stamp`` (sec, nanosec) of a little-endian CDR message with a header."""
    sec, nanosec = _STAMP.unpack_from(data, 4)
    return int(sec), int(nanosec)


def offset_stamped(kit: MessageKit, sec: int, nanosec: int, joint: str,
                   offset_m: float | None, validity: str) -> Any:
    """sensor_msgs/JointState of the offset: position ``[offset]`` (``[]`` when withheld)."""
    head = kit.new('std_msgs/msg/Header', frame_id=validity, stamp=kit.new(
        'builtin_interfaces/msg/Time', sec=int(sec), nanosec=int(nanosec)))
    return kit.new(JOINT_STATE, header=head, name=[joint],
                   position=kit.floats([] if offset_m is None else [offset_m]),
                   velocity=kit.floats([]), effort=kit.floats([]))


#: Stands in for the offset in the CDR templates of :class:`OffsetCdr` (found in the bytes).
_MARK_VALUE = -1.2345678901234567e-300
_F64 = struct.Struct('<d')


class OffsetCdr:
    """
    The offset's messages as CDR bytes cut from templates: no message object per sample.

    ``typestore``: a rosbags typestore (``jazzy_typestore()``), whose CDR
    has the exact length and zero padding. :meth:`float64` and
    :meth:`stamped` return the bytes it gives for :func:`float64` and
    :func:`offset_stamped`.
    """

    def __init__(self, typestore: Any, joint: str, validities: Iterable[str]) -> None:
        self._kit, self._store, self._joint = rosbags_kit(typestore), typestore, joint
        self._float64 = _cut(self._cdr(self._kit.new(FLOAT64, data=_MARK_VALUE)))
        #: per validity word: (encapsulation, from after the stamp to the value, after it)
        self._stamped = {}
        for word in validities:
            head, tail = _cut(self._cdr(offset_stamped(self._kit, 0, 0, joint, _MARK_VALUE,
                                                       word)))
            self._stamped[word] = (head[:4], head[12:], tail)

    def _cdr(self, msg: Any) -> bytes:
        return bytes(self._store.serialize_cdr(msg, msg.__msgtype__))

    def float64(self, value: float) -> bytes:
        """Return the CDR of std_msgs/Float64 ``value``."""
        head, tail = self._float64
        return head + _F64.pack(value) + tail

    def stamped(self, joint_cdr: bytes, validity: str, value: float | None) -> bytes:
        """
        Return the CDR of :func:`offset_stamped` with the stamp of ``joint_cdr``.

        ``joint_cdr``: a little-endian CDR message with a header (the
        JointState answered); its stamp is copied as it came. ``value``
        None: withheld (``position`` empty).
        """
        if value is None:
            return self._cdr(offset_stamped(self._kit, *cdr_stamp(joint_cdr), self._joint,
                                            None, validity))
        encapsulation, middle, tail = self._stamped[validity]
        return b''.join((encapsulation, joint_cdr[4:12], middle, _F64.pack(value), tail))


def _cut(template: bytes) -> tuple[bytes, bytes]:
    """Split CDR bytes around the one value :data:`_MARK_VALUE` in them."""
    mark = _F64.pack(_MARK_VALUE)
    at = template.find(mark)
    if at < 4 or template.count(mark) != 1:
        raise ValueError('the template has no single marked value')
    return template[:at], template[at + 8:]


def compensation_names(joint: str) -> list[str]:
    """``name`` of the stamped line: ``joint/offset_at_reference_m`` and so on."""
    return [f'{joint}/{label}' for label in COMPENSATION_LABELS]


def compensation_stamped(kit: MessageKit, t_s: float, joint: str, line: Any,
                         validity: str) -> Any:
    """sensor_msgs/JointState of the line: position ``[offset, slope, reference]``."""
    return kit.new(JOINT_STATE, header=header(kit, t_s, validity),
                   name=compensation_names(joint),
                   position=kit.floats([] if line is None else line),
                   velocity=kit.floats([]), effort=kit.floats([]))


def joint_state(kit: MessageKit, t_s: float, joint: str | list[str],
                position_m: float | list[float], velocity_m_per_s: float | list[float]) -> Any:
    """sensor_msgs/JointState of one joint, or of several (lists), without effort."""
    names = [joint] if isinstance(joint, str) else list(joint)
    positions = [position_m] if isinstance(position_m, (int, float)) else list(position_m)
    velocities = ([velocity_m_per_s] if isinstance(velocity_m_per_s, (int, float))
                  else list(velocity_m_per_s))
    return kit.new(JOINT_STATE, header=header(kit, t_s), name=names,
                   position=kit.floats(positions), velocity=kit.floats(velocities),
                   effort=kit.floats([]))


def clock(kit: MessageKit, t_s: float) -> Any:
    """rosgraph_msgs/Clock."""
    return kit.new(CLOCK, clock=stamp(kit, t_s))


def clock_ns(kit: MessageKit, stamp_ns: int) -> Any:
    """rosgraph_msgs/Clock of integer nanoseconds since the epoch (exact, as bags store them)."""
    return kit.new(CLOCK, clock=kit.new('builtin_interfaces/msg/Time', sec=stamp_ns // 10**9,
                                        nanosec=stamp_ns % 10**9))


def diagnostic_array(kit: MessageKit, t_s: float, statuses: Iterable[DiagStatus],
                     hardware_id: str = 'ballscrew') -> Any:
    """diagnostic_msgs/DiagnosticArray of the twin's statuses."""
    status = [
        kit.new('diagnostic_msgs/msg/DiagnosticStatus', level=kit.byte(s.level), name=s.name,
                message=s.message, hardware_id=hardware_id,
                values=[kit.new('diagnostic_msgs/msg/KeyValue', key=k, value=v)
                        for k, v in s.values])
        for s in statuses]
    return kit.new(DIAGNOSTIC_ARRAY, header=header(kit, t_s), status=status)


def flux_label(values: Any) -> str:
    """Return the dimension label of the observer's flux estimates (6 or 8 values)."""
    return ','.join(FLUX_LABELS + (EXTRA_LABELS if len(values) > len(FLUX_LABELS) else ()))


def output_topics(params: TwinParams, sensors: Iterable[str],
                  stamped: bool = True) -> dict[str, str]:
    """Every output topic of the twin and its type (``stamped``: with the stamped ones)."""
    types = {**OUTPUT_TYPES, **STAMPED_TYPES} if stamped else OUTPUT_TYPES
    topics = {params.topic(name): typename for name, typename in types.items()}
    for sensor in sensors:
        topics[params.topic(f'predicted/{sensor}')] = TEMPERATURE
    if params.observer == 'state+fluxes':
        topics[params.topic(FLUX_TOPIC)] = FLOAT64_ARRAY
    return topics


def latched_topics(params: TwinParams) -> tuple[str, ...]:
    """Return the output topics published once, transient local (the others are periodic)."""
    return (params.topic('cell_positions'),)


def output_messages(kit: MessageKit, params: TwinParams, outputs: Outputs,
                    validity: Mapping[str, str] | None = None,
                    topics: Container[str] | None = None) -> list[tuple[str, Any]]:
    """
    Build the periodic output messages of one model state, as (topic, message).

    An offset or compensation the guard withheld (None) gets no Float64
    message. ``validity`` maps ``'offset'`` and ``'linear_compensation'``
    to their validity words: each one named gets its stamped message too
    (a withheld one with an empty ``position``). With ``topics``, only the
    messages of those topics are built.
    """
    out: list[tuple[str, Any]] = []

    def wanted(name: str) -> str | None:
        topic = params.topic(name)
        return topic if topics is None or topic in topics else None

    if topic := wanted('temperature_profile'):
        out.append((topic, float_array(kit, outputs.temperature_c, 'cell')))
    if topic := wanted('growth_profile'):
        out.append((topic, float_array(kit, outputs.growth_m, 'cell')))
    if outputs.offset_m is not None and (topic := wanted('offset')):
        out.append((topic, float64(kit, outputs.offset_m)))
    if outputs.compensation is not None and (topic := wanted('linear_compensation')):
        out.append((topic, float_array(kit, outputs.compensation,
                                       ','.join(COMPENSATION_LABELS))))
    validity = validity or {}
    if 'offset' in validity and (topic := wanted('offset_stamped')):
        sec, nanosec = stamp_parts(outputs.stamp_s)
        out.append((topic, offset_stamped(kit, sec, nanosec, params.joint_name,
                                          outputs.offset_m, validity['offset'])))
    if 'linear_compensation' in validity and (topic := wanted('linear_compensation_stamped')):
        out.append((topic, compensation_stamped(kit, outputs.stamp_s, params.joint_name,
                                                outputs.compensation,
                                                validity['linear_compensation'])))
    for sensor, value in outputs.predicted_c.items():
        if topic := wanted(f'predicted/{sensor}'):
            out.append((topic, temperature(kit, outputs.stamp_s, sensor, value)))
    if outputs.fluxes is not None and (topic := wanted(FLUX_TOPIC)):
        out.append((topic, float_array(kit, outputs.fluxes, flux_label(outputs.fluxes))))
    return out


def cell_positions(kit: MessageKit, s_m: Any) -> Any:
    """Build the latched message of the cell centres [m]."""
    return float_array(kit, s_m, 's_m')
