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

"""Health of the twin's inputs and outputs: counters, verdicts, diagnostic statuses."""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import NamedTuple

#: diagnostic_msgs/DiagnosticStatus levels.
OK, WARN, ERROR, STALE = 0, 1, 2, 3
#: Name of the axis input in counters and diagnostics.
JOINT_INPUT = 'joint_states'


class Verdict(NamedTuple):
    """What happened to one input message."""

    accepted: bool
    reason: str = ''


#: Reasons counted in ``InputHealth.rejected`` whose sample is still taken (handled).
HANDLED_REASONS = ('clock_jump', 'gap')


@dataclass
class InputHealth:
    """Counters and last value of one input."""

    name: str
    accepted: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    last_receive_s: float | None = None
    last_stamp_s: float | None = None
    last_value: float = math.nan
    last_variance: float = 0.0      #: the last reading's variance (0: unknown) [K^2]
    last_reason: str = ''
    stale: bool | None = None
    went_stale: bool = False
    reported_rejected: int = 0
    lost: int = 0                   #: messages missed (gaps in the publisher's sequence)
    reported_lost: int = 0
    last_sequence: int | None = None

    @property
    def rejected_total(self) -> int:
        """Rejected messages, all reasons."""
        return sum(self.rejected.values())

    @property
    def dropped(self) -> dict[str, int]:
        """Rejections whose sample was not taken, by reason (not the handled ones)."""
        return {k: v for k, v in self.rejected.items() if k not in HANDLED_REASONS}


class DiagStatus(NamedTuple):
    """One diagnostic_msgs/DiagnosticStatus, message-type free."""

    level: int
    name: str
    message: str
    values: tuple[tuple[str, str], ...]


def missed(last: int | None, sequence: int | None) -> int:
    """
    Messages missing between two publication sequence numbers of one publisher.

    0 when either is unknown (None, or 0: the middleware does not number) or
    when ``sequence`` is not after ``last`` (a restarted publisher): the
    count restarts rather than guesses.
    """
    if last is None or sequence is None or last <= 0 or sequence <= last:
        return 0
    return sequence - last - 1


@dataclass
class OutputHealth:
    """What the guard did to one controller-facing output (offset or compensation)."""

    name: str
    published: int = 0
    limited: int = 0                #: clamped or slew-limited
    withheld: int = 0
    last_level: str = 'ok'          #: of the latest verdict: 'ok', 'warn' or 'error'
    last_reason: str = ''           #: of the latest warn/error verdict
    worst_since_report: str = 'ok'
    last_value_m: float = math.nan
