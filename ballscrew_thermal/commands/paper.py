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
Reproduction of the paper's figures with Tables 1-3 taken literally.

For each condition of Tables 4-5 the model is run as configured (after
optimisation) and compared with what the paper reports (Section 3.3 and
Fig. 9). Where they differ, the single parameter change that would reproduce
the paper's figure is found by root finding on the model, so the docs can
say what would explain the difference rather than guess.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import brentq

from ballscrew_thermal.commands.deviation import DEVIATION_TARGETS_M, moving_range_mask
from ballscrew_thermal.core.duty import Trajectory
from ballscrew_thermal.core.params import Condition, load_conditions, load_machine, MachineModel
from ballscrew_thermal.core.solver import simulate

#: Figures the paper reports for the simulation (Section 3.3, Figs. 9-11).
PAPER = {
    '1': {'peak_moving_c': 36.0},
    '2': {'peak_moving_c': 29.0, 'max_deviation_um': 81.0},
    '3': {'max_deviation_um': 82.0},
}
SEARCH_DX_M = 0.002


def _run(machine: MachineModel, cond: Condition, dx_m: float = 0.001) -> dict[str, float]:
    traj = Trajectory.from_condition(cond)
    res = simulate(machine, traj, [cond.duration_s], dx_m=dx_m)
    band = moving_range_mask(machine, cond, res.s_m)
    dev = res.deviation_um(DEVIATION_TARGETS_M)[-1]
    return {'peak_c': float(res.temperature_c[-1].max()),
            'peak_moving_c': float(res.temperature_c[-1][band].max()),
            'max_deviation_um': float(np.abs(dev).max()),
            'deviation_800_um': float(dev[-1]),
            'front_bearing_c': float(res.sensors_c['front_bearing'][-1]),
            'rear_bearing_c': float(res.sensors_c['rear_bearing'][-1]),
            'nut_c': float(res.sensors_c['nut'][-1])}


def _solve(machine: MachineModel, cond: Condition, key: str, target: float,
           change: str) -> float | None:
    """Value of one change that makes ``key`` hit ``target`` (None if out of reach)."""
    b = machine.boundary

    def variant(v: float) -> MachineModel:
        if change == 'h_forced_w_per_m2_k':
            return machine.with_boundary(h_forced_w_per_m2_k=v)
        if change == 'q_nut_w_per_m2':
            return machine.with_boundary(q_nut_w_per_m2=v)
        return machine.with_boundary(q_front_w_per_m2=v * b.q_front_w_per_m2,
                                     q_rear_w_per_m2=v * b.q_rear_w_per_m2,
                                     q_nut_w_per_m2=v * b.q_nut_w_per_m2)

    def gap(v: float) -> float:
        return _run(variant(v), cond, SEARCH_DX_M)[key] - target

    lo, hi = {'h_forced_w_per_m2_k': (0.5, 500.0), 'q_nut_w_per_m2': (0.0, 1e5),
              'heat_scale': (0.05, 50.0)}[change]
    try:
        return float(brentq(gap, lo, hi, xtol=1e-3, rtol=1e-4))
    except ValueError:
        return None


def reproduction_table(config: Path | None = None) -> dict[str, Any]:
    """Model figures for conditions 1-5, A, B beside the paper's, with explanations."""
    machine = load_machine(config)
    rows: dict[str, Any] = {}
    for name, cond in load_conditions().items():
        m = cond.apply(machine)
        row: dict[str, Any] = {'model': _run(m, cond), 'paper': PAPER.get(name, {})}
        fixes = {}
        for key, target in row['paper'].items():
            fixes[key] = {c: _solve(m, cond, key, target, c)
                          for c in ('h_forced_w_per_m2_k', 'q_nut_w_per_m2', 'heat_scale')}
        row['single_change'] = fixes
        rows[name] = row
    return {'boundary': dict(machine.boundary.__dict__), 'conditions': rows}


def format_table(table: dict[str, Any]) -> str:
    """Markdown table of :func:`reproduction_table`."""
    lines = ['| cond. | peak in moving range [degC] model / paper | max deviation [um] '
             'model / paper | front / rear / nut [degC] | single change reproducing the '
             "paper's figure |", '|---|---|---|---|---|']
    for name, row in table['conditions'].items():
        m, p = row['model'], row['paper']
        peak = f"{m['peak_moving_c']:.1f} / {p.get('peak_moving_c', '-')}"
        dev = f"{m['max_deviation_um']:.1f} / {p.get('max_deviation_um', '-')}"
        sens = f"{m['front_bearing_c']:.1f} / {m['rear_bearing_c']:.1f} / {m['nut_c']:.1f}"
        fixes = []
        for key, by in row['single_change'].items():
            what = 'peak' if key.startswith('peak') else 'deviation'
            parts = []
            if by['h_forced_w_per_m2_k'] is not None:
                parts.append(f"x4 = {by['h_forced_w_per_m2_k']:.1f} W/m2K")
            if by['q_nut_w_per_m2'] is not None:
                parts.append(f"x3 = {by['q_nut_w_per_m2']:.0f} W/m2")
            if by['heat_scale'] is not None:
                parts.append(f"all fluxes x {by['heat_scale']:.2f}")
            fixes.append(f'{what}: ' + (' or '.join(parts) if parts else 'none in range'))
        lines.append(f"| {name} | {peak} | {dev} | {sens} | {'; '.join(fixes) or '-'} |")
    return '\n'.join(lines)
