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

"""Reading bags: :class:`BagReader` and :func:`read_bag`, errors naming file, topic and message."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Any, NamedTuple, TYPE_CHECKING

from rosbags.interfaces import Qos
from rosbags.rosbag2 import Reader
import yaml

from ballscrew_thermal.core.errors import BagError
from ballscrew_thermal.io.bag.qos import parse_offered_qos
from ballscrew_thermal.io.bag.writer import _METADATA, jazzy_typestore, STORAGE_SUFFIX

if TYPE_CHECKING:
    from collections.abc import Iterable, Iterator

    from rosbags.typesys.store import Typestore


class BagMessage(NamedTuple):
    """One message of a bag: topic, type, receive time [ns], message or CDR bytes."""

    topic: str
    msgtype: str
    stamp_ns: int
    data: Any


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
