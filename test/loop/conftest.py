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
Shared plant data for the loop tests.

To keep the tier short the data sets are shortened (each condition runs
1.5 h, then rests 0.5 h) and the plant runs at 2 mm / 15 s, still finer
than the model under test (5 mm / 30 s).
"""

from __future__ import annotations

import dataclasses

import pytest

from ballscrew_thermal.core import plant
from ballscrew_thermal.core.params import load_conditions, load_machine
from ballscrew_thermal.core.response import observations_from_dataset, Responses
from ballscrew_thermal.io.dataset import dataset_in_memory

SETTINGS = plant.PlantSettings(dx_m=0.002, dt_s=15.0)
TRAIN, TEST = ('1', '2', '4'), ('3',)


def short(condition, seconds: float = 5400.0):  # noqa: ANN001, ANN201
    """Shorten a condition to ``seconds`` (segments scaled in proportion)."""
    scale = seconds / condition.duration_s
    segs = tuple(dataclasses.replace(s, duration_s=s.duration_s * scale)
                 for s in condition.segments)
    return dataclasses.replace(condition, segments=segs)


@pytest.fixture(scope='session')
def plant_tools():  # noqa: ANN201
    """Give the tier's plant settings and condition shortener (no import of conftest)."""
    return SETTINGS, short


@pytest.fixture(scope='session')
def machine():  # noqa: ANN201
    """Load the DK-1200 X axis with Table 3 values (the plant truth)."""
    return load_machine()


@pytest.fixture(scope='session')
def make_responses(machine):  # noqa: ANN001, ANN201
    """Build model responses of plant data sets: f(effects, conditions, seed)."""
    conditions = load_conditions()

    def build(effects, names, seed=0):  # noqa: ANN001, ANN202
        out = []
        for i, n in enumerate(names):
            data = plant.run_plant(machine, short(conditions[n]), effects, seed=seed + i,
                                   settings=SETTINGS)
            obs = observations_from_dataset(dataset_in_memory(data, f'cond{n}'), machine)
            out.append(Responses(machine, obs))
        return out

    return build
