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
The bad-input table: every malformed input required gets a clear answer, nothing is lost.

The rows come from :func:`benchmarks.badinput.run_bad_inputs`,
the same function that prints the table of ``docs/reliability.md``
(``python -m benchmarks.stress --bad-input-table``).
"""

from __future__ import annotations

import re

import pytest

from benchmarks.badinput import markdown_table, run_bad_inputs
from benchmarks.stress import main as stress_main

#: The malformed inputs the twin is required to survive, each a prefix of at least one row.
REQUIRED_INPUTS = [
    'temperature NaN', 'temperature +inf', 'temperature -300 degC', 'temperature 5000 degC',
    'JointState with empty arrays', "JointState name ['x'], position []",
    'JointState of unknown joint', 'temperature with unknown frame_id',
    'JointState stamp 0.5 s backwards', 'temperature stamp 0.5 s backwards',
    'truncated MCAP bag', 'truncated sqlite3 bag', 'bag with no metadata.yaml',
    'data set with no deviation.csv', 'deviation.csv missing column',
    'deviation.csv non-numeric value', 'deviation.csv duplicated sweep rows',
    'machine file missing key', 'machine file wrong type', 'machine file negative size',
    'thermal_model params wrong type', 'thermal_model params negative size',
    'thermal_model params unstable explicit step',
]


@pytest.fixture(scope='module')
def rows(tmp_path_factory):
    return run_bad_inputs(tmp_path_factory.mktemp('bad'))


def test_every_listed_input_is_tried(rows):
    tried = [row.what for row in rows]
    missing = [item for item in REQUIRED_INPUTS if not any(t.startswith(item) for t in tried)]
    assert not missing


def test_every_bad_input_gets_a_clear_answer_and_nothing_is_lost(rows):
    for row in rows:
        assert row.outcome in ('rejected', 'handled', 'refused'), row
        assert row.clear and row.kept, row


def test_file_refusals_name_the_file(rows):
    for row in rows:
        if row.group in ('bag', 'data set', 'config') and 'explicit' not in row.what:
            text = row.got.split(': ', 1)[1]  # after the error class
            assert re.search(r'\w+/[\w.]+|^\w+: ', text), row  # a path or folder is named
        if row.group == 'bag' and 'truncated' in row.what:
            assert '.mcap' in row.got or '.db3' in row.got
    explicit = next(r for r in rows if 'explicit' in r.what)
    assert 'thermal_model.yaml' in explicit.got and 'largest stable step' in explicit.got


def test_message_rejections_are_counted_in_diagnostics(rows):
    for row in rows:
        if row.outcome == 'rejected':
            assert row.got.startswith('`rejected_') and '/diagnostics WARN' in row.got
    jump = next(r for r in rows if 'bag loop' in r.what)
    assert 'clock jump back' in jump.got and 'resets=1' in jump.got


def test_the_docs_table_is_printed_from_the_same_rows(rows, capsys):
    assert stress_main(['--bad-input-table']) == 0
    out = capsys.readouterr().out
    assert out.strip() == markdown_table(run_bad_inputs()).strip()
    assert out.count('\n| ') == len(rows)  # one line per row after the header


def test_the_docs_table_is_what_the_code_gives(rows):
    """Check the table of docs/reliability.md is the output of ``stress --bad-input-table``."""
    from pathlib import Path
    page = (Path(__file__).resolve().parents[2] / 'docs' / 'reliability.md').read_text(
        encoding='utf-8')
    generated = [line for line in markdown_table(rows).splitlines() if line.startswith('|')]
    assert generated[0] in page
    start = page.splitlines().index(generated[0])
    assert page.splitlines()[start:start + len(generated)] == generated
