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
Subcommands of the closed loop (issue 4).

``plant`` writes a synthetic data set, ``calibrate`` runs the RSM of Section
3.2 and the direct fit, ``close-loop`` calibrates, traces the residual to an
effect and reports before and after, ``close-loop-bench`` runs the loop over
plant data sets with each effect injected and prints the target table.
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path
import tempfile
import time
from typing import Any, Callable, Sequence

import numpy as np
import yaml

from ballscrew_thermal.commands import add_command
from ballscrew_thermal.commands.argtypes import positive_float
from ballscrew_thermal.core import calibration as cal
from ballscrew_thermal.core import diagnosis, plant
from ballscrew_thermal.core.errors import CalibrationError
from ballscrew_thermal.core.params import (
    check_cell_size, load_conditions, load_machine, machine_to_mapping)
from ballscrew_thermal.core.response import observations_from_dataset, Responses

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
                      help='processes for the candidate fits (default: 2 if a core is idle)')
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
                   help='processes for the candidate fits (default: 2 if a core is idle)')
    b.set_defaults(func=run_bench)


# ----------------------------------------------------------------- helpers

def _responses(paths: Sequence[Path], machine: Any, deviation_sigma_um: float | None = None
               ) -> list[Responses]:
    from ballscrew_thermal.io.dataset import load_dataset
    out = []
    for path in paths:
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
    machine = load_machine(args.machine)
    resp = _responses(args.datasets, machine)
    t0 = time.perf_counter()
    rsm = cal.rsm_calibrate(resp)
    direct = cal.fit(resp)
    checked = {name: [cal.simulated_objective(machine, f, r.obs, dx_m=MODEL_DX_M,
                                              dt_s=MODEL_DT_S) for r in resp]
               for name, f in (('rsm', rsm.optimum), ('direct', direct))}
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
    """Run the loop of issue 4 item 5; write report.json, report.md, model.yaml."""
    machine = load_machine(args.machine)
    train = _responses(args.train, machine, args.deviation_sigma_um)
    test = _responses(args.test, machine, args.deviation_sigma_um)
    report, base, final = diagnosis.close_loop(train, test, args.max_effects, args.workers)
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
    print(f"verdict: {report['verdict']}; effects: "
          f"{', '.join(e['name'] for e in report['effects']) or 'none'}")
    return 0


def write_report_md(out: Path, report: dict[str, Any], resp: Sequence[Responses],
                    base: cal.Fit, final: cal.Fit) -> None:
    """Report with plots: residual over time and along the axis, measured vs model."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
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
        axes[k, 0].set_ylabel(f'{ch} residual [{"um" if ch == "deviation" else "degC"}]')
    axes[0, 0].set_title('before (paper model, calibrated)')
    axes[0, 1].set_title('after (effects added)')
    axes[-1, 0].set_xlabel('time [h]')
    axes[-1, 1].set_xlabel('time [h]')
    axes[0, 1].legend(fontsize=6, markerscale=6)
    fig.tight_layout()
    fig.savefig(out / 'residual_time.png', dpi=80)
    plt.close(fig)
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
    if axes[1].lines:  # no deviation measured: an empty plot, no legend
        axes[1].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(out / 'residual_axis.png', dpi=80)
    plt.close(fig)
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
                label = f'{ch} rise'
                if ch == 'deviation':  # one curve: the farthest target of each sweep
                    far = float(np.max(r.full.dev_x))
                    pick = np.isclose(r.full.dev_x, far)
                    label = f'deviation at x = {far:g} m [um]'
                axes[k].plot(t[pick], y[sl][pick], '.', ms=3, color='0.6')
                axes[k].plot(t[pick], rows[sl][pick], '-', lw=1, label=Path(r.obs.name).name)
                axes[k].set_ylabel(label)
    axes[0].set_title('measured (grey) vs model after (lines), last data sets')
    axes[0].legend(fontsize=6)
    axes[-1].set_xlabel('time [h]')
    fig.tight_layout()
    fig.savefig(out / 'measured_vs_model.png', dpi=80)
    plt.close(fig)
    within = 'within' if report['after_within_noise'] else 'NOT within'
    lines = ['# Closed-loop report', '', f"Verdict: **{report['verdict']}**; the final model "
             f'is {within} the noise on the train sets', '']
    if 'evidence_note' in report:
        lines += [f"Note: {report['evidence_note']}.", '']
    for name, chans in report.get('channels', {}).items():
        lines.append(f"- {name}: channels {', '.join(chans)}"
                     + ('; the deviation was not measured (temperatures only)'
                        if name in report['deviation_not_measured'] else ''))
    lines.append('')
    for e in report['effects']:
        loc = f", location {e['location_m']} m" if 'location_m' in e else ''
        lines.append(f"- {e['name']}: {e['params']}{loc}; {e['evidence']}")
    conf = report['configured']
    lines += ['', '| channel (test sets) | machine file as it is | before (calibrated) | after |',
              '|---|---|---|---|']
    for key, val in report['baseline']['rmse'].items():
        lines.append(f"| RMSE {key} | {conf['rmse'][key]:.3f} | {val:.3f} | "
                     f"{report['after']['rmse'][key]:.3f} |")
    lines.append(f"| peak deviation error um | {conf['peak_deviation_error_um']} | "
                 f"{report['baseline']['peak_deviation_error_um']} | "
                 f"{report['after']['peak_deviation_error_um']} |")
    lines += ['', '![residual over time](residual_time.png)', '',
              '![residual along the axis](residual_axis.png)', '',
              '![measured vs model](measured_vs_model.png)', '']
    (out / 'report.md').write_text('\n'.join(lines), encoding='utf8')


# ----------------------------------------------------------------- bench

def bench_case(machine: Any, effects: dict[str, dict[str, float]], seed: int,
               in_memory: bool, workers: int | None = None) -> tuple[dict[str, Any], float]:
    """Plant data sets of conditions 1-5, loop trained on 1, 2, 4 and tested on 3, 5."""
    from ballscrew_thermal.io.dataset import load_dataset, write_dataset
    conditions = load_conditions()
    datas = {n: plant.run_plant(machine, conditions[n], effects, seed=seed + i)
             for i, n in enumerate(('1', '2', '4', '3', '5'))}
    with tempfile.TemporaryDirectory() as tmp:
        paths = {}
        if not in_memory:
            for n, d in datas.items():
                paths[n] = write_dataset(Path(tmp) / f'cond{n}', **d)
        t0 = time.perf_counter()
        resp = {}
        for n, d in datas.items():
            ds = plant.as_dataset(d, f'cond{n}') if in_memory else load_dataset(paths[n])
            resp[n] = Responses(machine, observations_from_dataset(ds, machine),
                                dx_m=MODEL_DX_M, dt_s=MODEL_DT_S)
        report, _, _ = diagnosis.close_loop([resp['1'], resp['2'], resp['4']],
                                            [resp['3'], resp['5']], workers=workers)
        return report, time.perf_counter() - t0


def run_bench(args: argparse.Namespace) -> int:
    """Print the target table of issue 4."""
    machine = load_machine()
    header = ('| injected | found | verdict | dev RMSE um before/after | sensor RMSE degC '
              'before/after (worst) | peak dev err um | loop s | ok |')
    print(header)
    print('|' + '---|' * 8)
    failures = 0
    for case in filter(None, args.cases.split(',')):
        names = [] if case == 'none' else case.split('+')
        effects = plant.parse_effects(','.join(names))
        report, seconds = bench_case(machine, effects, args.seed, args.in_memory, args.workers)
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
        ok = right and a['deviation_um'] <= 1.0 and worst_a <= 0.1 and seconds <= 60.0
        failures += not ok
        print(f"| {case} | {', '.join(map(str, found)) or '-'} | {report['verdict']} | "
              f"{b['deviation_um']:.2f} / {a['deviation_um']:.2f} | {worst_b:.3f} / "
              f"{worst_a:.3f} | {report['after']['peak_deviation_error_um']:.2f} | "
              f"{seconds:.1f} | {'yes' if ok else 'NO'} |", flush=True)
    return 0 if failures == 0 else 1
