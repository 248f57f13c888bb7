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

"""Offline replay refuses a data set the twin's bad-input rules reject (no ROS graph)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ballscrew_thermal.cli import main
from ballscrew_thermal.core.duty import Trajectory
from ballscrew_thermal.core.errors import DatasetError
from ballscrew_thermal.core.params import load_conditions
from ballscrew_thermal.io.dataset import load_dataset, write_dataset
from ballscrew_thermal.nodes.replay import replay_dataset
from ballscrew_thermal.twin.params import TwinParams

T0 = 1.7e9


def _write(path, scale_x=1.0, kelvin=0.0):  # noqa: ANN001, ANN202
    traj = Trajectory.from_condition(load_conditions()['2'], start_s=T0)
    t = T0 + np.arange(0.0, 300.0, 0.2)
    tt = T0 + np.arange(0.0, 300.0, 1.0)
    temps = {s: (tt, np.full(tt.size, 20.0 + kelvin)) for s in ('nut', 'ambient_1')}
    return write_dataset(path, joint_stamp_s=t, position_m=scale_x * traj.position_m(t),
                         temperatures=temps, sweeps=([T0 + 300.0] * 2, [0.0, 0.8], [1.0, 2.0]))


def test_positions_in_mm_fail_with_the_reason(tmp_path, capsys):  # noqa: ANN001
    """Positions x1000 replayed with exit 0 and no /axis/thermal/* output."""
    _write(tmp_path / 'ds', scale_x=1000.0)
    out = tmp_path / 'out'
    assert main(['replay', str(tmp_path / 'ds'), '--out', str(out)]) == 1
    err = capsys.readouterr().err
    assert '/axis/joint_states: positions' in err and 'outside the travel 0..0.8 m' in err
    # the two samples at x = 0 pass: most rejected is enough
    assert 'in metres' in err and 'accepted 2 of 1500 samples (rejected: outside_travel' in err
    assert not out.exists()


def test_temperatures_in_kelvin_fail_with_the_reason(tmp_path):  # noqa: ANN001
    ds = load_dataset(_write(tmp_path / 'ds', kelvin=273.15))
    with pytest.raises(DatasetError, match=r'/axis/temperature/(ambient_1|nut): temperatures '
                       r'293\.15\.\.293\.15 degC .*not K.*out_of_range 300'):
        replay_dataset(ds, TwinParams(), tmp_path / 'out')
    assert not (tmp_path / 'out').exists()


def test_most_axis_samples_rejected_fails(tmp_path):  # noqa: ANN001
    """Rejections of any reason count: here one stamp repeated (duplicate_stamp)."""
    ds = load_dataset(_write(tmp_path / 'ds'))
    same = dataclasses.replace(ds, joint_stamp_s=np.full(ds.joint_stamp_s.size, T0))
    with pytest.raises(DatasetError, match=r'/axis/joint_states: the twin accepted 1 of 1500 '
                       r'samples \(rejected: duplicate_stamp 1499; last: duplicate_stamp'):
        replay_dataset(same, TwinParams(), tmp_path / 'out')
    assert not (tmp_path / 'out').exists()
    counts = replay_dataset(ds, TwinParams(), tmp_path / 'good')
    assert counts['/axis/thermal/offset'] > 0


def test_a_bundled_data_set_replays_with_the_machine_file_it_names(tmp_path, capsys):
    """dataset.yaml's ``machine_file: config/dk1200_x_axis.yaml`` is the package's file."""
    from ballscrew_thermal.core.params import default_config
    src = default_config('paper_measured') / 'cond5'
    assert load_dataset(src).machine_file == 'config/dk1200_x_axis.yaml'
    assert main(['replay', str(src), '--out', str(tmp_path / 'out')]) == 0
    assert 'wrote' in capsys.readouterr().out
