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
Progress bars of the long commands, on a terminal only.

:class:`StageBar` counts a command's stages (tqdm on stderr, nothing when
stderr is not a terminal) and keeps its clock ticking while one long stage
runs, so a minute-long fit shows that it is alive. A command passes the
bar's :meth:`StageBar.step` as a progress callback: ``step(what)`` ends the
current stage and names the next.
"""

from __future__ import annotations

import sys
import threading
from typing import Any

#: How often the elapsed time of a running stage is redrawn [s].
TICK_S = 0.5


class StageBar:
    """A progress bar over ``total`` stages; a context manager (closes the bar)."""

    def __init__(self, total: int, what: str, enabled: bool | None = None,
                 stream: Any = None) -> None:
        stream = sys.stderr if stream is None else stream
        on = stream.isatty() if enabled is None else enabled
        self.steps = 0
        self._bar: Any = None
        self._stop = threading.Event()
        if not on:
            return
        from tqdm import tqdm
        self._bar = tqdm(total=total, desc=what, unit='stage', file=stream, leave=True,
                         bar_format='{desc}: {n_fmt}/{total_fmt} stages [{elapsed}] {postfix}')
        self._ticker = threading.Thread(target=self._tick, daemon=True)
        self._ticker.start()

    def _tick(self) -> None:
        while not self._stop.wait(TICK_S):
            self._bar.refresh()

    def __call__(self, what: str) -> None:
        """End the running stage (if any); ``what`` is the one that starts now."""
        if self.steps and self._bar is not None:
            self._bar.update(1)
        self.steps += 1
        if self._bar is not None:
            self._bar.set_postfix_str(what)

    def note(self, what: str) -> None:
        """Say what the running stage is doing now (it does not end the stage)."""
        if self._bar is not None:
            self._bar.set_postfix_str(what)

    def close(self) -> None:
        """End the running stage, stop the clock and close the bar."""
        self._stop.set()
        if self._bar is not None:
            self._ticker.join()
            if self.steps:
                self._bar.update(1)
            self._bar.set_postfix_str('done')
            self._bar.close()
            self._bar = None

    def __enter__(self) -> StageBar:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def bar(items: Any, what: str, enabled: bool | None = None) -> Any:
    """Wrap ``items`` in a tqdm bar on a terminal; elsewhere return them as they are."""
    if not (sys.stderr.isatty() if enabled is None else enabled):
        return items
    from tqdm import tqdm
    return tqdm(items, unit=what, file=sys.stderr)
