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


def positive_float(text: str) -> float:
    """Argparse type: a positive finite number."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None
    if not (value > 0.0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f'{text!r} must be positive')
    return value


def positive_int(text: str) -> int:
    """Argparse type: a positive integer."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not an integer') from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f'{text!r} must be positive')
    return value


def time_list(text: str) -> list[float]:
    """Argparse type: comma separated output times in seconds."""
    try:
        values = [float(v) for v in text.split(',') if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f'{text!r}: expected comma separated seconds, e.g. 1800,3600') from None
    if not values:
        raise argparse.ArgumentTypeError(
            f'{text!r}: no times in the list; expected comma separated seconds, e.g. 1800,3600')
    if any(v < 0.0 or not math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f'{text!r}: times must be finite and >= 0 s')
    return sorted(values)
