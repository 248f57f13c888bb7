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
:func:`recover_bag`: a bag readable again after a kill, nothing deleted.

It rebuilds ``metadata.yaml`` from the complete storage files, salvages the
messages that decode from incomplete ones (MCAP read with ``mcap``'s
``StreamReader``, sqlite3 with sqlite3) and moves every piece it cannot read
into ``<bag>/set_aside/`` with a ``REPORT.txt``.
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
import tempfile
import time
from typing import Any, BinaryIO, NamedTuple, TYPE_CHECKING

from mcap.exceptions import EndOfFile
from mcap.records import Channel, Chunk, McapRecord, Message, Schema
from mcap.stream_reader import get_chunk_data_stream, StreamReader
from rosbags.interfaces import Qos
from rosbags.rosbag2 import Reader
from rosbags.rosbag2.metadata import parse_qos
import yaml

from ballscrew_thermal.core.errors import BagError
from ballscrew_thermal.io.bag.reader import _check_counts, _storage_error
from ballscrew_thermal.io.bag.writer import (
    _FileInfo, _METADATA, _metadata_dict, _TopicMeta, _write_metadata, BagWriter,
    jazzy_typestore, REQUALIFY_DIR, requalify_file, STORAGE_SUFFIX, UNREADABLE_DIR,
    WRITING_DIR)

if TYPE_CHECKING:
    from collections.abc import Iterator

    from rosbags.typesys.store import Typestore

logger = logging.getLogger(__name__)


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


def _mcap_records(source: BinaryIO, size: int, *, chunk: bool = False) -> Iterator[McapRecord]:
    """
    MCAP records in file order, those inside chunks one by one.

    The end of a chunk's data, or a record cut off in it, ends that chunk
    only; any other error ends the reading (the caller keeps what came).
    """
    reader = StreamReader(source, skip_magic=chunk, emit_chunks=True, record_size_limit=size)
    records = reader.records
    while True:
        try:
            record = next(records)
        except StopIteration:
            return
        except EndOfFile:
            if chunk:
                return
            raise
        if isinstance(record, Chunk):
            data, length = get_chunk_data_stream(record)
            yield from _mcap_records(io.BytesIO(data.read(length)), length, chunk=True)
        else:
            yield record


def _salvage_mcap(path: Path) -> _Salvaged:
    """Read an MCAP file's records in order until the data ends or breaks off."""
    out = _Salvaged({}, [])
    schemas: dict[int, tuple[str, str]] = {}
    channels: dict[int, str] = {}
    with open(path, 'rb') as stream:
        try:
            for record in _mcap_records(stream, path.stat().st_size):
                if isinstance(record, Schema):
                    schemas[record.id] = (record.name, record.data.decode('utf8'))
                elif isinstance(record, Channel) and record.schema_id in schemas:
                    msgtype, msgdef = schemas[record.schema_id]
                    try:
                        qos = tuple(parse_qos(record.metadata.get('offered_qos_profiles', '')))
                    except Exception:  # QoS is advisory; keep the messages
                        qos = ()
                    channels[record.id] = record.topic
                    out.topics[record.topic] = (
                        msgtype, msgdef, record.metadata.get('topic_type_hash', ''), qos)
                elif isinstance(record, Message) and record.channel_id in channels:
                    out.messages.append((channels[record.channel_id], record.log_time,
                                         record.data))
        except Exception:  # mcap and its decompressors raise assorted errors on damaged data
            pass  # keep what was read before the break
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
                        qos = tuple(parse_qos(qos_text or ''))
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
            if part.name == REQUALIFY_DIR:
                _move_aside(bag, part, report, 'unfinished rewrite with new QoS profiles of '
                            'files that are still in the bag, complete')
                continue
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
        info.qos = {meta.name: meta.qos for meta in metas}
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
            info.qos = {meta.name: meta.qos for meta in metas}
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
    # rosbags reads a file's messages of a topic only under the QoS list metadata.yaml gives
    # it: a file written before a publisher came carries a shorter list and is rewritten
    stale = [f for f in files if any(q != topics[t].qos for t, q in f.qos.items())]
    for info in stale:
        requalify_file(bag, info.name, storage, topics)
    if stale:
        report.append(f'rewrote {len(stale)} storage file(s) with the QoS profiles of every '
                      'publisher seen, so that every reader takes their messages')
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
