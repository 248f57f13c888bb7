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
Safety of the offset a controller applies.

CNC temperature compensation bounds what it applies (SINUMERIK's position
dependent temperature compensation limits the compensation value and its
gradient). :class:`OffsetGuard` does the same to the model's offset before it
leaves the package: the magnitude is clamped to ``max_offset_m``, the change
per second to ``max_rate_m_per_s`` (a slew limit), and a model whose state is
not finite or not physically plausible publishes nothing and says why,
rather than a wrong number.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from ballscrew_thermal.core.errors import ParameterError


@dataclass(frozen=True)
class GuardLimits:
    """Limits on the published offset and on a plausible model state."""

    max_offset_m: float = 300e-6        #: largest offset magnitude applied [m]
    max_rate_m_per_s: float = 2e-6      #: largest change of the offset per second [m/s]
    min_temperature_c: float = -50.0    #: plausible screw temperature range [degC]
    max_temperature_c: float = 200.0

    def __post_init__(self) -> None:
        """Check the limits."""
        for key in ('max_offset_m', 'max_rate_m_per_s'):
            value = getattr(self, key)
            if not (value > 0.0 and math.isfinite(value)):
                raise ParameterError(f'{key}: {value} must be a positive number')
        if not self.min_temperature_c < self.max_temperature_c:
            raise ParameterError('min_temperature_c must be below max_temperature_c')


class GuardVerdict(NamedTuple):
    """What to publish: ``value_m`` (None: publish nothing), the level and why."""

    value_m: float | None
    level: str      #: 'ok', 'warn' (clamped or slewed) or 'error' (withheld)
    reason: str


class OffsetGuard:
    """Clamp, slew-limit and sanity-check the offset, one call per publication."""

    def __init__(self, limits: GuardLimits | None = None) -> None:
        self.limits = limits or GuardLimits()
        self._last_value: float | None = None
        self._last_t: float | None = None

    def reset(self) -> None:
        """Forget the last published value (after a model reset)."""
        self._last_value = self._last_t = None

    def state_error(self, temperature_c: npt.ArrayLike) -> str:
        """Return why a model state (screw temperatures [degC]) is unfit to publish; '' if fit."""
        lim = self.limits
        temp = np.asarray(temperature_c, dtype=float)
        lo, hi = float(temp.min()), float(temp.max())
        if not (math.isfinite(lo) and math.isfinite(hi)):  # a NaN or an inf anywhere
            return 'model state is not finite: no offset'
        if lo < lim.min_temperature_c or hi > lim.max_temperature_c:
            return (f'model state implausible ({lo:.1f}..{hi:.1f} degC outside '
                    f'{lim.min_temperature_c:g}..{lim.max_temperature_c:g}): no offset')
        return ''

    def check(self, t_s: float, offset_m: float,
              temperature_c: npt.ArrayLike | None = None, *,
              state_error: str | None = None) -> GuardVerdict:
        """
        Return the value to publish at ``t_s`` for the model's ``offset_m``.

        The model state is checked from ``temperature_c``, or given as its
        :meth:`state_error` (a caller that publishes many offsets of one
        state checks the state once).
        """
        lim = self.limits
        if state_error is None and temperature_c is not None:
            state_error = self.state_error(temperature_c)
        if state_error:
            return GuardVerdict(None, 'error', state_error)
        if not math.isfinite(offset_m):
            return GuardVerdict(None, 'error', 'offset is not finite: no offset')
        value, level, reasons = offset_m, 'ok', []
        if abs(value) > lim.max_offset_m:
            value = math.copysign(lim.max_offset_m, value)
            level = 'warn'
            reasons.append(f'offset {offset_m * 1e6:.1f} um clamped to '
                           f'{lim.max_offset_m * 1e6:.1f} um')
        if self._last_value is not None and self._last_t is not None:
            span = max(t_s - self._last_t, 0.0)
            step = lim.max_rate_m_per_s * span
            if abs(value - self._last_value) > step:
                value = self._last_value + math.copysign(step, value - self._last_value)
                level = 'warn'
                reasons.append(f'change limited to {lim.max_rate_m_per_s * 1e6:g} um/s')
        self._last_value, self._last_t = value, t_s
        return GuardVerdict(value, level, '; '.join(reasons) or 'ok')
