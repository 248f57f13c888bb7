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
Plots a person reads at a glance, in the form of the paper's Figs. 10-11.

matplotlib is imported lazily with the Agg backend, so nothing here needs a
display and importing the package stays cheap.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ballscrew_thermal.commands.sim import ConditionRun


def pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def plot_simulation(run: ConditionRun, targets_m: np.ndarray, out: Path,
                    title: str = '') -> list[str]:
    """Write temperature / deviation (Fig. 10-11 style) and sensor plots; return names."""
    plt = pyplot()
    res, pick = run.result, run.pick
    m = res.machine
    fig, (ax_t, ax_d) = plt.subplots(1, 2, figsize=(12, 4.6), constrained_layout=True)
    colours = plt.cm.viridis(np.linspace(0.1, 0.9, len(pick)))
    for i, c in zip(pick, colours):
        label = f'{res.t_s[i] / 3600:g} h'
        ax_t.plot(1e3 * res.s_m, res.temperature_c[i], color=c, label=label)
        ax_d.plot(1e3 * targets_m, run.deviation_um[i], 'o-', color=c, ms=3,
                  label=label)
    start, ln = m.screw.travel_start_m, m.nut.length_m
    ax_t.axvspan(1e3 * start, 1e3 * (start + m.screw.travel_m + ln), color='0.92', zorder=0,
                 label='nut travel')
    ax_t.set(xlabel='screw coordinate s [mm] (0: fixed front bearing)',
             ylabel='temperature [degC]', title='(a) temperature along the screw')
    ax_d.set(xlabel='axis coordinate x [mm]', ylabel='positioning deviation [um]',
             title='(b) positioning deviation (growth at the nut mid-length)')
    for ax in (ax_t, ax_d):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.savefig(out / 'temperature_deviation.png', dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    for name, series in run.sensors_c.items():
        ax.plot(res.t_s / 3600.0, series, label=name.replace('_', ' '))
    ax.set(xlabel='time [h]', ylabel='model temperature [degC]',
           title='Model sensor readings (shaft under bearing / nut, effects applied)')
    ax.grid(alpha=0.3)
    ax.legend()
    fig.savefig(out / 'sensors.png', dpi=110)
    plt.close(fig)
    return ['temperature_deviation.png', 'sensors.png']
