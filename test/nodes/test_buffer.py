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

"""The twin's rolling bag of its inputs: it rolls, survives a SIGKILL, and keeps data sets."""

from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Any

import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader
import yaml

from ballscrew_thermal.io.bag import BagWriter, cdr
from ballscrew_thermal.io.dataset import load_dataset
from ballscrew_thermal.twin.buffer import ROLLING
from ballscrew_thermal.twin.params import TwinParams
from ballscrew_thermal.twin.twin import Twin

HERE = Path(__file__).resolve().parent


def _stamps(bag: Path) -> list[int]:
    """Receive stamps of every message, read by rosbags' Reader; AnyReader must agree."""
    with Reader(bag) as reader:
        stamps = sorted(t for _, t, _ in reader.messages())
        assert len(stamps) == reader.message_count
    with AnyReader([bag]) as reader:
        assert sorted(t for _, t, _ in reader.messages()) == stamps
    return stamps


def test_a_rolling_bag_drops_whole_old_files(tmp_path: Path) -> None:
    """Files older than keep_s (in stamps) go; what stays reads whole in every reader."""
    bag = tmp_path / 'rolling'
    with BagWriter(bag, split_s=0.05, consolidate=False, merge_every=4, keep_s=10.0) as w:
        w.add_topic('/axis/temperature/nut', 'sensor_msgs/msg/Temperature')
        for k in range(60):  # one message per stamp second, a file every few
            w.write('/axis/temperature/nut', k * 10**9, cdr.temperature(k, 0, 'nut', 20.0))
            if k % 3 == 2:
                time.sleep(0.12)
    stamps = _stamps(bag)
    assert stamps[-1] == 59 * 10**9
    assert 49 * 10**9 >= stamps[0] >= 30 * 10**9  # 10 s kept, plus at most one merged file
    assert stamps == list(range(stamps[0], 60 * 10**9, 10**9))  # nothing missing in between
    listed = yaml.safe_load((bag / 'metadata.yaml').read_text())[
        'rosbag2_bagfile_information']['relative_file_paths']
    assert {p.name for p in bag.glob('*.mcap')} == set(listed)  # dropped files are deleted


def test_the_buffer_survives_a_sigkill(tmp_path: Path) -> None:
    """Killed mid-write, the rolling bag holds every input given up to 0.2 s before the kill."""
    root = tmp_path / 'buffer'
    proc = subprocess.Popen([sys.executable, str(HERE / '_kill_twin.py'), str(root)],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == 'ready'
    given: list[int] = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < 2.0:
        given.append(int(proc.stdout.readline()))
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(10)
    given = sorted(given + [int(line) for line in proc.stdout.read().split()])
    stamps = _stamps(root / ROLLING)  # the twin's receive times are float seconds: 240 ns
    recent = max(given) - int(0.6e9)  # a split is due every 0.2 s, written within 0.2 s more
    old = [s for s in given if s <= recent]
    assert len(stamps) >= len(old)
    assert max(abs(a - b) for a, b in zip(old, stamps)) < 1000
    assert len(stamps) <= len(given)
    dataset = load_dataset(root / ROLLING)
    assert dataset.joint_stamp_s.size > 100 and not dataset.deviation_measured
    # a new twin sets the killed run's bag aside and keeps its own inputs as a data set
    twin = Twin(TwinParams(dx_m=0.01, buffer_dir=str(root), observer='off'))
    assert twin.buffer is not None and twin.buffer.previous is not None
    assert _stamps(twin.buffer.previous) == stamps
    now = time.time_ns()
    for k in range(50):
        sec, nsec = divmod(now + k * 10**8, 10**9)
        twin.on_joint_state_cdr(cdr.joint_state(sec, nsec, '', ['x'], [0.2], [0.0]),
                                (now + k * 10**8) * 1e-9)
        twin.on_temperature_cdr('nut', cdr.temperature(sec, nsec, 'nut', 21.0),
                                (now + k * 10**8 + 1) * 1e-9)
    kept = twin.buffer.keep('flagged_test', 'a test')
    twin.close()
    data = load_dataset(kept)
    assert data.joint_stamp_s.size == 50 and data.temperatures['nut'].stamp_s.size == 50
    assert data.machine_file and Path(data.machine_file).is_file()


def test_no_buffer_by_default() -> None:
    assert Twin(TwinParams(dx_m=0.01)).buffer is None


def test_a_flag_keeps_the_inputs(tmp_path: Path) -> None:
    """The twin keeps its buffer as a data set named after the flag."""
    twin = Twin(TwinParams(dx_m=0.01, buffer_dir=str(tmp_path)))
    assert twin.buffer is not None
    twin.on_temperature_cdr('nut', cdr.temperature(400, 0, 'nut', 21.0), 400.0)
    from ballscrew_thermal.core.monitor import Flag
    flag = Flag('nut', 100.0, 400.0, 9.0, 0.3, 'motor_heat', 4.0, 'W', (('motor_heat', 50.0),))
    for _ in range(3):  # three flags in one second: three data sets
        twin._keep_inputs(flag)
    twin.close()
    kept, *again = twin.buffer.kept
    assert kept.name == 'flagged_19700101T000640_nut'
    assert [p.name for p in again] == [f'{kept.name}_1', f'{kept.name}_2']
    assert 'motor_heat' in (kept / 'dataset.yaml').read_text()
    with pytest.raises(FileExistsError):
        twin.buffer.keep(kept.name, 'again')


def test_an_unwritable_buffer_dir_is_named(tmp_path: Path) -> None:
    from ballscrew_thermal.core.errors import ParameterError

    blocker = tmp_path / 'a_file'
    blocker.write_text('')
    with pytest.raises(ParameterError, match='buffer_dir: .*a_file/inputs: cannot write'):
        Twin(TwinParams(dx_m=0.01, buffer_dir=str(blocker / 'inputs')))


def test_a_clock_that_jumps_back_keeps_the_newest_inputs(tmp_path: Path) -> None:
    """A receive clock 1000 s back (a simulated clock restarted): the newest 10 s stay."""
    bag = tmp_path / 'rolling'
    with BagWriter(bag, split_s=0.05, consolidate=False, merge_every=4, keep_s=10.0) as w:
        w.add_topic('/axis/temperature/nut', 'sensor_msgs/msg/Temperature')
        for epoch in (1000, 0):
            for k in range(30):
                t = epoch + k
                w.write('/axis/temperature/nut', t * 10**9, cdr.temperature(t, 0, 'nut', 20.0))
                if k % 3 == 2:
                    time.sleep(0.12)
    stamps = _stamps(bag)
    new = [s for s in stamps if s < 1000 * 10**9]
    assert new[-1] == 29 * 10**9
    assert new[0] <= 19 * 10**9  # 10 s of the new clock kept, the files before it dropped
    assert new == list(range(new[0], 30 * 10**9, 10**9))  # nothing missing in between


def _file(start_s: int, end_s: int, count: int = 1) -> Any:
    from ballscrew_thermal.io.bag.writer import _FileInfo
    return _FileInfo('f', start_s * 10**9, end_s * 10**9, {'/t': count})


def test_file_ages_count_back_in_the_order_written() -> None:
    """Steps between newest stamps; across a jump back the newer file's own span; empty: 0."""
    from ballscrew_thermal.io.bag.writer import _ages_ns
    s = 10**9
    assert _ages_ns([_file(0, 2), _file(3, 5), _file(0, 0, count=0), _file(6, 8)]) == [
        6 * s, 3 * s, 0, 0]
    assert _ages_ns([_file(1000, 1029), _file(0, 2), _file(3, 5)]) == [5 * s, 3 * s, 0]
    # back and then forward again: the return counts whole, as stamp time
    assert _ages_ns([_file(900, 1000), _file(0, 30), _file(1031, 1060)]) == [
        1060 * s, 1030 * s, 0]


def test_a_file_exactly_keep_s_old_stays(tmp_path: Path) -> None:
    """Dropped when older than keep_s, each file by its own age; the newest never."""
    writer = BagWriter(tmp_path / 'bag', keep_s=10.0)
    writer.path.mkdir()
    writer._files = [_file(0, 1), _file(1, 2), _file(11, 12)]
    for info, name in zip(writer._files, ['a.mcap', 'b.mcap', 'c.mcap']):
        info.name = name
        (writer.path / name).write_bytes(b'')
    writer._drop_old({})
    assert [f.name for f in writer._files] == ['b.mcap', 'c.mcap']  # a: 11 s old, b: 10 s
    assert sorted(p.name for p in writer.path.glob('*.mcap')) == ['b.mcap', 'c.mcap']
    listed = yaml.safe_load((writer.path / 'metadata.yaml').read_text())[
        'rosbag2_bagfile_information']['relative_file_paths']
    assert listed == ['b.mcap', 'c.mcap']
