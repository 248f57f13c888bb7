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
Load: thermal_model under JointState at 1 kHz and 8 temperatures at 10 Hz.

Counts and bounds only (the machine is shared): every message sent is
either accepted by the node or counted as lost in its ``/diagnostics``;
memory does not grow. The fast tier runs 5 s; the ``slow`` one the specified
60 s (``ballscrew-thermal stress --load 60`` prints the same figures).
Timings (CPU share, latency) are printed, not asserted.
"""

from __future__ import annotations

import json

import pytest

from ballscrew_thermal.nodes.bench import run_bench


def check(figures, max_growth_mb):
    print(json.dumps(figures, indent=1))
    assert figures['joint_rate_achieved_hz'] > 900.0
    assert (figures['joint_states_accepted_by_node'] + figures['joint_states_lost']
            == figures['joint_states_sent'])
    assert (figures['temperatures_accepted_by_node'] + figures['temperatures_lost']
            == figures['temperatures_sent'])
    assert figures['offsets_received'] + figures['offsets_lost_on_the_way'] == (
        figures['joint_states_accepted_by_node'])
    assert figures['rss_mb_end'] - figures['rss_mb_start'] < max_growth_mb


def test_load_1khz_is_held_or_its_loss_counted():
    check(run_bench(5.0, 1000.0, 10.0), max_growth_mb=10.0)


@pytest.mark.slow
def test_load_1khz_for_60_s():
    figures = run_bench(60.0, 1000.0, 10.0)
    check(figures, max_growth_mb=5.0)
    assert abs(figures['rss_mb_per_minute']) < 2.0
