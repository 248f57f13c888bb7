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
Load: thermal_model under JointState at 1 kHz, the recorder beside CPU hogs.

Counts and bounds only (the machine is shared): every message sent is
either accepted by the node or counted as lost in its ``/diagnostics``;
memory does not grow. The fast tier runs 5 s; the ``slow`` one the specified
60 s (``python -m benchmarks.stress --load 60`` prints the same figures).
Timings (CPU share, latency) are printed, not asserted. The recorder runs in
``bringup --record`` at 120x while two busy loops take both cores: the bag
holds >= 99.9 % of what was published and the recorder counted the rest.
"""

from __future__ import annotations

import json

import pytest

from benchmarks.faults import run_recorder_load
from benchmarks.node import run_bench

#: rates held and queues kept up with: each runs alone under xdist
pytestmark = pytest.mark.timing


def check(figures, max_growth_mb):
    print(json.dumps(figures, indent=1))
    # the load was applied: a starved feeder sends late, not fewer than half
    assert figures['joint_rate_achieved_hz'] > 500.0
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


def check_recording(figures):
    print(json.dumps(figures, indent=1))
    assert figures['failed'] == []
    for name in ('joint_states', 'offsets'):
        published = figures['joint_states_published' if name == 'joint_states'
                            else 'offsets_published']
        assert figures[f'{name}_in_bag'] + figures[f'{name}_counted_lost'] == published
        assert figures[f'{name}_in_bag'] >= 0.999 * published
    assert figures['offsets_published'] == figures['joint_states_received_by_twin']


def test_recorder_keeps_up_beside_two_cpu_hogs(tmp_path):
    """1200 s of condition 2 at 120x (12 001 JointStates in 10 s) with both cores busy."""
    figures = run_recorder_load(tmp_path, duration_s=1200.0, time_scale=120.0, hogs=2)
    assert figures['joint_states_published'] == 12001
    check_recording(figures)


@pytest.mark.slow
def test_recorder_keeps_up_for_all_of_condition_2():
    """The whole condition (108 001 JointStates in 90 s) beside two CPU hogs."""
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as workdir:
        figures = run_recorder_load(Path(workdir), duration_s=10800.0, time_scale=120.0,
                                    hogs=2)
    assert figures['joint_states_published'] == 108001
    check_recording(figures)
