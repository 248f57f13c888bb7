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
Faults the live nodes must survive, thermal_model in its own process.

The faults: silent sensors, a lost JointState, clock jumps, a SIGKILLed node
and recorder, a full disk and a read-only file system (docs/reliability.md).
The fast tier shortens what is specified in real time: the 5-min silent
sensor runs on sim time at 60x (``/clock`` from the test, 300 sim seconds in
5 wall seconds). Kills are real SIGKILLs. The full disk is a 1 MB tmpfs
(needs root; skipped otherwise, but not under CI), the read-only case a read-only remount of
it (or a mode-0555 directory when not root). The ``slow`` tests run the
silent sensor in real time (5 min) and sqlite3 recording;
``python -m benchmarks.stress --faults`` prints the same figures.
"""

from __future__ import annotations

import json
import os

import pytest

from benchmarks import faults


def check(figures):
    print(json.dumps(figures, indent=1, default=str))
    assert figures['failed'] == []


@pytest.mark.timing  # the profile's rate at the return is taken from wall-clock arrivals
def test_inputs_fail_and_return_on_sim_time(tmp_path):
    figures = faults.run_input_faults(tmp_path, silence_s=300.0, time_scale=60.0,
                                      phase_wall_s=3.0)
    check(figures)
    assert figures['largest_profile_rate_at_return_k_per_s'] <= faults.MAX_PROFILE_RATE_K_PER_S
    assert figures['resets_after_clock_jumps'] == '2'
    assert figures['node_alive'] and figures['exit_code'] == 0


def test_node_sigkilled_and_restarted_from_its_checkpoint(tmp_path):
    figures = faults.run_node_kill(tmp_path)
    check(figures)
    assert figures['restored'] and figures['profile_difference_vs_uninterrupted_k'] <= 0.1


@pytest.mark.timing  # what a SIGKILL loses within a window
def test_recorder_sigkilled_loses_at_most_the_last_second(tmp_path):
    figures = faults.run_recorder_kill(tmp_path, storage='mcap')
    check(figures)
    assert figures['readable_after_recover'] > 0


@pytest.mark.parametrize('read_only', [False, True], ids=['full', 'read_only'])
def test_full_or_read_only_disk(tmp_path, read_only):
    try:
        figures = faults.run_full_disk(tmp_path, read_only=read_only)
    except PermissionError as err:  # no tmpfs mount here; CI has the rights: never skip there
        if os.environ.get('CI'):
            raise
        pytest.skip(str(err))
    check(figures)
    assert figures['recorder_exit_code'] == 1
    assert figures['offsets_after_checkpoint_failed'] >= 100


@pytest.mark.slow
def test_sensor_silent_for_5_min_in_real_time(tmp_path):
    check(faults.run_input_faults(tmp_path, silence_s=300.0, time_scale=1.0,
                                  clock_jumps=False))


@pytest.mark.slow
def test_recorder_sigkilled_sqlite3(tmp_path):
    check(faults.run_recorder_kill(tmp_path, storage='sqlite3'))


@pytest.mark.parametrize(('downtime_s', 'how'), [(8.0, 'moved straight on'),
                                                 (60.0, 'resting')])
def test_restart_bridges_a_short_downtime_and_rests_over_a_long_one(tmp_path, downtime_s,
                                                                    how):
    from ballscrew_thermal.twin.params import TwinParams
    from ballscrew_thermal.twin.twin import Twin

    first = Twin(TwinParams(), checkpoint_path=tmp_path / 'c.npz')
    for k in range(100):
        first.on_joint_sample(faults.T0 + 0.1 * k, 0.01 * k, 0.0)
    first.save()
    second = Twin(TwinParams(), checkpoint_path=tmp_path / 'c.npz')
    second.on_joint_sample(faults.T0 + 9.9 + downtime_s, 0.5, 0.0)
    assert second.restored == 1 and how in second.state_origin
