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
Write the paper's measured figures (Li et al., Sections 4.2 and 5) as data sets.

The paper gives no time series, only these figures (PAPER below); the
shapes in time and the values between them are assumptions (the constants after
PAPER), said
again in each ``dataset.yaml``. Run from the repository root:
``python -m benchmarks.paper_measured`` (writes ``ballscrew_thermal/config/paper_measured``).
"""

from __future__ import annotations

from pathlib import Path
import shutil

import numpy as np

from ballscrew_thermal.core.duty import Trajectory
from ballscrew_thermal.core.params import load_conditions
from ballscrew_thermal.io.dataset import write_dataset

#: The paper's numbers: nut rise [K] at the end of each condition (Section 4.2:
#: "about 3 degC under working condition 1 to 4 ... 2 degC under working
#: condition 5"); deviation at x = 0.8 m [um] (condition 2: "about 88 um
#: eventually", after 3 h; condition 5: "more than 80 um after 1.5 h").
PAPER = {'nut_rise_c': {'1': 3.0, '2': 3.0, '3': 3.0, '4': 3.0, '5': 2.0},
         'deviation_0p8_um': {'2': 88.0, '5': 80.0}}
#: Assumptions: first-order rise in time with this time constant (the paper:
#: "after about 3 h, the positioning deviations were basically unchanged",
#: 1 - exp(-3) = 95 %); deviation exactly linear in the distance of the nut
#: mid-length from the fixed front bearing, s = 0.52 + x (the paper: curves
#: near-linear in position; "the position at the front bearing is considered 0,
#: and its positioning deviation is treated as 0"); the
#: ambient constant at Table 3's 20 degC; sampling (nut every 60 s, sweeps
#: every 30 min at x = 0, 0.2, ..., 0.8 m); joint states are the commanded
#: motion of Table 5 at its reversals (exact for the piecewise-linear motion).
TAU_S = 3600.0
AMBIENT_C = 20.0
EPOCH_S = 1767254400.0
TARGETS_M = np.array([0.0, 0.2, 0.4, 0.6, 0.8])
S0_M = 0.46 + 0.06  #: screw coordinate of the nut mid-length at x = 0 (docs/data_contract.md)


def shape(t_s: np.ndarray, end_s: float) -> np.ndarray:
    """Rise normalised to 1 at the end of the condition (assumed first order)."""
    return (1.0 - np.exp(-t_s / TAU_S)) / (1.0 - np.exp(-end_s / TAU_S))


def write(root: Path) -> None:
    """Write cond1..cond5 under ``root``."""
    for name, cond in load_conditions().items():
        if name not in PAPER['nut_rise_c']:
            continue
        traj = Trajectory.from_condition(cond)
        end = float(traj.end_s)
        t = np.arange(0.0, end + 1e-9, 60.0)
        nut = AMBIENT_C + PAPER['nut_rise_c'][name] * shape(t, end)
        temps = {'nut': (EPOCH_S + t, np.round(nut, 2), np.full(t.size, 0.25)),
                 'ambient_1': (EPOCH_S + t, np.full(t.size, AMBIENT_C), np.zeros(t.size))}
        sweep_t = np.arange(0.0, end + 1e-9, 1800.0)
        if name in PAPER['deviation_0p8_um']:
            dev = PAPER['deviation_0p8_um'][name] * shape(sweep_t, end)[:, None] * (
                (S0_M + TARGETS_M[None, :]) / (S0_M + 0.8))
            sweeps = (np.repeat(EPOCH_S + sweep_t, TARGETS_M.size),
                      np.tile(TARGETS_M, sweep_t.size), np.round(dev, 1).ravel())
            dev_text = (f'deviation at 0.8 m {PAPER["deviation_0p8_um"][name]:g} um at the end '
                        '(paper)')
        else:  # only the cold sweep at t = 0, zero by the contract's definition
            sweeps = (np.full(TARGETS_M.size, EPOCH_S), TARGETS_M, np.zeros(TARGETS_M.size))
            dev_text = ('no deviation figure in the paper for this condition: only the '
                        'cold sweep at t = 0 (zero by definition)')
        out = root / f'cond{name}'
        if out.exists():
            shutil.rmtree(out)
        write_dataset(
            out, joint_stamp_s=EPOCH_S + traj.t_s, position_m=traj.x_m, velocity_m_per_s=None,
            temperatures=temps, sweeps=sweeps, machine_file='config/dk1200_x_axis.yaml',
            description=(
                f'Reconstruction of the measured figures of Li et al. (Sections 4.2, 5), '
                f'condition {name}: {cond.description}. From the paper: nut temperature '
                f'rise {PAPER["nut_rise_c"][name]:g} degC at the end; {dev_text}. Assumed: a '
                f'first-order rise in time (tau {TAU_S:g} s) through those end values, '
                'deviation linear in the distance of the nut mid-length (0.52 + x) from '
                'the fixed front bearing, ambient 20 degC constant, the nut sensor '
                'every 60 s (variance 0.25 degC^2: the paper says "about"), sweeps every '
                '30 min at 0, 0.2, ..., 0.8 m, joint states = the commanded motion at its '
                'reversals. No bearing temperatures: the paper gives none as numbers '
                '(only that the model is higher than the housing sensors).'))
        print(f'wrote {out}')


if __name__ == '__main__':
    write(Path(__file__).resolve().parents[1] / 'ballscrew_thermal' / 'config' / 'paper_measured')
