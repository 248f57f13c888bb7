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


"""Subcommands of the ``ballscrew-thermal`` command line, one module per area."""

from __future__ import annotations

import argparse
import textwrap
from typing import Any


def add_command(subparsers: Any, name: str, summary: str, description: str,
                *examples: str) -> argparse.ArgumentParser:
    """
    Add a subcommand with its one-line summary, a description and examples.

    ``--help`` prints the description and, below the options, each example
    as a command line.
    """
    lines = '\n'.join(f'  ballscrew-thermal {name} {example}' for example in examples)
    return subparsers.add_parser(
        name, help=summary, description=textwrap.fill(description, 79),
        epilog=f'example{"s" if len(examples) > 1 else ""}:\n{lines}',
        formatter_class=argparse.RawDescriptionHelpFormatter)
