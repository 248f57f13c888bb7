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
Reader and writer of measured data sets (``docs/data_contract.md``).

A data set is a directory holding ``bag/`` (rosbag2, Jazzy, CDR),
``deviation.csv`` (interferometer sweeps) and optionally ``dataset.yaml``
(keys ``description`` and ``machine_file``). Without ``deviation.csv`` it
holds temperatures only (``Dataset.deviation_measured`` is False); a bag
directory itself (a recording: ``metadata.yaml``, no ``bag/``) is read as
such a data set. :func:`load_dataset` returns a
frozen :class:`Dataset` of float64 arrays in SI units (temperature in degC);
:func:`write_dataset` writes one (the plant simulator uses it).

Times are ``header.stamp`` in seconds (float64, epoch), never the bag's
receive time. What the contract tolerates (gaps, dropouts, extra topics,
unknown sensors, out-of-order or non-finite samples) is accepted, counted
and described in ``Dataset.notes``; what breaks it raises
:class:`~ballscrew_thermal.core.errors.DatasetError` naming the file, topic
or column.

Speed: a 3.5-h data set has ~126 000 JointState and ~100 000 Temperature
messages. Deserialising each with rosbags costs tens of microseconds, so
the fixed little-endian CDR layouts of both types are decoded here with
``struct`` (:func:`decode_joint_state`, :func:`decode_temperature`); other
encodings fall back to rosbags' deserialiser. Both paths are tested
against each other on the same bytes.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
from pathlib import Path
import struct
from typing import Any, TYPE_CHECKING

import numpy as np
import yaml

from ballscrew_thermal.core.contract import (  # noqa: F401  (re-exported: io's names)
    DEVIATION_COLUMNS, JOINT_STATE_TYPE, JOINT_TOPIC, KNOWN_SENSORS, TEMPERATURE_PREFIX,
    TEMPERATURE_TYPE)
from ballscrew_thermal.core.errors import DatasetError
from ballscrew_thermal.io.bag import (
    BagReader, BagWriter, damaged_message_error, jazzy_typestore)

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    import numpy.typing as npt

    FloatArray = npt.NDArray[np.float64]

#: A sweep's stamp_s is on the clock of header.stamp (the contract), but may lie
#: outside the recording (a cool-down sweep after it stopped): the model takes the
#: axis at rest there. Farther out than the recording's own length, and this [s],
#: it is on another clock (milliseconds, another epoch) and is refused.
SWEEP_OUTSIDE_MAX_S = 3600.0

_HEAD = struct.Struct('<iII')  # stamp.sec, stamp.nanosec, len(frame_id)
_STAMP = struct.Struct('<iI')
_U32 = struct.Struct('<I')
_F64X2 = struct.Struct('<dd')
_F64 = struct.Struct('<d')
_CDR_LE = (b'\x00\x01', b'\x00\x03')  # CDR_LE, PL_CDR_LE
#: Per joint name, the layout of the last JointState decoded for it (a publisher's
#: messages share theirs): its bytes from the frame_id's length to the position count,
#: where they end, and the offsets of the position, the velocity count and the velocity.
_LAYOUTS: dict[str, tuple[bytes, int, int, int, bytes, int]] = {}


@dataclasses.dataclass(frozen=True)
class TemperatureSeries:
    """Samples of one temperature sensor, sorted by stamp."""

    #: header.stamp [s since the epoch]
    stamp_s: FloatArray
    #: temperature [degC]
    temperature_c: FloatArray
    #: variance [degC^2], 0 if unknown
    variance_c2: FloatArray


@dataclasses.dataclass(frozen=True)
class Sweep:
    """One interferometer sweep: the rows of deviation.csv sharing a stamp_s."""

    #: time of the sweep [s since the epoch]
    stamp_s: float
    #: target axis coordinates x [m], ascending
    target_m: FloatArray
    #: positioning deviation at each target [um]
    deviation_um: FloatArray


@dataclasses.dataclass(frozen=True)
class Dataset:
    """A measured data set, loaded and checked against the data contract."""

    #: the data-set directory
    path: Path
    #: joint trajectory: header.stamp [s], sorted, unique
    joint_stamp_s: FloatArray
    #: axis coordinate x [m]
    position_m: FloatArray
    #: axis velocity [m/s] (derived from positions where the message had none)
    velocity_m_per_s: FloatArray
    #: per sensor name (frame_id = topic suffix)
    temperatures: Mapping[str, TemperatureSeries]
    #: sweeps in time order (none when the deviation was not measured)
    sweeps: tuple[Sweep, ...]
    #: free text of dataset.yaml ('' if none)
    description: str = ''
    #: machine parameter file named by dataset.yaml (None if none)
    machine_file: str | None = None
    #: bag topics that are not part of the contract and were ignored
    skipped_topics: tuple[str, ...] = ()
    #: number of samples with NaN/inf values dropped, per topic or file
    dropped_nonfinite: Mapping[str, int] = dataclasses.field(default_factory=dict)
    #: number of samples that arrived out of stamp order (then sorted), per topic
    out_of_order: Mapping[str, int] = dataclasses.field(default_factory=dict)
    #: True where velocity_m_per_s was derived from positions
    velocity_derived: npt.NDArray[np.bool_] | None = None
    #: human-readable list of everything tolerated while loading
    notes: tuple[str, ...] = ()
    #: False when the data set has no deviation.csv (temperatures only)
    deviation_measured: bool = True
    #: with ``keep_messages``: every message of the bag as ``(topic, stamp_ns, cdr)``, in
    #: the order the bag reader gives them (what a replay copies); else None
    messages: tuple[tuple[str, int, bytes], ...] | None = dataclasses.field(
        default=None, repr=False, compare=False)

    @property
    def sensors(self) -> tuple[str, ...]:
        """Sensor names present, sorted."""
        return tuple(sorted(self.temperatures))

    @property
    def unknown_sensors(self) -> tuple[str, ...]:
        """Sensors present that are not in the paper's Table 6."""
        return tuple(s for s in self.sensors if s not in KNOWN_SENSORS)


def dataset_in_memory(data: Mapping[str, Any], name: str = 'in_memory') -> Dataset:
    """
    Build a :class:`Dataset` from the keyword arrays of :func:`write_dataset` (no files).

    ``data`` holds ``joint_stamp_s``, ``position_m``, ``velocity_m_per_s``,
    ``temperatures`` (name -> (stamp_s, temperature_c, variance_c2)),
    ``sweeps`` ((stamp_s, target_m, deviation_um) columns) and ``description``,
    as the synthetic plants return them.
    """
    temps = {k: TemperatureSeries(*(np.asarray(c, dtype=float) for c in v))
             for k, v in data['temperatures'].items()}
    st, tg, dv = (np.asarray(c, dtype=float) for c in data['sweeps'])
    sweeps = tuple(Sweep(float(s), tg[st == s], dv[st == s]) for s in np.unique(st))
    return Dataset(path=Path(name), joint_stamp_s=np.asarray(data['joint_stamp_s']),
                   position_m=np.asarray(data['position_m']),
                   velocity_m_per_s=np.asarray(data['velocity_m_per_s']),
                   temperatures=temps, sweeps=sweeps, description=data['description'])


# -- fast CDR decoding --------------------------------------------------------------


def _align(pos: int, size: int) -> int:
    """Align an offset of the CDR buffer (alignment counts from byte 4)."""
    return pos + (-(pos - 4) % size)


def _cdr_header(buf: memoryview) -> tuple[int, int, int]:
    """Check the CDR encapsulation; return the header stamp and frame_id length."""
    if bytes(buf[0:2]) not in _CDR_LE:
        msg = 'not little-endian CDR'
        raise ValueError(msg)
    return _HEAD.unpack_from(buf, 4)


def decode_joint_state(
    data: bytes | memoryview, joint: str = 'x'
) -> tuple[int, int, float, float] | None:
    """
    Decode the stamp, position and velocity of one joint from JointState CDR.

    A message with the bytes of the last one decoded for ``joint`` from its
    frame_id to its position count (and the same velocity count) has its
    values where that one had them: they are read there directly.

    Parameters
    ----------
    data
        Serialised ``sensor_msgs/msg/JointState`` (little-endian CDR).
    joint
        Joint name to pick.

    Returns
    -------
    tuple or None
        ``(sec, nanosec, position, velocity)``; velocity is NaN if the
        message has no velocity for the joint. None if the joint is not in
        ``name``.

    Raises
    ------
    ValueError
        The joint has no position, or the bytes are not little-endian CDR.
    struct.error
        The buffer is too short.

    """
    layout = _LAYOUTS.get(joint)
    if layout is not None:  # the same bytes before the values: the same offsets
        prefix, end, at_position, at_count, count_bytes, at_velocity = layout
        if data[12:end] == prefix and data[at_count:at_count + 4] == count_bytes \
                and data[0:2] in _CDR_LE:
            sec, nanosec = _STAMP.unpack_from(data, 4)
            (position,) = _F64.unpack_from(data, at_position)
            if at_velocity < 0:
                return sec, nanosec, position, math.nan
            return sec, nanosec, position, _F64.unpack_from(data, at_velocity)[0]
    buf = memoryview(data)
    sec, nanosec, flen = _cdr_header(buf)
    pos = _align(16 + flen, 4)
    (count,) = _U32.unpack_from(buf, pos)
    pos += 4
    wanted = joint.encode('utf8')
    index = -1
    for k in range(count):
        pos = _align(pos, 4)
        (size,) = _U32.unpack_from(buf, pos)
        if index < 0 and buf[pos + 4:pos + 3 + size] == wanted:
            index = k
        pos += 4 + size
    if index < 0:
        return None
    pos = _align(pos, 4)
    (npos,) = _U32.unpack_from(buf, pos)
    pos += 4
    if index >= npos:
        msg = f'joint {joint!r} has no position ({npos} positions for {count} names)'
        raise ValueError(msg)
    end = pos
    at_position = _align(pos, 8) + 8 * index
    (position,) = _F64.unpack_from(buf, at_position)
    pos = _align(_align(pos, 8) + 8 * npos, 4)
    (nvel,) = _U32.unpack_from(buf, pos)
    velocity, at_velocity = math.nan, -1
    if index < nvel:
        at_velocity = _align(pos + 4, 8) + 8 * index
        (velocity,) = _F64.unpack_from(buf, at_velocity)
    elif nvel:
        msg = f'joint {joint!r} has no velocity ({nvel} velocities for {count} names)'
        raise ValueError(msg)
    _LAYOUTS[joint] = (bytes(buf[12:end]), end, at_position, pos, bytes(buf[pos:pos + 4]),
                       at_velocity)
    return sec, nanosec, position, velocity


def decode_temperature(data: bytes | memoryview) -> tuple[int, int, str, float, float]:
    """
    Decode one ``sensor_msgs/msg/Temperature`` from little-endian CDR.

    Parameters
    ----------
    data
        Serialised message.

    Returns
    -------
    tuple
        ``(sec, nanosec, frame_id, temperature, variance)``.

    Raises
    ------
    ValueError
        Not little-endian CDR.
    struct.error
        The buffer is too short.

    """
    buf = memoryview(data)
    sec, nanosec, flen = _cdr_header(buf)
    frame_id = bytes(buf[16:15 + flen]).decode('utf8') if flen else ''
    temperature, variance = _F64X2.unpack_from(buf, _align(16 + flen, 8))
    return sec, nanosec, frame_id, temperature, variance


def _slow_joint_state(data: Any, joint: str) -> tuple[int, int, float, float] | None:
    msg = jazzy_typestore().deserialize_cdr(data, JOINT_STATE_TYPE)
    if joint not in msg.name:
        return None
    index = msg.name.index(joint)
    if index >= len(msg.position):
        text = f'joint {joint!r} has no position'
        raise ValueError(text)
    velocity = float(msg.velocity[index]) if index < len(msg.velocity) else math.nan
    return msg.header.stamp.sec, msg.header.stamp.nanosec, float(msg.position[index]), velocity


def _slow_temperature(data: Any) -> tuple[int, int, str, float, float]:
    msg = jazzy_typestore().deserialize_cdr(data, TEMPERATURE_TYPE)
    stamp = msg.header.stamp
    return stamp.sec, stamp.nanosec, msg.header.frame_id, msg.temperature, msg.variance


# -- loading -------------------------------------------------------------------------


def _sort_by_stamp(
    stamp_s: FloatArray, *columns: FloatArray
) -> tuple[int, tuple[FloatArray, ...]]:
    """Sort samples by stamp (stable); return how many were out of order."""
    backwards = int(np.count_nonzero(np.diff(stamp_s) < 0.0)) if stamp_s.size > 1 else 0
    if not backwards:
        return 0, (stamp_s, *columns)
    order = np.argsort(stamp_s, kind='stable')
    return backwards, tuple(a[order] for a in (stamp_s, *columns))


def _derive_velocity(stamp_s: FloatArray, position_m: FloatArray) -> FloatArray:
    """Velocity from positions by central differences (one-sided at the ends)."""
    if stamp_s.size < 2:
        return np.zeros_like(position_m)
    return np.gradient(position_m, stamp_s)


class _Loader:
    """State of one load_dataset() call."""

    def __init__(self, root: Path, joint: str) -> None:
        self.root = root
        # a recording (a bag directory) is a data set of its own
        self.bag = root if not (root / 'bag').is_dir() and (root / 'metadata.yaml').is_file() \
            else root / 'bag'
        self.joint = joint
        self.notes: list[str] = []
        self.dropped: dict[str, int] = {}
        self.out_of_order: dict[str, int] = {}
        self.sweep_lines: list[int] = []  # first line of each sweep in deviation.csv
        self.reader: BagReader | None = None
        self.messages: tuple[tuple[str, int, bytes], ...] | None = None

    def note_drop(self, where: str, count: int, what: str) -> None:
        if count:
            self.dropped[where] = self.dropped.get(where, 0) + count
            self.notes.append(f'{where}: dropped {count} {what}')

    def read_bag(self, keep: bool = False
                 ) -> tuple[dict[str, Any], dict[str, TemperatureSeries], list[str]]:
        reader = self.reader = BagReader(self.bag)
        topics = reader.topics
        if JOINT_TOPIC not in topics:
            msg = (f'{self.bag}: no {JOINT_TOPIC} topic (topics: '
                   f'{", ".join(sorted(topics)) or "none"}).')
            raise DatasetError(msg)
        skipped = []
        wanted = {}
        for topic, msgtype in topics.items():
            expected = None
            if topic == JOINT_TOPIC:
                expected = JOINT_STATE_TYPE
            elif topic.startswith(TEMPERATURE_PREFIX) and len(topic) > len(TEMPERATURE_PREFIX):
                expected = TEMPERATURE_TYPE
            if expected is None:
                skipped.append(topic)
                continue
            if msgtype != expected:
                msg = f'{self.bag}: topic {topic} has type {msgtype}, expected {expected}.'
                raise DatasetError(msg)
            wanted[topic] = msgtype

        joint_rows: list[tuple[int, int, float, float]] = []
        missing_joint = 0
        temps: dict[str, list[tuple[int, int, float, float]]] = {}
        fast_js, fast_t = decode_joint_state, decode_temperature
        joint = self.joint
        kept: list[tuple[str, int, bytes]] = []
        for topic, _, stamp_ns, data in reader.messages(None if keep else wanted, raw=True):
            if keep:
                kept.append((topic, stamp_ns, data))
                if topic not in wanted:
                    continue
            if topic == JOINT_TOPIC:
                try:
                    row = fast_js(data, joint)
                except (ValueError, struct.error):
                    row = self._slow(topic, _slow_joint_state, data, joint)
                if row is None:
                    missing_joint += 1
                else:
                    joint_rows.append(row)
                continue
            try:
                sec, nanosec, frame_id, value, variance = fast_t(data)
            except (ValueError, struct.error):
                sec, nanosec, frame_id, value, variance = self._slow(
                    topic, _slow_temperature, data)
            sensor = topic[len(TEMPERATURE_PREFIX):]
            if frame_id != sensor:
                msg = (f'{self.bag}: topic {topic}: header.frame_id is {frame_id!r}, but the '
                       f'topic says sensor {sensor!r} (message at stamp '
                       f'{sec}.{nanosec:09d} s).')
                raise DatasetError(msg)
            temps.setdefault(sensor, []).append((sec, nanosec, value, variance))

        if keep:
            self.messages = tuple(kept)
        if not joint_rows:
            if missing_joint:
                msg = (f'{self.bag}: topic {JOINT_TOPIC}: no message has a joint named '
                       f'{self.joint!r} ({missing_joint} messages).')
            else:
                msg = f'{self.bag}: topic {JOINT_TOPIC} holds no messages.'
            raise DatasetError(msg)
        if missing_joint:
            self.notes.append(f'{JOINT_TOPIC}: {missing_joint} message(s) without joint '
                              f'{self.joint!r} ignored')
        joint_data = self.joint_arrays(joint_rows)
        temperatures = {}
        for sensor in sorted(temps):
            series = self.temperature_series(TEMPERATURE_PREFIX + sensor, temps[sensor])
            if series is not None:
                temperatures[sensor] = series
        for sensor in temperatures:
            if sensor not in KNOWN_SENSORS:
                self.notes.append(f'{TEMPERATURE_PREFIX}{sensor}: sensor not in Table 6 '
                                  'of the paper, loaded anyway')
        for topic in skipped:
            self.notes.append(f'{topic}: not part of the data contract, ignored')
        return joint_data, temperatures, sorted(skipped)

    def _slow(self, topic: str, decode: Any, *args: Any) -> Any:
        try:
            return decode(*args)
        except Exception as err:  # rosbags raises assorted errors on bad CDR
            assert self.reader is not None and self.reader.position is not None
            raise damaged_message_error(self.bag, self.reader.position, topic, err) from None

    def joint_arrays(self, rows: list[tuple[int, int, float, float]]) -> dict[str, Any]:
        table = np.array(rows, dtype=np.float64)
        stamp = table[:, 0] + table[:, 1] * 1e-9
        position, velocity = table[:, 2], table[:, 3]
        has_velocity = ~np.isnan(velocity)
        bad = ~np.isfinite(stamp) | ~np.isfinite(position) | (
            has_velocity & ~np.isfinite(velocity))
        self.note_drop(JOINT_TOPIC, int(bad.sum()), 'sample(s) with NaN/inf values')
        keep = ~bad
        stamp, position, velocity = stamp[keep], position[keep], velocity[keep]
        if stamp.size == 0:
            msg = f'{self.bag}: topic {JOINT_TOPIC}: every sample is NaN or inf.'
            raise DatasetError(msg)
        backwards, (stamp, position, velocity) = _sort_by_stamp(
            stamp, position, velocity)
        if backwards:
            self.out_of_order[JOINT_TOPIC] = backwards
            self.notes.append(f'{JOINT_TOPIC}: {backwards} sample(s) out of stamp order, sorted')
        unique = np.ones(stamp.size, dtype=bool)
        unique[1:] = np.diff(stamp) > 0.0
        if not unique.all():
            count = int((~unique).sum())
            self.notes.append(f'{JOINT_TOPIC}: {count} sample(s) with a repeated stamp ignored')
            stamp, position, velocity = stamp[unique], position[unique], velocity[unique]
        derived = np.isnan(velocity)
        if derived.any():
            velocity = np.where(derived, _derive_velocity(stamp, position), velocity)
            self.notes.append(f'{JOINT_TOPIC}: velocity derived from positions for '
                              f'{int(derived.sum())} sample(s)')
        return {'joint_stamp_s': stamp, 'position_m': position,
                'velocity_m_per_s': velocity, 'velocity_derived': derived}

    def temperature_series(
        self, topic: str, rows: list[tuple[int, int, float, float]]
    ) -> TemperatureSeries | None:
        table = np.array(rows, dtype=np.float64)
        stamp = table[:, 0] + table[:, 1] * 1e-9
        value, variance = table[:, 2], table[:, 3]
        bad = ~np.isfinite(stamp) | ~np.isfinite(value) | ~np.isfinite(variance)
        self.note_drop(topic, int(bad.sum()), 'sample(s) with NaN/inf values')
        stamp, value, variance = stamp[~bad], value[~bad], variance[~bad]
        if stamp.size == 0:
            self.notes.append(f'{topic}: no finite sample, sensor left out')
            return None
        backwards, (stamp, value, variance) = _sort_by_stamp(stamp, value, variance)
        if backwards:
            self.out_of_order[topic] = backwards
            self.notes.append(f'{topic}: {backwards} sample(s) out of stamp order, sorted')
        return TemperatureSeries(stamp, value, variance)

    def read_deviation(self) -> tuple[Sweep, ...]:
        path = self.root / 'deviation.csv'
        if not path.is_file():
            self.notes.append(f'{self.root}: no deviation.csv: temperatures only, the '
                              'deviation was not measured')
            return ()
        try:
            text = path.read_text(encoding='utf-8-sig')  # Excel starts its CSV with a BOM
        except (OSError, UnicodeDecodeError) as err:
            msg = f'{path}: cannot read: {err}'
            raise DatasetError(msg) from None
        lines = [(n, line) for n, line in enumerate(text.splitlines(), start=1)
                 if line.strip() and not line.lstrip().startswith('#')]
        if not lines:
            msg = f'{path}: no header line (expected columns {", ".join(DEVIATION_COLUMNS)}).'
            raise DatasetError(msg)
        rows = list(csv.reader([line for _, line in lines]))
        header = [name.strip() for name in rows[0]]
        index = {}
        for column in DEVIATION_COLUMNS:
            if column not in header:
                msg = (f'{path}: missing column {column!r} (header line {lines[0][0]} has: '
                       f'{", ".join(header)}).')
                raise DatasetError(msg)
            index[column] = header.index(column)
        values = np.empty((len(rows) - 1, 3))
        for k, ((lineno, _), row) in enumerate(zip(lines[1:], rows[1:])):
            for j, column in enumerate(DEVIATION_COLUMNS):
                if index[column] >= len(row) or not row[index[column]].strip():
                    msg = f'{path}: line {lineno}: column {column!r} is missing.'
                    raise DatasetError(msg)
                cell = row[index[column]].strip()
                try:
                    values[k, j] = float(cell)
                except ValueError:
                    msg = f'{path}: line {lineno}: column {column!r} is not a number: {cell!r}.'
                    raise DatasetError(msg) from None
        linenos = np.array([n for n, _ in lines[1:]], dtype=np.int64)
        bad = ~np.isfinite(values).all(axis=1)
        self.note_drop('deviation.csv', int(bad.sum()), 'row(s) with NaN/inf values')
        values, linenos = values[~bad], linenos[~bad]
        if values.shape[0] == 0:
            msg = f'{path}: no data rows.'
            raise DatasetError(msg)
        order = np.lexsort((values[:, 1], values[:, 0]))
        values, linenos = values[order], linenos[order]
        same = (np.diff(values[:, 0]) == 0.0) & (np.diff(values[:, 1]) == 0.0)
        if same.any():
            k = int(np.argmax(same))
            first, second = sorted((int(linenos[k]), int(linenos[k + 1])))
            msg = (f'{path}: duplicated sweep rows: lines {first} and {second} both give '
                   f'stamp_s {float(values[k, 0])!r}, target_m {float(values[k, 1])!r}.')
            raise DatasetError(msg)
        starts = np.flatnonzero(np.r_[True, np.diff(values[:, 0]) != 0.0])
        ends = np.r_[starts[1:], values.shape[0]]
        self.sweep_lines = [int(linenos[a:b].min()) for a, b in zip(starts, ends)]
        return tuple(
            Sweep(float(values[a, 0]), values[a:b, 1].copy(), values[a:b, 2].copy())
            for a, b in zip(starts, ends))

    def read_description(self) -> tuple[str, str | None]:
        path = self.root / 'dataset.yaml'
        if not path.exists():
            return '', None
        try:
            text = path.read_text(encoding='utf8')
        except (OSError, UnicodeDecodeError) as err:
            msg = f'{path}: cannot read: {err}'
            raise DatasetError(msg) from None
        try:
            content = yaml.safe_load(text)
        except yaml.YAMLError as err:
            msg = f'{path}: not valid YAML: {err}'
            raise DatasetError(msg) from None
        if content is None:
            return '', None
        if not isinstance(content, dict):
            msg = f'{path}: expected a mapping with description and machine_file.'
            raise DatasetError(msg)
        description = content.get('description', '')
        machine = content.get('machine_file')
        if not isinstance(description, str):
            msg = f'{path}: description must be text, got {type(description).__name__}.'
            raise DatasetError(msg)
        if machine is not None and not isinstance(machine, str):
            msg = f'{path}: machine_file must be a file name, got {type(machine).__name__}.'
            raise DatasetError(msg)
        return description, machine

    def check_sweeps(self, sweeps: Sequence[Sweep], stamps: Sequence[FloatArray]) -> None:
        """Note sweeps outside the span of the bag's header.stamp values; refuse far ones."""
        low = min(float(s[0]) for s in stamps if s.size)
        high = max(float(s[-1]) for s in stamps if s.size)
        limit = max(SWEEP_OUTSIDE_MAX_S, high - low)
        csv = self.root / 'deviation.csv'
        for sweep, line in zip(sweeps, self.sweep_lines):
            if low <= sweep.stamp_s <= high:
                continue
            side = 'before' if sweep.stamp_s < low else 'after'
            distance = low - sweep.stamp_s if side == 'before' else sweep.stamp_s - high
            where = (f'{csv}: line {line}: sweep at stamp_s {sweep.stamp_s!r} is '
                     f'{distance:.6g} s {side} the header.stamp values of {self.bag} '
                     f'[{low!r}, {high!r}]')
            if distance > limit:
                msg = (f'{where}, farther than the recording is long (or {limit:g} s): '
                       "stamp_s must be seconds on the bag's clock.")
                raise DatasetError(msg)
            self.notes.append(f'{where}: the axis is taken at rest there')


def load_dataset(path: str | os.PathLike[str], *, joint: str = 'x',
                 keep_messages: bool = False) -> Dataset:
    """
    Load a measured data set and check it against the data contract.

    Parameters
    ----------
    path
        The data-set directory (``bag/``, ``deviation.csv``, ``dataset.yaml``).
    joint
        Name of the axis joint in ``/axis/joint_states``.
    keep_messages
        Also keep every message of the bag, of all topics, as CDR bytes
        (:attr:`Dataset.messages`): the bag is then read once for both.

    Returns
    -------
    Dataset
        Arrays sorted by ``header.stamp``; see :class:`Dataset`.

    Raises
    ------
    DatasetError
        The data set breaks the contract; the message names the file, topic
        or column (a :class:`~ballscrew_thermal.core.errors.BagError` for an
        unreadable bag).

    """
    root = Path(path)
    if not root.is_dir():
        msg = f'Data set {root} is not a directory.'
        raise DatasetError(msg)
    loader = _Loader(root, joint)
    if not loader.bag.is_dir():
        msg = (f'{root}: no bag/ directory (the data contract requires a rosbag2 bag there) '
               'and not a bag directory itself (no metadata.yaml).')
        raise DatasetError(msg)
    description, machine_file = loader.read_description()
    sweeps = loader.read_deviation()
    joint_data, temperatures, skipped = loader.read_bag(keep_messages)
    loader.check_sweeps(sweeps, [joint_data['joint_stamp_s']]
                        + [s.stamp_s for s in temperatures.values()])
    return Dataset(
        path=root,
        temperatures=temperatures,
        sweeps=sweeps,
        description=description,
        machine_file=machine_file,
        skipped_topics=tuple(skipped),
        dropped_nonfinite=loader.dropped,
        out_of_order=loader.out_of_order,
        notes=tuple(loader.notes),
        deviation_measured=(root / 'deviation.csv').is_file(),
        messages=loader.messages,
        **joint_data,
    )


# -- writing -------------------------------------------------------------------------


def _stamp_parts(stamp_s: FloatArray) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """Split float seconds into (sec, nanosec) exactly as far as float64 allows."""
    sec = np.floor(stamp_s)
    nanosec = np.round((stamp_s - sec) * 1e9)
    carry = nanosec >= 1e9
    sec, nanosec = sec + carry, np.where(carry, nanosec - 1e9, nanosec)
    return sec.astype(np.int64), nanosec.astype(np.int64)


def _column(name: str, values: Any) -> FloatArray:
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 1:
        msg = f'{name} must be one-dimensional, got shape {array.shape}.'
        raise DatasetError(msg)
    return array


def write_dataset(
    path: str | os.PathLike[str],
    *,
    joint_stamp_s: Sequence[float] | FloatArray,
    position_m: Sequence[float] | FloatArray,
    velocity_m_per_s: Sequence[float] | FloatArray | None = None,
    temperatures: Mapping[str, Sequence[Any]],
    sweeps: Sequence[Any],
    description: str = '',
    machine_file: str | None = None,
    storage: str = 'mcap',
    joint: str = 'x',
    receive_delay_s: float = 0.0,
) -> Path:
    """
    Write a data set that follows the data contract.

    Parameters
    ----------
    path
        Data-set directory; created if missing, must not hold ``bag/`` yet.
    joint_stamp_s, position_m
        Joint trajectory: header.stamp [s] and axis coordinate x [m].
    velocity_m_per_s
        Axis velocity [m/s]; None writes empty velocity arrays (the reader
        then derives velocity from positions).
    temperatures
        Sensor name -> ``(stamp_s, temperature_c)`` or
        ``(stamp_s, temperature_c, variance_c2)``; one topic
        ``/axis/temperature/<sensor>`` each, ``frame_id`` = sensor.
    sweeps
        ``(stamp_s, target_m, deviation_um)``: three equal-length columns,
        one row per target (rows sharing stamp_s form one sweep).
    description, machine_file
        Written to dataset.yaml.
    storage
        ``'mcap'`` or ``'sqlite3'``.
    joint
        Joint name in JointState.name.
    receive_delay_s
        Bag receive time minus header.stamp [s] (transport delay).

    Returns
    -------
    Path
        The data-set directory.

    """
    root = Path(path)
    stamp = _column('joint_stamp_s', joint_stamp_s)
    position = _column('position_m', position_m)
    velocity = None if velocity_m_per_s is None else _column('velocity_m_per_s',
                                                             velocity_m_per_s)
    if position.size != stamp.size or (velocity is not None and velocity.size != stamp.size):
        msg = 'joint_stamp_s, position_m and velocity_m_per_s must have equal lengths.'
        raise DatasetError(msg)
    series = {}
    for sensor, columns in temperatures.items():
        if not sensor or sensor.startswith('/'):
            msg = f'Invalid sensor name {sensor!r}.'
            raise DatasetError(msg)
        arrays = [_column(f'temperatures[{sensor!r}]', c) for c in columns]
        if len(arrays) == 2:
            arrays.append(np.zeros_like(arrays[0]))
        if len(arrays) != 3 or len({a.size for a in arrays}) != 1:
            msg = (f'temperatures[{sensor!r}] must be (stamp_s, temperature_c[, variance_c2]) '
                   'of equal lengths.')
            raise DatasetError(msg)
        series[sensor] = arrays
    if len(sweeps) != 3:
        msg = 'sweeps must be (stamp_s, target_m, deviation_um).'
        raise DatasetError(msg)
    sweep_cols = [_column(name, c) for name, c in zip(DEVIATION_COLUMNS, sweeps)]
    if len({c.size for c in sweep_cols}) != 1:
        msg = 'sweeps columns stamp_s, target_m and deviation_um must have equal lengths.'
        raise DatasetError(msg)
    bag = root / 'bag'
    if bag.exists():
        msg = f'{bag} exists already; a data set is never overwritten.'
        raise DatasetError(msg)
    root.mkdir(parents=True, exist_ok=True)

    ts = jazzy_typestore()
    header_t = ts.types['std_msgs/msg/Header']
    time_t = ts.types['builtin_interfaces/msg/Time']
    joint_t = ts.types[JOINT_STATE_TYPE]
    temp_t = ts.types[TEMPERATURE_TYPE]
    serialize = ts.serialize_cdr
    delay_ns = int(round(receive_delay_s * 1e9))
    empty = np.empty(0, dtype=np.float64)
    with BagWriter(bag, storage=storage, split_s=1e9) as writer:
        writer.add_topic(JOINT_TOPIC, JOINT_STATE_TYPE)
        sec, nanosec = _stamp_parts(stamp)
        for k in range(stamp.size):
            msg = joint_t(
                header=header_t(stamp=time_t(sec=int(sec[k]), nanosec=int(nanosec[k])),
                                frame_id=''),
                name=[joint], position=position[k:k + 1],
                velocity=empty if velocity is None else velocity[k:k + 1], effort=empty)
            writer.write(JOINT_TOPIC, int(sec[k]) * 10**9 + int(nanosec[k]) + delay_ns,
                         serialize(msg, JOINT_STATE_TYPE))
        for sensor, (t_s, value, variance) in series.items():
            topic = TEMPERATURE_PREFIX + sensor
            writer.add_topic(topic, TEMPERATURE_TYPE)
            sec, nanosec = _stamp_parts(t_s)
            for k in range(t_s.size):
                msg = temp_t(
                    header=header_t(stamp=time_t(sec=int(sec[k]), nanosec=int(nanosec[k])),
                                    frame_id=sensor),
                    temperature=float(value[k]), variance=float(variance[k]))
                writer.write(topic, int(sec[k]) * 10**9 + int(nanosec[k]) + delay_ns,
                             serialize(msg, TEMPERATURE_TYPE))
    with (root / 'deviation.csv').open('w', encoding='utf8', newline='') as stream:
        stream.write('# laser-interferometer sweeps; a sweep is all rows sharing stamp_s\n')
        stream.write(','.join(DEVIATION_COLUMNS) + '\n')
        for row in zip(*sweep_cols):
            stream.write(','.join(repr(float(v)) for v in row) + '\n')
    write_description(root, description, machine_file)
    return root


def write_description(root: str | os.PathLike[str], description: str,
                      machine_file: str | None = None) -> Path:
    """Write ``<root>/dataset.yaml`` (``description``, ``machine_file``); return its path."""
    info: dict[str, Any] = {'description': description}
    if machine_file is not None:
        info['machine_file'] = machine_file
    path = Path(root) / 'dataset.yaml'
    with path.open('w', encoding='utf8') as stream:
        yaml.safe_dump(info, stream, sort_keys=False, allow_unicode=True)
    return path
