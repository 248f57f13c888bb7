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

"""Progress bars: drawn on a terminal, silent elsewhere."""

from __future__ import annotations

import io

from ballscrew_thermal.commands.progress import StageBar


def test_stage_bar_counts_the_stages_and_names_the_running_one():
    stream = io.StringIO()
    with StageBar(3, 'calibrate', enabled=True, stream=stream) as progress:
        progress('reading ds1')
        progress('direct fit')
        progress.note('7 candidates, last motor_heat(idle): cv 1.2')
        assert progress.steps == 2  # a note names what the stage does, it ends nothing
        progress('both optima simulated')
        assert progress.steps == 3
    text = stream.getvalue()
    assert '7 candidates, last motor_heat(idle)' in text
    assert 'calibrate: 0/3 stages' in text and 'reading ds1' in text
    assert '2/3 stages' in text and 'both optima simulated' in text
    assert '3/3 stages' in text and 'done' in text


def test_stage_bar_is_silent_when_stderr_is_not_a_terminal():
    stream = io.StringIO()  # isatty() is False, as for a pipe or a CI log
    with StageBar(2, 'close-loop', stream=stream) as progress:
        progress('reading ds1')
        progress('calibration, candidate effects, refit')
        progress.note('3 candidates')
    assert stream.getvalue() == '' and progress.steps == 2
