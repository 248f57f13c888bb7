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
What a user can get wrong at the loop's door: one training set, units, sweeps.

A short, coarse plant data set (1 h of condition 4, plant at 20 mm / 10 s) is
enough: the loop only has to run, or to refuse with a message naming what is
wrong.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from ballscrew_thermal.cli import main
from ballscrew_thermal.core import calibration as cal
from ballscrew_thermal.core import plant
from ballscrew_thermal.core.errors import DatasetError
from ballscrew_thermal.core.params import load_conditions
from ballscrew_thermal.core.response import BOUNDARY_KEYS, observations_from_dataset
from ballscrew_thermal.io.dataset import dataset_in_memory, write_dataset

SETTINGS = plant.PlantSettings(dx_m=0.02, dt_s=10.0, rest_s=600.0)


@pytest.fixture(scope='module')
def data(machine, plant_tools):  # noqa: ANN001, ANN201
    _, short = plant_tools
    return plant.run_plant(machine, short(load_conditions()['4'], 3000.0), {}, seed=3,
                           settings=SETTINGS)


def test_close_loop_with_one_training_set(tmp_path, data, capsys):  # noqa: ANN001
    """One --train set: no cross-validation, said in the report (was an IndexError)."""
    write_dataset(tmp_path / 'ds', **data)
    out = tmp_path / 'cl'
    assert main(['close-loop', '--train', str(tmp_path / 'ds'), '--test',
                 str(tmp_path / 'ds'), '--out', str(out), '--workers', '1']) == 0
    assert 'no cross-validation' in capsys.readouterr().out
    report = json.loads((out / 'report.json').read_text())
    assert report['verdict'] == 'none'
    assert 'leave-one-out needs two' in report['evidence_note']
    assert 'no cross-validation' in (out / 'report.md').read_text()


@pytest.mark.parametrize('argv, message', [
    (['--workers', '0'], "argument --workers: '0' must be >= 1"),
    (['--max-effects', '-1'], "argument --max-effects: '-1' must be >= 0"),
    (['--workers', 'two'], "argument --workers: 'two' is not an integer")])
def test_close_loop_checks_its_integers(tmp_path, capsys, argv, message):  # noqa: ANN001
    with pytest.raises(SystemExit) as exc:
        main(['close-loop', '--train', 'a', '--test', 'b', '--out', str(tmp_path), *argv])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_positions_in_mm_are_refused(tmp_path, machine, data, capsys):  # noqa: ANN001
    """Positions x1000 gave 'SVD did not converge'; now the topic, range and travel."""
    ds = dataset_in_memory(data, 'mm')
    mm = dataclasses.replace(ds, position_m=ds.position_m * 1000.0)
    with pytest.raises(DatasetError, match=r'mm: /axis/joint_states: positions 600\.\.800 m '
                       r'.*outside the travel 0\.\.0\.8 m .*in metres'):
        observations_from_dataset(mm, machine)
    write_dataset(tmp_path / 'ds', **{**data, 'position_m': data['position_m'] * 1000.0})
    assert main(['calibrate', str(tmp_path / 'ds'), '--out', str(tmp_path / 'cal')]) == 1
    err = capsys.readouterr().err
    assert err.startswith('ERROR: ') and '/axis/joint_states' in err and 'Traceback' not in err


def test_temperatures_in_kelvin_are_refused(machine, data):  # noqa: ANN001
    ds = dataset_in_memory(data, 'kelvin')
    temps = dict(ds.temperatures)
    temps['nut'] = dataclasses.replace(temps['nut'],
                                       temperature_c=temps['nut'].temperature_c + 273.15)
    with pytest.raises(DatasetError, match=r'kelvin: /axis/temperature/nut: temperatures '
                       r'2\d\d\.\d+\.\.2\d\d\.\d+ degC .*-50\.\.200 degC.*not K'):
        observations_from_dataset(dataclasses.replace(ds, temperatures=temps), machine)


def test_simulation_check_takes_sweeps_with_other_targets(machine, data):  # noqa: ANN001
    """A sweep without one target (valid data) was refused by simulated_objective."""
    ds = dataset_in_memory(data, 'full')
    sweeps = list(ds.sweeps)
    k = 2
    sweeps[k] = dataclasses.replace(sweeps[k], target_m=np.delete(sweeps[k].target_m, 5),
                                    deviation_um=np.delete(sweeps[k].deviation_um, 5))
    full = observations_from_dataset(ds, machine)
    gap = observations_from_dataset(dataclasses.replace(ds, sweeps=tuple(sweeps)), machine)
    assert gap.targets_m[k].size == full.targets_m[0].size - 1
    fit = cal.Fit({key: float(getattr(machine.boundary, key)) for key in BOUNDARY_KEYS})
    want = cal.simulated_objective(machine, fit, full)
    got = cal.simulated_objective(machine, fit, gap)
    # the same model errors, one deviation sample fewer
    assert 0.3 < want < 3.0
    assert got == pytest.approx(want, rel=0.02)
