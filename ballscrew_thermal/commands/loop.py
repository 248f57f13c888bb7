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
Subcommands of the closed loop.

``plant`` writes a synthetic data set, ``calibrate`` runs the RSM of Section
3.2 and the direct fit, ``close-loop`` calibrates, traces the residual to an
effect and reports before and after, ``close-loop-bench`` runs the loop over
plant data sets: with each library effect injected in the library's form
(the fixed cases), or ``--randomised N`` draws of the independent plant of
:mod:`~ballscrew_thermal.core.plant_families`.
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path
import resource
import sys
import tempfile
import time
from typing import Any, Callable, Sequence, TYPE_CHECKING

import numpy as np
import yaml

from ballscrew_thermal.commands import add_command
from ballscrew_thermal.commands.argtypes import positive_float
from ballscrew_thermal.commands.progress import StageBar
from ballscrew_thermal.core import plant
from ballscrew_thermal.core.effects import source_knots
from ballscrew_thermal.core.errors import CalibrationError
from ballscrew_thermal.core.params import (
    check_cell_size, load_conditions, load_machine, machine_to_mapping)
from ballscrew_thermal.core.response import observations_from_dataset, Responses

if TYPE_CHECKING:  # the fits and the loop are imported by the commands that run them
    from ballscrew_thermal.core import calibration as cal

LOG = logging.getLogger(__name__)
MODEL_DX_M = 0.005
MODEL_DT_S = 30.0
#: Evidence of the loop with one training set (nothing to hold out).
IN_SAMPLE = ('one --train set: no cross-validation (leave-one-out needs two); the evidence '
             'is the training objective, which favours extra effects')


def int_at_least(low: int) -> Callable[[str], int]:
    """Return an argparse type: an integer >= ``low``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{text!r} is not an integer') from None
        if value < low:
            raise argparse.ArgumentTypeError(f'{text!r} must be >= {low}')
        return value

    return parse


def effects_help() -> str:
    """Return the plant's effects with their parameters and defaults, for ``--help``."""
    known = {name: dict(zip(spec.params, spec.default)) for name, spec in
             plant.REGISTRY.items() if name != 'unexplained_source'}
    known.update(plant.UNDECLARED)
    return '; '.join(f'{name} (' + ', '.join(f'{k}={v:g}' for k, v in params.items()) + ')'
                     for name, params in known.items())


def register(subparsers: Any) -> None:
    """Add plant, calibrate, close-loop and close-loop-bench."""
    p = add_command(
        subparsers, 'plant', 'write a synthetic data set (plant simulator)',
        'Simulate a working condition on the fine plant model, with injected effects and '
        'measurement noise, and write it as a data set (bag/, deviation.csv, dataset.yaml).',
        '--condition 2 --effects sensor_lag:tau_s=600,hot_spot:s_m=1.0 --seed 3 --out ds2')
    p.add_argument('--condition', required=True, help="working condition ('1'..'5')")
    p.add_argument('--effects', default='',
                   help='injected effects, NAME[:key=value...] comma separated (units in the '
                   f'key names; defaults shown): {effects_help()}')
    p.add_argument('--seed', type=int, default=0, help='seed of the measurement noise (0)')
    p.add_argument('--out', required=True, type=Path, help='data-set directory to write')
    p.add_argument('--machine', type=Path, default=None,
                   help="machine file of the truth (default: the package's DK-1200 X axis)")
    p.add_argument('--dx-m', type=positive_float, default=0.001, help='plant cell size [m]')
    p.add_argument('--dt-s', type=positive_float, default=10.0, help='plant step [s]')
    p.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap',
                   help='bag storage format (default mcap)')
    p.set_defaults(func=run_plant)

    c = add_command(
        subparsers, 'calibrate', 'RSM calibration of x1..x4 (Section 3.2)',
        'Calibrate the boundary values x1..x4 (Eq 35) on data sets by the response surface '
        'of Section 3.2 and by a direct fit; write calibration.json and calibrated.yaml. '
        'A data set without deviation.csv (a recording) is fitted on its temperatures.',
        'ds1 ds2 ds4 --out cal/', 'run1 --out cal/   # a bringup --record run1 --dataset')
    c.add_argument('datasets', nargs='+', type=Path, metavar='DATASET',
                   help='data-set directories (or recorded bag directories)')
    c.add_argument('--out', required=True, type=Path, help='output directory')
    c.add_argument('--machine', type=Path, default=None,
                   help="machine file to calibrate (default: the package's DK-1200 X axis)")
    c.set_defaults(func=run_calibrate)

    loop = add_command(
        subparsers, 'close-loop', 'calibrate, trace the residual, refit',
        'Calibrate on the --train data sets, find the effects that explain what the paper '
        'model misses (cross-validated), and report before and after on the --test sets: '
        'report.json, report.md with plots, model.yaml.',
        '--train ds1 ds2 ds4 --test ds3 ds5 --out loop/',
        '--train run1 --test run2 --out loop/   # recordings: temperatures only')
    loop.add_argument('--train', nargs='+', required=True, type=Path, metavar='DATASET',
                      help='data sets to fit on (two or more for cross-validation)')
    loop.add_argument('--test', nargs='+', required=True, type=Path, metavar='DATASET',
                      help='data sets to score on, not fitted')
    loop.add_argument('--out', required=True, type=Path, help='output directory')
    loop.add_argument('--machine', type=Path, default=None,
                      help="machine file to start from (default: the package's DK-1200 X axis)")
    loop.add_argument('--max-effects', type=int_at_least(0), default=2,
                      help='most effects added to the paper model (default 2)')
    loop.add_argument('--deviation-sigma-um', type=positive_float, default=None,
                      help='uncertainty of the deviation readings [um] (default 0.5)')
    loop.add_argument('--workers', type=int_at_least(1), default=None,
                      help='processes for the candidate fits (default 1)')
    loop.set_defaults(func=run_close_loop)

    b = add_command(
        subparsers, 'close-loop-bench', 'the loop over plant data sets',
        'Run the loop over plant data sets of conditions 1-5 with each case injected '
        '(train 1, 2, 4; test 3, 5) and print the target table.',
        '--cases none,sensor_lag --in-memory')
    b.add_argument('--cases', default='none,ambient_drift,sensor_lag,motor_heat,'
                   'friction_temperature,structure_growth,sensor_lag+structure_growth,hot_spot',
                   help='comma-separated cases; effects of a case joined by +')
    b.add_argument('--seed', type=int, default=1, help='seed of the plant noise (1)')
    b.add_argument('--in-memory', action='store_true',
                   help='skip writing and reading the bags (loop only)')
    b.add_argument('--workers', type=int_at_least(1), default=None,
                   help='processes for the candidate fits (default 1)')
    b.add_argument('--randomised', type=int_at_least(1), default=0, metavar='N',
                   help="run N draws of the plant's effect families (forms and parameters "
                   "drawn at random, not the library's) instead of the fixed cases")
    b.add_argument('--json', action='store_true',
                   help='with --randomised: print one JSON object (draws, right, cases)')
    b.set_defaults(func=run_bench)


# ----------------------------------------------------------------- helpers

def _responses(paths: Sequence[Path], machine: Any, deviation_sigma_um: float | None = None,
               progress: Callable[[str], None] | None = None) -> list[Responses]:
    from ballscrew_thermal.io.dataset import load_dataset
    out = []
    for path in paths:
        if progress is not None:
            progress(f'reading {path}')
        obs = observations_from_dataset(load_dataset(path), machine, deviation_sigma_um)
        out.append(Responses(machine, obs, dx_m=MODEL_DX_M, dt_s=MODEL_DT_S))
    return out


def channels_used(resp: Sequence[Responses]) -> dict[str, list[str]]:
    """Return the measured channels each data set contributes to the fit, by data set."""
    return {str(r.obs.name): list(r.full.slices) for r in resp}


def _note_channels(resp: Sequence[Responses], out: dict[str, Any]) -> None:
    """Put the channels used (and data sets without a deviation) into ``out``; print them."""
    out['channels'] = channels_used(resp)
    out['deviation_not_measured'] = [name for name, chans in out['channels'].items()
                                     if 'deviation' not in chans]
    for name, chans in out['channels'].items():
        print(f'{name}: channels {", ".join(chans)}'
              + ('; the deviation was not measured (no deviation.csv): temperatures only'
                 if name in out['deviation_not_measured'] else ''))


def run_plant(args: argparse.Namespace) -> int:
    """Write one plant data set."""
    from ballscrew_thermal.io.dataset import write_dataset
    machine = load_machine(args.machine)
    check_cell_size(args.dx_m, machine.screw.length_m, '--dx-m')
    conditions = load_conditions()
    if args.condition not in conditions:
        raise CalibrationError(f'--condition: {args.condition!r} is not one of '
                               f'{", ".join(conditions)}')
    data = plant.run_plant(machine, conditions[args.condition], plant.parse_effects(
        args.effects), seed=args.seed, settings=plant.PlantSettings(dx_m=args.dx_m,
                                                                    dt_s=args.dt_s))
    write_dataset(args.out, storage=args.storage, **data)
    print(f'wrote {args.out}')
    return 0


def run_calibrate(args: argparse.Namespace) -> int:
    """RSM and direct calibration; writes calibration.json and calibrated.yaml."""
    from ballscrew_thermal.core import calibration as cal
    machine = load_machine(args.machine)
    progress = StageBar(len(args.datasets) + 3, 'calibrate')
    resp = _responses(args.datasets, machine, progress=progress)
    t0 = time.perf_counter()
    progress('response surface (RSM)')
    rsm = cal.rsm_calibrate(resp)
    progress('direct fit')
    direct = cal.fit(resp)
    progress('both optima simulated')
    checked = {name: [cal.simulated_objective(machine, f, r.obs, dx_m=MODEL_DX_M,
                                              dt_s=MODEL_DT_S) for r in resp]
               for name, f in (('rsm', rsm.optimum), ('direct', direct))}
    progress.close()
    best = rsm.optimum if sum(checked['rsm']) <= sum(checked['direct']) else direct
    out = {
        'datasets': [str(p) for p in args.datasets],
        'rsm': {'params': dict(rsm.optimum.boundary), 'r2': list(rsm.r2),
                'regions': [list(map(list, b)) for b in rsm.boxes],
                'surface_at_optimum': rsm.surface_value,
                'objective_superposition': rsm.optimum.objective,
                'objective_simulated': checked['rsm'], 'model_runs': rsm.evaluations},
        'direct': {'params': dict(direct.boundary), 'objective': direct.objective,
                   'objective_simulated': checked['direct']},
        'difference_percent': {k: 100.0 * (rsm.optimum.boundary[k] / direct.boundary[k] - 1.0)
                               for k in direct.boundary},
        'table3_after': {'q_front_w_per_m2': 1788.6, 'q_rear_w_per_m2': 1027.3,
                         'q_nut_w_per_m2': 605.7, 'h_forced_w_per_m2_k': 67.2},
        'inputs': sorted({f'{r.obs.name}: {n}' for r in resp for n in r.obs.notes}),
        'seconds': time.perf_counter() - t0,
    }
    _note_channels(resp, out)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / 'calibration.json').write_text(json.dumps(out, indent=2), encoding='utf8')
    _write_model(args.out / 'calibrated.yaml', best.machine(machine))
    print(json.dumps({'rsm': out['rsm']['params'], 'direct': out['direct']['params']},
                     indent=1))
    return 0


def _write_model(path: Path, machine: Any) -> None:
    with path.open('w', encoding='utf8') as stream:
        stream.write('# machine model written by ballscrew-thermal (effects included)\n')
        yaml.safe_dump(machine_to_mapping(machine), stream, sort_keys=False)


def run_close_loop(args: argparse.Namespace) -> int:
    """Run the loop; write report.json, report.md and model.yaml (the final model)."""
    from ballscrew_thermal.core import diagnosis
    machine = load_machine(args.machine)
    progress = StageBar(len(args.train) + len(args.test) + 2, 'close-loop')
    train = _responses(args.train, machine, args.deviation_sigma_um, progress)
    test = _responses(args.test, machine, args.deviation_sigma_um, progress)
    progress('calibration, candidate effects, refit')
    report, base, final = diagnosis.close_loop(train, test, args.max_effects, args.workers,
                                               progress.note)
    progress('report and plots')
    report['train'] = [str(p) for p in args.train]
    report['test'] = [str(p) for p in args.test]
    _note_channels(train + test, report)
    if len(train) < 2:
        report['evidence_note'] = IN_SAMPLE
        for e in report['effects']:
            e['evidence'] = e['evidence'].replace('cross-validated', 'training')
        print(f'note: {IN_SAMPLE}')
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / 'report.json').write_text(json.dumps(report, indent=2), encoding='utf8')
    _write_model(args.out / 'model.yaml', final.machine(machine))
    write_report_md(args.out, report, train + test, base, final)
    progress.close()
    print(f"verdict: {report['verdict']}; effects: "
          f"{', '.join(e['name'] for e in report['effects']) or 'none'}")
    for f in report['findings']:
        print(f'finding: {finding_text(f)}')
    return 0


#: Units of parameters by the ending of their names, longest ending first.
UNITS = (('_w_per_m2_k', 'W/(m^2 K)'), ('_w_per_m2', 'W/m^2'), ('_w_per_k', 'W/K'),
         ('_um_per_m2_k', 'um/(m^2 K)'), ('_um_per_m_k', 'um/(m K)'), ('_um_per_m', 'um/m'),
         ('_um_per_k', 'um/K'),
         ('_c_per_h', 'K/h'), ('_per_k', '1/K'), ('_w', 'W'), ('_s', 's'), ('_c', 'K'),
         ('_m', 'm'))
#: Names of x1..x4 in words.
BOUNDARY_WORDS = {'q_front_w_per_m2': 'x1, front bearing heat flux',
                  'q_rear_w_per_m2': 'x2, rear bearing heat flux',
                  'q_nut_w_per_m2': 'x3, nut heat flux',
                  'h_forced_w_per_m2_k': 'x4, forced convection coefficient'}


def unit_of(name: str) -> str:
    """Return the unit of a parameter from the ending of its name ('1' where it has none)."""
    for end, unit in UNITS:
        if name.endswith(end):
            return unit
    return '1'


def _pm(value: float, err: float | None) -> str:
    if err is None or not np.isfinite(err):
        return f'{value:.4g}'
    return f'{value:.4g} +- {err:.2g}'


def finding_text(f: dict[str, Any]) -> str:
    """One finding in words."""
    param = f['param']
    unit = unit_of(param)
    what = BOUNDARY_WORDS.get(param, param)
    if f['kind'] == 'at_bound' and 'widened_value' in f:
        lo, hi = f['widened_box']
        return (f"{what} ended on the {f['side']} bound {f['bound']:g} {unit} of the "
                f'calibration box; refitted in the widened box {lo:.4g}..{hi:.4g} {unit}: '
                f"{_pm(f['widened_value'], f['widened_stderr'])} {unit}")
    if f['kind'] == 'at_bound':
        return (f"{what} ended on the {f['side']} bound {f['bound']:g} {unit} of its "
                'plausible range: the data ask for more than the form allows')
    if f['kind'] == 'boundary_off':
        lo, hi = f['source_location_m']
        return (f'the extra heat at s = {lo:g}..{hi:g} m is {what} off its value: '
                f"{f['configured']:.5g} {unit} in the machine file, "
                f"{_pm(f['fitted'], f['fitted_stderr'])} {unit} fitted")
    return str(f)


def write_report_md(out: Path, report: dict[str, Any], resp: Sequence[Responses],
                    base: cal.Fit, final: cal.Fit) -> None:
    """Report a person reads: findings, tables with uncertainties, residual plots."""
    from ballscrew_thermal.core import calibration as cal
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    plt.rcParams.update({'legend.fontsize': 9, 'font.size': 10})
    chans = [c for c in ('front_bearing', 'rear_bearing', 'nut', 'deviation')
             if any(c in r.full.slices for r in resp)]
    fig, axes = plt.subplots(len(chans), 2, figsize=(12, 2.5 * len(chans) + 1), sharex=True,
                             squeeze=False)
    for r in resp:
        y = r.full.values
        for col, f in enumerate((base, final)):
            rows = cal.predict_rows(r, f)
            for k, ch in enumerate(chans):
                if ch in r.full.slices:
                    sl = r.full.slices[ch]
                    axes[k, col].plot(r.obs.times(ch) / 3600.0, rows[sl] - y[sl], '.',
                                      ms=1, label=Path(r.obs.name).name)
    for k, ch in enumerate(chans):
        axes[k, 0].set_ylabel(f'{ch} residual [{"um" if ch == "deviation" else "K"}]')
    axes[0, 0].set_title('before (paper model, calibrated)')
    axes[0, 1].set_title('after (effects added)')
    axes[-1, 0].set_xlabel('time [h]')
    axes[-1, 1].set_xlabel('time [h]')
    axes[0, 1].legend(markerscale=6)
    fig.tight_layout()
    fig.savefig(out / 'residual_time.png', dpi=150)
    plt.close(fig)
    plots = ['![residual over time](residual_time.png)']
    if any('deviation' in r.full.slices for r in resp):
        fig, axes = plt.subplots(1, 2, figsize=(12, 4), sharey=True)
        for r in resp:
            if 'deviation' not in r.full.slices:
                continue
            y = r.full.values
            sl = r.full.slices['deviation']
            last = r.obs.times('deviation') == r.obs.sweep_t_s[int(np.argmax(
                [np.max(np.abs(d)) for d in r.obs.deviation_um]))]
            for col, f in enumerate((base, final)):
                res = (cal.predict_rows(r, f)[sl] - y[sl])[last]
                axes[col].plot(r.full.dev_x[last], res, 'o-', label=Path(r.obs.name).name)
        axes[0].set_title('deviation residual along the axis, largest sweep (before)')
        axes[1].set_title('after')
        for a in axes:
            a.set_xlabel('axis x [m]')
        axes[0].set_ylabel('model - measured [um]')
        axes[1].legend()
        fig.tight_layout()
        fig.savefig(out / 'residual_axis.png', dpi=150)
        plt.close(fig)
        plots.append('![residual along the axis](residual_axis.png)')
    fig, axes = plt.subplots(len(chans), 1, figsize=(10, 2.5 * len(chans) + 1), sharex=True,
                             squeeze=False)
    axes = axes[:, 0]
    for r in resp[-2:]:
        y = r.full.values
        rows = cal.predict_rows(r, final)
        for k, ch in enumerate(chans):
            if ch in r.full.slices:
                sl = r.full.slices[ch]
                t = r.obs.times(ch) / 3600.0
                pick = np.ones(t.size, dtype=bool)
                label = f'{ch} rise [K]'
                if ch == 'deviation':  # one curve: the farthest target of each sweep
                    far = float(np.max(r.full.dev_x))
                    pick = np.isclose(r.full.dev_x, far)
                    label = f'deviation at x = {far:g} m [um]'
                axes[k].plot(t[pick], y[sl][pick], '.', ms=3, color='0.6')
                axes[k].plot(t[pick], rows[sl][pick], '-', lw=1, label=Path(r.obs.name).name)
                axes[k].set_ylabel(label)
    axes[0].set_title('measured (grey) vs model after (lines), last data sets')
    axes[0].legend()
    axes[-1].set_xlabel('time [h]')
    fig.tight_layout()
    fig.savefig(out / 'measured_vs_model.png', dpi=150)
    plt.close(fig)
    plots.append('![measured vs model](measured_vs_model.png)')
    source = next((e for e in report['effects'] if e['name'] == 'unexplained_source'), None)
    if source is not None:
        _plot_source(out / 'unexplained_source.png', source, resp[0].machine)
        plots.append('![unexplained source along the screw](unexplained_source.png)')
    within = 'within' if report['after_within_noise'] else 'NOT within'
    lines = ['# Closed-loop report', '', f"Verdict: **{report['verdict']}**; the final model "
             f'is {within} the noise on the train sets.', '']
    if 'evidence_note' in report:
        lines += [f"Note: {report['evidence_note']}.", '']
    lines += ['## Findings', '']
    lines += [f'- {finding_text(f)}' for f in report['findings']] or ['- none']
    lines += ['', '## Inputs', '']
    for name, chans in report.get('channels', {}).items():
        lines.append(f"- {name}: channels {', '.join(chans)}"
                     + ('; the deviation was not measured (temperatures only)'
                        if name in report['deviation_not_measured'] else ''))
    lines += [f'- {n}' for n in report.get('inputs', [])]
    lines += ['', '## Boundary values (x1..x4)', '',
              '| value | machine file | before (calibrated) | after |', '|---|---|---|---|']
    for key in report['after']['params']:
        before, after = report['baseline'], report['after']
        lines.append(f'| {BOUNDARY_WORDS[key]} [{unit_of(key)}] | '
                     f"{report['configured']['params'][key]:.5g} | "
                     f"{_pm(before['params'][key], before['stderr'].get(key))} | "
                     f"{_pm(after['params'][key], after['stderr'].get(key))} |")
    lines += ['', '## Effects', '']
    if report['effects']:
        lines += ['| effect | form | parameter | value +- standard error | unit |',
                  '|---|---|---|---|---|']
        for e in report['effects']:
            if e['name'] == 'unexplained_source':
                lo, hi = e['location_m']
                lines.append(f'| unexplained_source | profile | location | {lo:g}..{hi:g} | m |')
                continue
            for key, value in e['params'].items():
                lines.append(f"| {e['name']} | {e['form']} | {key} | "
                             f"{_pm(value, e['stderr'].get(key))} | {unit_of(key)} |")
        lines += [''] + [f"- {e['name']}: {e['evidence']}" for e in report['effects']]
    else:
        lines.append('none added: the paper model explains the data within their noise')
    conf = report['configured']
    noise = report.get('noise', {})
    lines += ['', '## Error on the test sets', '',
              '| RMSE | machine file as it is | before (calibrated) | after | noise |',
              '|---|---|---|---|---|']
    for key, val in report['baseline']['rmse'].items():
        n = noise.get('deviation_um' if key == 'deviation_um' else 'temperature_c')
        unit = 'um' if key == 'deviation_um' else 'K'
        lines.append(f"| {key.rsplit('_', 1)[0]} [{unit}] | {conf['rmse'][key]:.3f} | "
                     f"{val:.3f} | {report['after']['rmse'][key]:.3f} | "
                     f"{'' if n is None else f'{n:.3f}'} |")
    if 'deviation_um' in report['baseline']['rmse']:
        lines.append(f"| peak deviation error [um] | {conf['peak_deviation_error_um']} | "
                     f"{report['baseline']['peak_deviation_error_um']} | "
                     f"{report['after']['peak_deviation_error_um']} | |")
    lines += [''] + [p for plot in plots for p in (plot, '')]
    (out / 'report.md').write_text('\n'.join(lines), encoding='utf8')


def _plot_source(path: Path, entry: dict[str, Any], machine: Any) -> None:
    """Plot the unexplained source as W/m along the screw, its interval and the sources."""
    from ballscrew_thermal.core import diagnosis
    import matplotlib.pyplot as plt
    knots, q = source_knots(entry['params'])
    fig, ax = plt.subplots(figsize=(10, 3.5))
    ax.plot(knots, q, 'o-', color='C3', label='estimated extra heat')
    lo, hi = entry['location_m']
    ax.axvspan(lo, hi, color='C3', alpha=0.15, label=f'above half its peak: {lo:g}..{hi:g} m')
    for key, (a, b) in diagnosis.source_regions(machine).items():
        ax.axvspan(a, b, color='0.5', alpha=0.12)
        ax.text(0.5 * (a + b), 0.98, diagnosis.SOURCE_OF[key], transform=ax.get_xaxis_transform(),
                ha='center', va='top', fontsize=8)
    ax.axhline(0.0, color='k', lw=0.5)
    ax.set_xlabel('screw coordinate s [m] (0 at the motor end)')
    ax.set_ylabel('extra heat [W/m]')
    ax.legend(loc='lower right')
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)


# ----------------------------------------------------------------- bench

def cpu_seconds() -> float:
    """CPU time of this process and its reaped children (the loop's forked workers) [s]."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(
        resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def loop_on_datas(machine: Any, datas: dict[str, dict[str, Any]], in_memory: bool,
                  workers: int | None = None, *, model: list[Any] | None = None
                  ) -> tuple[dict[str, Any], float, float]:
    """
    Run the loop on plant data sets of conditions 1, 2, 4 (train) and 3, 5 (test).

    Returns the report and the loop's wall-clock and CPU seconds (the CPU
    figure is the one a shared machine does not inflate). ``model``, if
    given, receives the final machine (what ``close-loop`` writes as model.yaml).
    """
    from ballscrew_thermal.core import diagnosis
    from ballscrew_thermal.io.dataset import dataset_in_memory, load_dataset, write_dataset
    with tempfile.TemporaryDirectory() as tmp:
        paths = {}
        if not in_memory:
            for n, d in datas.items():
                paths[n] = write_dataset(Path(tmp) / f'cond{n}', **d)
        t0, c0 = time.perf_counter(), cpu_seconds()
        resp = {}
        for n, d in datas.items():
            ds = dataset_in_memory(d, f'cond{n}') if in_memory else load_dataset(paths[n])
            resp[n] = Responses(machine, observations_from_dataset(ds, machine),
                                dx_m=MODEL_DX_M, dt_s=MODEL_DT_S)
        report, _, final = diagnosis.close_loop([resp['1'], resp['2'], resp['4']],
                                                [resp['3'], resp['5']], workers=workers)
        if model is not None:
            model.append(final.machine(machine))
        return report, time.perf_counter() - t0, cpu_seconds() - c0


BENCH_CONDITIONS = ('1', '2', '4', '3', '5')


def bench_case(machine: Any, effects: dict[str, dict[str, float]], seed: int,
               in_memory: bool, workers: int | None = None
               ) -> tuple[dict[str, Any], float, float]:
    """Plant data sets of conditions 1-5 (library forms), loop trained on 1, 2, 4."""
    conditions = load_conditions()
    datas = {n: plant.run_plant(machine, conditions[n], effects, seed=seed + i)
             for i, n in enumerate(BENCH_CONDITIONS)}
    return loop_on_datas(machine, datas, in_memory, workers)


def judge_draw(draw: Any, report: dict[str, Any]) -> dict[str, Any]:
    """
    One case of the randomised bench: what was injected and found, and the errors.

    Right: the found effects are the expected ones (a local source located
    within 0.1 m of where it was put), every expected finding of a boundary
    value is there and no other boundary value is reported off.
    """
    found = [e['name'] for e in report['effects']]
    boundary = {(f['param'], f.get('side')) for f in report['findings']
                if f['param'] in BOUNDARY_WORDS}
    expected = {(f['param'], f.get('side')) for f in draw.expected_findings}
    right = sorted(found) == sorted(draw.expected)
    right = right and {p for p, _ in boundary} == {p for p, _ in expected}
    loc = next((e['location_m'] for e in report['effects']
                if e['name'] == 'unexplained_source'), None)
    if draw.source_s_m is not None and loc is not None:
        a, b = draw.source_s_m
        right = right and loc[0] - 0.1 <= b and a <= loc[1] + 0.1
    after, noise = report['after']['rmse'], report['noise']
    return {'injected': sorted(draw.effects), 'expected': sorted(draw.expected),
            'expected_findings': [dict(f) for f in draw.expected_findings],
            'found': found, 'found_forms': {e['name']: e['form'] for e in report['effects']},
            'findings': report['findings'], 'location_m': loc,
            'source_s_m': None if draw.source_s_m is None else list(draw.source_s_m),
            'missing_channels': list(draw.missing_channels), 'right': bool(right),
            'spurious': sorted(set(found) - set(draw.expected)),
            'dev_rmse_before_um': report['baseline']['rmse'].get('deviation_um'),
            'dev_rmse_after_um': after.get('deviation_um'),
            'sens_rmse_before_c': max((v for k, v in report['baseline']['rmse'].items()
                                       if k.endswith('_C')), default=None),
            'sens_rmse_after_c': max((v for k, v in after.items() if k.endswith('_C')),
                                     default=None),
            'noise_dev_um': noise['deviation_um'], 'noise_sens_c': noise['temperature_c']}


def randomised_bench(n: int, seed: int, in_memory: bool, workers: int | None = None,
                     progress: bool = False) -> dict[str, Any]:
    """Run the loop on ``n`` draws of the plant's effect families (``core.plant_families``)."""
    from ballscrew_thermal.core import plant_families
    machine = load_machine()
    conditions = load_conditions()
    rng = np.random.default_rng(seed)
    cases = []
    for k in _progress(range(n), progress, 'draws'):
        draw = plant_families.draw(rng, machine)
        datas = plant_families.run_draws(machine, conditions, draw, BENCH_CONDITIONS)
        report, seconds, cpu = loop_on_datas(machine, datas, in_memory, workers)
        case = judge_draw(draw, report)
        case['draw'] = k
        case['seed'] = draw.seed
        case['loop_s'] = round(seconds, 1)
        case['loop_cpu_s'] = round(cpu, 1)
        case['within_2x_noise'] = bool(
            (case['dev_rmse_after_um'] is None
             or case['dev_rmse_after_um'] <= 2.0 * case['noise_dev_um'])
            and (case['sens_rmse_after_c'] is None
                 or case['sens_rmse_after_c'] <= 2.0 * case['noise_sens_c']))
        cases.append(case)
    clean = [c for c in cases if not c['expected'] and not c['expected_findings']]
    return {'draws': n, 'seed': seed, 'right': sum(c['right'] for c in cases),
            'within_2x_noise': sum(c['within_2x_noise'] for c in cases),
            'with_spurious': sum(bool(c['spurious']) for c in cases),
            'clean': len(clean), 'clean_none': sum(not c['found'] for c in clean),
            'loop_s_max': max((c['loop_s'] for c in cases), default=0.0),
            'loop_cpu_s_max': max((c['loop_cpu_s'] for c in cases), default=0.0),
            'cases': cases}


def _progress(items: Any, on: bool, what: str) -> Any:
    """Wrap items in a progress bar on a terminal (tqdm); elsewhere return them as they are."""
    if not on:
        return items
    from tqdm import tqdm
    return tqdm(items, unit=what, disable=not sys.stderr.isatty())


def run_bench(args: argparse.Namespace) -> int:
    """Print the target table (fixed library forms) or the randomised bench's figures."""
    if args.randomised:
        out = randomised_bench(args.randomised, args.seed, args.in_memory, args.workers,
                               progress=True)
        if args.json:
            print(json.dumps(out))
        else:
            print(randomised_table(out))
        return 0
    machine = load_machine()
    header = ('| injected | found | verdict | dev RMSE um before/after | sensor RMSE degC '
              'before/after (worst) | peak dev err um | loop s (CPU s) | ok |')
    print(header)
    print('|' + '---|' * 8)
    failures = 0
    for case in _progress([c for c in args.cases.split(',') if c], True, 'cases'):
        names = [] if case == 'none' else case.split('+')
        effects = plant.parse_effects(','.join(names))
        report, seconds, cpu = bench_case(machine, effects, args.seed, args.in_memory,
                                          args.workers)
        found = [e['name'] for e in report['effects']]
        b, a = report['baseline']['rmse'], report['after']['rmse']
        worst_b = max(v for k, v in b.items() if k.endswith('_C'))
        worst_a = max(v for k, v in a.items() if k.endswith('_C'))
        if case == 'none':
            right = report['verdict'] == 'none'
        elif names == ['hot_spot']:
            loc = report['effects'][-1].get('location_m', [np.nan, np.nan]) if found else [
                np.nan, np.nan]
            s = effects['hot_spot']['s_m']
            right = 'unexplained_source' in found and loc[0] - 0.1 <= s <= loc[1] + 0.1
            found = [f'{f} {loc}' if f == 'unexplained_source' else f for f in found]
        else:
            right = sorted(found) == sorted(names)
        ok = right and a['deviation_um'] <= 1.0 and worst_a <= 0.1 and cpu <= 60.0
        failures += not ok
        print(f"| {case} | {', '.join(map(str, found)) or '-'} | {report['verdict']} | "
              f"{b['deviation_um']:.2f} / {a['deviation_um']:.2f} | {worst_b:.3f} / "
              f"{worst_a:.3f} | {report['after']['peak_deviation_error_um']:.2f} | "
              f"{seconds:.1f} ({cpu:.1f}) | {'yes' if ok else 'NO'} |", flush=True)
    return 0 if failures == 0 else 1


def randomised_table(out: dict[str, Any]) -> str:
    """Format the randomised bench as a Markdown table and a summary line."""
    rows = ['| draw | expected | found | findings | right | dev RMSE um (noise) | '
            'sensor RMSE K (noise) | loop s (CPU s) |', '|' + '---|' * 8]
    for c in out['cases']:
        fnd = ', '.join(f"{f['kind']} {f['param']}" for f in c['findings']) or '-'
        exp = ', '.join(c['expected'] + [f"{f['kind']} {f['param']}"
                                         for f in c['expected_findings']]) or '-'
        dev = c['dev_rmse_after_um']
        sens = c['sens_rmse_after_c']
        rows.append(f"| {c['draw']} | {exp} | {', '.join(c['found']) or '-'} | {fnd} | "
                    f"{'yes' if c['right'] else 'NO'} | "
                    f"{'-' if dev is None else f'{dev:.2f}'} ({c['noise_dev_um']:.2f}) | "
                    f"{'-' if sens is None else f'{sens:.3f}'} ({c['noise_sens_c']:.3f}) | "
                    f"{c['loop_s']} ({c['loop_cpu_s']}) |")
    rows.append('')
    rows.append(f"right {out['right']} of {out['draws']}; within 2x noise "
                f"{out['within_2x_noise']}; with a spurious effect {out['with_spurious']}; "
                f"clean data with verdict none {out['clean_none']} of {out['clean']}; "
                f"slowest loop {out['loop_s_max']} s ({out['loop_cpu_s_max']} s of CPU)")
    return '\n'.join(rows)
