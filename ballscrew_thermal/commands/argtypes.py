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


"""Argparse ``type=`` validators shared by the subcommands (as ros2cli's ``positive_float``)."""

from __future__ import annotations

import argparse
import math
import re


def positive_float(text: str) -> float:
    """Argparse type: a positive finite number."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None
    if not (value > 0.0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f'{text!r} must be positive')
    return value


def _integer(text: str, least: int, must: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not an integer') from None
    if value < least:
        raise argparse.ArgumentTypeError(f'{text!r} must be {must}')
    return value


def positive_int(text: str) -> int:
    """Argparse type: a positive integer."""
    return _integer(text, 1, 'positive')


def nonnegative_int(text: str) -> int:
    """Argparse type: an integer of 0 or more."""
    return _integer(text, 0, '0 or more')


#: Suffixes --times accepts, in seconds.
TIME_UNITS_S = {'': 1.0, 's': 1.0, 'min': 60.0, 'h': 3600.0}
_TIME = re.compile(r'^\s*([-+0-9.eE]+)\s*(h|min|s)?\s*$')


def time_list(text: str) -> list[float]:
    """Argparse type: comma separated output times in seconds, or with an h/min/s suffix."""
    hint = 'expected comma separated seconds (or with h/min: 30min, 0.5h), e.g. 1800,3600'
    values = []
    for part in (v for v in text.split(',') if v.strip()):
        match = _TIME.match(part)
        try:
            value = float(match.group(1)) * TIME_UNITS_S[match.group(2) or ''] if match \
                else float('nan')
        except ValueError:
            value = float('nan')
        if math.isnan(value):
            raise argparse.ArgumentTypeError(f'{text!r}: {part.strip()!r} is not a time; {hint}')
        values.append(value)
    if not values:
        raise argparse.ArgumentTypeError(f'{text!r}: no times in the list; {hint}')
    if any(v < 0.0 or not math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f'{text!r}: times must be finite and >= 0 s')
    return sorted(values)
