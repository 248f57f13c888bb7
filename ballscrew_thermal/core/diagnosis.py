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
The closed loop: calibrate, find the residual, trace it to an effect, refit.

1. Baseline: x1..x4 of the paper model fitted on the train sets (Eq 36).
2. Evidence of a model: leave-one-data-set-out cross-validation of the
   objective (every parameter, x1..x4 and the effects', refitted on the
   other sets), times ``1 + PENALTY * extra parameters``.
3. Greedy: each named effect is fitted with x1..x4; the best is kept if it
   lowers the evidence by more than ``MIN_GAIN``; stop when the model is
   within noise (objective per data set below ``NOISE_CHI2``; 1 is the noise
   floor). If the named effects leave it above noise, ``unexplained_source``
   is tried and its location reported. Last, an effect of a model of two or
   more is dropped if the model without it is within ``MIN_GAIN`` of it.

The candidates of a step are independent fits: they run in ``workers``
forked processes.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
from typing import Any, Sequence

import numpy as np

from ballscrew_thermal.core import calibration as cal
from ballscrew_thermal.core.effects import source_knots
from ballscrew_thermal.core.response import BOUNDARY_KEYS, Responses

NAMED = ('ambient_drift', 'sensor_lag', 'motor_heat', 'friction_temperature',
         'structure_growth')
PENALTY = 0.02
MIN_GAIN = 0.10
NOISE_CHI2 = 1.5
CHANNEL_KEYS = {'deviation': 'deviation_um', 'front_bearing': 'front_bearing_C',
                'rear_bearing': 'rear_bearing_C', 'nut': 'nut_C'}


@dataclasses.dataclass
class Candidate:
    """A fitted model and its evidence."""

    effects: tuple[str, ...]
    fit: cal.Fit
    cv: float                  #: mean held-out objective per data set
    score: float               #: cv with the parameter penalty


def evaluate(train: Sequence[Responses], effects: Sequence[str],
             start: cal.Fit | None) -> Candidate:
    """Fit a set of effects on the train sets and score it by cross-validation."""
    fitter = cal.Fitter(train, effects)
    result = fitter.run(start)
    cv = float(np.mean(fitter.cross_validate(result)))
    return Candidate(tuple(effects), result, cv, cv * (1.0 + PENALTY * (result.n_params - 4)))


_SHARED: dict[str, Sequence[Responses]] = {}  # train sets of the forked workers


def _job(job: tuple[tuple[str, ...], cal.Fit | None]) -> Candidate:
    return evaluate(_SHARED['train'], *job)


def default_workers() -> int:
    """
    Two worker processes where a second core is idle, else one.

    On a shared machine a second worker only competes for the busy core
    (measured: no gain at a load of 2.5 on 2 cores).
    """
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cores = os.cpu_count() or 1
    idle = cores - os.getloadavg()[0]
    return 2 if cores >= 2 and idle >= 1.5 else 1


def evaluate_all(train: Sequence[Responses],
                 jobs: Sequence[tuple[tuple[str, ...], cal.Fit | None]],
                 workers: int = 1) -> list[Candidate]:
    """Evaluate candidates, in forked worker processes when ``workers`` > 1."""
    if workers <= 1 or len(jobs) < 2 or 'fork' not in multiprocessing.get_all_start_methods():
        return [evaluate(train, *job) for job in jobs]
    _SHARED['train'] = train
    try:
        with multiprocessing.get_context('fork').Pool(min(workers, len(jobs))) as pool:
            return pool.map(_job, jobs, chunksize=1)
    finally:
        _SHARED.clear()


def source_location(params: dict[str, float]) -> list[float]:
    """Screw interval [s0, s1] where the estimated source is above half its peak."""
    knots, q = source_knots(params)
    fine = np.linspace(knots[0], knots[-1], 2001)
    prof = np.interp(fine, knots, q)
    k = int(np.argmax(np.abs(prof)))
    half = 0.5 * abs(prof[k])
    lo = k
    while lo > 0 and abs(prof[lo - 1]) >= half:
        lo -= 1
    hi = k
    while hi < fine.size - 1 and abs(prof[hi + 1]) >= half:
        hi += 1
    return [round(float(fine[lo]), 3), round(float(fine[hi]), 3)]


def trace(train: Sequence[Responses], max_effects: int = 2,
          log: list[str] | None = None, workers: int | None = None
          ) -> tuple[Candidate, Candidate, list[dict[str, Any]]]:
    """Baseline and chosen model with the evidence of every candidate tried."""
    log = [] if log is None else log
    workers = default_workers() if workers is None else workers
    base = evaluate(train, (), None)
    log.append(f'baseline: cv {base.cv:.3g}, train {base.fit.objective / len(train):.3g}')
    current = base
    tried: list[dict[str, Any]] = []

    def record(cands: Sequence[Candidate]) -> None:
        for c in cands:
            tried.append({'effects': list(c.effects), 'cv': c.cv, 'score': c.score})
            log.append(f'{"+".join(c.effects) or "none"}: cv {c.cv:.3g}, score {c.score:.3g}')

    for _ in range(max_effects):
        if current.fit.objective / len(train) < NOISE_CHI2:
            log.append('within noise: stop')
            break
        rest = [e for e in NAMED if e not in current.effects]
        cands = evaluate_all(train, [(current.effects + (e,), current.fit) for e in rest],
                             workers)
        record(cands)
        best = min(cands, key=lambda c: c.score)
        if best.score < current.score * (1.0 - MIN_GAIN):
            current = best
        else:
            break
    if current.fit.objective / len(train) >= NOISE_CHI2:
        cand = evaluate(train, current.effects + ('unexplained_source',), current.fit)
        record([cand])
        if cand.score < current.score * (1.0 - MIN_GAIN):
            current = cand
    if len(current.effects) > 1:
        jobs = [(tuple(e for e in current.effects if e != drop), current.fit)
                for drop in current.effects]
        cands = evaluate_all(train, jobs, workers)
        record(cands)
        lighter = min(cands, key=lambda c: c.score)
        if lighter.score <= current.score * (1.0 + MIN_GAIN):
            log.append(f'dropped {set(current.effects) - set(lighter.effects)}: no gain')
            current = lighter
    return base, current, tried


def _rmse_keys(values: dict[str, float]) -> dict[str, float]:
    return {CHANNEL_KEYS[k]: round(v, 4) for k, v in values.items()}


def test_metrics(test: Sequence[Responses], result: cal.Fit) -> dict[str, Any]:
    """RMSE per channel over the test sets (pooled) and the peak deviation error."""
    sq: dict[str, list[float]] = {}
    peak = 0.0
    for r in test:
        rows = cal.predict_rows(r, result)
        y = r.full.values
        for ch in r.obs.channels:
            err = rows[r.full.slices[ch]] - y[r.full.slices[ch]]
            sq.setdefault(ch, []).extend((err ** 2).tolist())
            if ch == 'deviation':
                peak = max(peak, float(np.max(np.abs(err))))
    out = {k: float(np.sqrt(np.mean(v))) for k, v in sq.items()}
    return {'rmse': _rmse_keys(out), 'peak_deviation_error_um': round(peak, 3)}


def close_loop(train: Sequence[Responses], test: Sequence[Responses],
               max_effects: int = 2, workers: int | None = None
               ) -> tuple[dict[str, Any], cal.Fit, cal.Fit]:
    """Run the loop; returns the report (issue 4 schema), baseline and final fits."""
    log: list[str] = []
    base, final, tried = trace(train, max_effects, log, workers)
    effects = []
    for name in final.effects:
        entry: dict[str, Any] = {
            'name': name, 'params': {k: round(v, 6) for k, v in final.fit.effects[name].items()},
            'evidence': (f'cross-validated objective {base.cv:.3g} -> {final.cv:.3g} '
                         f'(noise floor 1) with {final.fit.n_params} parameters')}
        if name == 'unexplained_source':
            entry['location_m'] = source_location(dict(final.fit.effects[name]))
        effects.append(entry)
    if not final.effects:
        verdict = 'none'
    elif 'unexplained_source' in final.effects:
        verdict = 'unexplained'
    else:
        verdict = 'explained'
    within = base.fit.objective / len(train) < NOISE_CHI2
    b = train[0].machine.boundary
    configured = cal.Fit({k: float(getattr(b, k)) for k in BOUNDARY_KEYS})
    report = {
        'configured': {'params': dict(configured.boundary), **test_metrics(test, configured)},
        'baseline': {'params': dict(base.fit.boundary), **test_metrics(test, base.fit)},
        'effects': effects,
        'after': {'params': dict(final.fit.boundary), **test_metrics(test, final.fit)},
        'verdict': verdict,
        'baseline_within_noise': bool(within),
        'after_within_noise': bool(final.fit.objective / len(train) < NOISE_CHI2),
        'train': [r.obs.name for r in train], 'test': [r.obs.name for r in test],
        'candidates': tried, 'log': log,
    }
    return report, base.fit, final.fit
