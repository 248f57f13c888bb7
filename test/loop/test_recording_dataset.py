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
A recording is a data set: ``bringup --record DIR --dataset`` feeds ``calibrate``.

The simulator plays 1200 s of condition 2 at 120x with the package's
machine (Table 3 as it is); the recording has temperatures and no
deviation.csv. ``calibrate`` and ``close-loop`` read it as it is (and a
bare bag directory too), say which channels they used and that the
deviation was not measured.
"""

from __future__ import annotations

import json

import yaml

from ballscrew_thermal.cli import main as cli_main
from ballscrew_thermal.io.dataset import load_dataset
from ballscrew_thermal.nodes.process import isolate_ros_graph

from benchmarks.faults import run_recorder_load

NOT_MEASURED = 'the deviation was not measured'
TABLE3 = {'q_front_w_per_m2': 1788.6, 'q_rear_w_per_m2': 1027.3, 'q_nut_w_per_m2': 605.7,
          'h_forced_w_per_m2_k': 67.2}


def test_a_recording_is_a_data_set_for_the_loop(tmp_path, capsys):
    isolate_ros_graph()
    figures = run_recorder_load(tmp_path, duration_s=1200.0, hogs=0, dataset=True)
    assert figures['failed'] == []
    recording = tmp_path / 'recording'
    info = yaml.safe_load((recording / 'dataset.yaml').read_text())
    assert info['machine_file'] == 'dk1200_x_axis.yaml'
    assert 'condition load at time scale 120' in info['description']
    data = load_dataset(recording)
    assert not data.deviation_measured and data.sweeps == ()
    assert data.joint_stamp_s.size == 12001
    assert sorted(data.temperatures) == ['ambient_1', 'ambient_2', 'front_bearing', 'nut',
                                         'rear_bearing']
    assert load_dataset(recording / 'bag').joint_stamp_s.size == 12001  # the bare bag too
    capsys.readouterr()
    assert cli_main(['calibrate', str(recording), '--out', str(tmp_path / 'cal')]) == 0
    out = capsys.readouterr().out
    assert f'{recording}: channels front_bearing, rear_bearing, nut; {NOT_MEASURED}' in out
    cal = json.loads((tmp_path / 'cal' / 'calibration.json').read_text())
    # the simulator's machine is Table 3 as it is: the temperatures alone give it back
    fitted = cal['direct']['params']
    for key, truth in TABLE3.items():
        assert abs(fitted[key] / truth - 1.0) < 0.02, (key, fitted[key], truth)
    assert cal['deviation_not_measured'] == [str(recording)]
    assert cal['channels'] == {str(recording): ['front_bearing', 'rear_bearing', 'nut']}
    assert cli_main(['close-loop', '--train', str(recording), '--test', str(recording / 'bag'),
                     '--out', str(tmp_path / 'loop')]) == 0
    report = (tmp_path / 'loop' / 'report.md').read_text()
    assert f'- {recording / "bag"}: channels front_bearing, rear_bearing, nut; ' \
           f'{NOT_MEASURED}' in report
