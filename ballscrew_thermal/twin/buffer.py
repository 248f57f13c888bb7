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
The twin's inputs of the last hours on disk, and the data sets kept from them.

``<root>/rolling`` is a rolling :class:`~ballscrew_thermal.io.bag.BagWriter`
bag of the input messages as received (CDR bytes, receive time): complete
storage files every ``split_s``, so a kill loses at most that much, and
files older than ``keep_s`` dropped. :meth:`InputBuffer.keep` links the bag
as it is into ``<root>/<name>/bag`` with a ``dataset.yaml``: a data set of
the data contract without ``deviation.csv`` (temperatures only), which
``close-loop`` and ``replay`` read. A ``rolling`` bag left by an earlier
run (stopped or killed) is renamed ``previous_<time>`` at start, the two
newest such kept.
"""

from __future__ import annotations

import os
from pathlib import Path
import shutil
import time
from typing import Mapping

from ballscrew_thermal.io.bag import BagWriter
from ballscrew_thermal.io.dataset import write_description

ROLLING = 'rolling'
#: Splits per merge: with 5-s splits, files of 1 min, then of 12 min, never longer.
MERGE_EVERY = 12
#: Earlier runs' rolling bags kept at start.
PREVIOUS_KEPT = 2


class InputBuffer:
    """
    A rolling bag of the inputs; :meth:`keep` makes a data set of it.

    Parameters
    ----------
    root
        Directory of the rolling bag and of the data sets kept.
    topics
        Topic -> message type of every input.
    keep_s
        Stamp seconds of inputs kept (whole files: up to 12 ``split_s`` x 12 more).
    split_s
        Wall seconds after which received messages are on disk.
    machine_file
        The machine file a kept data set refers to (``dataset.yaml``).

    """

    def __init__(self, root: str | os.PathLike[str], topics: Mapping[str, str], *,
                 keep_s: float = 14400.0, split_s: float = 5.0,
                 machine_file: str | None = None) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.machine_file = machine_file
        self.previous = self._set_aside()
        self.writer = BagWriter(self.root / ROLLING, split_s=split_s, consolidate=False,
                                merge_every=MERGE_EVERY, max_level=2, keep_s=keep_s)
        self.writer.start()
        for topic, msgtype in topics.items():
            self.writer.add_topic(topic, msgtype)
        self.kept: list[Path] = []

    def _set_aside(self) -> Path | None:
        """Rename an earlier run's rolling bag; drop all but the newest kept."""
        old = self.root / ROLLING
        moved = None
        if old.exists():
            moved = self.root / f'previous_{time.strftime("%Y%m%dT%H%M%S")}_{os.getpid()}'
            old.rename(moved)
        earlier = sorted(self.root.glob('previous_*'), key=lambda p: p.stat().st_mtime)
        for path in earlier[:-PREVIOUS_KEPT]:
            shutil.rmtree(path, ignore_errors=True)
        return moved

    def add(self, topic: str, stamp_ns: int, data: bytes | memoryview) -> None:
        """Buffer one message (its CDR bytes, its receive time [ns])."""
        self.writer.write(topic, stamp_ns, data)

    def keep(self, name: str, description: str) -> Path:
        """Link the buffer as it is into ``<root>/<name>``, a data set; return its path."""
        dest = self.root / name
        self.writer.flush()
        self.writer.snapshot(dest / 'bag')
        write_description(dest, description, self.machine_file)
        self.kept.append(dest)
        return dest

    def close(self) -> None:
        """Write what is left; the rolling bag stays readable as it is."""
        self.writer.close()
