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
Speed and accuracy of both solvers side by side: ``python -m benchmarks.solver``.

Paper condition 1 (3 h) at 1 mm cells: the explicit solver at its largest
stable step against the implicit one at its defaults, both against a
converged run; the cost against cell count and simulated duration.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import Any, Callable, Sequence

import numpy as np

from ballscrew_thermal.commands.progress import bar
from ballscrew_thermal.core.duty import Trajectory
from ballscrew_thermal.core.params import load_conditions, load_machine
from ballscrew_thermal.core.solver import (
    DEFAULT_DT_S, DEFAULT_DX_M, ScrewModel, simulate, SimulationResult)

from benchmarks import make_parser, run


def _best_time(fn: Callable[[], Any], repeat: int) -> tuple[float, Any]:
    best, out = math.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _errors(res: SimulationResult, ref: SimulationResult) -> tuple[float, float]:
    """Max |dT| [K] on the coarse cells and max |dE| [um] at the coarse faces."""
    factor = ref.s_m.size // res.s_m.size
    t_ref = ref.temperature_c.reshape(ref.t_s.size, res.s_m.size, factor).mean(axis=2)
    e_ref = ref.growth_faces_m[:, ::factor]
    return (float(np.abs(res.temperature_c - t_ref).max()),
            float(1e6 * np.abs(res.growth_faces_m - e_ref).max()))


def bench_figures(quick: bool = False) -> dict[str, Any]:
    """Measure the solver figures of ``docs/performance.md``."""
    machine = load_machine()
    cond = load_conditions()['1']
    machine = cond.apply(machine)
    duration = 1800.0 if quick else cond.duration_s
    traj = Trajectory.from_condition(cond)
    times = np.arange(600.0, duration + 1.0, 600.0)
    ref_dx, ref_dt = (0.0005, 2.0) if quick else (0.00025, 0.5)
    t_ref, ref = _best_time(lambda: simulate(machine, traj, times, dx_m=ref_dx, dt_s=ref_dt), 1)
    t_imp, imp = _best_time(lambda: simulate(machine, traj, times), 5)
    explicit_model = ScrewModel(machine, solver='explicit', dx_m=DEFAULT_DX_M)
    t_exp, exp = _best_time(lambda: simulate(machine, traj, times, solver='explicit'), 1)
    imp_dt, imp_de = _errors(imp, ref)
    exp_dt, exp_de = _errors(exp, ref)
    cells, cell_cost = [], []
    for dx in bar([0.004, 0.002, 0.001, 0.0005, 0.00025], 'cell size'):
        t, _ = _best_time(lambda: simulate(machine, traj, [duration], dx_m=dx), 3)
        cells.append(int(round(machine.screw.length_m / dx)))
        cell_cost.append(t)
    durations, dur_cost = [], []
    for frac in (0.125, 0.25, 0.5, 1.0):
        t, _ = _best_time(lambda: simulate(machine, traj, [duration * frac]), 3)
        durations.append(duration * frac)
        dur_cost.append(t)

    def linear(x: list[float], y: list[float]) -> dict[str, float]:
        slope, icpt = np.polyfit(x, y, 1)
        fit = icpt + slope * np.asarray(x)
        return {'intercept_s': float(icpt), 'per_unit_s': float(slope),
                'max_rel_dev': float(np.max(np.abs(fit - y) / np.asarray(y))),
                'loglog_slope': float(np.polyfit(np.log(x), np.log(y), 1)[0])}

    return {
        'condition': '1', 'duration_s': duration, 'dx_m': DEFAULT_DX_M,
        'implicit_s': t_imp, 'implicit_dt_s': DEFAULT_DT_S,
        'explicit_s': t_exp, 'explicit_dt_s': explicit_model.dt_s,
        'speedup': t_exp / t_imp,
        'max_abs_dT_K': imp_dt, 'max_abs_dE_um': imp_de,
        'explicit_max_abs_dT_K': exp_dt, 'explicit_max_abs_dE_um': exp_de,
        'reference': {'dx_m': ref_dx, 'dt_s': ref_dt, 'seconds': t_ref},
        'energy_residual': (imp.energy['heat_in_j'] - imp.energy['convected_j']
                            - imp.energy['stored_j']) / imp.energy['heat_in_j'],
        'cost_vs_cells': {'cells': cells, 'seconds': cell_cost, **linear(cells, cell_cost)},
        'cost_vs_duration': {'duration_s': durations, 'seconds': dur_cost,
                             **linear(durations, dur_cost)},
    }


def cmd_bench(args: argparse.Namespace) -> int:
    """Print the figures, as a table or one JSON object."""
    fig = bench_figures(quick=args.quick)
    if args.json:
        print(json.dumps(fig, indent=1))
        return 0
    print(f"solver bench: condition {fig['condition']}, {fig['duration_s']:g} s simulated, "
          f"{fig['dx_m'] * 1e3:g} mm cells, against a converged run "
          f"(dx {fig['reference']['dx_m'] * 1e3:g} mm, dt {fig['reference']['dt_s']:g} s)")
    print(f"{'solver':10} {'dt [s]':>10} {'wall [s]':>10} {'max|dT| [K]':>12} "
          f"{'max|dE| [um]':>13}")
    print(f"{'explicit':10} {fig['explicit_dt_s']:10.4g} {fig['explicit_s']:10.3f} "
          f"{fig['explicit_max_abs_dT_K']:12.4f} {fig['explicit_max_abs_dE_um']:13.4f}")
    print(f"{'implicit':10} {fig['implicit_dt_s']:10.4g} {fig['implicit_s']:10.4f} "
          f"{fig['max_abs_dT_K']:12.4f} {fig['max_abs_dE_um']:13.4f}")
    print(f"speedup implicit vs explicit: {fig['speedup']:.0f}x; "
          f"energy residual {fig['energy_residual']:.1e}")
    c, d = fig['cost_vs_cells'], fig['cost_vs_duration']
    print('cost vs cells:    ' + ', '.join(f'{n}: {t * 1e3:.1f} ms'
                                           for n, t in zip(c['cells'], c['seconds'])))
    print(f"  linear fit {c['intercept_s'] * 1e3:.1f} ms + {c['per_unit_s'] * 1e6:.2f} us "
          f"per cell, largest deviation from it {c['max_rel_dev']:.0%}")
    print('cost vs duration: ' + ', '.join(f'{n / 3600:g} h: {t * 1e3:.1f} ms'
                                           for n, t in zip(d['duration_s'], d['seconds'])))
    print(f"  linear fit {d['intercept_s'] * 1e3:.1f} ms + {d['per_unit_s'] * 3.6e6:.2f} ms "
          f"per simulated hour, largest deviation from it {d['max_rel_dev']:.0%}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Parser of ``python -m benchmarks.solver``."""
    b = make_parser('solver',
                    'Paper condition 1 (3 h) at 1 mm cells: explicit at its largest stable '
                    'step vs implicit at its defaults, both against a converged run; cost '
                    'against cell count and duration.', '--quick', '--json')
    b.add_argument('--json', action='store_true', help='print one JSON object')
    b.add_argument('--quick', action='store_true',
                   help='shorter runs (30 min simulated) for a smoke test')
    return b


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``python -m benchmarks.solver``; return the exit code."""
    return run(build_parser(), cmd_bench, argv)


if __name__ == '__main__':
    sys.exit(main())
