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
The observer over plant data sets: ``python -m benchmarks.observer`` (observer-bench).

Each case is a 3.5-h plant data set (1 mm / 10 s, the contract's noise and
quantisation, a random ambient) replayed by the twin with the machine file
as shipped (Table 3, not calibrated to the data), the model at 5 mm / 30 s,
with ``observer`` off, state and state+fluxes. Score: RMSE of the predicted
deviation at every sweep's targets against the data set's sweeps (which
carry 0.5 um of interferometer noise). Cases:

* ``clean``: the machine as filed (10 seeds, conditions 1-5 in turn);
* ``boundary``: x1..x4 each 5-25 % off the machine file (random signs);
* ``motor``: a motor heating the front end (``motor_heat``, 5-15 W);
* ``source``: a 4-W source at s = 0.9 m switched on after 1 h of running;
* ``family`` (``--families N``): machines of
  :mod:`~ballscrew_thermal.core.plant_families`, a plant of other code and
  other forms (x1..x4 anywhere in Eq 35's box, a drifting hall, the
  effects' families at the loop bench's frequencies, channels missing).

Per case it prints the scores, the mean NIS per sensor and overall, the
residual monitor's flags and the observer's mean step time; then the
targets, judged on the twin's default mode: it cuts the score by >= 50 % on
boundary and motor cases, is within 10 % of off on clean ones with mean NIS
in 0.5-2, flags the source within 30 min and no clean case. The family
cases are reported by what their machine holds, with one target: the
default mode is never worse than off by more than 10 % (part of their
error, a structure's growth or an air the sensors do not read, is outside
what the shaft's sensors can show). Each is replayed twice: with the file
as shipped, and with the model ``close-loop`` makes of the machine's other
data sets.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from multiprocessing import Pool
import sys
import time
from typing import Any

import numpy as np

from ballscrew_thermal.commands.argtypes import nonnegative_int, positive_int
from ballscrew_thermal.core import plant_families
from ballscrew_thermal.core.params import load_conditions, load_machine, MachineModel
from ballscrew_thermal.core.plant import EPOCH_S, run_plant
from ballscrew_thermal.io.dataset import Dataset, dataset_in_memory
from ballscrew_thermal.nodes.replay import feed
from ballscrew_thermal.twin.params import TwinParams
from ballscrew_thermal.twin.twin import Twin

from benchmarks import make_parser, run

MODES = ('off', 'state', 'state+fluxes')
#: The mode the targets judge: the twin's default.
DEFAULT_MODE = TwinParams().observer
SOURCE_ON_S = 3600.0
SOURCE_AT_M = 0.9
#: The targets of the observer.
CUT_MIN = 0.5
CLEAN_WORSE_MAX = 0.10
NIS_RANGE = (0.5, 2.0)
FLAG_WITHIN_S = 1800.0


def cases(seed: int, n_clean: int, n_boundary: int, n_motor: int, n_family: int = 0
          ) -> list[dict[str, Any]]:
    """Return the cases: name, condition, boundary factors, effects, the plant's seed."""
    rng = np.random.default_rng(seed)
    out: list[dict[str, Any]] = []
    for k in range(n_clean):
        out.append({'case': f'clean_{k}', 'condition': str(1 + k % 5), 'seed': seed + k})
    for k in range(n_boundary):
        factors = {key: float(1.0 + rng.choice((-1.0, 1.0)) * rng.uniform(0.05, 0.25))
                   for key in ('q_front_w_per_m2', 'q_rear_w_per_m2', 'q_nut_w_per_m2',
                               'h_forced_w_per_m2_k')}
        out.append({'case': f'boundary_{k}', 'condition': str(1 + (k + 1) % 5),
                    'seed': seed + 100 + k, 'boundary': factors})
    for k in range(n_motor):
        out.append({'case': f'motor_{k}', 'condition': str(1 + (k + 2) % 5),
                    'seed': seed + 200 + k,
                    'effects': {'motor_heat': {'power_w': float(rng.uniform(5.0, 15.0)),
                                               'tau_s': float(rng.uniform(900.0, 3600.0))}}})
    q = 4.0 / 0.1  # W/m at the middle knot of a hat 0.1 m either side: 4 W
    out.append({'case': 'source', 'condition': '2', 'seed': seed + 300,
                'effects': {'unexplained_source': {
                    'start_m': SOURCE_AT_M - 0.1, 'step_m': 0.1, 'q_00': 0.0, 'q_01': q,
                    'q_02': 0.0, 'on_s': SOURCE_ON_S}}})
    for k in range(n_family):
        out.append({'case': f'family_{k}', 'condition': str(1 + k % 5),
                    'family_seed': seed + 400 + k})
    return out


def family_case(case: dict[str, Any], machine: MachineModel) -> dict[str, Any]:
    """
    Replay a family case with the file as shipped and with close-loop's model of it.

    The loop is trained on the machine's data sets of conditions 1, 2, 4
    and tested on 3 and 5 (as ``loop-bench --randomised``); the replayed
    data set is another run of the case's condition, seen by neither.
    """
    from ballscrew_thermal.commands.loop import BENCH_CONDITIONS, loop_on_datas

    d = plant_families.draw(np.random.default_rng(case['family_seed']), machine)
    conditions = load_conditions(None)
    datas = plant_families.run_draws(machine, conditions, d, BENCH_CONDITIONS)
    model: list[MachineModel] = []
    report, _, cpu_s = loop_on_datas(machine, datas, True, 1, model=model)
    live = dataset_in_memory(plant_families.run_draw(
        machine, conditions[case['condition']], d,
        seed=plant_families.dataset_seed(d, f"{case['condition']}/live")))
    truth = {'effects': {k: v['form'] for k, v in d.effects.items()},
             'boundary_over_file': {k: round(v / getattr(machine.boundary, k), 3)
                                    for k, v in d.boundary.items()},
             'missing': list(d.missing_channels),
             'loop_found': [e['name'] for e in report['effects']],
             'loop_cpu_s': round(cpu_s, 1)}
    return {**case, 'truth': truth,
            **{mode: replay_score(live, machine, mode) for mode in MODES},
            'calibrated': {mode: replay_score(live, model[0], mode) for mode in MODES}}


def replay_score(dataset: Dataset, machine: MachineModel, mode: str) -> dict[str, Any]:
    """Replay the data set through the twin; the deviation RMSE, NIS and flags."""
    params = TwinParams(dx_m=0.005, dt_s=30.0, observer=mode)
    twin = Twin(params, machine)
    sensors = [s for s in dataset.sensors if s in twin.inputs]
    sweeps = list(dataset.sweeps)
    errors, k = [], 0
    nis: dict[str, list[float]] = {}
    step_s: list[float] = []
    if twin.observer is not None:
        observer, assimilate = twin.observer, twin._assimilate
        update = observer.update

        def timed(trajectory: Any) -> None:
            t0 = time.perf_counter()
            assimilate(trajectory)
            step_s.append(time.perf_counter() - t0)

        def kept(*args: Any) -> Any:
            corr = update(*args)
            for inn in corr.innovations:
                nis.setdefault(inn.sensor, []).append(inn.nis)
            return corr

        twin._assimilate = timed  # type: ignore[method-assign]
        observer.update = kept  # type: ignore[method-assign]
    cpu0 = time.process_time()
    for stamp in feed(twin, dataset, sensors, 1.0):
        twin.update()
        while k < len(sweeps) and sweeps[k].stamp_s <= stamp:
            sweep = sweeps[k]
            k += 1
            predicted = twin.model.deviation_m(sweep.target_m) + twin.effects.deviation_extra_m(
                sweep.target_m)
            errors.append(1e6 * predicted - sweep.deviation_um)
    out: dict[str, Any] = {'rmse_um': round(float(np.sqrt(np.mean(np.concatenate(errors) ** 2))),
                                            3),
                           'cpu_s': round(time.process_time() - cpu0, 2)}
    if twin.observer is not None:
        assert twin.monitor is not None
        out['mean_nis'] = {s: round(float(np.mean(v)), 3) for s, v in nis.items()}
        out['mean_nis_all'] = round(float(np.mean(np.concatenate(list(nis.values())))), 3)
        out['flux_multipliers'] = [round(float(v), 3) for v in twin.observer.flux]
        out['flux_sd'] = [round(float(v), 3) for v in twin.observer.flux_sd()]
        out['flags'] = [{'sensor': f.sensor, 'after_s': round(f.flagged_s - EPOCH_S, 1),
                         'effect': f.effect, 'amplitude': round(f.amplitude, 3),
                         'unit': f.unit} for f in twin.monitor.history]
        out['observer_step_ms'] = {'mean': round(1e3 * float(np.mean(step_s)), 3),
                                   'p99': round(1e3 * float(np.percentile(step_s, 99)), 3)}
    return out


def run_case(case: dict[str, Any]) -> dict[str, Any]:
    """Make the case's data set and replay it in the three modes."""
    machine = load_machine(None)
    if 'family_seed' in case:
        return family_case(case, machine)
    truth = machine
    if 'boundary' in case:
        truth = dataclasses.replace(machine, boundary=dataclasses.replace(
            machine.boundary, **{k: getattr(machine.boundary, k) * f
                                 for k, f in case['boundary'].items()}))
    condition = load_conditions(None)[case['condition']]
    dataset = dataset_in_memory(run_plant(truth, condition, case.get('effects'),
                                          seed=case['seed']))
    return {**case, **{mode: replay_score(dataset, machine, mode) for mode in MODES}}


def judge(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Judge the targets over all cases."""
    def cut(r: dict[str, Any]) -> float:
        return 1.0 - r[DEFAULT_MODE]['rmse_um'] / r['off']['rmse_um']

    clean = [r for r in results if r['case'].startswith('clean')]
    family = [r for r in results if r['case'].startswith('family')]
    off_nominal = [r for r in results if r['case'].startswith(('boundary', 'motor'))]
    source = [r for r in results if r['case'] == 'source']
    flag_s = [min((f['after_s'] for f in r[DEFAULT_MODE]['flags']), default=None)
              for r in source]
    return {
        'cut_min': round(min(cut(r) for r in off_nominal), 3) if off_nominal else None,
        'cut_met': all(cut(r) >= CUT_MIN for r in off_nominal),
        'clean_worse_max': round(max(-cut(r) for r in clean), 3) if clean else None,
        'clean_met': all(-cut(r) <= CLEAN_WORSE_MAX for r in clean),
        'clean_nis': [r[DEFAULT_MODE]['mean_nis_all'] for r in clean],
        'nis_met': all(NIS_RANGE[0] <= r[DEFAULT_MODE]['mean_nis_all'] <= NIS_RANGE[1]
                       for r in clean),
        'clean_flagged': sum(bool(r[DEFAULT_MODE]['flags']) for r in clean),
        'source_flag_after_on_s': [None if t is None else round(t - SOURCE_ON_S, 1)
                                   for t in flag_s],
        'source_met': all(t is not None and 0.0 <= t - SOURCE_ON_S <= FLAG_WITHIN_S
                          for t in flag_s),
        'step_ms_p99_max': max(s[m]['observer_step_ms']['p99'] for r in results
                               for s in (r, r.get('calibrated', r)) for m in MODES[1:]),
        **({} if not family else {
            **against_off('family', family, cut),
            **against_off('calibrated', [r['calibrated'] for r in family], cut)}),
    }


def against_off(prefix: str, scores: list[dict[str, Any]], cut: Any) -> dict[str, Any]:
    """Return the default mode's cuts on ``scores``, the worst, and the target (within 10 %)."""
    cuts = [cut(r) for r in scores]
    return {f'{prefix}_cuts': [round(c, 3) for c in cuts],
            f'{prefix}_cut_median': round(float(np.median(cuts)), 3),
            f'{prefix}_worse_max': round(max(-c for c in cuts), 3),
            f'{prefix}_met': all(-c <= CLEAN_WORSE_MAX for c in cuts),
            f'{prefix}_nis': [r[DEFAULT_MODE]['mean_nis_all'] for r in scores]}


def table(results: list[dict[str, Any]]) -> str:
    """Markdown table of the cases: scores of the modes; cut, NIS and flags of the default."""
    lines = [f'| case | off um | state um | state+fluxes um | cut ({DEFAULT_MODE}) '
             f'| NIS ({DEFAULT_MODE}) '
             f'| flux x (state+fluxes) | flags ({DEFAULT_MODE}) |',
             '|---|---|---|---|---|---|---|---|']
    rows = []
    for r in results:
        held = r.get('truth')
        rows.append((r['case'] if held is None else f"{r['case']} ({family_label(held)})", r))
        if 'calibrated' in r:
            found = ', '.join(held['loop_found']) or 'no effect'
            rows.append((f"{r['case']}, close-loop's model ({found})", r['calibrated']))
    for name, r in rows:
        sf, mode = r['state+fluxes'], r[DEFAULT_MODE]
        flags = '; '.join(f"{f['sensor']} at {f['after_s']:.0f} s: {f['effect']}"
                          for f in mode['flags']) or '-'
        lines.append(f"| {name} | {r['off']['rmse_um']:.2f} | {r['state']['rmse_um']:.2f} "
                     f"| {sf['rmse_um']:.2f} | {1 - mode['rmse_um'] / r['off']['rmse_um']:+.0%} "
                     f"| {mode['mean_nis_all']:.2f} "
                     f"| {', '.join(f'{v:.2f}' for v in sf['flux_multipliers'])} "
                     f'| {flags} |')
    return '\n'.join(lines)


def family_label(held: dict[str, Any]) -> str:
    """Short text of what a family case's machine holds: effects, boundary, missing."""
    parts = [f'{k} {v}' for k, v in held['effects'].items()] or ['no effect']
    far = {k: v for k, v in held['boundary_over_file'].items() if abs(v - 1.0) > 0.25}
    parts += [f"{k.split('_')[1]} x{v:.2f}" for k, v in far.items()]
    parts += [f'no {s}' for s in held['missing']]
    return ', '.join(parts)


def bounds_table(dx_m: float = 0.005, modes: tuple[int, ...] = (4, 8, 16, 32)) -> str:
    """Tabulate the reduced model's error bound [K/W] and its share of the gain (Markdown)."""
    from ballscrew_thermal.core.effects import front_end_cells
    from ballscrew_thermal.core.observer import reference_heat_w, truncation_bound
    from ballscrew_thermal.core.solver import ScrewModel

    model = ScrewModel(load_machine(None), dx_m=dx_m, dt_s=30.0)
    heat = reference_heat_w(model)
    sources = {'motor (front end)': front_end_cells(model.faces_m), 'front bearing': heat[0],
               'rear bearing': heat[1], 'nut (its travel)': heat[2]}
    lines = ['| heat | sensor | gain K/W | ' + ' | '.join(f'bound, {n} modes' for n in modes)
             + ' |',
             '|---|---|---|' + '---|' * len(modes)]
    for name, h in sources.items():
        h = h / h.sum()
        for sensor in ('front_bearing', 'rear_bearing'):
            w = model.bearing_weights[sensor]
            cells = [truncation_bound(model, n, h, w) for n in modes]
            gain = cells[0][1]
            lines.append(f'| {name} | {sensor} | {gain:.3g} | ' + ' | '.join(
                f'{b:.3g}' + (f' ({b / abs(gain):.1%})' if abs(gain) > 0.1 else '')
                for b, _ in cells) + ' |')
    return '\n'.join(lines)


def cmd_observer(args: argparse.Namespace) -> int:
    """Run the cases (in ``--workers`` processes) and print the figures."""
    if args.bounds:
        print(bounds_table())
        return 0
    todo = cases(args.seed, args.clean, args.boundary, args.motor, args.families)
    with Pool(args.workers) as pool:
        results = pool.map(run_case, todo, chunksize=1)
    verdict = judge(results)
    if args.json:
        print(json.dumps({'cases': results, 'targets': verdict}, indent=1))
    else:
        print(table(results))
        print(json.dumps(verdict))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Parser of ``python -m benchmarks.observer``."""
    p = make_parser('observer', 'The twin with observer off, state and state+fluxes over plant '
                    'data sets: deviation scores, NIS, monitor flags, step times.',
                    '--json', '--clean 2 --boundary 1 --motor 1', '--families 10 --json')
    p.add_argument('--json', action='store_true', help='one JSON object: cases and targets')
    p.add_argument('--seed', type=int, default=1, help='seed of the cases (default 1)')
    p.add_argument('--clean', type=positive_int, default=10, help='clean data sets (10)')
    p.add_argument('--boundary', type=positive_int, default=4,
                   help='data sets with x1..x4 off (4)')
    p.add_argument('--motor', type=positive_int, default=2, help='data sets with motor heat (2)')
    p.add_argument('--families', type=nonnegative_int, default=0, metavar='N',
                   help='machines drawn from core.plant_families, other forms (0)')
    p.add_argument('--workers', type=positive_int, default=2, help='processes (2)')
    p.add_argument('--bounds', action='store_true',
                   help="only the reduced model's error bounds (5-mm cells)")
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    return run(build_parser(), cmd_observer, argv)


if __name__ == '__main__':
    sys.exit(main())
