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
Writing rosbag2 bags that survive a kill: :class:`BagWriter`, in splits.

Every storage file is written and closed by a rosbags ``Writer`` (version 9,
the Jazzy typestore), fsynced and renamed into place, and ``metadata.yaml``
is then replaced atomically; a clean close merges the splits into one file.
Why it is done this way: ``docs/bags.md``.
"""

from __future__ import annotations

from collections import Counter
import contextlib
import dataclasses
from operator import itemgetter
import os
from pathlib import Path
import shutil
import struct
import threading
import time
from typing import Any, TYPE_CHECKING

from rosbags.interfaces import Qos
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer, WriterError
from rosbags.rosbag2.enums import CompressionMode
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.typesys import get_typestore, Stores
import yaml

from ballscrew_thermal.core.errors import BagError

if TYPE_CHECKING:
    from collections.abc import Iterable, Iterator, Sequence
    from types import TracebackType

    from rosbags.typesys.store import Typestore


#: Storage plugins and the suffix of their files.
STORAGE_SUFFIX = {'mcap': '.mcap', 'sqlite3': '.db3'}
_PLUGIN = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
#: Directory inside a bag where the split being written lives.
WRITING_DIR = '.writing'
#: Under WRITING_DIR: files being rewritten with a topic's new QoS list (same messages).
REQUALIFY_DIR = 'requalify'
#: Directory inside a bag where recover_bag() moves what it cannot read.
UNREADABLE_DIR = 'set_aside'
_METADATA = 'metadata.yaml'
#: An MCAP Message record up to its data: opcode, length, channel, sequence, log and
#: publish time; and the chunk size at which rosbags' McapWriter closes a chunk.
_MCAP_MESSAGE = struct.Struct('<BQHIQQ')
_MCAP_CHUNK_BYTES = 2**20
#: Queue depth of the recorder's subscriptions: what each holds while the
#: recorder waits for a core (8 s of JointState at the 1200 Hz of a 120x bringup).
RECORD_DEPTH = 10000
_TYPESTORE: Typestore | None = None


def jazzy_typestore() -> Typestore:
    """
    Return the shared rosbags typestore of ROS 2 Jazzy.

    Returns
    -------
    Typestore
        ``get_typestore(Stores.ROS2_JAZZY)``, built once per process.

    """
    global _TYPESTORE
    if _TYPESTORE is None:
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


@dataclasses.dataclass(frozen=True)
class _TopicMeta:
    """What metadata.yaml says about one topic."""

    name: str
    msgtype: str
    rihs01: str
    qos: tuple[Qos, ...] = ()
    serialization_format: str = 'cdr'


@dataclasses.dataclass
class _FileInfo:
    """What metadata.yaml says about one storage file."""

    name: str
    start_ns: int
    end_ns: int
    counts: dict[str, int]
    #: 0 for a split, n + 1 for a merge of files of level n
    level: int = 0
    #: indices of the first and last split it holds
    first: int = 0
    last: int = 0
    #: offered_qos_profiles of each topic's connection in the file
    qos: dict[str, tuple[Qos, ...]] = dataclasses.field(default_factory=dict)

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())


def _ages_ns(files: list[_FileInfo]) -> list[int]:
    """
    Stamp time [ns] from each file's newest message to the newest written, file by file.

    ``files`` in the order written. A step from one file to the next is the
    difference of their newest stamps, or the newer file's own span when its
    stamps are behind (a clock that jumped back); empty files add nothing.
    """
    ages = [0] * len(files)
    newer: _FileInfo | None = None
    age = 0
    for k in range(len(files) - 1, -1, -1):
        f = files[k]
        if f.message_count:
            if newer is not None:
                step = newer.end_ns - f.end_ns
                age += step if step >= 0 else max(0, newer.end_ns - newer.start_ns)
            newer = f
        ages[k] = age
    return ages


def write_messages(writer: Writer, conns: dict[str, Any],
                   batch: Sequence[tuple[str, int, bytes]]) -> None:
    """
    Write ``(topic, stamp_ns, data)`` with ``conns[topic]``, as ``writer.write`` one by one.

    Into an uncompressed MCAP file the records go straight into the open
    chunk of rosbags' ``McapWriter``, with its indexes and counts (the same
    file, checked by the tests): its checks and writes per message cost more
    than an offline replay's other writing.
    """
    storage = writer.storage
    if type(storage) is not McapWriter or writer.compression_mode != CompressionMode.NONE:
        for topic, stamp_ns, data in batch:
            writer.write(conns[topic], stamp_ns, data)
        return
    ids = {topic: conn.id for topic, conn in conns.items()}
    counts = dict.fromkeys(ids.values(), 0)
    pack = _MCAP_MESSAGE.pack
    chunk = storage.chunk
    start, end = chunk.message_start_time, chunk.message_end_time
    for topic, stamp_ns, data in batch:
        cid = ids[topic]
        counts[cid] += 1
        start, end = min(start, stamp_ns), max(end, stamp_ns)
        bio = chunk.bio
        chunk.msgs[cid].append((stamp_ns, bio.tell()))
        bio.write(pack(5, 22 + len(data), cid, 0, stamp_ns, stamp_ns))
        bio.write(data)
        if bio.tell() > _MCAP_CHUNK_BYTES:
            chunk.message_start_time, chunk.message_end_time = start, end
            storage.close_chunk()
            storage.message_start_time = min(storage.message_start_time, start)
            storage.message_end_time = max(storage.message_end_time, end)
            chunk = storage.chunk
            start, end = chunk.message_start_time, chunk.message_end_time
    chunk.message_start_time, chunk.message_end_time = start, end
    storage.message_start_time = min(storage.message_start_time, start)
    storage.message_end_time = max(storage.message_end_time, end)
    writer.min_timestamp = min(writer.min_timestamp, storage.message_start_time)
    writer.max_timestamp = max(writer.max_timestamp, storage.message_end_time)
    for cid, n in counts.items():
        writer.counts[cid] += n
        storage.channel_stats[cid] += n


def requalify_file(bag: Path, name: str, storage: str, topics: dict[str, _TopicMeta], *,
                   fsync: bool = True) -> None:
    """
    Rewrite storage file ``name`` of ``bag`` with the QoS lists of ``topics``.

    The same messages, connections and types; only the connections'
    ``offered_qos_profiles`` change (a topic not in ``topics`` keeps its
    own). Crash-safe: the new file is written under ``.writing/requalify/``
    and then renamed over the old one; a kill leaves the old file, complete.
    """
    stem = name[:-len(STORAGE_SUFFIX[storage])]
    tmpdir = bag / WRITING_DIR / REQUALIFY_DIR / stem
    tmpdir.parent.mkdir(parents=True, exist_ok=True)
    if tmpdir.exists():
        shutil.rmtree(tmpdir)
    try:
        with Reader(bag / name) as reader, \
                Writer(tmpdir, version=9, storage_plugin=_PLUGIN[storage]) as writer:
            conns = {}
            for conn in reader.connections:
                meta = topics.get(conn.topic)
                qos = meta.qos if meta is not None else tuple(
                    getattr(conn.ext, 'offered_qos_profiles', ()) or ())
                rihs01 = meta.rihs01 if meta is not None else conn.digest
                conns[conn.id] = writer.add_connection(
                    conn.topic, conn.msgtype, msgdef=conn.msgdef.data, rihs01=rihs01,
                    offered_qos_profiles=list(qos))
            for conn, stamp_ns, data in reader.messages():
                writer.write(conns[conn.id], stamp_ns, data)
    except (WriterError, ReaderError, AssertionError) as err:  # rosbags asserts a hash
        msg = f'Cannot rewrite {bag / name} with the new QoS profiles: {err or type(err)}'
        raise BagError(msg) from None
    src = tmpdir / name
    if fsync:
        _file_fsync(src)
    os.replace(src, bag / name)
    shutil.rmtree(tmpdir)
    with contextlib.suppress(OSError):
        tmpdir.parent.rmdir()


def _dir_fsync(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _file_fsync(path: Path) -> None:
    with path.open('rb+') as stream:
        os.fsync(stream.fileno())


def _metadata_dict(
    storage: str, files: Sequence[_FileInfo], topics: Iterable[_TopicMeta],
    custom_data: dict[str, str] | None = None,
) -> dict[str, Any]:
    """Build metadata.yaml (rosbag2 version 9) for storage files in time order."""
    counts: dict[str, int] = {}
    for info in files:
        for topic, count in info.counts.items():
            counts[topic] = counts.get(topic, 0) + count
    nonempty = [f for f in files if f.message_count]
    start = min((f.start_ns for f in nonempty), default=0)
    end = max((f.end_ns for f in nonempty), default=0)
    return {
        'rosbag2_bagfile_information': {
            'version': 9,
            'storage_identifier': storage,
            'relative_file_paths': [f.name for f in files],
            'duration': {'nanoseconds': max(0, end - start)},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': sum(counts.values()),
            'topics_with_message_count': [
                {
                    'topic_metadata': {
                        'name': t.name,
                        'type': t.msgtype,
                        'serialization_format': t.serialization_format,
                        'offered_qos_profiles': dump_qos_v9(list(t.qos)),
                        'type_description_hash': t.rihs01,
                    },
                    'message_count': counts.get(t.name, 0),
                }
                for t in topics
            ],
            'compression_format': '',
            'compression_mode': '',
            'files': [
                {
                    'path': f.name,
                    'starting_time': {
                        'nanoseconds_since_epoch': f.start_ns if f.message_count else 0,
                    },
                    'duration': {
                        'nanoseconds': max(0, f.end_ns - f.start_ns) if f.message_count else 0,
                    },
                    'message_count': f.message_count,
                }
                for f in files
            ],
            'custom_data': dict(custom_data) if custom_data else None,
            'ros_distro': 'rosbags',
        },
    }


def _write_metadata(bag: Path, metadata: dict[str, Any], *, fsync: bool) -> None:
    """Replace bag/metadata.yaml atomically."""
    target = bag / _METADATA
    tmp = bag / f'.{_METADATA}.tmp'
    with tmp.open('w', encoding='utf8') as stream:
        yaml.safe_dump(metadata, stream, sort_keys=False, default_flow_style=False)
        stream.flush()
        if fsync:
            os.fsync(stream.fileno())
    os.replace(tmp, target)
    if fsync:
        _dir_fsync(bag)


class BagWriter:
    """
    Crash-safe rosbag2 writer (context manager), MCAP or sqlite3, version 9.

    The bag is written as a sequence of complete storage files, one per
    ``split_s`` seconds of wall-clock time (see the module docstring), so a
    SIGKILL loses at most the messages of the last ``split_s`` seconds.
    Messages are kept in memory until their split is due; a background
    thread then writes the split with a rosbags ``Writer``, closes it and
    updates metadata.yaml (all storage I/O happens in that one thread, which
    the sqlite3 module requires). ``write()`` is thread-safe.

    Parameters
    ----------
    path
        Bag directory to create; it must not exist.
    storage
        ``'mcap'`` (default) or ``'sqlite3'``.
    split_s
        Longest time a written message stays in memory or in a storage file
        that is not yet closed [s].
    fsync
        Fsync every closed storage file and metadata.yaml (survives power
        loss, not only a killed process).
    consolidate
        On a clean close, merge the splits into one storage file
        ``<name>.mcap`` (or ``.db3``), so that tools that open one file
        (PlotJuggler, ``mcap`` CLI) see the whole recording. Crash-safe: the
        splits stay listed until the merged file is complete, and
        :func:`recover_bag` recognises a merged file that supersedes them.
    merge_every
        While recording, every ``merge_every`` consecutive files of one
        level are merged into one file of the next level
        (``<name>_<first>-<last>``), in the same crash-safe way; this keeps
        the bag at a few hundred files and metadata.yaml small (rewriting
        it every second must stay cheap).
    keep_s
        A rolling bag: once a storage file's newest message is more than
        ``keep_s`` of stamp time older than the newest written, the file is
        dropped (whole files: the bag keeps ``keep_s`` plus up to one file).
        Age is counted back in the order written: across a receive clock that
        jumps back (a simulated clock restarted) only the newer file's own span
        counts, so the newest inputs are not the ones dropped. A step forward
        counts whole, as stamp time: after a clock that jumps forward by more
        than ``keep_s`` (or back and then forward again) the files before the
        jump are dropped. A merged file that spans a jump back keeps its parts
        longer, by at most the jump.
        :meth:`snapshot` links the bag as it is into a new one.
    max_level
        Files of this merge level are not merged further (None: no limit):
        a rolling bag drops at most one such file's span at a time.
    typestore
        rosbags typestore for message types and for serialising message
        objects; default Jazzy.

    Examples
    --------
    >>> with BagWriter(path) as bag:                      # doctest: +SKIP
    ...     bag.add_topic('/axis/joint_states', 'sensor_msgs/msg/JointState')
    ...     bag.write('/axis/joint_states', stamp_ns, cdr_bytes)

    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        storage: str = 'mcap',
        split_s: float = 1.0,
        fsync: bool = True,
        consolidate: bool = True,
        merge_every: int = 60,
        keep_s: float | None = None,
        max_level: int | None = None,
        typestore: Typestore | None = None,
    ) -> None:
        """Set the writer up; nothing is created before :meth:`start`."""
        if storage not in STORAGE_SUFFIX:
            msg = f'Unknown bag storage {storage!r}; expected one of {sorted(STORAGE_SUFFIX)}.'
            raise BagError(msg)
        if not split_s > 0.0:
            msg = f'split_s must be positive, got {split_s!r}.'
            raise BagError(msg)
        self.path = Path(path)
        self.storage = storage
        self.split_s = float(split_s)
        self.fsync = fsync
        self.consolidate = consolidate
        if merge_every < 2:
            msg = f'merge_every must be at least 2, got {merge_every!r}.'
            raise BagError(msg)
        self.merge_every = int(merge_every)
        if keep_s is not None and not keep_s > 0.0:
            msg = f'keep_s must be positive, got {keep_s!r}.'
            raise BagError(msg)
        self.keep_ns = None if keep_s is None else int(keep_s * 1e9)
        self.max_level = max_level
        self._files_lock = threading.Lock()  # the listed files: held to change or link them
        self.typestore = typestore if typestore is not None else jazzy_typestore()
        self._topics: dict[str, _TopicMeta] = {}
        self._indexed: dict[str, _TopicMeta] = {}  # topics of the last metadata.yaml
        self._indexed_custom: dict[str, str] = {}  # and its custom_data
        self._msgdefs: dict[str, str] = {}
        self._custom: dict[str, str] = {}
        self._files: list[_FileInfo] = []
        self._index = 0
        self._pending: list[tuple[str, int, bytes]] = []
        self._written: Counter[str] = Counter()
        self._deadline = 0.0
        self._splits_taken = 0  # splits the thread has taken from _pending
        self._splits_done = 0   # and installed
        self._cond = threading.Condition()
        self._thread: threading.Thread | None = None
        self._state = 'new'  # new -> open -> closing -> closed
        self._failure: BaseException | None = None

    # -- context manager ------------------------------------------------------

    def __enter__(self) -> BagWriter:
        """Create the bag directory and start the split thread."""
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        """Write the last split and the final metadata.yaml, even after an error."""
        self.close()

    def start(self) -> None:
        """Create the bag directory and start the split thread (done by ``with``)."""
        if self._state != 'new':
            return
        try:
            self.path.mkdir(parents=True)
        except FileExistsError:
            msg = f'{self.path} exists already; a bag is never overwritten.'
            raise BagError(msg) from None
        (self.path / WRITING_DIR).mkdir()
        self._state = 'open'
        self._thread = threading.Thread(
            target=self._split_loop, name=f'BagWriter {self.path.name}', daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Write the last split and the final metadata.yaml; idempotent."""
        if self._state != 'open':
            return
        with self._cond:
            self._state = 'closing'
            self._cond.notify_all()
        assert self._thread is not None
        self._thread.join()
        self._state = 'closed'
        self._raise_failure()
        if self._pending or not self._files:  # an empty bag still gets one file
            self._flush(self._pending, dict(self._topics))
            self._pending = []
        if self.consolidate and len(self._files) > 1:
            self._consolidate()  # one file, written with the current QoS lists
        elif self._indexed != self._topics or self._custom != self._indexed_custom:
            self._requalify(dict(self._topics))
            self._write_index(dict(self._topics))  # QoS or custom data since the last split
        with contextlib.suppress(OSError):
            (self.path / WRITING_DIR).rmdir()

    # -- public API -----------------------------------------------------------

    @property
    def topics(self) -> dict[str, str]:
        """Topics added so far and their message types."""
        return {name: meta.msgtype for name, meta in self._topics.items()}

    def add_topic(
        self,
        topic: str,
        msgtype: str,
        *,
        offered_qos: Sequence[Qos] = (),
        msgdef: str | None = None,
        rihs01: str | None = None,
    ) -> None:
        """
        Register a topic before writing to it.

        Parameters
        ----------
        topic
            Topic name, e.g. ``'/axis/joint_states'``.
        msgtype
            ROS 2 type name, e.g. ``'sensor_msgs/msg/JointState'``.
        offered_qos
            QoS profiles of the publishers (rosbags ``Qos``), recorded in
            metadata.yaml as Jazzy does.
        msgdef, rihs01
            Message definition (ros2msg) and type hash, needed only for types
            the typestore does not know.

        """
        with self._cond:
            if topic in self._topics:
                if self._topics[topic].msgtype != msgtype:
                    msg = (f'Topic {topic} was added as {self._topics[topic].msgtype}, '
                           f'not {msgtype}.')
                    raise BagError(msg)
                return
            if msgdef is None or rihs01 is None:
                if msgtype not in self.typestore.types:
                    msg = (f'Message type {msgtype} of topic {topic} is not in the '
                           'typestore; pass msgdef and rihs01.')
                    raise BagError(msg)
                msgdef, _ = self.typestore.generate_msgdef(msgtype, ros_version=2)
                rihs01 = self.typestore.hash_rihs01(msgtype)
            self._msgdefs[topic] = msgdef
            self._topics[topic] = _TopicMeta(topic, msgtype, rihs01, tuple(offered_qos))

    def _registered(self, topic: str) -> _TopicMeta:
        """Return a topic added with :meth:`add_topic` (the caller holds the lock)."""
        meta = self._topics.get(topic)
        if meta is None:
            msg = f'Topic {topic} was not added to bag {self.path}; call add_topic() first.'
            raise BagError(msg)
        return meta

    def offered_qos(self, topic: str) -> tuple[Qos, ...]:
        """Return the QoS profiles recorded for a topic (as metadata.yaml will hold them)."""
        with self._cond:
            return self._registered(topic).qos

    def set_offered_qos(self, topic: str, offered_qos: Sequence[Qos]) -> None:
        """
        Replace the QoS profiles recorded for a topic (publishers came or went).

        The splits written from now on and every later metadata.yaml hold the
        new list; files already closed keep the list they were written with.

        Parameters
        ----------
        topic
            A topic registered with :meth:`add_topic`.
        offered_qos
            QoS profiles of the publishers (rosbags ``Qos``).

        """
        with self._cond:
            self._topics[topic] = dataclasses.replace(self._registered(topic),
                                                      qos=tuple(offered_qos))

    def set_custom_data(self, key: str, value: str) -> None:
        """
        Set an entry of the bag's ``custom_data`` (metadata.yaml, rosbag2 version 9).

        Written with the next split and at :meth:`close`; both must be strings.
        """
        if not isinstance(key, str) or not isinstance(value, str):
            msg = f'custom_data entries are strings, got {key!r}: {value!r}.'
            raise TypeError(msg)
        with self._cond:
            self._custom[key] = value

    def write(self, topic: str, stamp_ns: int, message: Any) -> None:
        """
        Write one message.

        Parameters
        ----------
        topic
            A topic registered with :meth:`add_topic`.
        stamp_ns
            Receive time, integer nanoseconds since the epoch.
        message
            CDR bytes (``bytes``, ``bytearray``, ``memoryview``) or a message
            object of the typestore, serialised with ``serialize_cdr``.

        """
        if isinstance(stamp_ns, bool) or not hasattr(stamp_ns, '__index__'):
            msg = f'stamp_ns must be integer nanoseconds, got {stamp_ns!r}.'
            raise TypeError(msg)
        stamp_ns = int(stamp_ns.__index__())
        meta = self._topics.get(topic)
        if meta is None:
            msg = f'Topic {topic} was not added to bag {self.path}; call add_topic() first.'
            raise BagError(msg)
        if isinstance(message, (bytes, bytearray, memoryview)):
            data = bytes(message)
        else:
            msgtype = getattr(message, '__msgtype__', None)
            if msgtype != meta.msgtype:
                msg = f'Message of type {msgtype} written to {topic} ({meta.msgtype}).'
                raise BagError(msg)
            data = bytes(self.typestore.serialize_cdr(message, meta.msgtype))
        self._append([(topic, stamp_ns, data)])

    def write_many(self, items: Iterable[tuple[str, int, bytes | bytearray | memoryview]]
                   ) -> None:
        """
        Write CDR messages ``(topic, stamp_ns, data)``, as :meth:`write` does one by one.

        For bulk writers (an offline replay): one lock and one check per
        topic for the lot; stamps must be integer nanoseconds.
        """
        batch = []
        known: set[str] = set()
        for topic, stamp_ns, data in items:
            if topic not in known:
                self._registered(topic)
                known.add(topic)
            if type(stamp_ns) is not int:
                if isinstance(stamp_ns, bool) or not hasattr(stamp_ns, '__index__'):
                    msg = f'stamp_ns must be integer nanoseconds, got {stamp_ns!r}.'
                    raise TypeError(msg)
                stamp_ns = int(stamp_ns.__index__())
            batch.append((topic, stamp_ns, data if type(data) is bytes else bytes(data)))
        if batch:
            self._append(batch)

    def _append(self, batch: list[tuple[str, int, bytes]]) -> None:
        """Queue checked messages for the next split."""
        with self._cond:
            self._raise_failure()
            if self._state != 'open':
                msg = f'Bag {self.path} is not open for writing.'
                raise BagError(msg)
            if not self._pending:
                # Close a little before split_s so that writing fits in it.
                self._deadline = time.monotonic() + 0.9 * self.split_s
                self._cond.notify_all()
            self._pending += batch
            self._written.update(Counter(map(itemgetter(0), batch)))

    def counts(self) -> dict[str, int]:
        """Return the messages written so far per topic."""
        with self._cond:
            return dict(self._written)

    # -- splits ---------------------------------------------------------------

    def _raise_failure(self) -> None:
        if self._failure is not None:
            msg = f'Writing bag {self.path} failed: {self._failure}'
            raise BagError(msg)

    def _split_loop(self) -> None:
        while True:
            with self._cond:
                while self._state == 'open':
                    if not self._pending:
                        self._cond.wait()
                        continue
                    remaining = self._deadline - time.monotonic()
                    if remaining <= 0.0:
                        break
                    self._cond.wait(min(remaining, 60.0))
                if self._state != 'open':
                    return  # close() writes what is left
                batch, self._pending = self._pending, []
                topics = dict(self._topics)
                self._splits_taken += 1
            try:
                self._flush(batch, topics)
            except Exception as err:  # reported by the next write() or close()
                with self._cond:
                    self._failure = err
                    self._cond.notify_all()
                return
            with self._cond:
                self._splits_done += 1
                self._cond.notify_all()

    @contextlib.contextmanager
    def _storage_writer(self, tmpdir: Path, topics: dict[str, _TopicMeta]
                        ) -> Iterator[tuple[Writer, dict[str, Any]]]:
        """Open a rosbags Writer in ``tmpdir`` with a connection for every topic."""
        with Writer(tmpdir, version=9, storage_plugin=_PLUGIN[self.storage]) as writer:
            yield writer, {
                meta.name: writer.add_connection(
                    meta.name, meta.msgtype, msgdef=self._msgdefs[meta.name],
                    rihs01=meta.rihs01, offered_qos_profiles=list(meta.qos))
                for meta in topics.values()
            }

    def _flush(self, batch: list[tuple[str, int, bytes]], topics: dict[str, _TopicMeta]) -> None:
        """Write one complete split, move it into the bag, rewrite metadata.yaml."""
        name = f'{self.path.name}_{self._index}'
        tmpdir = self.path / WRITING_DIR / name
        info = _FileInfo(name + STORAGE_SUFFIX[self.storage], 2**63 - 1, 0, {},
                         level=0, first=self._index, last=self._index,
                         qos={t: m.qos for t, m in topics.items()})
        try:
            with self._storage_writer(tmpdir, topics) as (writer, conns):
                write_messages(writer, conns, batch)
            info.counts = dict(Counter(map(itemgetter(0), batch)))
            if batch:  # an empty bag's one file keeps the empty span
                stamps = list(map(itemgetter(1), batch))
                info.start_ns, info.end_ns = min(stamps), max(stamps)
        except WriterError as err:
            msg = f'Cannot write bag split {tmpdir}: {err}'
            raise BagError(msg) from None
        with self._files_lock:
            self._install(tmpdir, info.name)
            self._files.append(info)
            self._index += 1
            self._write_index(topics)
        self._compact(topics)
        self._requalify(topics)
        self._drop_old(topics)

    def _drop_old(self, topics: dict[str, _TopicMeta]) -> None:
        """Drop the files a rolling bag no longer keeps (listed out first, then unlinked)."""
        if self.keep_ns is None or len(self._files) < 2:
            return
        old = [f for f, age in zip(self._files[:-1], _ages_ns(self._files))
               if f.message_count and age > self.keep_ns]
        if not old:
            return
        with self._files_lock:
            self._files = [f for f in self._files if f not in old]
            self._write_index(topics)
            for info in old:
                (self.path / info.name).unlink()

    def flush(self, timeout_s: float = 30.0) -> None:
        """Write what is pending as a split now; return once it is in the bag."""
        with self._cond:
            if self._state != 'open':
                return
            target = self._splits_taken + (1 if self._pending else 0)
            if target <= self._splits_done:
                return
            self._deadline = 0.0
            self._cond.notify_all()
            end = time.monotonic() + timeout_s
            while (self._splits_done < target and self._failure is None
                   and self._state == 'open' and time.monotonic() < end):
                self._cond.wait(0.5)
            late = self._splits_done < target and self._failure is None
        self._raise_failure()
        if late:
            msg = f'{self.path}: the split asked for was not written within {timeout_s:g} s'
            raise BagError(msg)

    def snapshot(self, path: str | os.PathLike[str]) -> Path:
        """
        Make a new bag at ``path`` of the files written so far (hard links, no copy).

        The messages of the split not yet written (at most ``split_s``) are
        not in it. Thread-safe; the files are complete and never change.
        """
        dest = Path(path)
        dest.mkdir(parents=True)
        with self._files_lock:
            for info in self._files:
                try:
                    os.link(self.path / info.name, dest / info.name)
                except OSError:  # another file system: copy
                    shutil.copy2(self.path / info.name, dest / info.name)
            shutil.copy2(self.path / 'metadata.yaml', dest / 'metadata.yaml')
        return dest

    def _install(self, tmpdir: Path, name: str) -> None:
        """Move a complete storage file from its writing directory into the bag."""
        src = tmpdir / name
        if self.fsync:
            _file_fsync(src)
        os.replace(src, self.path / name)
        shutil.rmtree(tmpdir)

    def _write_index(self, topics: dict[str, _TopicMeta]) -> None:
        """Rewrite metadata.yaml for the files now in the bag (atomically)."""
        with self._cond:
            custom = dict(self._custom)
        metadata = _metadata_dict(self.storage, self._files, topics.values(), custom)
        _write_metadata(self.path, metadata, fsync=self.fsync)
        self._indexed = topics
        self._indexed_custom = custom

    def _compact(self, topics: dict[str, _TopicMeta]) -> None:
        """Merge the trailing run of files of one level once it is merge_every long."""
        while self._files:
            level = self._files[-1].level
            run = 0
            for info in reversed(self._files):
                if info.level != level:
                    break
                run += 1
            if run < self.merge_every or (self.max_level is not None
                                          and level >= self.max_level):
                return
            parts = self._files[-self.merge_every:]
            self._merge(parts, f'{self.path.name}_{parts[0].first}-{parts[-1].last}',
                        level + 1, topics)

    def _consolidate(self) -> None:
        """Merge all files into <name><suffix>, then list only that file."""
        self._merge(list(self._files), self.path.name, 99, dict(self._topics))

    def _merge(
        self, parts: list[_FileInfo], stem: str, level: int, topics: dict[str, _TopicMeta]
    ) -> None:
        """Write parts (consecutive in self._files) as one file, then replace them."""
        tmpdir = self.path / WRITING_DIR / stem
        merged = _FileInfo(stem + STORAGE_SUFFIX[self.storage],
                           min(f.start_ns for f in parts), max(f.end_ns for f in parts), {},
                           level=level, first=parts[0].first, last=parts[-1].last,
                           qos={t: m.qos for t, m in topics.items()})
        for info in parts:
            for topic, count in info.counts.items():
                merged.counts[topic] = merged.counts.get(topic, 0) + count
        try:
            with self._storage_writer(tmpdir, topics) as (writer, conns):
                for info in parts:
                    with Reader(self.path / info.name) as reader:
                        for conn, stamp_ns, data in reader.messages():
                            writer.write(conns[conn.topic], stamp_ns, data)
        except (WriterError, ReaderError) as err:
            msg = f'Cannot merge files of {self.path} into {stem}: {err}'
            raise BagError(msg) from None
        with self._files_lock:
            self._install(tmpdir, merged.name)
            start = self._files.index(parts[0])
            self._files[start:start + len(parts)] = [merged]
            self._write_index(topics)
            for info in parts:  # every message of these is in the merged file now
                (self.path / info.name).unlink()

    def _requalify(self, topics: dict[str, _TopicMeta]) -> None:
        """
        Rewrite the files whose connections carry an older QoS list of a topic.

        rosbags' ``Reader`` (and ``AnyReader``) take a file's messages of a
        topic only when the file's connection has the QoS list metadata.yaml
        gives the topic: every file must carry the current one.
        """
        with self._files_lock:
            for info in self._files:
                if any(topic in topics and qos != topics[topic].qos
                       for topic, qos in info.qos.items()):
                    requalify_file(self.path, info.name, self.storage, topics,
                                   fsync=self.fsync)
                    info.qos = {t: topics[t].qos if t in topics else q
                                for t, q in info.qos.items()}
