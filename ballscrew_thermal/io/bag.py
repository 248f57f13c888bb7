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
Rosbag2 I/O of ballscrew_thermal: the one module that reads and writes bags.

Everything here uses rosbags 0.11 (``Writer(path, version=9)``, the
``Stores.ROS2_JAZZY`` typestore); nothing imports rclpy.

Crash safety, and why it is done this way
-----------------------------------------
A rosbags ``Writer`` killed before ``close()`` leaves nothing readable: the
MCAP writer buffers its chunks and writes the summary and footer only on
close, the sqlite3 writer commits only on close, and ``metadata.yaml`` is
written last. :class:`BagWriter` therefore writes the bag as a sequence of
short *splits*, the way ``ros2 bag record --max-bag-duration`` does:

* messages are kept in memory; at the latest ``0.9 * split_s`` seconds
  (wall clock) after the first message of a split, a background thread
  writes them with an ordinary rosbags ``Writer`` into the private
  directory ``<bag>/.writing/<name>_<i>/`` and closes it (footer, summary,
  rosbag2 metadata record; or the sqlite3 commit);
* the closed storage file is fsynced and renamed into the bag directory
  as ``<name>_<i>.mcap`` (or ``.db3``), the name rosbag2 gives its splits;
* ``metadata.yaml`` is then rebuilt (every topic with its
  ``offered_qos_profiles`` and ``type_description_hash``, one ``files``
  entry per split with its own start, duration and message count,
  ``relative_file_paths``) and replaced atomically (write, fsync, rename);
* on a clean close the splits are merged into one file ``<name>.mcap``,
  which replaces them in metadata.yaml before they are removed, so that a
  finished recording is a single standalone file (PlotJuggler opens one
  file; a 3.5-h recording would otherwise be 12 600 files).

At every instant the bag directory is a valid multi-file rosbag2 bag,
version 9, holding every message older than ``split_s``. Each storage file
is a complete, standalone file written by rosbags itself, so ``ros2 bag
info``/``play`` on Jazzy, rosbags' ``Reader`` and MCAP tools (Foxglove,
PlotJuggler, the ``mcap`` library) read it without any special casing; no
storage format is hand-written here. The alternatives were worse: a
hand-written MCAP with a flushed chunk per second would be readable only by
tools that recover summary-less files (rosbags' reader needs the footer),
and a sqlite3 database committed every second would be readable but leaves
``metadata.yaml`` stale, which Jazzy's ``ros2 bag info`` trusts.

A kill can leave (a) a partial split or merge under ``.writing/``, (b) a
split renamed into place just before ``metadata.yaml`` was rewritten and
(c) a merged file next to the splits it holds.
:func:`recover_bag` rebuilds ``metadata.yaml`` from the complete storage
files, salvages what it can from incomplete ones, and moves every piece it
cannot read into ``<bag>/set_aside/`` with a ``REPORT.txt``; it never
deletes data.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import logging
import math
import os
from pathlib import Path
import re
import shutil
import sqlite3
import struct
import tempfile
import threading
import time
from typing import Any, NamedTuple, TYPE_CHECKING

from rosbags.interfaces import (
    Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime)
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer, WriterError
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from rosbags.typesys import get_typestore, Stores
import yaml

from ballscrew_thermal.core.errors import BagError

if TYPE_CHECKING:
    from collections.abc import Iterable, Iterator, Sequence
    from types import TracebackType

    from rosbags.typesys.store import Typestore

logger = logging.getLogger(__name__)

#: Storage plugins and the suffix of their files.
STORAGE_SUFFIX = {'mcap': '.mcap', 'sqlite3': '.db3'}
_PLUGIN = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
#: Directory inside a bag where the split being written lives.
WRITING_DIR = '.writing'
#: Directory inside a bag where recover_bag() moves what it cannot read.
UNREADABLE_DIR = 'set_aside'
_METADATA = 'metadata.yaml'
#: Queue depth of the publishers of ``play`` (DDS discovery does not report
#: history and depth, so a bag never holds them).
PLAY_DEPTH = 1000
#: Queue depth of the recorder's subscriptions: what each holds while the
#: recorder waits for a core (8 s of JointState at the 1200 Hz of a 120x bringup).
RECORD_DEPTH = 10000
#: The offer of ``play`` for a topic whose bag holds no usable QoS.
DEFAULT_PLAY_QOS = Qos(QosHistory.KEEP_LAST, PLAY_DEPTH, QosReliability.RELIABLE,
                       QosDurability.VOLATILE, QosTime(0, 0), QosTime(0, 0),
                       QosLiveliness.SYSTEM_DEFAULT, QosTime(0, 0), False)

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


class BagMessage(NamedTuple):
    """One message of a bag: topic, type, receive time [ns], message or CDR bytes."""

    topic: str
    msgtype: str
    stamp_ns: int
    data: Any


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

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())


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
        self.typestore = typestore if typestore is not None else jazzy_typestore()
        self._topics: dict[str, _TopicMeta] = {}
        self._indexed: dict[str, _TopicMeta] = {}  # topics of the last metadata.yaml
        self._indexed_custom: dict[str, str] = {}  # and its custom_data
        self._msgdefs: dict[str, str] = {}
        self._custom: dict[str, str] = {}
        self._files: list[_FileInfo] = []
        self._index = 0
        self._pending: list[tuple[str, int, bytes]] = []
        self._deadline = 0.0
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
            self._consolidate()
        elif self._indexed != self._topics or self._custom != self._indexed_custom:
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
        with self._cond:
            self._raise_failure()
            if self._state != 'open':
                msg = f'Bag {self.path} is not open for writing.'
                raise BagError(msg)
            if not self._pending:
                # Close a little before split_s so that writing fits in it.
                self._deadline = time.monotonic() + 0.9 * self.split_s
                self._cond.notify_all()
            self._pending.append((topic, stamp_ns, data))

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
            try:
                self._flush(batch, topics)
            except Exception as err:  # reported by the next write() or close()
                with self._cond:
                    self._failure = err
                return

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
                         level=0, first=self._index, last=self._index)
        try:
            with self._storage_writer(tmpdir, topics) as (writer, conns):
                for topic, stamp_ns, data in batch:
                    writer.write(conns[topic], stamp_ns, data)
                    info.counts[topic] = info.counts.get(topic, 0) + 1
                    info.start_ns = min(info.start_ns, stamp_ns)
                    info.end_ns = max(info.end_ns, stamp_ns)
        except WriterError as err:
            msg = f'Cannot write bag split {tmpdir}: {err}'
            raise BagError(msg) from None
        self._install(tmpdir, info.name)
        self._files.append(info)
        self._index += 1
        self._write_index(topics)
        self._compact(topics)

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
            if run < self.merge_every:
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
                           level=level, first=parts[0].first, last=parts[-1].last)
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
        self._install(tmpdir, merged.name)
        start = self._files.index(parts[0])
        self._files[start:start + len(parts)] = [merged]
        self._write_index(topics)
        for info in parts:  # every message of these is in the merged file now
            (self.path / info.name).unlink()


# -- reading --------------------------------------------------------------------


def _load_metadata(bag: Path) -> dict[str, Any]:
    """Return rosbag2_bagfile_information of a bag, with clear errors."""
    if not bag.exists():
        msg = f'Bag {bag} does not exist.'
        raise BagError(msg)
    if not bag.is_dir():
        msg = f'Bag {bag} is not a directory (a rosbag2 bag is a directory with metadata.yaml).'
        raise BagError(msg)
    metapath = bag / _METADATA
    if not metapath.is_file():
        msg = (f'Bag {bag} has no {_METADATA}; if its writer died, run '
               f'`ballscrew-thermal recover {bag}` to rebuild it.')
        raise BagError(msg)
    try:
        text = metapath.read_text(encoding='utf8')
    except PermissionError as err:
        msg = f'{metapath}: cannot read: {err.strerror}.'
        raise BagError(msg) from None
    try:
        info = yaml.safe_load(text)['rosbag2_bagfile_information']
        files = [str(x) for x in info['relative_file_paths']]
        storage = str(info['storage_identifier'])
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError) as err:
        msg = (f'{metapath} is not a valid rosbag2 metadata file ({err!r}); run '
               f'`ballscrew-thermal recover {bag}` to rebuild it.')
        raise BagError(msg) from None
    if storage not in STORAGE_SUFFIX:
        msg = f'{metapath}: storage {storage!r} is not supported (mcap or sqlite3).'
        raise BagError(msg)
    if info.get('compression_mode') not in (None, '', 'none', 'NONE'):
        msg = f'{metapath}: compressed bags are not supported.'
        raise BagError(msg)
    missing = [f for f in files if not (bag / Path(f).name).is_file()]
    if missing:
        msg = (f'{metapath} lists storage files that are missing: {", ".join(missing)}; run '
               f'`ballscrew-thermal recover {bag}`.')
        raise BagError(msg)
    info['relative_file_paths'] = files
    return info


def _storage_error(
    path: Path, err: BaseException, what: str = '', bag: Path | None = None
) -> BagError:
    if isinstance(err, PermissionError):
        return BagError(f'{path}: cannot read: {err.strerror}.')
    text = f'{type(err).__name__}: {str(err).rstrip(".")}' if str(err) else type(err).__name__
    if path.suffix == '.mcap':
        hint = 'truncated, incomplete or damaged MCAP file (its writer may have died)'
    elif path.suffix == '.db3':
        hint = 'truncated or corrupt sqlite3 database'
    else:
        hint = 'unreadable storage file'
    return BagError(f'{path}: {hint}: {what}{text}{_recover_hint(bag)}')


def _recover_hint(bag: Path | None) -> str:
    """Return the advice appended to a storage file's error ('' without a bag)."""
    return f'; run `ballscrew-thermal recover {bag}` to salvage its messages' if bag else ''


def _check_counts(path: Path, conns: Iterable[Any], read: dict[int, int], tail: str = '') -> None:
    """Refuse a file that lists more messages than it yields (rosbags skips damaged chunks)."""
    short = [f'{c.topic}: {read.get(c.id, 0)} of {c.msgcount}' for c in conns
             if read.get(c.id, 0) < c.msgcount]
    if short:
        msg = (f'{path}: damaged storage file: it lists more messages than can be read '
               f'({"; ".join(short)}){tail}')
        raise BagError(msg)


class BagReader:
    """
    Reader of a rosbag2 directory (MCAP or sqlite3), context manager.

    Parameters
    ----------
    path
        The bag directory.
    typestore
        rosbags typestore used to deserialise messages; default Jazzy.

    Raises
    ------
    BagError
        The path is not a bag directory, metadata.yaml is missing or
        invalid, or a storage file is truncated or damaged; the message names
        the file.

    """

    def __init__(
        self, path: str | os.PathLike[str], *, typestore: Typestore | None = None
    ) -> None:
        """Check metadata.yaml and the storage files it lists."""
        self.path = Path(path)
        self.typestore = typestore if typestore is not None else jazzy_typestore()
        self.metadata = _load_metadata(self.path)
        self.files = [self.path / Path(f).name for f in self.metadata['relative_file_paths']]
        self.topics: dict[str, str] = {
            x['topic_metadata']['name']: x['topic_metadata']['type']
            for x in self.metadata.get('topics_with_message_count') or []
        }
        #: storage file of the message yielded last and its index among the messages of
        #: its topic in that file (for error messages)
        self.position: tuple[Path, int] | None = None

    def __enter__(self) -> BagReader:
        """Return self."""
        return self

    def __exit__(self, *exc: object) -> None:
        """Nothing to release: storage files are opened per iteration."""

    def messages(
        self, topics: Iterable[str] | None = None, *, raw: bool = False
    ) -> Iterator[BagMessage]:
        """
        Iterate over the messages, file by file, in time order within a file.

        Parameters
        ----------
        topics
            Only these topics; default all.
        raw
            Yield CDR bytes (``memoryview``/``bytes``) instead of message objects.

        Yields
        ------
        BagMessage
            ``(topic, msgtype, stamp_ns, data)``; ``stamp_ns`` is the receive
            time the bag stores, not ``header.stamp``.

        """
        wanted = None if topics is None else set(topics)
        for path in self.files:
            yield from self._file_messages(path, wanted, raw)

    def _file_messages(
        self, path: Path, wanted: set[str] | None, raw: bool
    ) -> Iterator[BagMessage]:
        try:
            reader = Reader(path)
            reader.open()
        except MemoryError:
            raise
        except Exception as err:  # rosbags raises assorted errors on damaged files
            raise _storage_error(path, err, 'opening failed: ', self.path) from None
        try:
            conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
            if not conns:
                return
            stream = reader.messages(connections=conns)
            index = 0
            read: dict[int, int] = {}
            while True:
                try:
                    conn, stamp_ns, data = next(stream)
                except StopIteration:
                    _check_counts(path, conns, read, _recover_hint(self.path))
                    return
                except MemoryError:
                    raise
                except Exception as err:  # e.g. OverflowError on a garbled record size
                    what = f'reading failed after {index} message(s): '
                    raise _storage_error(path, err, what, self.path) from None
                self.position = (path, read.get(conn.id, 0))
                read[conn.id] = self.position[1] + 1
                index += 1
                if not raw:
                    data = self._deserialize(self.position, conn.topic, conn.msgtype, data)
                yield BagMessage(conn.topic, conn.msgtype, stamp_ns, data)
        finally:
            with contextlib.suppress(Exception):
                reader.close()

    def offered_qos(self, topic: str) -> tuple[Qos, ...]:
        """
        Return the QoS profiles metadata.yaml records for a topic.

        Parameters
        ----------
        topic
            A topic of the bag.

        Returns
        -------
        tuple of Qos
            One profile per recorded publisher (rosbags ``Qos``); empty when
            the bag records none.

        Raises
        ------
        BagError
            The topic is not in the bag, or its ``offered_qos_profiles`` is
            malformed or holds an unknown policy; the message names the
            metadata file and the topic.

        """
        where = f'{self.path / _METADATA}: topic {topic}'
        for entry in self.metadata.get('topics_with_message_count') or []:
            meta = entry.get('topic_metadata') or {}
            if meta.get('name') == topic:
                return parse_offered_qos(meta.get('offered_qos_profiles'), where)
        msg = f'{self.path}: no topic {topic}.'
        raise BagError(msg)

    def _deserialize(
        self, position: tuple[Path, int], topic: str, msgtype: str, data: Any
    ) -> Any:
        try:
            return self.typestore.deserialize_cdr(data, msgtype)
        except KeyError:
            msg = (f'{position[0]}: topic {topic}: message type {msgtype} is not in the '
                   'typestore.')
            raise BagError(msg) from None
        except Exception as err:  # rosbags raises assorted errors on bad CDR
            raise damaged_message_error(self.path, position, topic, err) from None


def damaged_message_error(
    bag: Path, position: tuple[Path, int], topic: str, err: BaseException
) -> BagError:
    """
    Return the error for a message whose CDR bytes do not decode.

    Parameters
    ----------
    bag
        The bag directory.
    position
        Storage file and index of the message among those of its topic in it
        (``BagReader.position``).
    topic
        The message's topic.
    err
        What the decoder raised.

    Returns
    -------
    BagError
        Names the file, topic and message and says how to get past it.

    """
    path, index = position
    return BagError(
        f'{path}: topic {topic}: message {index} of the topic in this file cannot be '
        f'decoded ({err}); the file is damaged: run `ballscrew-thermal recover {bag}`, '
        'which sets it aside and keeps the messages that decode.')


#: Durations that mean infinite: RMW_DURATION_INFINITE and the values of Foxy RMWs.
_FOXY_INFINITE = ((9223372036, 854775807), (0x7FFFFFFF, 0xFFFFFFFF), (0x7FFFFFFF, 0x7FFFFFFF))
_INFINITE_NS = 2**63 - 1


def parse_offered_qos(value: Any, where: str) -> tuple[Qos, ...]:
    """
    Parse an ``offered_qos_profiles`` entry of metadata.yaml (rosbags' ``parse_qos``).

    Takes what rosbag2 writes: a YAML list of profiles (version 9, Jazzy:
    policies as strings such as ``transient_local``) or a YAML string holding
    such a list (version 8 and older, policies as integers). A policy value
    rosbags does not know becomes ``UNKNOWN`` (:func:`playback_qos` then
    plays the default and says so).

    Parameters
    ----------
    value
        The entry as loaded from YAML (``None``, ``''``, a string or a list).
    where
        What the error messages name, e.g. ``'<bag>/metadata.yaml: topic /x'``.

    Returns
    -------
    tuple of Qos
        The profiles, in the order of the file.

    Raises
    ------
    BagError
        The entry is not valid YAML, not a list of profile mappings, or a
        profile misses a key or has a malformed value.

    """
    if value is None or value == '':
        return ()
    if isinstance(value, str):
        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError as err:
            msg = f'{where}: offered_qos_profiles is not valid YAML: {err}'
            raise BagError(msg) from None
    if not isinstance(value, list) or not all(isinstance(item, dict) for item in value):
        msg = (f'{where}: offered_qos_profiles must be a list of QoS profile mappings, '
               f'got {value!r}.')
        raise BagError(msg)
    try:
        return tuple(parse_qos(value))
    except (ReaderError, KeyError, TypeError, AttributeError, ValueError) as err:
        msg = f'{where}: offered_qos_profiles is malformed ({type(err).__name__}: {err}).'
        raise BagError(msg) from None


def qos_time_ns(value: QosTime) -> int:
    """
    Return a QoS duration in nanoseconds, ``2**63 - 1`` meaning infinite.

    Parameters
    ----------
    value
        ``QosTime(sec, nsec)``; Foxy's "infinite" values count as infinite,
        as rosbag2 reads them.

    Returns
    -------
    int
        Nanoseconds, at most ``2**63 - 1`` (``RMW_DURATION_INFINITE``).

    """
    if (value.sec, value.nsec) in _FOXY_INFINITE:
        return _INFINITE_NS
    return min(value.sec * 10**9 + value.nsec, _INFINITE_NS)


def playback_qos(topic: str, profiles: Sequence[Qos], depth: int = PLAY_DEPTH) -> Qos:
    """
    Return the QoS ``play`` offers for a topic, from the profiles the bag recorded.

    Follows rosbag2's rule: when every recorded publisher offered the same
    reliability, durability, deadline, liveliness and lease duration, that
    profile is offered again (so a ``transient_local`` topic stays latched);
    with no profile, or mixed ones (logged as a warning), the default is
    reliable, volatile. History and depth are never recorded by DDS
    discovery: the offer is always ``keep_last`` ``depth``. A policy
    recorded as ``unknown`` falls back to the default, with a warning.

    Parameters
    ----------
    topic
        The topic (for the warnings).
    profiles
        Its recorded profiles (:meth:`BagReader.offered_qos`).
    depth
        Queue depth of the publisher.

    Returns
    -------
    Qos
        The profile to offer (rosbags ``Qos``).

    """
    default = DEFAULT_PLAY_QOS._replace(depth=depth)
    if not profiles:
        return default

    def key(q: Qos) -> tuple[Any, ...]:
        return (q.reliability, q.durability, qos_time_ns(q.deadline), q.liveliness,
                qos_time_ns(q.liveliness_lease_duration))

    if any(key(q) != key(profiles[0]) for q in profiles[1:]):
        logger.warning('not all recorded publishers of %s offered the same QoS; playing it '
                       'reliable, volatile', topic)
        return default
    offer = profiles[0]._replace(history=QosHistory.KEEP_LAST, depth=depth)
    for field, unknown in (('reliability', QosReliability.UNKNOWN),
                           ('durability', QosDurability.UNKNOWN),
                           ('liveliness', QosLiveliness.UNKNOWN)):
        if getattr(offer, field) == unknown:
            logger.warning('%s: recorded %s is unknown; playing it %s', topic, field,
                           getattr(default, field).name.lower())
            offer = offer._replace(**{field: getattr(default, field)})
    return offer


def read_bag(
    path: str | os.PathLike[str],
    *,
    topics: Iterable[str] | None = None,
    raw: bool = False,
    typestore: Typestore | None = None,
) -> Iterator[BagMessage]:
    """
    Iterate over ``(topic, msgtype, stamp_ns, message)`` of a bag directory.

    Parameters
    ----------
    path
        The bag directory (MCAP or sqlite3).
    topics
        Only these topics; default all.
    raw
        Yield CDR bytes instead of deserialised message objects.
    typestore
        rosbags typestore; default Jazzy.

    Yields
    ------
    BagMessage
        One per message; ``stamp_ns`` is the receive time.

    """
    yield from BagReader(path, typestore=typestore).messages(topics, raw=raw)


# -- recovery -------------------------------------------------------------------


class _Salvaged(NamedTuple):
    topics: dict[str, tuple[str, str, str, tuple[Qos, ...]]]  # type, msgdef, rihs01, qos
    messages: list[tuple[str, int, bytes]]


def _checkable(typestore: Typestore, msgtype: str, rihs01: str) -> bool:
    """Whether the typestore decodes a type as it was recorded (same hash, if known)."""
    return msgtype in typestore.types and (
        not rihs01.startswith('RIHS01_') or rihs01 == typestore.hash_rihs01(msgtype))


def _decodes(typestore: Typestore, msgtype: str, data: Any) -> bool:
    try:
        typestore.deserialize_cdr(data, msgtype)
    except Exception:  # rosbags raises assorted errors on bad CDR
        return False
    return True


def _scan_complete(path: Path, typestore: Typestore, *, decode: bool = True
                   ) -> tuple[_FileInfo, list[_TopicMeta]]:
    """
    Read and decode one storage file fully; BagError if it is not complete or damaged.

    ``decode=False`` skips decoding the messages (a file written from messages
    already checked).
    """
    try:
        reader = Reader(path)
        reader.open()
    except PermissionError:
        raise
    except Exception as err:  # any failure means: not a complete file
        raise _storage_error(path, err) from None
    try:
        counts: dict[str, int] = {}
        start, end = 2**63 - 1, 0
        checked: dict[int, bool] = {}
        read: dict[int, int] = {}
        for conn, stamp_ns, data in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            index = read.get(conn.id, 0)
            read[conn.id] = index + 1
            start, end = min(start, stamp_ns), max(end, stamp_ns)
            if conn.id not in checked:
                checked[conn.id] = decode and _checkable(typestore, conn.msgtype, conn.digest)
            if checked[conn.id] and not _decodes(typestore, conn.msgtype, data):
                msg = f'{path}: topic {conn.topic}: message {index} does not decode'
                raise BagError(msg)
        _check_counts(path, reader.connections, read)
        metas = []
        for conn in reader.connections:
            rihs01 = conn.digest if conn.digest.startswith('RIHS01_') else ''
            if not rihs01 and conn.msgtype in typestore.types:
                rihs01 = typestore.hash_rihs01(conn.msgtype)
            qos = tuple(getattr(conn.ext, 'offered_qos_profiles', ()) or ())
            metas.append(_TopicMeta(conn.topic, conn.msgtype, rihs01, qos))
    except (PermissionError, BagError):
        raise
    except Exception as err:
        raise _storage_error(path, err) from None
    finally:
        with contextlib.suppress(Exception):
            reader.close()
    return _FileInfo(path.name, start, end, counts), metas


def _mcap_string(buf: memoryview, pos: int) -> tuple[str, int]:
    (size,) = struct.unpack_from('<I', buf, pos)
    pos += 4
    return bytes(buf[pos:pos + size]).decode('utf8'), pos + size


def _mcap_records(buf: memoryview, out: _Salvaged, state: dict[str, Any]) -> None:
    """Parse MCAP records until the data ends or breaks off."""
    pos = 0
    while pos + 9 <= len(buf):
        opcode = buf[pos]
        (size,) = struct.unpack_from('<Q', buf, pos + 1)
        body = buf[pos + 9:pos + 9 + size]
        if len(body) != size:
            return
        pos += 9 + size
        if opcode == 0x03:  # schema
            (sid,) = struct.unpack_from('<H', body, 0)
            name, p = _mcap_string(body, 2)
            _, p = _mcap_string(body, p)
            (dsize,) = struct.unpack_from('<I', body, p)
            state['schemas'][sid] = (name, bytes(body[p + 4:p + 4 + dsize]).decode('utf8'))
        elif opcode == 0x04:  # channel
            cid, sid = struct.unpack_from('<HH', body, 0)
            topic, p = _mcap_string(body, 4)
            _, p = _mcap_string(body, p)
            (msize,) = struct.unpack_from('<I', body, p)
            p += 4
            meta: dict[str, str] = {}
            stop = p + msize
            while p < stop:
                key, p = _mcap_string(body, p)
                meta[key], p = _mcap_string(body, p)
            if sid in state['schemas']:
                msgtype, msgdef = state['schemas'][sid]
                qos_text = meta.get('offered_qos_profiles', '')
                try:
                    qos = tuple(parse_qos(yaml.safe_load(qos_text) or []))
                except Exception:  # QoS is advisory; keep the messages
                    qos = ()
                state['channels'][cid] = topic
                out.topics[topic] = (msgtype, msgdef, meta.get('topic_type_hash', ''), qos)
        elif opcode == 0x05:  # message
            cid, _, log_time = struct.unpack_from('<HIQ', body, 0)
            if cid in state['channels']:
                out.messages.append((state['channels'][cid], log_time, bytes(body[22:])))
        elif opcode == 0x06:  # chunk
            (usize,) = struct.unpack_from('<Q', body, 16)
            comp, p = _mcap_string(body, 28)
            (csize,) = struct.unpack_from('<Q', body, p)
            data = body[p + 8:p + 8 + csize]
            if comp == 'zstd':
                from backports import zstd
                data = memoryview(zstd.decompress(bytes(data)))
            elif comp == 'lz4':
                from lz4.frame import decompress
                data = memoryview(decompress(bytes(data)))
            elif comp:
                continue
            del usize
            _mcap_records(data, out, state)


def _salvage_mcap(path: Path) -> _Salvaged:
    out = _Salvaged({}, [])
    buf = memoryview(path.read_bytes())
    if bytes(buf[:8]) != b'\x89MCAP0\r\n':
        return out
    try:
        _mcap_records(buf[8:], out, {'schemas': {}, 'channels': {}})
    except (struct.error, UnicodeDecodeError, ValueError, IndexError):
        pass  # keep what was parsed before the break
    return out


def _salvage_sqlite3(path: Path) -> _Salvaged:
    out = _Salvaged({}, [])
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / path.name
        for suffix in ('', '-journal', '-wal', '-shm'):
            src = path.with_name(path.name + suffix)
            if src.exists():
                shutil.copyfile(src, copy.with_name(copy.name + suffix))
        try:
            conn = sqlite3.connect(copy)
            try:
                cols = [row[1] for row in conn.execute('PRAGMA table_info(topics)')]
                hashcol = 'type_description_hash' if 'type_description_hash' in cols else "''"
                qoscol = 'offered_qos_profiles' if 'offered_qos_profiles' in cols else "''"
                names = {}
                for tid, name, msgtype, rihs01, qos_text in conn.execute(
                        f'SELECT id, name, type, {hashcol}, {qoscol} FROM topics'):
                    try:
                        qos = tuple(parse_qos(yaml.safe_load(qos_text) or []))
                    except Exception:  # QoS is advisory; keep the messages
                        qos = ()
                    names[tid] = name
                    out.topics[name] = (msgtype, '', rihs01 or '', qos)
                for tid, stamp, data in conn.execute(
                        'SELECT topic_id, timestamp, data FROM messages ORDER BY id'):
                    if tid in names:
                        out.messages.append((names[tid], int(stamp), bytes(data)))
            finally:
                conn.close()
        except sqlite3.Error:
            pass  # keep what was read
    return out


def _write_salvaged(
    salvaged: _Salvaged, target: Path, storage: str, typestore: Typestore
) -> tuple[int, list[str], int]:
    """Write salvaged messages that decode to a complete file; return count, lost, damaged."""
    lost = []
    damaged = 0
    checkable = {topic: meta[0] for topic, meta in salvaged.topics.items()
                 if _checkable(typestore, meta[0], meta[2])}
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        bag = Path(tmp) / target.stem
        writer = BagWriter(bag, storage=storage, split_s=1e9, fsync=True,
                           consolidate=False, typestore=typestore)
        count = 0
        with writer:
            for topic, (msgtype, msgdef, rihs01, qos) in salvaged.topics.items():
                if not msgdef or not rihs01:
                    if msgtype not in typestore.types:
                        lost.append(topic)
                        continue
                    msgdef, rihs01 = '', ''
                writer.add_topic(topic, msgtype, offered_qos=qos,
                                 msgdef=msgdef or None, rihs01=rihs01 or None)
            for topic, stamp_ns, data in sorted(salvaged.messages, key=lambda m: m[1]):
                if topic in checkable and not _decodes(typestore, checkable[topic], data):
                    damaged += 1
                elif topic in writer.topics:
                    writer.write(topic, stamp_ns, data)
                    count += 1
        if count:
            produced = bag / f'{bag.name}_0{STORAGE_SUFFIX[storage]}'
            os.replace(produced, target)
    return count, lost, damaged


def _move_aside(bag: Path, piece: Path, report: list[str], why: str) -> None:
    aside = bag / UNREADABLE_DIR
    aside.mkdir(exist_ok=True)
    dest = aside / piece.name
    k = 1
    while dest.exists():
        dest = aside / f'{piece.name}.{k}'
        k += 1
    shutil.move(str(piece), str(dest))
    report.append(f'moved {piece.relative_to(bag)} to {dest.relative_to(bag)}: {why}')


def _storage_files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir()
                  if p.is_file() and p.suffix in ('.mcap', '.db3'))


def recover_bag(path: str | os.PathLike[str], *, typestore: Typestore | None = None) -> Path:
    """
    Make a bag whose writer died readable again.

    Salvages the messages of incomplete or damaged storage files (the partial
    split under ``.writing/``, a truncated MCAP, an uncommitted sqlite3
    database, a file with fewer messages than its summary lists or with a
    message of a known type that does not decode) into new, complete files,
    leaving out messages that do not decode; moves
    every incomplete, damaged or unreadable original into
    ``<bag>/set_aside/`` (listed in ``set_aside/REPORT.txt`` and logged as
    warnings; nothing is deleted), and rebuilds ``metadata.yaml`` from the
    complete storage files present. The previous metadata.yaml, if any, is
    kept in ``set_aside/`` too.

    Parameters
    ----------
    path
        The bag directory.
    typestore
        rosbags typestore for hashing known types; default Jazzy.

    Returns
    -------
    Path
        The bag directory, now readable by :class:`BagReader`, rosbags and
        ``ros2 bag``.

    Raises
    ------
    BagError
        The path is not a directory, holds both MCAP and sqlite3 files, or
        nothing readable is left.

    """
    bag = Path(path)
    typestore = typestore if typestore is not None else jazzy_typestore()
    if not bag.is_dir():
        msg = f'Cannot recover {bag}: not a directory.'
        raise BagError(msg)
    report: list[str] = []
    writing = bag / WRITING_DIR
    candidates: list[tuple[Path, Path]] = []  # (storage file, piece to move aside)
    if writing.is_dir():
        for part in sorted(p for p in writing.iterdir() if p.is_dir()):
            span = _span(bag.name, part.name)
            if span is not None and span[0] != span[1]:
                _move_aside(bag, part, report, 'unfinished merge of files that still hold '
                            'the same messages')
                continue
            for storage_file in _storage_files(part):
                candidates.append((storage_file, part))
            if not _storage_files(part):
                _move_aside(bag, part, report, 'no storage file in it')
    top = _storage_files(bag)
    suffixes = {p.suffix for p in top} | {f.suffix for f, _ in candidates}
    if len(suffixes) > 1:
        msg = f'Cannot recover {bag}: it holds both .mcap and .db3 storage files.'
        raise BagError(msg)
    if not suffixes:
        msg = f'Cannot recover {bag}: it holds no .mcap or .db3 storage file.'
        raise BagError(msg)
    suffix = suffixes.pop()
    storage = 'mcap' if suffix == '.mcap' else 'sqlite3'

    files: list[_FileInfo] = []
    topics: dict[str, _TopicMeta] = {}
    for storage_file in top:
        try:
            info, metas = _scan_complete(storage_file, typestore)
        except BagError as err:
            candidates.append((storage_file, storage_file))
            logger.debug('%s', err)
            continue
        files.append(info)
        for meta in metas:
            _add_topic_meta(topics, meta)
    files = _drop_superseded(bag, files, report)

    for storage_file, piece in candidates:
        salvage = _salvage_mcap if suffix == '.mcap' else _salvage_sqlite3
        salvaged = salvage(storage_file)
        target = bag / storage_file.name
        if piece == storage_file or target.exists():
            target = bag / f'{storage_file.stem}_salvaged{suffix}'
        count, lost, damaged = _write_salvaged(salvaged, target, storage, typestore)
        why = 'incomplete or damaged storage file'
        if count:
            why += f', {count} message(s) salvaged into {target.name}'
            info, metas = _scan_complete(target, typestore, decode=False)  # just checked
            files.append(info)
            for meta in metas:
                _add_topic_meta(topics, meta)
        else:
            why += ', no message could be salvaged'
        if damaged:
            why += f'; {damaged} damaged message(s) that do not decode left out'
        if lost:
            why += f'; topics of unknown type not salvaged: {", ".join(lost)}'
        for extra in ('-journal', '-wal', '-shm'):
            side = storage_file.with_name(storage_file.name + extra)
            if piece == storage_file and side.exists():
                _move_aside(bag, side, report, 'sqlite3 side file of an unreadable database')
        _move_aside(bag, piece, report, why)
    with contextlib.suppress(OSError):
        writing.rmdir()

    if not files:
        msg = f'Cannot recover {bag}: no readable message is left (see {UNREADABLE_DIR}/).'
        _write_report(bag, report)
        raise BagError(msg)
    files.sort(key=lambda f: (f.start_ns, f.name))
    metadata = _metadata_dict(storage, files, topics.values())
    old = bag / _METADATA
    if old.exists():
        with contextlib.suppress(Exception):
            if yaml.safe_load(old.read_text(encoding='utf8')) == metadata:
                _write_report(bag, report)
                return bag
        _move_aside(bag, old, report, 'replaced by a rebuilt metadata.yaml')
    _write_metadata(bag, metadata, fsync=True)
    report.append(f'rebuilt {_METADATA} from {len(files)} storage file(s), '
                  f'{sum(f.message_count for f in files)} message(s)')
    _write_report(bag, report)
    return bag


def _add_topic_meta(topics: dict[str, _TopicMeta], meta: _TopicMeta) -> None:
    """Add a topic of one storage file; the QoS lists of all files are joined."""
    known = topics.get(meta.name)
    if known is None:
        topics[meta.name] = meta
        return
    extra = tuple(q for q in meta.qos if q not in known.qos)
    if extra:
        topics[meta.name] = dataclasses.replace(known, qos=known.qos + extra)


def _span(bag_name: str, stem: str) -> tuple[float, float] | None:
    """Split indices a file name says it holds (BagWriter's naming), or None."""
    if stem == bag_name:
        return (0.0, math.inf)
    match = re.fullmatch(re.escape(bag_name) + r'_(\d+)(?:-(\d+))?', stem)
    if match is None:
        return None
    first = float(match.group(1))
    return (first, float(match.group(2)) if match.group(2) else first)


def _drop_superseded(bag: Path, files: list[_FileInfo], report: list[str]) -> list[_FileInfo]:
    """Set aside files whose messages a complete merged file holds too."""
    spans = {f.name: _span(bag.name, Path(f.name).stem) for f in files}
    merges = sorted((f for f in files if spans[f.name] and spans[f.name][0] != spans[f.name][1]),
                    key=lambda f: spans[f.name][0] - spans[f.name][1])  # widest first
    gone: set[str] = set()
    for merged in merges:
        if merged.name in gone:
            continue
        low, high = spans[merged.name]
        inside = [f for f in files if f is not merged and f.name not in gone
                  and spans[f.name] and low <= spans[f.name][0] and spans[f.name][1] <= high]
        counts: dict[str, int] = {}
        for info in inside:
            for topic, count in info.counts.items():
                counts[topic] = counts.get(topic, 0) + count
        nested = [f for f in inside if any(
            g is not f and spans[g.name][0] <= spans[f.name][0] and spans[f.name][1]
            <= spans[g.name][1] for g in inside)]
        if nested:  # count each message once: only the outermost files inside
            counts = {}
            for info in inside:
                if info in nested:
                    continue
                for topic, count in info.counts.items():
                    counts[topic] = counts.get(topic, 0) + count
        if any(count > merged.counts.get(topic, 0) for topic, count in counts.items()):
            continue
        for info in inside:
            gone.add(info.name)
            _move_aside(bag, bag / info.name, report,
                        f'superseded by {merged.name}, which holds the same messages')
    return [f for f in files if f.name not in gone]


def _write_report(bag: Path, report: list[str]) -> None:
    for line in report:
        logger.warning('recover %s: %s', bag, line)
    if not any(line.startswith('moved') for line in report):
        return
    stamp = time.strftime('%Y-%m-%dT%H:%M:%S')
    text = io.StringIO()
    for line in report:
        text.write(f'{stamp} {line}\n')
    with (bag / UNREADABLE_DIR / 'REPORT.txt').open('a', encoding='utf8') as stream:
        stream.write(text.getvalue())
