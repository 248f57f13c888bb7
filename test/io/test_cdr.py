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
The direct CDR encoders give the typestore's bytes; BagWriter.write_many as write.

And the direct MCAP writing gives the file of rosbags' Writer.write.
"""

from __future__ import annotations

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer

from ballscrew_thermal.core.errors import BagError
from ballscrew_thermal.io.bag import BagWriter, cdr, jazzy_typestore, read_bag
from ballscrew_thermal.io.bag.writer import write_messages
from ballscrew_thermal.nodes import messages
from ballscrew_thermal.twin.health import DiagStatus

TS = jazzy_typestore()
KIT = messages.rosbags_kit(TS)
#: lengths 0..5 move every field after them through each padding case; and non-ASCII
TEXTS = ('', 'a', 'ok', 'nut', 'warn', 'x/abc', 'ambient_1', 'Temperatur \u00b0C')


def serialized(msg, msgtype):  # noqa: ANN001, ANN201
    return bytes(TS.serialize_cdr(msg, msgtype))


def test_float64_and_temperature():
    for value in (0.0, -1.5e-6, 1e300, float('nan')):
        assert cdr.float64(value) == serialized(messages.float64(KIT, value), messages.FLOAT64)
    for text in TEXTS:
        want = serialized(messages.temperature(KIT, 1.7e9 + 0.25, text, 21.5, 0.25),
                          messages.TEMPERATURE)
        assert cdr.temperature(1_700_000_000, 250_000_000, text, 21.5, 0.25) == want
        want = serialized(messages.temperature(KIT, 3.5, text, -4.0), messages.TEMPERATURE)
        assert cdr.temperature(3, 500_000_000, text, -4.0) == want  # the frame_id known


@pytest.mark.parametrize('frame_id', TEXTS)
def test_joint_state(frame_id):
    for names in (['x'], messages.compensation_names('x_axis'), []):
        for position in ([], [1e-6], [1.0, -2.0, 3.0], np.arange(4.0)):
            msg = KIT.new(messages.JOINT_STATE, header=messages.header(KIT, 12.5, frame_id),
                          name=list(names), position=KIT.floats(position),
                          velocity=KIT.floats([]), effort=KIT.floats([0.5]))
            got = cdr.joint_state(12, 500_000_000, frame_id, names, position, [], [0.5])
            assert got == serialized(msg, messages.JOINT_STATE), (names, position)
            # again, with other values and stamp: from the layout of the first call
            other = [2.0 * float(v) - 1.0 for v in position]
            msg = KIT.new(messages.JOINT_STATE, header=messages.header(KIT, 7.25, frame_id),
                          name=list(names), position=KIT.floats(other),
                          velocity=KIT.floats(other[:1]), effort=KIT.floats([]))
            got = cdr.joint_state(7, 250_000_000, frame_id, names, np.array(other), other[:1])
            assert got == serialized(msg, messages.JOINT_STATE), (names, other)


@pytest.mark.parametrize('label', TEXTS)
def test_float_array(label):
    for n in (0, 1, 2, 3, 1801):
        values = np.linspace(-1.0, 1.0, n)
        want = serialized(messages.float_array(KIT, values, label), messages.FLOAT64_ARRAY)
        assert cdr.float_array(values, label) == want
        assert cdr.float_array(values.tolist(), label) == want


def test_diagnostic_array():
    statuses = [(level, f'replay: input {text}', text, tuple(
        (f'k{k}{text}', text * k) for k in range(level + 2))) for level, text in
        zip([0, 1, 2, 3, 0, 1, 2, 3], TEXTS)]
    bare = [(1, f'replay: {text}', text, ()) for text in TEXTS]  # statuses without values
    for hardware_id in ('ballscrew', 'hw', '', 'abc'):
        for sub in (statuses, statuses[:1], [], bare, bare[:3], statuses + bare[:1],
                    bare[:2] + statuses[2:4], statuses[::-1]):
            want = serialized(messages.diagnostic_array(
                KIT, 99.000000001, [DiagStatus(*s) for s in sub], hardware_id),
                messages.DIAGNOSTIC_ARRAY)
            assert cdr.diagnostic_array(99, 1, sub, hardware_id) == want


def test_write_many_is_write_one_by_one(tmp_path):
    items = [('/a', 10**18 + k, cdr.float64(k)) for k in range(5)] + [
        ('/b', 10**18 + 9, bytearray(cdr.float64(9.0)))]
    with BagWriter(tmp_path / 'bag', split_s=1e9) as writer:
        writer.add_topic('/a', messages.FLOAT64)
        writer.add_topic('/b', messages.FLOAT64)
        writer.write('/a', 10**18 - 1, messages.float64(KIT, -1.0))
        writer.write_many(iter(items))
        writer.write_many([])
        with pytest.raises(BagError, match='Topic /c was not added'):
            writer.write_many([('/c', 1, b'')])
        with pytest.raises(TypeError, match='integer nanoseconds'):
            writer.write_many([('/a', 1.5, b'')])
        assert writer.counts() == {'/a': 6, '/b': 1}
    back = [(m.topic, m.stamp_ns, m.data.data) for m in read_bag(tmp_path / 'bag')]
    first = [(t, s, float(k)) for k, (t, s, _) in enumerate(items[:5])]
    assert back == [('/a', 10**18 - 1, -1.0)] + first + [('/b', 10**18 + 9, 9.0)]


@pytest.mark.parametrize('plugin', [StoragePlugin.MCAP, StoragePlugin.SQLITE3])
def test_write_messages_is_writer_write(tmp_path, plugin):
    rng = np.random.default_rng(3)
    topics = ['/a', '/b', '/c']
    # three chunks' worth of sizes 0..3000 bytes, stamps out of order
    batch = [(topics[k % 3], int(10**18 + rng.integers(-10**9, 10**12)),
              bytes(rng.integers(0, 256, int(rng.integers(0, 3000)), dtype=np.uint8)))
             for k in range(2500)]
    files = []
    for how in ('write', 'write_messages'):
        with Writer(tmp_path / how / 'bag', version=9, storage_plugin=plugin) as writer:
            conns = {t: writer.add_connection(t, messages.FLOAT64, typestore=TS)
                     for t in topics}
            if how == 'write':
                for topic, stamp_ns, data in batch:
                    writer.write(conns[topic], stamp_ns, data)
            else:  # in two calls, the second one into the chunk the first left open
                write_messages(writer, conns, batch[:1200])
                write_messages(writer, conns, batch[1200:])
                write_messages(writer, conns, [])
        files.append({p.name: p.read_bytes() for p in (tmp_path / how / 'bag').iterdir()})
    if plugin == StoragePlugin.MCAP:
        assert files[0] == files[1]
    back = [[(m.topic, m.stamp_ns, bytes(m.data))
             for m in read_bag(tmp_path / how / 'bag', raw=True)]
            for how in ('write', 'write_messages')]
    assert back[0] == back[1] and len(back[0]) == len(batch)
