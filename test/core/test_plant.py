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

"""Injected plant effects are checked against the machine before anything runs."""

from __future__ import annotations

import pytest

from ballscrew_thermal.cli import main
from ballscrew_thermal.core import plant
from ballscrew_thermal.core.errors import ParameterError
from ballscrew_thermal.core.params import load_machine


@pytest.mark.parametrize('text, message', [
    ('hot_spot:s_m=9', 'hot_spot.s_m = 9 is outside the screw 0..1.8 m'),
    ('hot_spot:s_m=-0.1', 'hot_spot.s_m = -0.1 is outside the screw'),
    ('hot_spot:width_m=0', 'hot_spot.width_m = 0 is outside'),
    ('hot_spot:power_w=1e4', 'hot_spot.power_w = 10000 is outside -50..50 W'),
    ('ambient_drift:rate_c_per_h=1e6', 'ambient_drift.rate_c_per_h = 1e+06 is outside the '
     'plausible -5..5'),
    ('sensor_lag:tau_s=nan', 'sensor_lag.tau_s = nan is outside')])
def test_implausible_effects_are_refused(text, message):  # noqa: ANN001
    with pytest.raises(ParameterError, match=r'--effects\.' + message.replace('.', r'\.')
                       .replace('+', r'\+')):
        plant.check_injected(load_machine(), plant.parse_effects(text))


def test_plant_cli_refuses_a_hot_spot_off_the_screw(tmp_path, capsys):  # noqa: ANN001
    """s_m = 9 on the 1.8 m screw wrote a data set of NaN deviations with exit 0."""
    out = tmp_path / 'pz'
    assert main(['plant', '--condition', '4', '--out', str(out), '--dx-m', '0.02',
                 '--dt-s', '10', '--effects', 'hot_spot:s_m=9']) == 1
    assert 'hot_spot.s_m' in capsys.readouterr().err
    assert not out.exists()


def test_plausible_effects_pass():
    m = load_machine()
    plant.check_injected(m, plant.parse_effects(
        'hot_spot:s_m=1.8,ambient_drift:rate_c_per_h=-5,sensor_lag,motor_heat,'
        'friction_temperature,structure_growth'))
