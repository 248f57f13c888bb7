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

"""The paper's measured figures as a data set (paper_measured/) and what Table 3 misses."""

from __future__ import annotations


import numpy as np
import pytest

from ballscrew_thermal.core import calibration as cal
from ballscrew_thermal.core.params import default_config
from ballscrew_thermal.core.response import BOUNDARY_KEYS, observations_from_dataset, Responses
from ballscrew_thermal.io.dataset import load_dataset

ROOT = default_config('paper_measured')
TABLE3 = cal.Fit(dict(zip(BOUNDARY_KEYS, (1788.6, 1027.3, 605.7, 67.2))))


@pytest.mark.parametrize('name, nut_c, dev_um', [('2', 3.0, 88.0), ('5', 2.0, 80.0)])
def test_table3_misses_the_measured_rise(machine, name, nut_c, dev_um):  # noqa: ANN001
    resp = Responses(machine, observations_from_dataset(load_dataset(ROOT / f'cond{name}'),
                                                        machine, 5.0))
    rows = cal.predict_rows(resp, TABLE3)
    full = resp.full
    nut, dev = full.slices['nut'], full.slices['deviation']
    # the data set holds the paper's end values (Section 4.2) ...
    assert full.values[nut][-1] == pytest.approx(nut_c, abs=0.01)
    last = full.times_s[dev] == full.times_s[dev].max()
    at_08 = last & np.isclose(full.dev_x, 0.8)
    assert full.values[dev][at_08][0] == pytest.approx(dev_um, abs=0.1)
    # ... and Table 3 taken literally falls far short of the deviation (lead: 24.7 um in
    # condition 2), and of the nut rise in condition 2 (lead: 0.8 K); in condition 5 the
    # nut ends on the region the 300-400 mm segment heated and reads close to the 2 K
    assert rows[dev][at_08][0] < 0.45 * dev_um
    if name == '2':
        assert rows[dev][at_08][0] == pytest.approx(24.7, abs=1.5)
        assert rows[nut][-1] == pytest.approx(0.8, abs=0.25)
    else:
        assert abs(rows[nut][-1] - nut_c) < 0.5
