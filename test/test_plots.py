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

"""The simulation plots: the nut sensor drawn without aliasing the strokes."""

from __future__ import annotations

import numpy as np

from ballscrew_thermal.commands.plots import nut_band
from ballscrew_thermal.commands.sim import run_condition
from ballscrew_thermal.core.params import load_conditions, load_machine


def test_nut_band_holds_every_grid_sample_and_its_mean_does_not_alias():
    """Condition 2, 1 h: grid samples of the nut jump by strokes; the band's mean is smooth."""
    cond = load_conditions()['2']
    run = run_condition(cond.apply(load_machine()), cond, [3600.0], dx_m=0.005)
    res = run.result
    lo, mean, hi = nut_band(res, run.trajectory)
    grid = res.sensors_c['nut']  # the shaft under the nut at the grid times (no effects)
    assert np.all(lo - 1e-9 <= grid) and np.all(grid <= hi + 1e-9)
    assert np.all(lo <= mean) and np.all(mean <= hi)

    def wiggle(y):  # largest second difference after the first 5 minutes [K]
        return float(np.abs(np.diff(y[5:], 2)).max())

    assert wiggle(grid) > 0.5       # a stroke seen at random phases: the false oscillation
    assert wiggle(mean) < 0.05      # the mean over the strokes follows the slow warming
    assert 0.2 < float((hi - lo).max()) < 2.0  # the range over one stroke [K]
