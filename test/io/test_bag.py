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

"""Tests of ballscrew_thermal.io.bag: writer, reader, crash safety, recovery."""

from __future__ import annotations

import os
from pathlib import Path
import random
import signal
import subprocess
import sys
import threading
import time

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.interfaces import (
    Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime)
from rosbags.rosbag2 import Reader
import yaml

from ballscrew_thermal.core.errors import BagError
from ballscrew_thermal.io.bag import (
    BagReader, BagWriter, DEFAULT_PLAY_QOS, jazzy_typestore, parse_offered_qos, playback_qos,
    read_bag, recover_bag, STORAGE_SUFFIX)
from benchmarks.faults import KILL_WINDOW_S
from benchmarks.recover import cut_and_recover

TS = jazzy_typestore()
TEMPERATURE = 'sensor_msgs/msg/Temperature'
JOINT_STATE = 'sensor_msgs/msg/JointState'
REPO = Path(__file__).resolve().parents[2]
INFINITE = QosTime(9223372036, 854775807)
#: A latched publisher as rclpy's graph reports it (DDS gives no history or depth).
LATCHED = Qos(QosHistory.UNKNOWN, 0, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL,
              INFINITE, QosTime(5, 0), QosLiveliness.AUTOMATIC, INFINITE, False)
VOLATILE = LATCHED._replace(durability=QosDurability.VOLATILE, lifespan=INFINITE)
#: LATCHED as Jazzy's rosbag2 writes it into metadata.yaml (version 9).
LATCHED_YAML = {
    'history': 'unknown', 'depth': 0, 'reliability': 'reliable',
    'durability': 'transient_local', 'deadline': {'sec': 9223372036, 'nsec': 854775807},
    'lifespan': {'sec': 5, 'nsec': 0}, 'liveliness': 'automatic',
    'liveliness_lease_duration': {'sec': 9223372036, 'nsec': 854775807},
    'avoid_ros_namespace_conventions': False}


def temperature_msg(stamp_ns: int, value: float, frame_id: str = 'nut'):
    """Return a Temperature message object."""
    header = TS.types['std_msgs/msg/Header'](
        stamp=TS.types['builtin_interfaces/msg/Time'](
            sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
        frame_id=frame_id)
    return TS.types[TEMPERATURE](header=header, temperature=value, variance=0.0)


def write_small_bag(path: Path, storage: str, count: int = 30, split_s: float = 0.05,
                    consolidate: bool = False, merge_every: int = 60) -> None:
    """Write count Temperature messages, half as objects and half as CDR bytes."""
    with BagWriter(path, storage=storage, split_s=split_s, consolidate=consolidate,
                   merge_every=merge_every) as writer:
        writer.add_topic('/axis/temperature/nut', TEMPERATURE)
        for k in range(count):
            msg = temperature_msg(10**18 + k * 10**9, 20.0 + k)
            if k % 2:
                msg = TS.serialize_cdr(msg, TEMPERATURE)
            writer.write('/axis/temperature/nut', 10**18 + k * 10**9, msg)
            time.sleep(0.005)


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_round_trip_multi_file(tmp_path: Path, storage: str) -> None:
    """Split bags hold every message; metadata.yaml is Jazzy-complete."""
    bag = tmp_path / 'bag'
    write_small_bag(bag, storage)
    files = sorted(bag.glob('*' + STORAGE_SUFFIX[storage]))
    assert len(files) > 1, 'expected several splits'
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9
    assert info['storage_identifier'] == storage
    assert info['relative_file_paths'] == [f.name for f in files]
    assert info['message_count'] == 30
    assert sum(f['message_count'] for f in info['files']) == 30
    assert info['starting_time']['nanoseconds_since_epoch'] == 10**18
    assert info['duration']['nanoseconds'] == 29 * 10**9
    topic = info['topics_with_message_count'][0]['topic_metadata']
    assert topic['type_description_hash'] == TS.hash_rihs01(TEMPERATURE)
    assert topic['offered_qos_profiles'] == []
    assert not (bag / '.writing').exists()

    ours = list(read_bag(bag))
    assert [m.stamp_ns for m in ours] == [10**18 + k * 10**9 for k in range(30)]
    assert [m.data.temperature for m in ours] == [20.0 + k for k in range(30)]
    raw = list(read_bag(bag, raw=True))
    assert bytes(raw[3].data) == bytes(TS.serialize_cdr(ours[3].data, TEMPERATURE))
    with Reader(bag) as reader:  # rosbags' own directory reader
        values = [TS.deserialize_cdr(d, c.msgtype).temperature for c, _, d in reader.messages()]
        assert values == [20.0 + k for k in range(30)]
        assert reader.message_count == 30


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_consolidated_on_clean_close(tmp_path: Path, storage: str) -> None:
    """By default a clean close merges the splits into one <name> storage file."""
    bag = tmp_path / 'rec'
    write_small_bag(bag, storage, consolidate=True)
    merged = 'rec' + STORAGE_SUFFIX[storage]
    assert sorted(p.name for p in bag.iterdir()) == ['metadata.yaml', merged]
    assert [m.data.temperature for m in read_bag(bag)] == [20.0 + k for k in range(30)]
    with Reader(bag) as reader:
        assert reader.message_count == 30
    if storage == 'mcap':  # one standalone file for PlotJuggler-like tools
        with (bag / 'rec.mcap').open('rb') as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            assert len(list(reader.iter_decoded_messages())) == 30


def test_files_merged_while_recording(tmp_path: Path) -> None:
    """Runs of merge_every files are merged into one file of the next level."""
    bag = tmp_path / 'rec'
    write_small_bag(bag, 'mcap', count=60, split_s=0.02, merge_every=3)
    names = yaml.safe_load((bag / 'metadata.yaml').read_text())[
        'rosbag2_bagfile_information']['relative_file_paths']
    assert any('-' in name for name in names)
    assert len(names) < 12
    assert sorted(p.name for p in bag.glob('*.mcap')) == sorted(names)
    assert [m.data.temperature for m in read_bag(bag)] == [20.0 + k for k in range(60)]
    assert not (bag / '.writing').exists()


def test_recover_sets_aside_files_a_merge_holds(tmp_path: Path) -> None:
    """A merged file left next to the files it holds (kill before the unlinks)."""
    bag = tmp_path / 'rec'
    write_small_bag(bag, 'mcap', count=60, split_s=0.02)
    splits = sorted(bag.glob('rec_*.mcap'), key=lambda p: int(p.stem.split('_')[1]))
    assert len(splits) >= 4
    held = splits[1:3]
    with BagWriter(tmp_path / 'm', split_s=1e9) as writer:
        writer.add_topic('/axis/temperature/nut', TEMPERATURE)
        for path in held:
            with Reader(path) as reader:
                for conn, stamp_ns, data in reader.messages():
                    writer.write(conn.topic, stamp_ns, data)
    first, last = (int(p.stem.split('_')[1]) for p in (held[0], held[-1]))
    (tmp_path / 'm' / 'm_0.mcap').rename(bag / f'rec_{first}-{last}.mcap')
    recover_bag(bag)
    assert [m.data.temperature for m in read_bag(bag)] == [20.0 + k for k in range(60)]
    assert all((bag / 'set_aside' / p.name).exists() for p in held)
    assert (bag / splits[0].name).exists()


def test_recover_after_kill_during_merge(tmp_path: Path) -> None:
    """A merged file renamed in before metadata.yaml was rewritten supersedes the splits."""
    bag = tmp_path / 'rec'
    write_small_bag(bag, 'mcap')
    write_small_bag(tmp_path / 'other', 'mcap', consolidate=True)
    splits = sorted(p.name for p in bag.glob('rec_*.mcap'))
    (bag / splits[0]).unlink()  # killed while deleting the splits, too
    (tmp_path / 'other' / 'other.mcap').rename(bag / 'rec.mcap')
    (bag / '.writing' / 'rec').mkdir(parents=True)  # leftover of the merge
    recover_bag(bag)
    assert yaml.safe_load((bag / 'metadata.yaml').read_text())[
        'rosbag2_bagfile_information']['relative_file_paths'] == ['rec.mcap']
    assert [m.data.temperature for m in read_bag(bag)] == [20.0 + k for k in range(30)]
    assert all((bag / 'set_aside' / name).exists() for name in splits[1:])


def test_empty_bag_is_valid(tmp_path: Path) -> None:
    """A bag closed without messages is still a readable bag."""
    with BagWriter(tmp_path / 'bag') as writer:
        writer.add_topic('/a', TEMPERATURE)
    assert list(read_bag(tmp_path / 'bag')) == []
    with Reader(tmp_path / 'bag') as reader:
        assert reader.message_count == 0


def test_writer_refusals(tmp_path: Path) -> None:
    """The writer refuses to overwrite, unknown topics and float stamps."""
    (tmp_path / 'exists').mkdir()
    with pytest.raises(BagError, match='exists already'):
        with BagWriter(tmp_path / 'exists'):
            pass
    with pytest.raises(BagError, match='storage'):
        BagWriter(tmp_path / 'x', storage='rosbag1')
    with BagWriter(tmp_path / 'bag') as writer:
        writer.add_topic('/a', TEMPERATURE)
        with pytest.raises(BagError, match='call add_topic'):
            writer.write('/b', 1, b'')
        with pytest.raises(TypeError, match='integer nanoseconds'):
            writer.write('/a', 1.5, temperature_msg(1, 1.0))
        with pytest.raises(BagError, match='not in the typestore'):
            writer.add_topic('/c', 'foo_msgs/msg/Bar')
        writer.write('/a', np.int64(5), temperature_msg(5, 1.0))
    assert [m.stamp_ns for m in read_bag(tmp_path / 'bag')] == [5]


def test_reader_refusals(tmp_path: Path) -> None:
    """Missing, non-directory and metadata-less bags are refused clearly."""
    with pytest.raises(BagError, match='does not exist'):
        BagReader(tmp_path / 'nope')
    (tmp_path / 'file.mcap').write_bytes(b'x')
    with pytest.raises(BagError, match='not a directory'):
        BagReader(tmp_path / 'file.mcap')
    (tmp_path / 'empty').mkdir()
    with pytest.raises(BagError, match='no metadata.yaml.*ballscrew-thermal recover'):
        BagReader(tmp_path / 'empty')
    (tmp_path / 'empty' / 'metadata.yaml').write_text('{{{not yaml')
    with pytest.raises(BagError, match='not a valid rosbag2 metadata'):
        BagReader(tmp_path / 'empty')


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_truncated_storage_named(tmp_path: Path, storage: str) -> None:
    """A truncated or missing storage file is named in the error."""
    bag = tmp_path / 'bag'
    write_small_bag(bag, storage, count=400, split_s=100.0)
    (victim,) = bag.glob('*' + STORAGE_SUFFIX[storage])
    data = victim.read_bytes()
    victim.write_bytes(data[: len(data) // 2])
    with pytest.raises(BagError, match=victim.name):
        list(read_bag(bag))
    victim.unlink()
    with pytest.raises(BagError, match='missing.*' + victim.name):
        BagReader(bag)


def test_recover_salvages_truncated_mcap_and_unlisted_split(tmp_path: Path) -> None:
    """Recovery salvages a truncated MCAP and lists an unlisted split."""
    bag = tmp_path / 'bag'
    write_small_bag(bag, 'mcap', count=40, split_s=0.05)
    files = sorted(bag.glob('*.mcap'))
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())
    info = meta['rosbag2_bagfile_information']
    # as if killed just after the last split was renamed into place
    info['relative_file_paths'] = info['relative_file_paths'][:-1]
    info['files'] = info['files'][:-1]
    (bag / 'metadata.yaml').write_text(yaml.safe_dump(meta))
    # and a truncated first file (e.g. from another writer)
    first = files[0]
    data = first.read_bytes()
    first.write_bytes(data[: len(data) - 40])   # footer and summary gone
    with pytest.raises(BagError, match=first.name):
        list(read_bag(bag))
    recover_bag(bag)
    values = [m.data.temperature for m in read_bag(bag)]
    assert sorted(values) == [20.0 + k for k in range(40)]
    assert (bag / 'set_aside' / first.name).exists()
    assert first.name in (bag / 'set_aside' / 'REPORT.txt').read_text()
    with Reader(bag) as reader:
        assert reader.message_count == 40


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_recover_partial_split_in_writing_dir(tmp_path: Path, storage: str) -> None:
    """A split its writer left in .writing/ is salvaged or set aside, never deleted."""
    suffix = STORAGE_SUFFIX[storage]
    bag = tmp_path / 'rec'
    write_small_bag(bag, storage, count=10, split_s=1e9)
    write_small_bag(tmp_path / 'late', storage, count=10, split_s=1e9)
    part = bag / '.writing' / 'rec_1'
    part.mkdir(parents=True)
    data = (tmp_path / 'late' / f'late_0{suffix}').read_bytes()
    if storage == 'mcap':
        data = data[: len(data) - 200]  # cut into the summary, as if killed in close()
    (part / f'rec_1{suffix}').write_bytes(data)
    recover_bag(bag)
    assert not (bag / '.writing').exists()
    assert (bag / 'set_aside' / 'rec_1' / f'rec_1{suffix}').exists()
    stamps = [m.stamp_ns for m in read_bag(bag)]
    # the 'late' messages repeat the stamps of the first ten, salvaged from the partial file
    assert sorted(stamps) == sorted(2 * [10**18 + k * 10**9 for k in range(10)])
    assert 'salvaged' in (bag / 'set_aside' / 'REPORT.txt').read_text()


def test_a_cut_mcap_file_keeps_its_complete_chunks(tmp_path: Path) -> None:
    """A file cut as a killed writer leaves it: recover keeps the chunks before the cut."""
    figures = cut_and_recover(tmp_path, 30000, 0.75)
    assert 0 < figures['salvaged'] < 30000
    # read with mcap's StreamReader, chunk by chunk: the messages before the cut, in order
    assert [m.stamp_ns for m in read_bag(tmp_path / 'bag')] == [
        10**18 + k * 10**7 for k in range(figures['salvaged'])]


DAMAGE = {  # seed of the 5000 random bytes: how rosbags fails on them
    3: 'reading failed after 0 message.*OverflowError',  # a record length garbled
    0: 'it lists more messages than can be read .*: \\d+ of 2000',  # silently skipped
}


@pytest.mark.parametrize(('seed', 'failure'), DAMAGE.items())
def test_damaged_mcap_named_and_recovered(tmp_path: Path, seed: int, failure: str) -> None:
    """Random bytes in the middle of an MCAP: a BagError naming it; recover keeps what decodes."""
    bag = tmp_path / 'bag'
    with BagWriter(bag, split_s=1e9) as writer:
        writer.add_topic('/axis/temperature/nut', TEMPERATURE)
        for k in range(2000):
            writer.write('/axis/temperature/nut', 10**18 + k * 10**9,
                         temperature_msg(10**18 + k * 10**9, float(k)))
    (victim,) = bag.glob('*.mcap')
    data = bytearray(victim.read_bytes())
    data[len(data) // 2:len(data) // 2 + 5000] = random.Random(seed).randbytes(5000)
    victim.write_bytes(data)
    with pytest.raises(BagError, match=f'{victim}: .*{failure}.*ballscrew-thermal recover'):
        list(read_bag(bag))
    recover_bag(bag)
    assert 'damaged' in (bag / 'set_aside' / 'REPORT.txt').read_text()
    values = [m.data.temperature for m in read_bag(bag)]
    assert 1000 < len(values) < 2000
    # the message the garbage starts in may keep its header and decode to a wrong value
    assert sum(v != k for k, v in enumerate(values)) <= 1


def test_unreadable_metadata_and_storage_named(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """No read permission on metadata.yaml or a storage file: a BagError naming it."""
    bag = tmp_path / 'bag'
    write_small_bag(bag, 'mcap', count=3, split_s=1e9)

    def denied(*args: object, **kwargs: object) -> None:
        raise PermissionError(13, 'Permission denied')

    monkeypatch.setattr('ballscrew_thermal.io.bag.reader.Reader', denied)
    with pytest.raises(BagError, match='bag_0.mcap: cannot read: Permission denied'):
        list(read_bag(bag))
    monkeypatch.setattr(Path, 'read_text', denied)  # root may read anything: no chmod
    with pytest.raises(BagError, match='metadata.yaml: cannot read: Permission denied'):
        BagReader(bag)


def test_recover_refusals(tmp_path: Path) -> None:
    """Recovery refuses a missing or empty directory."""
    with pytest.raises(BagError, match='not a directory'):
        recover_bag(tmp_path / 'nope')
    (tmp_path / 'empty').mkdir()
    with pytest.raises(BagError, match='no .mcap or .db3'):
        recover_bag(tmp_path / 'empty')


def listed(bag: Path) -> int:
    """Return the message count metadata.yaml lists now (0 before the first split)."""
    try:
        text = (bag / 'metadata.yaml').read_text()
    except FileNotFoundError:
        return 0
    return yaml.safe_load(text)['rosbag2_bagfile_information']['message_count']


def _start_writer(
    bag: Path, storage: str, merge_every: int
) -> tuple[subprocess.Popen, list[int], threading.Thread]:
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(
        [str(REPO)] + ([env['PYTHONPATH']] if env.get('PYTHONPATH') else []))
    proc = subprocess.Popen(
        [sys.executable, str(Path(__file__).with_name('_kill_writer.py')), str(bag), storage,
         str(merge_every)],
        stdout=subprocess.PIPE, text=True, env=env)
    stamps: list[int] = []
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == 'ready'

    def collect() -> None:
        for line in proc.stdout:
            stamps.append(int(line))

    collector = threading.Thread(target=collect, daemon=True)
    collector.start()
    return proc, stamps, collector


@pytest.mark.timing  # what a SIGKILL loses within a window
@pytest.mark.parametrize(('storage', 'merge_every'),
                         [('mcap', 60), ('sqlite3', 60), ('mcap', 2)])
def test_sigkill_loses_at_most_last_second(
    tmp_path: Path, storage: str, merge_every: int
) -> None:
    """
    A SIGKILLed writer loses only its newest messages, none the bag listed.

    Nothing older than 1 s is lost while the split thread gets a core; the
    check allows KILL_WINDOW_S (a loaded machine) and prints what was lost.
    """
    bag = tmp_path / 'killed'
    proc, stamps, collector = _start_writer(bag, storage, merge_every)
    end = time.monotonic() + 30.0
    while listed(bag) < 200 and time.monotonic() < end:
        time.sleep(0.05)
    kill_ns = time.time_ns()
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    collector.join(10.0)  # the pipe drained to its end
    written = sorted(stamps)
    assert len(written) > 200

    # Even before recovery, the bag is readable up to its last listed split.
    before = {m.stamp_ns for m in read_bag(bag)}
    recover_bag(bag)
    after = [m.stamp_ns for m in read_bag(bag)]
    assert len(after) == len(set(after))
    got = set(after)
    assert before <= got
    assert len(before) >= 200 and all(s in got for s in written if s < max(got))  # no holes
    old = [s for s in written if s < kill_ns - KILL_WINDOW_S * 1e9]
    missing = [s for s in old if s not in got]
    assert not missing, f'{len(missing)} messages older than {KILL_WINDOW_S} s were lost'
    print(f'\n{storage}, merge_every={merge_every}: {len(written)} written, '
          f'{len(got)} readable after recovery, newest readable '
          f'{(kill_ns - max(got)) / 1e9:.2f} s before the kill')

    # rosbags' Reader and an MCAP tool (stand-in for Foxglove) read it too.
    with Reader(bag) as reader:
        assert reader.message_count == len(got)
    if storage == 'mcap':
        decoded = 0
        for path in sorted(bag.glob('*.mcap')):
            with path.open('rb') as stream:
                reader = make_reader(stream, decoder_factories=[DecoderFactory()])
                for _, _, _, ros_msg in reader.iter_decoded_messages():
                    assert ros_msg.header.stamp.sec > 0
                    decoded += 1
        assert decoded == len(got)


def topic_metadata(bag: Path) -> dict[str, dict]:
    """Return metadata.yaml's topic_metadata by topic name."""
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    return {t['topic_metadata']['name']: t['topic_metadata']
            for t in info['topics_with_message_count']}


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_offered_qos_recorded_as_jazzy_does(tmp_path: Path, storage: str) -> None:
    """Offered QoS goes to metadata.yaml as a v9 list and to the storage file as YAML text."""
    bag = tmp_path / 'bag'
    with BagWriter(bag, storage=storage) as writer:
        writer.add_topic('/latched', TEMPERATURE, offered_qos=[LATCHED])
        writer.add_topic('/plain', TEMPERATURE)
        writer.write('/latched', 10**18, temperature_msg(10**18, 1.0))
    meta = topic_metadata(bag)
    assert meta['/latched']['offered_qos_profiles'] == [LATCHED_YAML]
    assert meta['/plain']['offered_qos_profiles'] == []
    reader = BagReader(bag)
    assert reader.offered_qos('/latched') == (LATCHED,)
    assert reader.offered_qos('/plain') == ()
    with pytest.raises(BagError, match='no topic /nope'):
        reader.offered_qos('/nope')
    with Reader(bag) as rosbags_reader:  # what ros2 bag and rosbags read
        conns = {c.topic: c for c in rosbags_reader.connections}
        assert conns['/latched'].ext.offered_qos_profiles == [LATCHED]
    (storage_file,) = bag.glob('*' + STORAGE_SUFFIX[storage])
    if storage == 'mcap':
        with storage_file.open('rb') as stream:
            channels = make_reader(stream).get_summary().channels.values()
        text = {c.topic: c.metadata['offered_qos_profiles'] for c in channels}['/latched']
        assert isinstance(text, str) and yaml.safe_load(text) == [LATCHED_YAML]


def test_offered_qos_updated_while_recording_and_kept_by_recover(tmp_path: Path) -> None:
    """A publisher's QoS added after the last split reaches metadata.yaml; recover joins files."""
    bag = tmp_path / 'bag'

    def wait_for_splits(count: int) -> None:
        end = time.monotonic() + 10.0
        while len(list(bag.glob('*.mcap'))) < count and time.monotonic() < end:
            time.sleep(0.01)

    with BagWriter(bag, split_s=0.05, consolidate=False) as writer:
        writer.add_topic('/t', TEMPERATURE, offered_qos=[LATCHED])
        writer.write('/t', 10**18, temperature_msg(10**18, 1.0))
        wait_for_splits(1)  # the first split is written with [LATCHED]
        writer.set_offered_qos('/t', [LATCHED, VOLATILE])
        writer.write('/t', 2 * 10**18, temperature_msg(2 * 10**18, 2.0))
        wait_for_splits(2)
        writer.set_offered_qos('/t', [LATCHED, VOLATILE, VOLATILE._replace(depth=7)])
        assert writer.offered_qos('/t') == (LATCHED, VOLATILE, VOLATILE._replace(depth=7))
        with pytest.raises(BagError, match='call add_topic'):
            writer.set_offered_qos('/u', [])
        with pytest.raises(BagError, match='call add_topic'):
            writer.offered_qos('/u')
    assert len(list(bag.glob('*.mcap'))) == 2
    assert BagReader(bag).offered_qos('/t') == (LATCHED, VOLATILE, VOLATILE._replace(depth=7))
    (bag / 'metadata.yaml').unlink()
    recover_bag(bag)  # every split was rewritten with the last list: recover finds it
    assert BagReader(bag).offered_qos('/t') == (LATCHED, VOLATILE, VOLATILE._replace(depth=7))
    assert [m.data.temperature for m in read_bag(bag)] == [1.0, 2.0]


def read_by_every_reader(bag: Path, topic: str) -> dict[str, list[float]]:
    """Return the temperatures of ``topic`` as rosbags' Reader, AnyReader and mcap read them."""
    out: dict[str, list[float]] = {}
    with Reader(bag) as reader:
        out['Reader'] = [TS.deserialize_cdr(d, c.msgtype).temperature
                         for c, _, d in reader.messages() if c.topic == topic]
    with AnyReader([bag], default_typestore=TS) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        out['AnyReader'] = [reader.deserialize(d, c.msgtype).temperature
                            for c, _, d in reader.messages(connections=conns)]
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    out['mcap'] = []
    for name in info['relative_file_paths']:  # each file standalone, as Foxglove opens it
        with (bag / name).open('rb') as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            out['mcap'] += [m.temperature for _, c, _, m in
                            reader.iter_decoded_messages(topics=[topic])]
    return {k: sorted(v) for k, v in out.items()}


@pytest.mark.parametrize('ending', ['open', 'closed', 'killed'])
def test_a_qos_change_mid_recording_leaves_every_message_to_every_reader(
        tmp_path: Path, ending: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """
    A publisher with another QoS halfway: rosbags Reader, AnyReader and mcap read all 20.

    rosbags takes a file's messages of a topic only under the QoS list
    metadata.yaml gives it, so the files written before the change are
    rewritten with the new list: while recording (open), after a clean close
    without consolidation, and after a kill before the rewrite plus recover.
    """
    bag = tmp_path / 'bag'
    if ending == 'killed':  # as if the writer died between the change and the rewrite
        monkeypatch.setattr(BagWriter, '_requalify', lambda self, topics: None)
    writer = BagWriter(bag, split_s=0.05, consolidate=False)
    writer.start()

    def wait_for_files(count: int) -> None:
        end = time.monotonic() + 20.0
        while len(writer._files) < count and time.monotonic() < end:
            time.sleep(0.01)
        assert len(writer._files) >= count

    writer.add_topic('/t', TEMPERATURE, offered_qos=[VOLATILE])
    for k in range(10):
        writer.write('/t', 10**18 + k, temperature_msg(10**18 + k, float(k)))
    wait_for_files(1)
    writer.set_offered_qos('/t', [VOLATILE, VOLATILE._replace(
        reliability=QosReliability.BEST_EFFORT)])
    for k in range(10, 20):
        writer.write('/t', 10**18 + k, temperature_msg(10**18 + k, float(k)))
    wait_for_files(2)
    if ending == 'open':  # the split thread rewrites the first file after the second
        end = time.monotonic() + 20.0
        while time.monotonic() < end and any(
                f.qos.get('/t') != writer.offered_qos('/t') for f in writer._files):
            time.sleep(0.01)
    if ending == 'closed':
        writer.close()
    elif ending == 'killed':
        with writer._cond:  # stop the split thread as a kill would, leaving the files
            writer._state = 'killed'
            writer._cond.notify_all()
        writer._thread.join()
        assert BagReader(bag).offered_qos('/t')[1].reliability == QosReliability.BEST_EFFORT
        before = read_by_every_reader(bag, '/t')
        assert len(before['Reader']) == 10 and len(before['mcap']) == 20  # the defect
        recover_bag(bag)
    got = read_by_every_reader(bag, '/t')
    every = [float(k) for k in range(20)]
    assert got == {name: every for name in ('Reader', 'AnyReader', 'mcap')}
    assert [m.data.temperature for m in read_bag(bag)] == [float(k) for k in range(20)]
    assert len(list(bag.glob('*.mcap'))) == 2
    if ending == 'open':
        writer.close()


def test_parse_offered_qos_versions_and_errors() -> None:
    """Version 9 lists and version 8 strings parse; malformed QoS is named, not guessed."""
    where = 'bag/metadata.yaml: topic /t'
    assert parse_offered_qos([LATCHED_YAML], where) == (LATCHED,)
    assert parse_offered_qos(yaml.safe_dump([LATCHED_YAML]), where) == (LATCHED,)
    v8 = dict(LATCHED_YAML, history=3, reliability=1, durability=1, liveliness=1)
    assert parse_offered_qos(yaml.safe_dump([v8]), where) == (LATCHED,)  # Humble, Iron
    assert parse_offered_qos('', where) == () and parse_offered_qos(None, where) == ()
    foxy = dict(LATCHED_YAML, deadline={'sec': 2147483647, 'nsec': 4294967295})
    assert parse_offered_qos([foxy], where)[0].deadline == QosTime(2147483647, 4294967295)
    # a policy value rosbags does not know is kept as UNKNOWN (play then says so)
    odd = parse_offered_qos([dict(LATCHED_YAML, reliability='sometimes')], where)[0]
    assert odd.reliability == QosReliability.UNKNOWN
    assert odd.durability == QosDurability.TRANSIENT_LOCAL
    bad = {
        'missing': ({k: v for k, v in LATCHED_YAML.items() if k != 'deadline'}, 'deadline'),
        'not a duration': (dict(LATCHED_YAML, lifespan=5), 'TypeError'),
        'yaml': ('[{', 'topic /t: offered_qos_profiles is not valid YAML'),
        'not a list': ({'history': 'keep_last'}, 'must be a list'),
        'not mappings': ([LATCHED_YAML, 'reliable'], 'must be a list of QoS profile mappings'),
    }
    for case, (value, match) in bad.items():
        with pytest.raises(BagError, match=match):
            parse_offered_qos(value if case in ('yaml', 'not a list', 'not mappings')
                              else [value], where)
            pytest.fail(case)


def test_playback_qos_follows_rosbag2(caplog: pytest.LogCaptureFixture) -> None:
    """Same offers are re-offered keep_last 1000; none or mixed ones give reliable volatile."""
    latched = playback_qos('/t', [LATCHED, LATCHED._replace(lifespan=INFINITE)])
    assert latched == LATCHED._replace(history=QosHistory.KEEP_LAST, depth=1000)
    assert playback_qos('/t', [VOLATILE], depth=5).depth == 5
    assert playback_qos('/t', []) == DEFAULT_PLAY_QOS
    assert DEFAULT_PLAY_QOS.reliability == QosReliability.RELIABLE
    assert DEFAULT_PLAY_QOS.durability == QosDurability.VOLATILE
    assert caplog.records == []
    assert playback_qos('/mixed', [LATCHED, VOLATILE]) == DEFAULT_PLAY_QOS
    assert 'not all recorded publishers of /mixed' in caplog.text
    unknown = playback_qos('/u', [LATCHED._replace(reliability=QosReliability.UNKNOWN)])
    assert unknown.reliability == QosReliability.RELIABLE
    assert unknown.durability == QosDurability.TRANSIENT_LOCAL
    assert '/u: recorded reliability is unknown; playing it reliable' in caplog.text
