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
Direct little-endian CDR encoding of the few message types the twin writes.

The same bytes as the typestore's ``serialize_cdr`` of the same message
(checked by the tests), without building message objects: an offline replay
writes hundreds of thousands of small messages, and building and
serialising objects cost more than the model. Types: ``std_msgs/Float64``,
``std_msgs/Float64MultiArray`` (one dimension), ``sensor_msgs/Temperature``,
``sensor_msgs/JointState`` and ``diagnostic_msgs/DiagnosticArray``.
Stamps are ``(sec, nanosec)``.
"""

from __future__ import annotations

import struct
from typing import Iterable, Sequence, TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import numpy.typing as npt

    #: float64[] values: an array, or a short sequence of numbers
    Floats = npt.NDArray[np.float64] | Sequence[float]

#: Encapsulation header: CDR, little endian.
HEADER = b'\x00\x01\x00\x00'
_PAD = tuple(b'\0' * n for n in range(8))
_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')
_F64 = struct.Struct('<d')
_F64X2 = struct.Struct('<dd')
_U32X2 = struct.Struct('<II')
#: Encoded strings by value: names, keys and validity words repeat from message to message.
_STRINGS: dict[str, bytes] = {}
#: The same, padded to 4 bytes after them (the strings of a DiagnosticArray).
_PADDED: dict[str, bytes] = {}
_STRINGS_MAX = 4096
#: Temperature bytes between the stamp and the values, by frame_id.
_TEMPERATURE_FRAMES: dict[str, bytes] = {}
#: JointState bytes around the values, by (frame_id, names, lengths of the arrays).
_JOINT_STATE_LAYOUTS: dict[tuple[str, tuple[str, ...], int, int, int], tuple[bytes, ...]] = {}
#: A string's NUL and the padding after it, by the padding.
_NUL_PAD = tuple(b'\0' * (1 + n) for n in range(4))
#: A DiagnosticStatus's level (a byte) and the padding before its name, by the padding
#: cut off the string before it (0: the level starts 4-aligned).
_LEVEL = tuple(tuple(bytes((level,)) + bytes((cut or 4) - 1) for level in range(256))
               for cut in range(4))


def _string(text: str) -> bytes:
    """Length (with the NUL), UTF-8 bytes, NUL: a CDR string (4-byte aligned by the caller)."""
    enc = _STRINGS.get(text)
    if enc is None:
        raw = text.encode()
        enc = _U32.pack(len(raw) + 1) + raw + b'\0'
        if len(_STRINGS) < _STRINGS_MAX:
            _STRINGS[text] = enc
    return enc


def _align4(buf: bytearray) -> None:
    buf += _PAD[-len(buf) & 3]  # the 4-byte header keeps 4-alignment as is


def _align8(buf: bytearray) -> None:
    buf += _PAD[(4 - len(buf)) & 7]  # offsets count from the end of the header


def _header(buf: bytearray, sec: int, nanosec: int, frame_id: str) -> None:
    buf += _STAMP.pack(sec, nanosec)
    buf += _string(frame_id)


def _f64_bytes(values: Floats) -> bytes:
    """Little-endian float64 bytes of an array or a short sequence of numbers."""
    if isinstance(values, np.ndarray):
        return np.ascontiguousarray(values, dtype='<f8').reshape(-1).tobytes()
    seq = [float(v) for v in values]  # a short list: struct is faster than an array
    return struct.pack(f'<{len(seq)}d', *seq)


def _f64_seq(buf: bytearray, values: Floats) -> None:
    raw = _f64_bytes(values)
    buf += _PAD[-len(buf) & 3]
    buf += _U32.pack(len(raw) // 8)
    if raw:
        buf += _PAD[(4 - len(buf)) & 7]
        buf += raw


def float64(value: float) -> bytes:
    """``std_msgs/Float64``."""
    return HEADER + _F64.pack(value)


def temperature(sec: int, nanosec: int, frame_id: str, value_c: float,
                variance_c2: float = 0.0) -> bytes:
    """``sensor_msgs/Temperature`` (the frame_id's bytes and padding made once per frame_id)."""
    middle = _TEMPERATURE_FRAMES.get(frame_id)
    if middle is None:
        buf = bytearray(HEADER)
        _header(buf, 0, 0, frame_id)
        _align8(buf)
        middle = bytes(buf[len(HEADER) + _STAMP.size:])
        if len(_TEMPERATURE_FRAMES) < _STRINGS_MAX:
            _TEMPERATURE_FRAMES[frame_id] = middle
    return b''.join((HEADER, _STAMP.pack(sec, nanosec), middle,
                     _F64X2.pack(value_c, variance_c2)))


def _joint_state_layout(frame_id: str, names: Sequence[str], sizes: Sequence[int]
                        ) -> tuple[bytes, ...]:
    """Return the bytes of a JointState after its stamp, cut out around the values."""
    buf = bytearray(HEADER)
    _header(buf, 0, 0, frame_id)
    _align4(buf)
    buf += _U32.pack(len(names))
    for name in names:
        _align4(buf)
        buf += _string(name)
    pieces, start = [], len(HEADER) + _STAMP.size
    for size in sizes:
        _align4(buf)
        buf += _U32.pack(size)
        if size:
            _align8(buf)
            pieces.append(bytes(buf[start:]))
            start = len(buf) + 8 * size
            buf += bytes(8 * size)
    pieces.append(bytes(buf[start:]))
    return tuple(pieces)


def joint_state(sec: int, nanosec: int, frame_id: str, names: Sequence[str],
                position: Floats, velocity: Floats = (), effort: Floats = ()) -> bytes:
    """
    ``sensor_msgs/JointState``.

    The bytes around the values depend only on the frame_id, the names and
    the lengths: they are made once per such layout.
    """
    key = (frame_id, tuple(names), len(position), len(velocity), len(effort))
    pieces = _JOINT_STATE_LAYOUTS.get(key)
    if pieces is None:
        pieces = _joint_state_layout(frame_id, names, key[2:])
        if len(_JOINT_STATE_LAYOUTS) < _STRINGS_MAX:
            _JOINT_STATE_LAYOUTS[key] = pieces
    parts = [HEADER, _STAMP.pack(sec, nanosec), pieces[0]]
    k = 1
    for values in (position, velocity, effort):
        if len(values):
            parts += (_f64_bytes(values), pieces[k])
            k += 1
    return b''.join(parts)


def float_array(values: Floats, label: str) -> bytes:
    """``std_msgs/Float64MultiArray`` with one dimension (size = stride = the length)."""
    data = np.ascontiguousarray(values, dtype='<f8').reshape(-1)
    buf = bytearray(HEADER)
    buf += _U32.pack(1)
    buf += _string(label)
    _align4(buf)
    buf += _U32X2.pack(data.size, data.size)  # size, stride
    buf += _U32.pack(0)                     # data_offset
    _f64_seq(buf, data)
    return bytes(buf)


def _padded(text: str) -> bytes:
    """Return a CDR string with the padding to the next 4-byte boundary after it."""
    enc = _PADDED.get(text)
    if enc is None:
        raw = text.encode()
        size = len(raw) + 1
        enc = _U32.pack(size) + raw + _NUL_PAD[-size & 3]
        if len(_PADDED) < _STRINGS_MAX:
            _PADDED[text] = enc
    return enc


def diagnostic_array(sec: int, nanosec: int,
                     statuses: Iterable[tuple[int, str, str, Sequence[tuple[str, str]]]],
                     hardware_id: str) -> bytes:
    """
    ``diagnostic_msgs/DiagnosticArray`` of ``(level, name, message, values)`` statuses.

    The strings go in with the padding to the next 4-byte boundary, which the
    field after them needs, but a status's level (a byte, not aligned) and the
    end of the message need none: there the padding of the last string is cut.
    """
    statuses = list(statuses)
    parts = [HEADER, _STAMP.pack(sec, nanosec), _padded(''), _U32.pack(len(statuses))]
    hardware = _padded(hardware_id)
    known, pack, length = _PADDED, _U32.pack, _U32.unpack_from
    tail = 0                                # padding after the last part
    for level, name, message, values in statuses:
        if tail:
            parts[-1] = parts[-1][:-tail]
        parts += (_LEVEL[tail][level], known.get(name) or _padded(name),
                  known.get(message) or _padded(message), hardware, pack(len(values)))
        tail = 0
        for key, value in values:
            parts += (known.get(key) or _padded(key), known.get(value) or _padded(value))
        if values:
            tail = len(parts[-1]) - 4 - length(parts[-1])[0]
    if tail:
        parts[-1] = parts[-1][:-tail]
    return b''.join(parts)
