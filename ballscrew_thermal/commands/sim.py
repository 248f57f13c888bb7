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
Subcommands ``simulate`` and ``reproduce`` (the paper's model).

``simulate`` writes ``summary.json`` and plots like the paper's Figs. 10-11;
``reproduce`` prints the comparison with the paper's reported figures.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
import sys
import time
from typing import Any

import numpy as np

from ballscrew_thermal.commands import add_command
from ballscrew_thermal.commands.argtypes import positive_float, time_list
from ballscrew_thermal.commands.deviation import DEVIATION_TARGETS_M, moving_range_mask
from ballscrew_thermal.core import effects
from ballscrew_thermal.core.duty import Trajectory
from ballscrew_thermal.core.errors import ParameterError
from ballscrew_thermal.core.params import (
    check_cell_size, check_condition, Condition, default_config, load_conditions, load_machine,
    MachineModel)
from ballscrew_thermal.core.solver import (
    DEFAULT_DT_S, DEFAULT_DX_M, Grid, ScrewModel, simulate, SimulationResult)

TIME_SERIES_STEP_S = 60.0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``simulate`` and ``reproduce``."""
    p = add_command(sub, 'simulate', 'simulate a working condition, write summary and plots',
                    'Simulate a working condition of the paper (Tables 4-5) or of a conditions '
                    'file; write DIR/summary.json and PNG plots.',
                    '--condition 2 --out out/condition_2',
                    '--condition 5 --times 0.5h,1h,1.5h --solver explicit --out out/c5')
    p.add_argument('--condition', required=True, help='condition name, e.g. 2 or B')
    _add_model_args(p)
    p.add_argument('--times', type=time_list, default=None,
                   help='output times in seconds, comma separated, or with an h/min suffix '
                   '(e.g. 1800,3600 or 0.5h,1h); default: every 1800 s and the end')
    p.add_argument('--out', required=True, type=Path, help='output directory')
    p.add_argument('--no-plots', action='store_true', help='write summary.json only')
    p.add_argument('--progress', action=argparse.BooleanOptionalAction, default=None,
                   help='progress bar (default: when stderr is a terminal)')
    p.set_defaults(func=cmd_simulate)

    r = add_command(sub, 'reproduce', "compare with the paper's reported figures",
                    'Run conditions 1-5, A and B with Tables 1-3 taken literally and print '
                    'them beside the figures the paper reports.', '', '--json')
    r.add_argument('--config', type=Path, default=None, help='machine parameter file')
    r.add_argument('--json', action='store_true', help='print one JSON object')
    r.set_defaults(func=cmd_reproduce)


def _add_model_args(p: argparse.ArgumentParser) -> None:
    p.add_argument('--config', type=Path, default=None,
                   help='machine parameter file (default: the shipped dk1200_x_axis.yaml)')
    p.add_argument('--conditions', type=Path, default=None,
                   help='working conditions file (default: the shipped working_conditions.yaml)')
    p.add_argument('--solver', choices=('implicit', 'explicit'), default='implicit',
                   help='implicit: Crank-Nicolson, any step (default); explicit: Eq 28 '
                   'literally, steps up to the stability limit')
    p.add_argument('--dx', type=positive_float, default=DEFAULT_DX_M, help='cell size [m]')
    p.add_argument('--dt', type=positive_float, default=None,
                   help=f'time step [s] (implicit default {DEFAULT_DT_S:g}; explicit: largest '
                   'stable)')
    p.add_argument('--boundary', choices=('after', 'before'), default='after',
                   help='Table 3 boundary values after (default) or before optimisation')


def resolve_condition(args: argparse.Namespace) -> tuple[MachineModel, Condition]:
    """Load machine and condition named by the arguments, overrides applied."""
    machine = load_machine(args.config)
    conditions = load_conditions(args.conditions)
    if args.condition not in conditions:
        raise ParameterError(
            f'--condition: {args.condition!r} is not in '
            f'{args.conditions or default_config("working_conditions.yaml")} '
            f'(known: {", ".join(conditions)})')
    cond = conditions[args.condition]
    if getattr(args, 'boundary', 'after') == 'before':
        if machine.boundary_before_optimisation is None:
            raise ParameterError(f'{args.config}: boundary_before_optimisation: missing key')
        machine = dataclasses.replace(machine, boundary=machine.boundary_before_optimisation)
    check_condition(cond, machine, f'{args.conditions or "working_conditions.yaml"}: ')
    return cond.apply(machine), cond


@dataclasses.dataclass(frozen=True)
class ConditionRun:
    """A simulated condition: the field, and the outputs with the machine's effects."""

    result: SimulationResult        #: temperature and screw growth on the 60 s grid
    pick: np.ndarray                #: indices of the output times in ``result.t_s``
    sensors_c: dict[str, np.ndarray]  #: sensor readings (``sensor_lag`` applied)
    deviation_um: np.ndarray        #: (times, DEVIATION_TARGETS_M) incl. ``structure_growth``
    trajectory: Trajectory | None = None  #: the nut motion (the plots sample it densely)


def run_condition(machine: MachineModel, cond: Condition, out_times: list[float], *,
                  solver: str = 'implicit', dx_m: float = DEFAULT_DX_M,
                  dt_s: float | None = None, progress: bool | None = False) -> ConditionRun:
    """Simulate a condition, effects included, on a 60 s grid holding the output times."""
    end = max(out_times)
    grid = np.arange(0.0, end + 1e-9, TIME_SERIES_STEP_S)
    times = np.unique(np.concatenate((grid[1:], out_times)))
    times = times[times >= 0.0]
    traj = Trajectory.from_condition(cond)
    kw = effects.model_kwargs(machine, traj, Grid.from_dx(machine.screw.length_m, dx_m).faces_m)
    ambient = kw.pop('ambient')
    model = ScrewModel(machine, solver=solver, dx_m=dx_m, dt_s=dt_s, **kw)
    res = simulate(machine, traj, times, model=model, ambient=ambient, progress=progress)
    sensors, dev = effects.apply_outputs(
        machine, traj, {k: (res.t_s, v) for k, v in res.sensors_c.items()}, res.t_s,
        DEVIATION_TARGETS_M, res.deviation_um(DEVIATION_TARGETS_M))
    return ConditionRun(res, np.searchsorted(times, out_times), sensors, dev, traj)


def summary_dict(run: ConditionRun, cond: Condition, args: argparse.Namespace
                 ) -> dict[str, Any]:
    """Build the ``summary.json`` content (keys documented in ``docs/model.md``)."""
    res, pick = run.result, run.pick
    return {
        'condition': cond.name,
        'description': cond.description,
        'solver': args.solver,
        'dx_m': float(res.s_m[1] - res.s_m[0]),
        'dt_s': args.dt,
        'boundary': dict(res.machine.boundary.__dict__),
        'effects': {k: dict(v) for k, v in res.machine.effects.items()},
        's_m': res.s_m.round(6).tolist(),
        't_s': res.t_s[pick].tolist(),
        'T_C': res.temperature_c[pick].round(5).tolist(),
        'E_um': (1e6 * res.growth_m[pick]).round(4).tolist(),
        'sensors': {k: v[pick].round(5).tolist() for k, v in run.sensors_c.items()},
        'targets_m': DEVIATION_TARGETS_M.tolist(),
        'deviation_um': run.deviation_um[pick].round(4).tolist(),
        'nut_x_m': res.nut_x_m[pick].round(6).tolist(),
        'energy_j': {k: round(v, 3) for k, v in res.energy.items()},
    }


def cmd_simulate(args: argparse.Namespace) -> int:
    """Run ``simulate``."""
    machine, cond = resolve_condition(args)
    check_cell_size(args.dx, machine.screw.length_m, '--dx')
    if args.times is None:
        out_times = sorted({*np.arange(1800.0, cond.duration_s, 1800.0).tolist(),
                            cond.duration_s})
    else:
        out_times = [t for t in args.times if t <= cond.duration_s]
        if len(out_times) < len(args.times):
            raise ParameterError(f'--times: condition {cond.name} lasts only '
                                 f'{cond.duration_s:g} s')
        if max(out_times) < 60.0 < cond.duration_s / 10.0:
            print(f'note: --times are seconds ({", ".join(f"{t:g}" for t in out_times)} s '
                  'after the start); for hours or minutes write e.g. 0.5h,1h or 30min',
                  file=sys.stderr)
    args.out.mkdir(parents=True, exist_ok=True)  # before the run: a bad --out fails at once
    t0 = time.perf_counter()
    run = run_condition(machine, cond, out_times, solver=args.solver, dx_m=args.dx,
                        dt_s=args.dt, progress=args.progress)
    res = run.result
    elapsed = time.perf_counter() - t0
    summary = summary_dict(run, cond, args)
    summary['elapsed_s'] = round(elapsed, 4)
    (args.out / 'summary.json').write_text(json.dumps(summary, indent=1))
    written = ['summary.json']
    if not args.no_plots:
        from ballscrew_thermal.commands.plots import plot_simulation
        written += plot_simulation(run, DEVIATION_TARGETS_M, args.out,
                                   title=f'Condition {cond.name}: {cond.description}')
    last = summary['deviation_um'][-1]
    band = moving_range_mask(res.machine, cond, res.s_m)
    print(f'condition {cond.name}: {len(out_times)} outputs in {elapsed:.3f} s '
          f'({args.solver}); at {out_times[-1]:g} s: peak {res.temperature_c[-1].max():.2f} '
          f'degC, peak in moving range {res.temperature_c[-1][band].max():.2f} degC, '
          f'deviation at 0.8 m {last[-1]:.1f} um')
    print(f'wrote {", ".join(str(args.out / w) for w in written)}')
    return 0


# ------------------------------------------------------------------ reproduce

def cmd_reproduce(args: argparse.Namespace) -> int:
    """Run ``reproduce``."""
    from ballscrew_thermal.commands.paper import reproduction_table, format_table
    table = reproduction_table(args.config)
    print(json.dumps(table, indent=1) if args.json else format_table(table))
    return 0
