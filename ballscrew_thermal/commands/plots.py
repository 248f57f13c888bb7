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
display and importing the package stays cheap. Figures are saved at
:data:`DPI` with legends of at least 8 pt; temperature differences are in K.

The nut sensor moves with the nut: a stroke takes seconds, the model's
output grid is a minute, so a trace sampled on that grid aliases the
strokes into a slow false oscillation. The sensor plot draws the nut as the
range and the mean of the shaft temperature under the nut over the
positions it passed between two grid times (sampled every
:data:`NUT_SAMPLE_S`), not as grid samples.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ballscrew_thermal.commands.sim import ConditionRun
    from ballscrew_thermal.core.duty import Trajectory
    from ballscrew_thermal.core.solver import SimulationResult

#: Resolution of the saved figures [dots per inch].
DPI = 150
#: Smallest legend font [pt].
LEGEND_PT = 9
#: Sampling of the nut position between two output times [s] (a stroke is several seconds).
NUT_SAMPLE_S = 0.5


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
        ax.legend(fontsize=LEGEND_PT)
    fig.suptitle(title)
    fig.savefig(out / 'temperature_deviation.png', dpi=DPI)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 4.5), constrained_layout=True)
    hours = res.t_s / 3600.0
    for k, (name, series) in enumerate(run.sensors_c.items()):
        if name == 'nut' and run.trajectory is not None:
            lo, mean, hi = nut_band(res, run.trajectory)
            ax.fill_between(hours, lo, hi, color=f'C{k}', alpha=0.25, lw=0,
                            label='nut: range over the strokes')
            ax.plot(hours, mean, color=f'C{k}', label='nut: mean over the strokes')
            continue
        ax.plot(hours, series, color=f'C{k}', label=name.replace('_', ' '))
    ax.set(xlabel='time [h]', ylabel='model temperature [degC]',
           title='Model sensor readings (shaft under bearing / nut, effects applied)')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=LEGEND_PT)
    fig.savefig(out / 'sensors.png', dpi=DPI)
    plt.close(fig)
    return ['temperature_deviation.png', 'sensors.png']


def nut_band(res: SimulationResult, trajectory: Trajectory,
             sample_s: float = NUT_SAMPLE_S) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Return the least, mean and greatest shaft temperature under the nut [degC].

    For each output time ``t_i``, over the nut positions from ``t_(i-1)`` to
    ``t_i`` sampled every ``sample_s`` (the first output: that one time), on
    the temperature field at ``t_i``: the nut's mean over its length at
    each position, then their minimum, mean and maximum.
    """
    m = res.machine
    length = m.nut.length_m
    faces = res.faces_m
    # integral of the field from the front end to each face: the mean over any interval
    cumulative = np.concatenate((np.zeros((res.t_s.size, 1)), np.cumsum(
        res.temperature_c * np.diff(faces), axis=1)), axis=1)
    lo, mean, hi = (np.empty(res.t_s.size) for _ in range(3))
    for i, t_end in enumerate(res.t_s):
        t_start = res.t_s[i - 1] if i else t_end
        times = np.append(np.arange(t_start, t_end, sample_s), t_end)
        front = m.screw.travel_start_m + trajectory.position_m(times)
        reading = (np.interp(front + length, faces, cumulative[i])
                   - np.interp(front, faces, cumulative[i])) / length
        lo[i], mean[i], hi[i] = reading.min(), reading.mean(), reading.max()
    return lo, mean, hi
