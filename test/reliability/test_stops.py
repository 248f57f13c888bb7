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
Clean stops: every node and command, SIGINT or SIGTERM at a random instant, exits 0.

The instants are drawn from a fixed seed, so a failure can be repeated;
the assertions hold wherever the signal falls. The fast tier stops each of
thermal_model, duty_cycle_sim, record, play and bringup 4 times (20 stops),
the ``slow`` tier 20 times each (``python -m benchmarks.stress --stops 20``).
"""

from __future__ import annotations

import json

import pytest

from benchmarks.faults import run_random_stops


def check(figures, count):
    print(json.dumps(figures, indent=1))
    assert figures['failed'] == []
    for kind in ('thermal_model', 'duty_cycle_sim', 'record', 'play', 'bringup'):
        assert figures[f'{kind}_exit_0'] == f'{count} of {count}'


def test_every_command_stops_cleanly_at_random_instants(tmp_path):
    check(run_random_stops(tmp_path, count=4, seed=1), 4)


@pytest.mark.slow
def test_every_command_stops_cleanly_20_times(tmp_path):
    check(run_random_stops(tmp_path, count=20, seed=2), 20)
