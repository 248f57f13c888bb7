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

"""Tests of ballscrew_thermal.io.dataset against docs/data_contract.md."""

from __future__ import annotations

import math
from pathlib import Path
import re
import time

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from ballscrew_thermal.core.errors import BagError, DatasetError
from ballscrew_thermal.io import dataset
from ballscrew_thermal.io.bag import BagWriter, jazzy_typestore, recover_bag
from ballscrew_thermal.io.dataset import (
    _slow_joint_state, _slow_temperature, decode_joint_state, decode_temperature,
    KNOWN_SENSORS, load_dataset, write_dataset)

TS = jazzy_typestore()
T0 = 1767254400.0
JS = 'sensor_msgs/msg/JointState'
TEMP = 'sensor_msgs/msg/Temperature'


def header(stamp_s: float, frame_id: str = ''):
    """Return a std_msgs/Header."""
    sec = int(math.floor(stamp_s))
    return TS.types['std_msgs/msg/Header'](
        stamp=TS.types['builtin_interfaces/msg/Time'](
            sec=sec, nanosec=int(round((stamp_s - sec) * 1e9))),
        frame_id=frame_id)


def joint_state(stamp_s: float, names, position, velocity=()):
    """Return a JointState message object."""
    return TS.types[JS](header=header(stamp_s), name=list(names),
                        position=np.array(position, dtype=float),
                        velocity=np.array(velocity, dtype=float),
                        effort=np.array([], dtype=float))


def temperature(stamp_s: float, frame_id: str, value: float, variance: float = 0.0):
    """Return a Temperature message object."""
    return TS.types[TEMP](header=header(stamp_s, frame_id), temperature=value,
                          variance=variance)


def sample_arrays(n_joint: int = 200, n_temp: int = 20):
    """Return keyword arguments of write_dataset for a small data set."""
    js = T0 + np.arange(n_joint) * 0.1
    tt = T0 + np.arange(n_temp) * 1.0
    sweep_t = np.r_[np.full(3, T0), np.full(2, T0 + 10.0)]
    return {
        'joint_stamp_s': js,
        'position_m': 0.4 + 0.3 * np.sin(js - T0),
        'velocity_m_per_s': 0.3 * np.cos(js - T0),
        'temperatures': {
            'nut': (tt, 20.0 + 0.01 * np.arange(n_temp), np.full(n_temp, 0.04)),
            'front_bearing': (tt, 21.0 + 0.02 * np.arange(n_temp)),
        },
        'sweeps': (sweep_t, np.array([0.0, 0.4, 0.8, 0.0, 0.8]),
                   np.array([3.1, 5.4, 7.0, 3.3, 7.5])),
        'description': 'unit-test data set',
        'machine_file': 'dk1200.yaml',
    }


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_round_trip(tmp_path: Path, storage: str) -> None:
    """write_dataset then load_dataset gives the same arrays, both storages."""
    arrays = sample_arrays()
    write_dataset(tmp_path / 'ds', storage=storage, receive_delay_s=0.003, **arrays)
    ds = load_dataset(tmp_path / 'ds')
    np.testing.assert_allclose(ds.joint_stamp_s, arrays['joint_stamp_s'], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(ds.position_m, arrays['position_m'])
    np.testing.assert_array_equal(ds.velocity_m_per_s, arrays['velocity_m_per_s'])
    assert ds.joint_stamp_s.dtype == np.float64
    assert ds.sensors == ('front_bearing', 'nut')
    nut = ds.temperatures['nut']
    np.testing.assert_array_equal(nut.temperature_c, arrays['temperatures']['nut'][1])
    np.testing.assert_array_equal(nut.variance_c2, 0.04)
    np.testing.assert_array_equal(ds.temperatures['front_bearing'].variance_c2, 0.0)
    assert [s.stamp_s for s in ds.sweeps] == [T0, T0 + 10.0]
    np.testing.assert_array_equal(ds.sweeps[0].target_m, [0.0, 0.4, 0.8])
    np.testing.assert_array_equal(ds.sweeps[1].deviation_um, [3.3, 7.5])
    assert ds.description == 'unit-test data set'
    assert ds.machine_file == 'dk1200.yaml'
    assert ds.skipped_topics == ()
    assert not ds.velocity_derived.any()
    assert ds.notes == ()


def test_velocity_derived_when_empty(tmp_path: Path) -> None:
    """Empty JointState.velocity: velocity comes from the positions."""
    arrays = sample_arrays(n_joint=2000)
    arrays['velocity_m_per_s'] = None
    write_dataset(tmp_path / 'ds', **arrays)
    ds = load_dataset(tmp_path / 'ds')
    assert ds.velocity_derived.all()
    expected = 0.3 * np.cos(ds.joint_stamp_s - T0)
    np.testing.assert_allclose(ds.velocity_m_per_s[1:-1], expected[1:-1], atol=1e-3)


def make_bag_dataset(root: Path, messages, csv_text: str | None = None) -> Path:
    """Write a data set by hand: messages is a list of (topic, type, msg)."""
    root.mkdir(parents=True, exist_ok=True)
    with BagWriter(root / 'bag', split_s=1e9) as writer:
        for k, (topic, msgtype, msg) in enumerate(messages):
            writer.add_topic(topic, msgtype)
            writer.write(topic, 10**18 + k, msg)
    if csv_text is None:
        csv_text = f'stamp_s,target_m,deviation_um\n{T0!r},0.0,1.0\n'
    (root / 'deviation.csv').write_text(csv_text)
    return root


def joints(n: int = 5, start: float = T0):
    """Return n valid JointState messages at 10 Hz."""
    return [('/axis/joint_states', JS, joint_state(start + 0.1 * k, ['x'], [0.01 * k], [0.1]))
            for k in range(n)]


def test_extra_topic_unknown_sensor_and_dropout(tmp_path: Path) -> None:
    """Extra topics are skipped and listed; unknown sensors load; gaps are fine."""
    temps = [('/axis/temperature/nut', TEMP, temperature(T0 + k, 'nut', 20.0 + k))
             for k in (0, 1, 2, 30, 31)]  # a 28-s dropout
    extra = [('/diagnostics_like', 'std_msgs/msg/String',
              TS.types['std_msgs/msg/String'](data='hello'))]
    unknown = [('/axis/temperature/spindle', TEMP, temperature(T0, 'spindle', 30.0))]
    ds = load_dataset(make_bag_dataset(tmp_path / 'ds', joints() + temps + extra + unknown))
    assert ds.skipped_topics == ('/diagnostics_like',)
    assert ds.unknown_sensors == ('spindle',)
    np.testing.assert_allclose(ds.temperatures['nut'].stamp_s - T0, [0, 1, 2, 30, 31])
    assert any('spindle' in note for note in ds.notes)


def test_nonfinite_dropped_and_unsorted_sorted(tmp_path: Path) -> None:
    """NaN/inf samples are dropped and counted; stamps out of order are sorted."""
    msgs = joints(5)
    msgs.insert(2, ('/axis/joint_states', JS, joint_state(T0 + 0.05, ['x'], [math.nan], [0.1])))
    msgs.append(('/axis/joint_states', JS, joint_state(T0 - 1.0, ['x'], [0.5], [0.0])))
    msgs.append(('/axis/joint_states', JS, joint_state(T0 + 9.0, ['y'], [0.5], [0.0])))
    msgs.append(('/axis/temperature/nut', TEMP, temperature(T0, 'nut', math.inf)))
    msgs.append(('/axis/temperature/nut', TEMP, temperature(T0 + 1, 'nut', 20.0)))
    ds = load_dataset(make_bag_dataset(tmp_path / 'ds', msgs))
    assert ds.dropped_nonfinite == {'/axis/joint_states': 1, '/axis/temperature/nut': 1}
    assert ds.out_of_order == {'/axis/joint_states': 1}
    assert np.all(np.diff(ds.joint_stamp_s) > 0)
    assert ds.joint_stamp_s.size == 6
    assert ds.position_m[0] == 0.5
    assert ds.temperatures['nut'].temperature_c.tolist() == [20.0]


def test_joint_name_configurable(tmp_path: Path) -> None:
    """The joint picked is configurable, and found among several joints."""
    msgs = [('/axis/joint_states', JS,
             joint_state(T0 + k, ['y', 'x_axis'], [9.0, 0.1 * k], [8.0, 0.1]))
            for k in range(3)]
    root = make_bag_dataset(tmp_path / 'ds', msgs)
    ds = load_dataset(root, joint='x_axis')
    np.testing.assert_allclose(ds.position_m, [0.0, 0.1, 0.2])
    with pytest.raises(DatasetError,
                       match=r"/axis/joint_states: no message has a joint named 'x'"):
        load_dataset(root)


def test_refusals_of_the_bag(tmp_path: Path) -> None:
    """Bag-level contract breaches name the topic and what is wrong."""
    with pytest.raises(DatasetError, match='not a directory'):
        load_dataset(tmp_path / 'missing')
    (tmp_path / 'nobag').mkdir()
    with pytest.raises(DatasetError, match='no bag/ directory'):
        load_dataset(tmp_path / 'nobag')
    (tmp_path / 'nometa' / 'bag').mkdir(parents=True)
    (tmp_path / 'nometa' / 'deviation.csv').write_text('stamp_s,target_m,deviation_um\n1,0,0\n')
    with pytest.raises(BagError, match='no metadata.yaml.*ballscrew-thermal recover'):
        load_dataset(tmp_path / 'nometa')
    temps = [('/axis/temperature/nut', TEMP, temperature(T0, 'nut', 20.0))]
    with pytest.raises(DatasetError, match='no /axis/joint_states topic'):
        load_dataset(make_bag_dataset(tmp_path / 'nojs', temps))
    bad_frame = [('/axis/temperature/nut', TEMP, temperature(T0, 'motor', 20.0))]
    with pytest.raises(DatasetError, match=r"/axis/temperature/nut: header.frame_id is 'motor'"):
        load_dataset(make_bag_dataset(tmp_path / 'frame', joints() + bad_frame))
    wrong_type = [('/axis/temperature/nut', 'std_msgs/msg/Float64',
                   TS.types['std_msgs/msg/Float64'](data=1.0))]
    with pytest.raises(DatasetError, match='/axis/temperature/nut has type std_msgs/msg/Float64'):
        load_dataset(make_bag_dataset(tmp_path / 'type', joints() + wrong_type))
    nan_only = [('/axis/joint_states', JS, joint_state(T0, ['x'], [math.nan]))]
    with pytest.raises(DatasetError, match='/axis/joint_states: every sample is NaN'):
        load_dataset(make_bag_dataset(tmp_path / 'nan', nan_only))


def test_truncated_bag_refused(tmp_path: Path) -> None:
    """A truncated storage file is refused, naming the file."""
    root = write_dataset(tmp_path / 'ds', **sample_arrays())
    (victim,) = (root / 'bag').glob('*.mcap')
    victim.write_bytes(victim.read_bytes()[:-100])
    with pytest.raises(BagError, match=victim.name):
        load_dataset(root)


CSV_CASES = [
    ('target_m,deviation_um\n0,1\n', r"deviation.csv: missing column 'stamp_s'"),
    ('stamp_s,target_m,deviation_um\n1,0,1\n1,0.1,abc\n',
     r"deviation.csv: line 3: column 'deviation_um' is not a number: 'abc'"),
    ('# c\nstamp_s,target_m,deviation_um\n1,0,1\n1,0.1\n',
     r"deviation.csv: line 4: column 'deviation_um' is missing"),
    ('stamp_s,target_m,deviation_um\n1,0,1\n1,0.1,2\n1,0.0,3\n',
     r'deviation.csv: duplicated sweep rows: lines 2 and 4'),
    ('stamp_s,target_m,deviation_um\n# nothing\n', r'deviation.csv: no data rows'),
    ('# only a comment\n', r'deviation.csv: no header line'),
]


@pytest.mark.parametrize(('text', 'pattern'), CSV_CASES)
def test_refusals_of_deviation_csv(tmp_path: Path, text: str, pattern: str) -> None:
    """Broken deviation.csv files are refused naming the column and line."""
    root = make_bag_dataset(tmp_path / 'ds', joints(), csv_text=text)
    with pytest.raises(DatasetError, match=pattern):
        load_dataset(root)


def test_missing_deviation_csv_and_bad_yaml(tmp_path: Path) -> None:
    """No deviation.csv and an invalid dataset.yaml are refused."""
    root = make_bag_dataset(tmp_path / 'ds', joints())
    (root / 'dataset.yaml').write_text('description: [unclosed\n')
    with pytest.raises(DatasetError, match='dataset.yaml: not valid YAML'):
        load_dataset(root)
    (root / 'dataset.yaml').write_text('- a list\n')
    with pytest.raises(DatasetError, match='dataset.yaml: expected a mapping'):
        load_dataset(root)
    (root / 'dataset.yaml').unlink()
    (root / 'deviation.csv').unlink()
    data = load_dataset(root)  # temperatures only
    assert not data.deviation_measured and data.sweeps == ()
    assert f'{root}: no deviation.csv: temperatures only, the deviation was not measured' \
        in data.notes
    assert load_dataset(root / 'bag').joint_stamp_s.size == data.joint_stamp_s.size
    (root / 'bag' / 'metadata.yaml').rename(root / 'metadata.yaml')
    with pytest.raises(DatasetError, match='no bag/ directory .*itself .no metadata.yaml'):
        load_dataset(root / 'bag')


def test_nonfinite_deviation_rows_dropped_and_counted(tmp_path: Path) -> None:
    """A row with NaN/inf in any of the three columns is dropped and counted."""
    a, b = T0, T0 + 0.2
    text = ('stamp_s,target_m,deviation_um\n'
            f'{a},0.0,1.0\n'
            f'{a},0.4,nan\n'
            f'{a},inf,2.0\n'
            'nan,0.8,3.0\n'
            f'{a},0.8,-inf\n'
            f'{b},0.0,1.5\n')
    ds = load_dataset(make_bag_dataset(tmp_path / 'ds', joints(), csv_text=text))
    assert ds.dropped_nonfinite == {'deviation.csv': 4}
    assert 'deviation.csv: dropped 4 row(s) with NaN/inf values' in ds.notes
    assert [s.stamp_s for s in ds.sweeps] == [a, b]
    np.testing.assert_array_equal(ds.sweeps[0].target_m, [0.0])
    np.testing.assert_array_equal(ds.sweeps[0].deviation_um, [1.0])
    np.testing.assert_array_equal(ds.sweeps[1].deviation_um, [1.5])


def test_csv_any_column_order_comments_extra_columns(tmp_path: Path) -> None:
    """Columns in any order, comments, extra columns, sweeps of different targets."""
    a, b = T0 + 0.1, T0 + 0.2
    text = ('# interferometer export\n'
            'note , deviation_um,stamp_s,target_m\n'
            f'a,1.5,{a},0.2\n'
            '# mid comment\n'
            f'b,1.0,{a},0.0\n'
            f'c,2.0,{b},0.1\n')
    ds = load_dataset(make_bag_dataset(tmp_path / 'ds', joints(), csv_text=text))
    assert [s.stamp_s for s in ds.sweeps] == [a, b]
    np.testing.assert_array_equal(ds.sweeps[0].target_m, [0.0, 0.2])
    np.testing.assert_array_equal(ds.sweeps[0].deviation_um, [1.0, 1.5])
    np.testing.assert_array_equal(ds.sweeps[1].target_m, [0.1])
    assert ds.description == '' and ds.machine_file is None


def test_csv_with_utf8_bom(tmp_path: Path) -> None:
    """A byte-order mark before the header (Excel writes one) is not part of 'stamp_s'."""
    root = make_bag_dataset(tmp_path / 'ds', joints())
    csv_path = root / 'deviation.csv'
    csv_path.write_bytes(b'\xef\xbb\xbf' + csv_path.read_bytes())
    assert load_dataset(root).sweeps[0].stamp_s == T0


def test_unreadable_files_named(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """No read permission on deviation.csv or dataset.yaml: a DatasetError naming the file."""
    root = write_dataset(tmp_path / 'ds', **sample_arrays())
    read_text = Path.read_text
    denied = set()

    def guarded(self: Path, *args, **kwargs) -> str:
        if self.name in denied:  # root may read anything: no chmod
            raise PermissionError(13, 'Permission denied', str(self))
        return read_text(self, *args, **kwargs)

    monkeypatch.setattr(Path, 'read_text', guarded)
    for name in ('deviation.csv', 'dataset.yaml'):
        denied.add(name)
        with pytest.raises(DatasetError, match=f'{name}: cannot read: .*Permission denied'):
            load_dataset(root)


def test_sweep_outside_the_bag_noted_or_refused(tmp_path: Path) -> None:
    """
    A sweep outside the recording loads with a note; one on another clock is refused.

    The contract puts stamp_s on the bag's clock, not inside the recording: a
    cool-down sweep after the last message is valid (the axis is taken at
    rest). Farther out than the recording is long, and an hour, it is not the
    bag's clock (a 1e9 s typo once asked calibrate for 268 GiB).
    """
    cooling = [('/axis/temperature/nut', TEMP, temperature(T0 + k, 'nut', 20.0))
               for k in (0.0, 300.0, 600.0)]  # joint states end at T0 + 0.4
    head = 'stamp_s,target_m,deviation_um\n'
    span = rf'the header.stamp values of \S+/bag \[{T0!r}, {T0 + 600.0!r}\]'
    ok = f'{head}{T0},0.0,0.0\n{T0 + 600},0.0,1.0\n{T0 + 600 + 2000},0.0,0.9\n'
    ds = load_dataset(make_bag_dataset(tmp_path / 'ok', joints() + cooling, csv_text=ok))
    assert [s.stamp_s - T0 for s in ds.sweeps] == [0.0, 600.0, 2600.0]
    notes = [n for n in ds.notes if 'sweep' in n]  # the sweep at T0 + 600 is inside
    assert len(notes) == 1
    assert re.search(rf'line 4: sweep .* is 2000 s after {span}: the axis is taken at rest',
                     notes[0])
    late = f'{head}{T0},0.0,0.0\n{T0 + 1e9},0.0,1.0\n{T0 + 1e9},0.4,1.0\n'
    with pytest.raises(DatasetError, match=rf'deviation.csv: line 3: sweep at stamp_s '
                       rf'{T0 + 1e9!r} is 9\.99999e\+08 s after {span}, farther than'):
        load_dataset(make_bag_dataset(tmp_path / 'late', joints() + cooling, csv_text=late))
    early = f'{head}{T0 - 3601},0.0,0.0\n{T0},0.0,1.0\n'
    with pytest.raises(DatasetError, match=f'line 2: .* is 3601 s before {span}'):
        load_dataset(make_bag_dataset(tmp_path / 'early', joints() + cooling, csv_text=early))


def test_undecodable_message_named_and_recovered(tmp_path: Path) -> None:
    """A message that does not decode names file, topic and index; recover sets it aside."""
    garbage = b'\x00\x01\x00\x00' + bytes(8) + b'\xff\xff\xff\x7f'  # frame_id of 2 GB
    msgs = joints(5)
    msgs.insert(2, ('/axis/joint_states', JS, garbage))
    root = make_bag_dataset(tmp_path / 'ds', msgs)
    with pytest.raises(BagError, match=r'bag_0.mcap: topic /axis/joint_states: message 2 of '
                       r'the topic in this file cannot be decoded .*ballscrew-thermal recover'):
        load_dataset(root)
    recover_bag(root / 'bag')
    assert load_dataset(root).joint_stamp_s.size == 5


names = st.lists(st.text(alphabet='abcxyz_', min_size=0, max_size=6), max_size=4)
floats = st.floats(allow_nan=True, allow_infinity=True)


@settings(max_examples=200, deadline=None)
@given(names=names, frame=st.text(max_size=8), pick=st.sampled_from(['x', 'a', 'zz']),
       data=st.data())
def test_fast_decoders_match_rosbags(names, frame, pick, data) -> None:
    """The struct decoders agree with rosbags' deserialiser on the same bytes."""
    n = len(names)
    position = data.draw(st.lists(floats, min_size=n, max_size=n + 1))
    velocity = data.draw(st.sampled_from([[], position[:n]]))
    msg = joint_state(T0, names, position, velocity)
    msg.header.frame_id = frame
    raw = bytes(TS.serialize_cdr(msg, JS))
    # the same layout with other values (read where the last one had them), and a truncation
    other = joint_state(T0 + 1.5, names, [v + 1.0 for v in position], velocity[::-1])
    other.header.frame_id = frame
    for again in (raw, raw, bytes(TS.serialize_cdr(other, JS)), raw, memoryview(raw)):
        _decoders_agree(again, pick)
    for cut in (1, 4, 8, 12):  # truncated: the same outcome with and without the layout
        outcomes = []
        for known in (False, True):
            dataset._LAYOUTS.clear()
            if known:
                _outcome(raw, pick)
            outcomes.append(_outcome(raw[:-cut], pick))
        assert outcomes[0] == outcomes[1]
    value = data.draw(floats)
    raw_t = bytes(TS.serialize_cdr(temperature(T0, frame, value, 0.5), TEMP))
    fast_t, slow_t = decode_temperature(raw_t), _slow_temperature(raw_t)
    assert fast_t[:3] == slow_t[:3]
    assert np.array_equal(fast_t[3:], slow_t[3:], equal_nan=True)


def _outcome(raw, pick):  # noqa: ANN001, ANN202
    try:
        return repr(decode_joint_state(raw, pick))
    except Exception as err:  # noqa: B902
        return type(err).__name__


def _decoders_agree(raw, pick):  # noqa: ANN001, ANN202
    try:
        fast = decode_joint_state(raw, pick)
    except ValueError as err:
        fast = ('error', str(err))
    try:
        slow = _slow_joint_state(bytes(raw), pick)
    except ValueError as err:
        slow = ('error', str(err))
    if fast and fast[0] == 'error' or slow and slow[0] == 'error':
        assert fast[0] == slow[0] == 'error'
    else:
        assert np.array_equal(np.array(fast, dtype=float), np.array(slow, dtype=float),
                              equal_nan=True)


def test_speed_of_a_35_hour_data_set(tmp_path: Path) -> None:
    """Write and load 3.5 h (JointState 10 Hz, 8 sensors 1 Hz); print the times."""
    duration = 3.5 * 3600
    js = T0 + np.arange(0.0, duration, 0.1)
    tt = T0 + np.arange(0.0, duration, 1.0)
    temps = {s: (tt, 20.0 + 1e-4 * np.arange(tt.size)) for s in KNOWN_SENSORS}
    sweep_t = np.repeat(T0 + np.arange(0.0, duration, 1800.0), 17)
    sweep_x = np.tile(np.linspace(0.0, 0.8, 17), sweep_t.size // 17)
    start = time.perf_counter()
    write_dataset(tmp_path / 'ds', joint_stamp_s=js, position_m=0.4 + 0.3 * np.sin(js - T0),
                  velocity_m_per_s=0.3 * np.cos(js - T0), temperatures=temps,
                  sweeps=(sweep_t, sweep_x, 10.0 * sweep_x))
    written = time.perf_counter()
    ds = load_dataset(tmp_path / 'ds')
    loaded = time.perf_counter()
    assert ds.joint_stamp_s.size == js.size
    assert all(series.stamp_s.size == tt.size for series in ds.temperatures.values())
    assert len(ds.sweeps) == 7

    sample = [bytes(m) for m in (TS.serialize_cdr(
        joint_state(T0, ['x'], [0.1], [0.2]), JS),)] * 2000
    t_a = time.perf_counter()
    for raw in sample:
        TS.deserialize_cdr(raw, JS)
    t_b = time.perf_counter()
    for raw in sample:
        decode_joint_state(raw)
    t_c = time.perf_counter()
    print(f'\n3.5-h data set ({js.size} JointState, {8 * tt.size} Temperature messages): '
          f'write {written - start:.2f} s, load {loaded - written:.2f} s; per JointState '
          f'message: rosbags deserialise {(t_b - t_a) / 2000 * 1e6:.1f} us, '
          f'struct decode {(t_c - t_b) / 2000 * 1e6:.1f} us')
