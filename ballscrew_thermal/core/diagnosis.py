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

1. Inputs: the measured ambient is the boundary temperature of every fit;
   an effect with a measured driver (motor, slide, beam) may take its driven
   form when every data set has that channel, and its parametric forms in
   any case (:func:`choose_forms`; what is missing is said in the report).
2. Baseline: x1..x4 of the paper model fitted on the train sets (Eq 36) in
   the machine's calibration box. A value that ends on the box is a finding:
   the loop refits in the widened box and goes on from there.
3. Evidence of a model: leave-one-data-set-out cross-validation of the
   objective (every parameter, x1..x4 and the effects', refitted on the
   other sets), times ``1 + PENALTY * extra parameters``.
4. Greedy: each named effect (in each form the channels allow) is fitted
   with x1..x4, first in a short screening search, the best ``SCREEN_KEEP``
   then in full; the best is kept if it lowers the evidence by more than
   ``MIN_GAIN``, and the richer forms of its effects (``REFINE``) are then
   fitted from it and kept on the same gain (from each fully fitted form of
   the same effect that gains, the best refined one kept); stop when the model is within
   noise (:func:`within_noise`: the objective per data set and, in every
   channel, the mean squared error over the train sets below ``NOISE_CHI2``
   times its noise variance; 1 is the noise floor). If the named effects
   leave it above noise, ``unexplained_source`` is tried (unless its
   parameters' penalty alone, at the noise floor ``NOISE_FLOOR``, would cost
   more than ``MIN_GAIN``) and its location reported; one that sits on a
   bearing seat or the nut's range and is explained as well by that
   source's own flux in the widened box is reported as that boundary value
   being off.
5. Pruning: an effect whose amplitudes are within two standard errors of
   zero (Wald test on :meth:`~ballscrew_thermal.core.calibration.Fitter.standard_errors`),
   that moves no channel by half its noise, or without which the evidence
   is within ``MIN_GAIN``, is dropped.

The candidates of a step are independent fits: they run in ``workers``
forked processes.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import time
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import numpy.typing as npt
from scipy import stats

from ballscrew_thermal.core import calibration as cal
from ballscrew_thermal.core.effect_specs import HOUSINGS, REGISTRY
from ballscrew_thermal.core.effects import source_knots
from ballscrew_thermal.core.response import BOUNDARY_KEYS, Responses

FloatArray = npt.NDArray[np.float64]

NAMED = ('ambient_drift', 'sensor_lag', 'motor_heat', 'friction_temperature',
         'structure_growth')
#: Forms the loop tries for each effect, beside its driven forms where the channel is.
PARAMETRIC = {'ambient_drift': ('ramp', 'smooth', 'running', 'course'),
              'motor_heat': ('warm_up', 'idle', 'idle_lagged', 'two_lag'),
              'structure_growth': ('warm_up',),
              'sensor_lag': ('basic', 'housing', 'second_order', 'housing_air'),
              'friction_temperature': ('basic', 'saturating', 'lagged')}
#: Richer forms of a chosen form, tried from its fit instead of screened from scratch:
#: (effect, form) -> the forms that nest it.
REFINE = {('sensor_lag', 'basic'): ('housing', 'housing_air'),
          ('sensor_lag', 'housing'): ('second_order', 'housing_air'),
          ('ambient_drift', 'ramp'): ('smooth',),
          ('motor_heat', 'warm_up'): ('idle', 'two_lag'),
          ('motor_heat', 'idle'): ('idle_lagged', 'two_lag'),
          ('motor_heat', 'idle_lagged'): ('two_lag',),
          ('friction_temperature', 'basic'): ('saturating', 'lagged')}
#: Second time constant of a ``two_lag`` motor's starts, as a share of the first.
SECOND_LAG_RATIOS = (0.25, 0.5, 0.75)
PENALTY = 0.02
#: Search evaluations of a screening fit, and how many screened candidates get a full fit.
SCREEN_MAXFEV = 40
SCREEN_KEEP = 3
MIN_GAIN = 0.10
NOISE_CHI2 = 1.5
#: The held-out objective per data set of a model that explains all but the noise.
NOISE_FLOOR = 1.0
#: Parameters whose range is physical (a share, a decay), not a plausibility box.
PHYSICAL_LIMITS = ('air_share', 'decay_per_k')
#: Amplitudes of effects without linear ones: zero is the model without the effect.
AMPLITUDES = {'friction_temperature': ('coeff_per_k',)}
#: What an effect must move some channel by, in its noise (RMS), to be kept.
BELOW_NOISE = 0.5
#: Two standard errors: the coverage of +-2 sigma of one normal parameter.
TWO_SE = float(stats.norm.cdf(2.0) - stats.norm.cdf(-2.0))
CHANNEL_KEYS = {'deviation': 'deviation_um', 'front_bearing': 'front_bearing_C',
                'rear_bearing': 'rear_bearing_C', 'nut': 'nut_C'}
#: What each boundary value heats (for a source that only offsets it).
SOURCE_OF = {'q_front_w_per_m2': 'front bearing', 'q_rear_w_per_m2': 'rear bearing',
             'q_nut_w_per_m2': 'nut'}


@dataclasses.dataclass
class Candidate:
    """A fitted model and its evidence."""

    effects: tuple[str, ...]
    fit: cal.Fit
    cv: float                  #: mean held-out objective per data set
    score: float               #: cv with the parameter penalty
    cpu_s: float = 0.0         #: CPU time of its fit and cross-validation [s]

    @property
    def forms(self) -> dict[str, str]:
        """Form of each of its effects."""
        return self.fit.forms

    @property
    def label(self) -> str:
        """Its effects with their forms, e.g. ``motor_heat(idle)+sensor_lag``."""
        return '+'.join(f'{e}({self.forms[e]})' if len(REGISTRY[e].forms) > 1 else e
                        for e in self.effects) or 'none'


@dataclasses.dataclass(frozen=True)
class Setup:
    """What every fit of one loop shares: the forms each effect may take, the box of x1..x4."""

    options: Mapping[str, tuple[str, ...]]
    box: cal.Box

    def forms(self, effects: Sequence[str], chosen: Mapping[str, str] | None = None
              ) -> dict[str, str]:
        """Forms of ``effects``: as ``chosen``, else the first option of each."""
        chosen = chosen or {}
        return {e: chosen.get(e, self.options.get(e, ('basic',))[0]) for e in effects}


def choose_forms(sets: Sequence[Responses]) -> tuple[dict[str, tuple[str, ...]], list[str]]:
    """
    Forms the loop may give each named effect on these data sets, and notes.

    An effect with a measured driver may take its driven form where every
    data set has the driver's channel; its parametric forms (``PARAMETRIC``)
    are tried as well, with the channel or without it: a motor whose housing
    sensor reads warm need not be what heats the coupling.
    """
    options, notes = {}, []
    for name in NAMED:
        spec = REGISTRY[name]
        parametric = PARAMETRIC.get(name, (spec.forms[0].name,))
        measured = []
        for f in (f for f in spec.forms if f.inputs):
            lacking = [r.obs.name for r in sets if r.obs.measured is None
                       or not f.served_by(r.obs.measured.drivers)]
            if not lacking:
                measured.append(f.name)
            else:
                notes.append(f'{name}: no {f.sensor_words} sensor in {", ".join(lacking)}: '
                             f'the {f.name} form is not tried')
        options[name] = tuple(measured) + parametric
        if not measured and notes and notes[-1].startswith(name):
            notes.append(f'{name}: its {" or ".join(parametric)} form stands in')
    options['unexplained_source'] = ('switched',)
    return options, notes


def richer_forms(name: str, form: str, setup: Setup) -> tuple[str, ...]:
    """Forms of effect ``name`` that nest ``form`` (REFINE) and the data allow."""
    return tuple(f for f in REFINE.get((name, form), ()) if f in setup.options.get(name, ()))


def refined_starts(fit: cal.Fit, name: str, form: str) -> list[cal.Fit]:
    """
    Return the starts of a fit of effect ``name`` in the richer ``form`` from ``fit`` (REFINE).

    Two warm-ups (``two_lag``) start from each of ``SECOND_LAG_RATIOS``:
    lags in series (opposite powers, close time constants) and in parallel
    lie in basins of their own.
    """
    if name == 'motor_heat' and form == 'two_lag':
        return [refined_start(fit, name, form, r) for r in SECOND_LAG_RATIOS]
    return [refined_start(fit, name, form)]


def refined_start(fit: cal.Fit, name: str, form: str, ratio: float = SECOND_LAG_RATIOS[0]
                  ) -> cal.Fit:
    """``fit`` with effect ``name`` in the richer ``form``, at the same model (REFINE)."""
    p = dict(fit.effects[name])
    if name == 'sensor_lag' and 'tau_s' in p:  # basic -> housing: every housing the same
        p = {f'{h}_{k}': p[k] for h in HOUSINGS.values() for k in ('tau_s', 'gain')}
    elif name == 'sensor_lag' and form == 'second_order':  # split each lag into two
        for h in HOUSINGS.values():
            tau = p[f'{h}_tau_s']
            p[f'{h}_tau_s'], p[f'{h}_tau2_s'] = 0.8 * tau, max(10.0, 0.2 * tau)
    elif name == 'motor_heat' and form in ('idle_lagged', 'two_lag'):
        # the idle heat on the same lag; a second warm-up of no power, faster by ``ratio``
        p.setdefault('idle_tau_s', p['tau_s'])
        if form == 'two_lag':
            p['power2_w'], p['tau2_s'] = 0.0, max(60.0, ratio * p['tau_s'])
    elif name == 'friction_temperature' and form == 'lagged':  # the shortest lag
        p['tau_s'] = REGISTRY[name].form(form).bounds[1][0]
    # other forms nest by name: the new parameters start at their form's default (the
    # amplitudes are solved again in any case)
    f = REGISTRY[name].form(form)
    p = {**dict(zip(f.params, f.default)), **p}
    return dataclasses.replace(fit, effects={**fit.effects, name: p})


def nested_start(fit: cal.Fit, name: str, form: str) -> cal.Fit:
    """``fit`` with effect ``name`` brought back to the simpler ``form`` it nests (REFINE)."""
    p = dict(fit.effects[name])
    if name == 'sensor_lag' and form == 'basic':  # the mean housing
        taus = [p[f'{h}_tau_s'] + p.get(f'{h}_tau2_s', 0.0) for h in HOUSINGS.values()]
        p = {'tau_s': float(np.exp(np.mean(np.log(taus)))),
             'gain': float(np.mean([p[f'{h}_gain'] for h in HOUSINGS.values()]))}
    elif name == 'sensor_lag' and form == 'housing' and 'front_tau2_s' in p:  # one lag of two
        p = {f'{h}_{k}': p[f'{h}_tau_s'] + p[f'{h}_tau2_s'] if k == 'tau_s' else p[f'{h}_gain']
             for h in HOUSINGS.values() for k in ('tau_s', 'gain')}
    else:
        p = {k: v for k, v in p.items() if k in REGISTRY[name].form(form).params}
    return dataclasses.replace(fit, effects={**fit.effects, name: p})


def evaluate(train: Sequence[Responses], effects: Sequence[str],
             start: cal.Fit | None, setup: Setup | None = None,
             forms: Mapping[str, str] | None = None, quick: bool = False) -> Candidate:
    """
    Fit a set of effects (in ``forms``) on the train sets and score it by cross-validation.

    ``quick``: a screening fit (``SCREEN_MAXFEV`` evaluations of the search).
    """
    t0 = time.process_time()
    setup = setup or Setup(choose_forms(train)[0], cal.calibration_box(train[0].machine))
    fitter = cal.Fitter(train, effects, forms=setup.forms(effects, forms), box=setup.box)
    result = fitter.run(start, maxfev=SCREEN_MAXFEV if quick else None)
    cv = float(np.mean(fitter.cross_validate(result)))
    return Candidate(tuple(effects), result, cv, cv * (1.0 + PENALTY * (result.n_params - 4)),
                     time.process_time() - t0)


#: Worker processes of a loop unless told: a forked worker marches its own responses and
#: its caches die with it, so later fits in the parent march them again; on the 2-core
#: machine here two workers made the randomised bench's loops 0-55 % slower on the wall
#: clock (draws 0, 1, 3, 4, 6 of seed 11) at 1.3-2x the CPU. More are for idle cores.
DEFAULT_WORKERS = 1

_SHARED: dict[str, Any] = {}  # train sets and setup of the forked workers


Job = tuple[tuple[str, ...], 'cal.Fit | None', Mapping[str, str]]


def _job(job: Job) -> Candidate:
    effects, start, forms = job
    return evaluate(_SHARED['train'], effects, start, _SHARED['setup'], forms,
                    _SHARED['quick'])


def evaluate_all(train: Sequence[Responses],
                 jobs: Sequence[Job], workers: int = 1, setup: Setup | None = None,
                 quick: bool = False) -> list[Candidate]:
    """Evaluate candidates ``(effects, start, forms)``, forked when ``workers`` > 1."""
    if workers <= 1 or len(jobs) < 2 or 'fork' not in multiprocessing.get_all_start_methods():
        return [evaluate(train, e, s, setup, f, quick) for e, s, f in jobs]
    _SHARED['train'] = train
    _SHARED['setup'] = setup
    _SHARED['quick'] = quick
    try:
        with multiprocessing.get_context('fork').Pool(min(workers, len(jobs))) as pool:
            return pool.map(_job, jobs, chunksize=1)
    finally:
        _SHARED.clear()


def source_location(params: Mapping[str, float]) -> list[float]:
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


def source_regions(machine: Any) -> dict[str, tuple[float, float]]:
    """Screw interval [m] that each boundary value's source heats (bearing seats, nut range)."""
    sc = machine.screw
    return {'q_front_w_per_m2': (0.0, machine.front_bearing.width_m),
            'q_rear_w_per_m2': (sc.length_m - machine.rear_bearing.width_m, sc.length_m),
            'q_nut_w_per_m2': (sc.travel_start_m,
                               sc.travel_start_m + sc.travel_m + machine.nut.length_m)}


def insignificant(train: Sequence[Responses], cand: Candidate, setup: Setup
                  ) -> dict[str, str]:
    """
    Effects that change nothing beyond the noise: effect -> why.

    An effect is dropped when its amplitudes ``a`` (the linear ones, else
    ``AMPLITUDES``) are within two
    standard errors of zero (Wald statistic ``a' C^-1 a``, C their sandwich
    covariance, below the chi-square quantile of two standard errors), or
    when what they add moves no channel of any data set by more than
    ``BELOW_NOISE`` of its noise (RMS over the samples): a 0.01-W motor heat
    can be significant on long data and still change nothing.
    """
    fitter = cal.Fitter(train, cand.effects, forms=cand.forms, box=setup.box)
    fitter.standard_errors(cand.fit)
    names, cov = fitter.covariance
    h = cand.fit.boundary['h_forced_w_per_m2_k']
    nl = {k: dict(v) for k, v in cand.fit.effects.items()}
    theta = cal.linear_vector(cand.fit)
    columns = [d.columns(h, nl)[0] for d in fitter.designs]
    out = {}
    for name in cand.effects:
        keys = cal.LINEAR.get((name, cand.forms[name])) or AMPLITUDES.get(name)
        if not keys:
            continue
        idx = [names.index((name, k)) for k in keys]
        a = np.array([cand.fit.effects[name][k] for k in keys])
        stat = float(a @ np.linalg.pinv(cov[np.ix_(idx, idx)]) @ a)
        if stat < stats.chi2.ppf(TWO_SE, len(idx)):
            out[name] = f'amplitude within two standard errors of zero (Wald {stat:.2f})'
            continue
        moved = 0.0
        for d, cols in zip(fitter.designs, columns):
            if name in AMPLITUDES:  # a nonlinear amplitude: the rows without it
                off = {**nl, name: {**nl[name], **dict.fromkeys(keys, 0.0)}}
                added = (cols - d.columns(h, off)[0]) @ theta
            else:
                added = cols[:, idx] @ theta[idx]
            for ch, sl in d.rows.slices.items():
                value = d.rows.slope_of[sl] < 0
                rms = float(np.sqrt(np.mean(added[sl][value] ** 2)))
                moved = max(moved, rms / d.resp.obs.sigma[ch])
        if moved < BELOW_NOISE:
            out[name] = f'changes no channel by more than {moved:.2f} of its noise'
    return out


def trace(train: Sequence[Responses], max_effects: int = 2,
          log: list[str] | None = None, workers: int | None = None,
          setup: Setup | None = None, findings: list[dict[str, Any]] | None = None,
          progress: Callable[[str], None] | None = None
          ) -> tuple[Candidate, Candidate, list[dict[str, Any]], Setup]:
    """
    Baseline and chosen model with the evidence of every candidate tried.

    ``progress(text)``, if given, hears of the baseline and each candidate as scored.
    """
    log = [] if log is None else log
    findings = [] if findings is None else findings
    workers = DEFAULT_WORKERS if workers is None else workers
    machine = train[0].machine
    setup = setup or Setup(choose_forms(train)[0], cal.calibration_box(machine))
    tried: list[dict[str, Any]] = []
    refined: set[tuple[str, str]] = set()  # (effect, richer form) tried by refine

    def record(cands: Sequence[Candidate]) -> None:
        for c in cands:
            tried.append({'effects': list(c.effects), 'forms': c.forms, 'cv': c.cv,
                          'score': c.score, 'cpu_s': round(c.cpu_s, 2)})
            log.append(f'{c.label}: cv {c.cv:.3g}, score {c.score:.3g} ({c.cpu_s:.1f} s)')
            if progress is not None:
                progress(f'{len(tried)} candidates, last {log[-1]}')

    base = evaluate(train, (), None, setup)
    log.append(f'baseline: cv {base.cv:.3g}, train {base.fit.objective / len(train):.3g} '
               f'({base.cpu_s:.1f} s)')
    if progress is not None:
        progress(log[-1])
    if base.fit.at_bounds():
        wide = dataclasses.replace(setup, box=cal.widened_box(machine))
        wider = evaluate(train, (), base.fit, wide)
        findings += _bound_findings(train, base, wider, wide)
        log.append(f'baseline on the box {base.fit.at_bounds()}: refit in the widened box, '
                   f'cv {wider.cv:.3g}')
        base, setup = wider, wide
    current = base

    def prune(cur: Candidate) -> Candidate:
        assert setup is not None  # set above, before the first call
        weak = insignificant(train, cur, setup) if cur.effects else {}
        for name, why in weak.items():
            log.append(f'dropped {name}: {why}')
        if weak:
            keep = tuple(e for e in cur.effects if e not in weak)
            cur = evaluate(train, keep, cur.fit, setup, cur.forms)
            record([cur])
        return cur

    def refine(cur: Candidate) -> Candidate:
        """
        Try the richer form of each chosen effect from its fit (REFINE), keep a gain.

        A gain must be the form's, not the search's: the simpler form is
        fitted again from the richer fit brought back to it, and the richer
        one kept only if it still beats that by ``MIN_GAIN``. Each richer
        form of an effect is tried once per model (not from a second form it
        also refines): again when another effect takes a richer form, and when
        a later step adds an effect beside it, the named one or
        ``unexplained_source``, which can have covered for it.
        """
        assert setup is not None  # set above, before the first call
        options = setup

        def untried(name: str, form: str) -> tuple[str, ...]:
            return tuple(f for f in richer_forms(name, form, options) if (name, f) not in refined)

        pending = list(cur.effects)  # effects whose richer forms are still to try
        while pending:
            name = pending.pop(0)
            richer = untried(name, cur.forms[name])
            while richer:
                refined.update((name, f) for f in richer)
                tried_ = evaluate_all(train, [(cur.effects, start, {**cur.forms, name: form})
                                              for form in richer
                                              for start in refined_starts(cur.fit, name, form)],
                                      workers, setup)
                record(tried_)
                cand = min(tried_, key=lambda c: c.score)
                form = cand.forms[name]
                if cand.score >= cur.score * (1.0 - MIN_GAIN):
                    break
                again = evaluate(train, cur.effects, nested_start(cand.fit, name, cur.forms[name]),
                                 setup, cur.forms)
                record([again])
                cur = min(cur, again, key=lambda c: c.score)
                if cand.score >= cur.score * (1.0 - MIN_GAIN):
                    log.append(f'{name}: the {form} form gains nothing on the '
                               f'{cur.forms[name]} form refitted from it')
                    break
                log.append(f'{name}: the {form} form refines the {cur.forms[name]} form')
                cur = cand
                richer = untried(name, form)
                # the others' richer forms are tried again beside the new form
                others = [e for e in cur.effects if e != name]
                refined.difference_update({(e, f) for e, f in refined if e in others})
                pending += [e for e in others if e not in pending]
        return cur

    def refine_afresh(cur: Candidate) -> Candidate:
        """Refine a new model: every richer form of its effects is tried again."""
        refined.clear()
        return refine(cur)

    # a richer form is screened only where the form it refines is not an option
    by_refining = {(e, r) for (e, simple), rs in REFINE.items() for r in rs
                   if simple in setup.options.get(e, ())}
    for _ in range(max_effects):
        if within_noise(train, current.fit):
            log.append('within noise: stop')
            break
        rest = [e for e in NAMED if e not in current.effects]
        jobs = [(current.effects + (e,), current.fit, {**current.forms, e: form})
                for e in rest for form in setup.options[e] if (e, form) not in by_refining]
        # screen every effect-form pair with a short search, then fit the best few fully
        screened = sorted(evaluate_all(train, jobs, workers, setup, quick=True),
                          key=lambda c: c.score)
        log.append(f'screened ({sum(c.cpu_s for c in screened):.1f} s): '
                   + ', '.join(f'{c.label} {c.score:.3g}' for c in screened))
        cands = evaluate_all(train, [(c.effects, current.fit, c.forms)
                                     for c in screened[:SCREEN_KEEP]], workers, setup)
        record(cands)
        best = min(cands, key=lambda c: c.score)
        if best.score >= current.score * (1.0 - MIN_GAIN):
            break
        # the same effect in another form may refine to beat the best form (an idle
        # motor's two lags beside the driven form): refine each, keep the best
        added = best.effects[-1]
        others = [c for c in cands if c is not best and c.effects == best.effects
                  and c.score < current.score * (1.0 - MIN_GAIN)
                  and richer_forms(added, c.forms[added], setup)]
        current = min([refine_afresh(prune(c) if len(c.effects) > 1 else c)
                       for c in [best] + others], key=lambda c: c.score)
    source_n = current.fit.n_params + len(cal.source_grid_m(machine)) + 1
    above = not within_noise(train, current.fit)
    if above and (
            NOISE_FLOOR * (1.0 + PENALTY * (source_n - 4)) >= current.score * (1.0 - MIN_GAIN)):
        log.append(f'unexplained_source not tried: with its {source_n - current.fit.n_params} '
                   f'parameters even the noise floor would score above '
                   f'{current.score * (1.0 - MIN_GAIN):.3g}')
    elif above:
        cand = evaluate(train, current.effects + ('unexplained_source',), current.fit, setup,
                        current.forms)
        record([cand])
        if cand.score < current.score * (1.0 - MIN_GAIN):
            current = cand
            current, setup = _source_as_boundary(train, current, setup, log, findings,
                                                 record)
            if 'unexplained_source' in current.effects:
                # a richer form that gained too little alone can be what the source covers
                # for (a motor's second lag drew the source to the front end): try them
                # again beside it
                current = refine_afresh(current)
    current = prune(current)
    if current.effects:
        jobs = [(tuple(e for e in current.effects if e != drop), current.fit, current.forms)
                for drop in current.effects]
        cands = evaluate_all(train, jobs, workers, setup)
        record(cands)
        lighter = min(cands, key=lambda c: c.score)
        if lighter.score <= current.score * (1.0 + MIN_GAIN):
            log.append(f'dropped {set(current.effects) - set(lighter.effects)}: no gain')
            current = lighter
    if current.fit.at_bounds() and setup.box != cal.widened_box(machine):
        wide = dataclasses.replace(setup, box=cal.widened_box(machine))
        wider = evaluate(train, current.effects, current.fit, wide, current.forms)
        record([wider])
        findings += _bound_findings(train, current, wider, wide)
        if wider.score <= current.score:
            current, setup = wider, wide
    confirmed = []
    for f in findings:  # a value the final model puts back inside the box was a symptom
        if f['kind'] != 'at_bound':
            confirmed.append(f)
            continue
        lo, hi = cal.calibration_box(machine)[BOUNDARY_KEYS.index(f['param'])]
        value = current.fit.boundary[f['param']]
        if not lo < value < hi:
            err = cal.Fitter(train, current.effects, forms=current.forms,
                             box=setup.box).standard_errors(current.fit)['boundary']
            confirmed.append({**f, 'widened_value': value,
                              'widened_stderr': err[f['param']]})
        else:
            log.append(f'{f["param"]} is inside the box with {"+".join(current.effects)}: '
                       'it was on the bound for want of the effect')
    findings[:] = confirmed
    if setup.box != cal.calibration_box(machine) and not any(
            f['kind'] == 'at_bound' for f in findings) and not any(
            f['kind'] == 'boundary_off' for f in findings):
        setup = dataclasses.replace(setup, box=cal.calibration_box(machine))
        current = dataclasses.replace(current, fit=dataclasses.replace(current.fit,
                                                                       box=setup.box))
    return base, current, tried, setup


def _bound_findings(train: Sequence[Responses], inside: Candidate, wider: Candidate,
                    wide: Setup) -> list[dict[str, Any]]:
    """Return an ``at_bound`` finding for each x1..x4 of ``inside`` on its box, widened fit."""
    err = cal.Fitter(train, wider.effects, forms=wider.forms, box=wide.box).standard_errors(
        wider.fit)['boundary']
    return [{'kind': 'at_bound', 'param': key, 'side': side, 'bound': bound,
             'value': inside.fit.boundary[key], 'widened_box': list(wide.box[
                 BOUNDARY_KEYS.index(key)]),
             'widened_value': wider.fit.boundary[key], 'widened_stderr': err[key]}
            for key, side, bound in inside.fit.at_bounds()]


def _source_as_boundary(train: Sequence[Responses], current: Candidate, setup: Setup,
                        log: list[str], findings: list[dict[str, Any]], record: Any
                        ) -> tuple[Candidate, Setup]:
    """Report a source on a seat or the nut's range that its own flux explains as a finding."""
    machine = train[0].machine
    lo, hi = source_location(current.fit.effects['unexplained_source'])
    on = [k for k, (a, b) in source_regions(machine).items() if lo <= b and hi >= a]
    if not on:
        return current, setup
    wide = dataclasses.replace(setup, box=cal.widened_box(machine))
    rest = tuple(e for e in current.effects if e != 'unexplained_source')
    alt = evaluate(train, rest, current.fit, wide, current.forms)
    record([alt])
    if alt.score > current.score * (1.0 + MIN_GAIN):
        return current, setup
    err = cal.Fitter(train, rest, forms=alt.forms, box=wide.box).standard_errors(
        alt.fit)['boundary']
    b = machine.boundary
    for key in on:
        findings.append({'kind': 'boundary_off', 'param': key,
                         'source_location_m': [lo, hi],
                         'configured': float(getattr(b, key)),
                         'fitted': alt.fit.boundary[key], 'fitted_stderr': err[key]})
    log.append(f'source at {lo}..{hi} m is the {", ".join(SOURCE_OF[k] for k in on)} '
               f'flux off its value: cv {alt.cv:.3g} without it')
    return alt, wide


def _rmse_keys(values: dict[str, float]) -> dict[str, float]:
    return {CHANNEL_KEYS[k]: round(v, 4) for k, v in values.items()}


def channel_errors(sets: Sequence[Responses], result: cal.Fit
                   ) -> dict[str, list[tuple[Responses, FloatArray]]]:
    """Prediction minus measurement of each channel, per data set (every sample)."""
    out: dict[str, list[tuple[Responses, FloatArray]]] = {}
    for r in sets:
        rows = cal.predict_rows(r, result)
        y = r.full.values
        for ch in r.obs.channels:
            out.setdefault(ch, []).append((r, rows[r.full.slices[ch]] - y[r.full.slices[ch]]))
    return out


def within_noise(train: Sequence[Responses], result: cal.Fit) -> bool:
    """
    Whether ``result`` explains its train sets within noise in every channel.

    Its objective per data set below ``NOISE_CHI2`` (the cheap test, first),
    and each channel's mean squared error over the sets (every sample) below
    ``NOISE_CHI2`` noise variances: a channel alone above noise (a
    structure's growth in the deviation) is not averaged away by the others.
    """
    if result.objective / len(train) >= NOISE_CHI2:
        return False
    return all(sum(float(e @ e) / r.obs.sigma[ch] ** 2 for r, e in errs)
               < NOISE_CHI2 * n
               for ch, errs in channel_errors(train, result).items()
               if (n := sum(e.size for _, e in errs)))  # a channel with no samples says nothing


def test_metrics(test: Sequence[Responses], result: cal.Fit) -> dict[str, Any]:
    """RMSE per channel over the test sets (pooled) and the peak deviation error."""
    errors = channel_errors(test, result)
    out = {ch: float(np.sqrt(np.mean(np.concatenate([e for _, e in errs]) ** 2)))
           for ch, errs in errors.items()}
    peak = max((float(np.max(np.abs(e))) for _, e in errors.get('deviation', ()) if e.size),
               default=0.0)
    return {'rmse': _rmse_keys(out), 'peak_deviation_error_um': round(peak, 3)}


def _rounded(values: Mapping[str, float]) -> dict[str, float]:
    return {k: round(float(v), 6) for k, v in values.items()}


def _param_findings(fit: cal.Fit, forms: Mapping[str, str]) -> list[dict[str, Any]]:
    """Return an ``at_bound`` finding for each effect parameter on its plausible range."""
    out = []
    for name, params in fit.effects.items():
        if name == 'unexplained_source':
            continue
        form = REGISTRY[name].form(forms[name])
        for key, (lo, hi) in zip(form.params, form.bounds):
            v, span = params[key], hi - lo
            side = 'lower' if v <= lo + 1e-3 * span else 'upper' if v >= hi - 1e-3 * span \
                else None
            if side == 'lower' and key.endswith('tau_s'):
                continue  # a lag at its shortest: the data show no lag, nothing beyond a bound
            if key in PHYSICAL_LIMITS:
                continue  # a share of 0 or 1, no decay: the form's physical ends, not a prior
            if side:
                out.append({'kind': 'at_bound', 'param': f'{name}.{key}', 'side': side,
                            'bound': lo if side == 'lower' else hi, 'value': v})
    return out


def close_loop(train: Sequence[Responses], test: Sequence[Responses],
               max_effects: int = 2, workers: int | None = None,
               progress: Callable[[str], None] | None = None
               ) -> tuple[dict[str, Any], cal.Fit, cal.Fit]:
    """
    Run the loop; returns the report (schema in docs), baseline and final fits.

    ``progress(text)``, if given, hears of the baseline and each candidate as scored.
    """
    log: list[str] = []
    findings: list[dict[str, Any]] = []
    options, form_notes = choose_forms(list(train) + list(test))
    machine = train[0].machine
    setup = Setup(options, cal.calibration_box(machine))
    base, final, tried, setup = trace(train, max_effects, log, workers, setup, findings,
                                      progress)
    fitter = cal.Fitter(train, final.effects, forms=final.forms, box=setup.box)
    err = fitter.standard_errors(final.fit)
    findings += _param_findings(final.fit, final.forms)
    effects = []
    for name in final.effects:
        form = final.forms[name]
        entry: dict[str, Any] = {
            'name': name, 'form': form, 'params': _rounded(final.fit.effects[name]),
            'stderr': _rounded(err.get(name, {})),
            'driver': list(REGISTRY[name].form(form).drivers) or None,
            'evidence': (f'cross-validated objective {base.cv:.3g} -> {final.cv:.3g} '
                         f'(noise floor 1) with {final.fit.n_params} parameters')}
        if name == 'unexplained_source':
            entry['location_m'] = source_location(final.fit.effects[name])
        effects.append(entry)
    if not final.effects:
        verdict = 'none'
    elif 'unexplained_source' in final.effects:
        verdict = 'unexplained'
    else:
        verdict = 'explained'
    within = within_noise(train, base.fit)
    b = machine.boundary
    configured = cal.Fit({k: float(getattr(b, k)) for k in BOUNDARY_KEYS})
    base_err = cal.Fitter(train, (), box=base.fit.box).standard_errors(
        base.fit)['boundary']
    notes = sorted({n for r in list(train) + list(test) for n in
                    (f'{r.obs.name}: {x}' for x in r.obs.notes)}) + form_notes
    report = {
        'configured': {'params': dict(configured.boundary), **test_metrics(test, configured)},
        'baseline': {'params': dict(base.fit.boundary), 'stderr': _rounded(base_err),
                     'box': [list(x) for x in base.fit.box], **test_metrics(test, base.fit)},
        'effects': effects,
        'after': {'params': dict(final.fit.boundary), 'stderr': _rounded(err['boundary']),
                  'box': [list(x) for x in final.fit.box], **test_metrics(test, final.fit)},
        'findings': findings,
        'verdict': verdict,
        'baseline_within_noise': bool(within),
        'after_within_noise': within_noise(train, final.fit),
        'noise': {'deviation_um': float(np.median([r.obs.sigma.get('deviation', np.nan)
                                                   for r in train])),
                  'temperature_c': float(np.median([v for r in train for k, v in
                                                    r.obs.sigma.items()
                                                    if k != 'deviation']))},
        'inputs': notes,
        'train': [r.obs.name for r in train], 'test': [r.obs.name for r in test],
        'candidates': tried, 'log': log,
    }
    return report, base.fit, final.fit
