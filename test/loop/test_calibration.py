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

"""RSM (Section 3.2) and direct calibration recover Table 3 from plant data."""

from __future__ import annotations

import numpy as np
import pytest

from ballscrew_thermal.core import calibration as cal
from ballscrew_thermal.core.effects import simulate_effects
from ballscrew_thermal.core.response import BOUNDARY_KEYS
from ballscrew_thermal.io.dataset import dataset_in_memory

TABLE3 = (1788.6, 1027.3, 605.7, 67.2)
# the values are recovered within 0.19 % (Table 3) and 0.26 % (moved truth): 2x margin
RTOL = 5e-3


@pytest.fixture(scope='module')
def clean(make_responses):  # noqa: ANN001, ANN201
    return make_responses({}, ('1', '2', '4'), seed=11)


def test_superposition_matches_the_solver(machine, clean):  # noqa: ANN001
    r = clean[0]
    rows = r.component('sources', 67.2, 'full') @ np.array(TABLE3[:3])
    m = machine.with_boundary(**dict(zip(BOUNDARY_KEYS, TABLE3)))
    import dataclasses
    m = dataclasses.replace(m, ambient_c=r.obs.initial_c)
    sensors = {k: v[0] for k, v in r.obs.sensors.items()}
    read, dev = simulate_effects(m, r.obs.trajectory, sensors, r.obs.sweep_t_s,
                                 r.obs.targets_m[0], dx_m=0.005, dt_s=30.0)
    for ch in ('front_bearing', 'nut'):
        ref = read[ch] - r.obs.initial_c
        # 67.2 lies between the interpolation nodes of x4
        assert np.max(np.abs(rows[r.full.slices[ch]] - ref)) < 2e-3
    assert np.max(np.abs(rows[r.full.slices['deviation']] - dev.ravel())) < 0.02


def test_rsm_recovers_table3(clean):  # noqa: ANN001
    res = cal.rsm_calibrate(clean)
    got = [res.optimum.boundary[k] for k in BOUNDARY_KEYS]
    assert np.allclose(got, TABLE3, rtol=RTOL), got
    assert res.r2[-1] > 0.99
    direct = cal.fit(clean)
    got_d = [direct.boundary[k] for k in BOUNDARY_KEYS]
    assert np.allclose(got_d, TABLE3, rtol=RTOL), got_d
    # the optimum, checked by a real simulation, agrees with the superposition
    sim = cal.simulated_objective(clean[0].machine, res.optimum, clean[0].obs)
    assert sim == pytest.approx(res.optimum.per_dataset[0], rel=0.05)


def test_rsm_moves_with_the_truth(machine, make_responses, plant_tools):  # noqa: ANN001
    """A plant with other boundary values is not answered with Table 3."""
    from ballscrew_thermal.core import plant
    from ballscrew_thermal.core.params import load_conditions
    from ballscrew_thermal.core.response import observations_from_dataset, Responses
    settings, short = plant_tools
    truth = machine.with_boundary(q_front_w_per_m2=2200.0, q_rear_w_per_m2=1300.0,
                                  q_nut_w_per_m2=800.0, h_forced_w_per_m2_k=85.0)
    conds = load_conditions()
    resp = []
    for i, n in enumerate(('1', '2', '4')):
        data = plant.run_plant(truth, short(conds[n]), {}, seed=20 + i, settings=settings)
        resp.append(Responses(machine, observations_from_dataset(dataset_in_memory(data),
                                                                 machine)))
    res = cal.rsm_calibrate(resp)
    got = [res.optimum.boundary[k] for k in BOUNDARY_KEYS]
    assert np.allclose(got, (2200.0, 1300.0, 800.0, 85.0), rtol=RTOL), got
    assert res.r2[-1] > 0.99
    got_d = [cal.fit(resp).boundary[k] for k in BOUNDARY_KEYS]
    assert np.allclose(got_d, (2200.0, 1300.0, 800.0, 85.0), rtol=RTOL), got_d
