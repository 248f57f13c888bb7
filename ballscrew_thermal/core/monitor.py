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
The residual monitor: innovations that the noise does not explain, and what does.

Per sensor, the mean normalised innovation squared (NIS, 1 when the filter
is consistent) over a sliding window; a sensor whose mean stays above
``threshold`` for ``hold_s`` is flagged. The quantised readings make the
innovations of one sensor correlated from second to second, so the
threshold is a multiple of 1, not a chi-square quantile of the window.

Which effect: each candidate of the library enters the plant as a step of
unknown amplitude at the start of the inconsistent span. Its signature is
the innovations the filter would see from it (the filter's own error
dynamics, transition and gains of each step as they were); the candidate
whose signature explains the innovations best (the generalised likelihood
ratio ``(sum s nu / S)^2 / sum s^2 / S``, Willsky and Jones 1976) is named,
with its amplitude.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import math
from typing import Mapping, Sequence

import numpy as np
import numpy.typing as npt

from ballscrew_thermal.core.duty import overlap_m
from ballscrew_thermal.core.effect_specs import HOUSINGS
from ballscrew_thermal.core.effects import front_end_cells
from ballscrew_thermal.core.observer import Innovation, Observer

FloatArray = npt.NDArray[np.float64]

#: Spacing [m] of the band sources that are candidates, and their width [m]: a source
#: between two candidates of a coarser grid fits neither, and a far one fits better.
SOURCE_STEP_M = 0.05
SOURCE_WIDTH_M = 0.1


@dataclass(frozen=True)
class Candidate:
    """An effect and how it enters: heat [W per cell per unit], a flux, the air or a gain."""

    name: str                       #: what the report says
    unit: str                       #: unit of the amplitude
    heat_w: FloatArray | None = None  #: heat per cell per unit amplitude [W]
    flux: int | None = None         #: index of a boundary flux (amplitude: multiplier change)
    ambient: bool = False           #: an offset of the air [K]
    gain_of: tuple[str, ...] = ()   #: a gain error of these sensors' rises, the same for all


@dataclass(frozen=True)
class Flag:
    """A sensor whose innovations the noise does not explain."""

    sensor: str
    since_s: float                  #: when its window mean first exceeded the threshold [s]
    flagged_s: float                #: when it was flagged [s]
    mean_nis: float                 #: window mean of its NIS
    rms_k: float                    #: window RMS of its innovation [K]
    effect: str                     #: the candidate that explains the innovations best
    amplitude: float                #: that candidate's amplitude
    unit: str
    ranking: tuple[tuple[str, float], ...]  #: candidates and their likelihood ratios

    def text(self) -> str:
        """One line for ``/diagnostics`` and the log."""
        return (f'{self.sensor}: innovations {self.rms_k:.3f} K RMS, mean NIS '
                f'{self.mean_nis:.1f}, inconsistent for {self.flagged_s - self.since_s:.0f} s; '
                f'best fit: {self.effect} ({self.amplitude:+.3g} {self.unit})')


def candidates(observer: Observer) -> list[Candidate]:
    """Return the library's effects as the monitor tests them on this model."""
    model = observer.model
    faces = model.faces_m
    out = [Candidate('motor_heat', 'W', heat_w=front_end_cells(faces)),
           Candidate('ambient_drift', 'K', ambient=True)]
    if not observer.settings.fluxes:  # else the filter estimates them
        for k, name in enumerate(('front bearing', 'rear bearing', 'nut (or friction)')):
            out.append(Candidate(f'boundary flux of the {name}', 'x filed', flux=k))
    length = model.machine.screw.length_m
    for at in np.arange(SOURCE_STEP_M, length - 0.5 * SOURCE_STEP_M, SOURCE_STEP_M).round(6):
        lo, hi = at - 0.5 * SOURCE_WIDTH_M, at + 0.5 * SOURCE_WIDTH_M
        w = overlap_m(lo, hi - lo, faces[:-1], faces[1:])
        out.append(Candidate(f'unexplained_source at s = {at:g} m', 'W', heat_w=w / w.sum()))
    for sensor in observer.sensors:
        out.append(Candidate(f'sensor_lag gain of {sensor}', 'x rise', gain_of=(sensor,)))
    housings = tuple(s for s in HOUSINGS if s in observer.sensors)
    if len(housings) > 1:  # sensors on the housings, not the shaft: all reading a part of it
        out.append(Candidate('sensor_lag gain of every housing sensor', 'x rise',
                             gain_of=housings))
    return out


class _Banks:
    """
    Signature recursions of every candidate, one bank per onset, advanced step by step.

    A bank starts every ``every_s`` (its onset) and is dropped once older than
    ``keep_s``; all banks advance together (one matrix product per step), so
    the monitor costs the same at every step.
    """

    def __init__(self, monitor: ResidualMonitor) -> None:
        obs = monitor.observer
        self.monitor = monitor
        self.n, self.m, self.r = obs.size, len(monitor.candidates), obs.rates.size
        self.onsets: list[float] = []
        #: every bank's recursions side by side: bank k in columns k m .. (k + 1) m
        self.sig = np.zeros((self.n, 0))
        self.num = np.zeros(0)
        self.den = np.zeros(0)
        self.by_sensor = {name: np.zeros(0) for name in obs.sensors}
        self.ambient = np.array([c.ambient for c in monitor.candidates])
        self.fluxes = [(j, c.flux) for j, c in enumerate(monitor.candidates) if c.flux is not None]
        self.gain_of = {name: np.array([name in c.gain_of for c in monitor.candidates])
                        for name in obs.sensors}

    def clear(self) -> None:
        self.onsets = []
        self.sig = self.sig[:, :0]
        self.num, self.den = self.num[:0], self.den[:0]
        self.by_sensor = {k: v[:0] for k, v in self.by_sensor.items()}

    def start(self, onset_s: float, keep_s: float) -> None:
        """Start a bank at ``onset_s``; drop those older than ``keep_s``."""
        m = self.m
        keep = [k for k, t in enumerate(self.onsets) if t >= onset_s - keep_s]
        cols = np.concatenate([np.arange(k * m, (k + 1) * m) for k in keep] + [
            np.zeros(0, dtype=int)])
        self.onsets = [self.onsets[k] for k in keep] + [onset_s]
        self.sig = np.concatenate([self.sig[:, cols], np.zeros((self.n, m))], axis=1)
        self.num = np.concatenate([self.num[cols], np.zeros(m)])
        self.den = np.concatenate([self.den[cols], np.zeros(m)])
        self.by_sensor = {k: np.concatenate([v[cols], np.zeros(m)])
                          for k, v in self.by_sensor.items()}

    def step(self, innovations: Sequence[Innovation], rises: Mapping[str, float]) -> None:
        """Advance every bank over the observer's last prediction and update."""
        banks = len(self.onsets)
        if not banks:
            return
        obs, r, m = self.monitor.observer, self.r, self.m
        inputs = obs.last_gain @ self.monitor.heat_inputs
        inputs[:, self.ambient] += obs.last_ambient_column[:, None]
        for j, k in self.fluxes:
            inputs[:, j] += obs.last_source_columns[:, k]
        sig = obs.last_transition @ self.sig
        sig[:r].reshape(r, banks, m)[...] += inputs[:, None, :]
        for inn in innovations:
            h, gain = obs.last_gains[inn.sensor]
            sv = h @ sig
            sv.reshape(banks, m)[:, self.gain_of[inn.sensor]] += rises.get(inn.sensor, 0.0)
            sig -= np.outer(gain, sv)
            weighted = sv * (inn.value_k / inn.variance_k2)
            self.num += weighted
            self.by_sensor[inn.sensor] += weighted
            self.den += sv * sv / inn.variance_k2
        self.sig = sig

    def ranking(self, oldest_s: float, youngest_s: float
                ) -> tuple[list[tuple[str, float, float]], str, float] | None:
        """Return the best bank with onset in [oldest, youngest]: ranking, sensor, onset."""
        ok = [k for k, t in enumerate(self.onsets) if oldest_s <= t <= youngest_s]
        if not ok:
            return None
        shape = (len(self.onsets), self.m)
        num, den = self.num.reshape(shape)[ok], self.den.reshape(shape)[ok]
        den = np.where(den > 0.0, den, np.inf)
        ratio = num ** 2 / den
        k_best = int(np.argmax(ratio.max(axis=1)))
        bank = ok[k_best]
        ratios, amps = ratio[k_best], num[k_best] / den[k_best]
        order = np.argsort(-ratios)
        best = int(order[0])
        cands = self.monitor.candidates
        channel = max(self.by_sensor, key=lambda name: abs(
            self.by_sensor[name].reshape(shape)[bank, best]))
        return ([(cands[j].name, float(ratios[j]), float(amps[j])) for j in order], channel,
                self.onsets[bank])


class ResidualMonitor:
    """
    Windowed NIS per sensor, the signatures' likelihood ratio, flags and what fits them.

    Parameters
    ----------
    observer
        The filter whose innovations are watched.
    window_s
        Window of the NIS means and the span of the signatures [s].
    hold_s
        How long a test must fail before it flags [s].
    threshold
        Window mean NIS above which a sensor is inconsistent.
    glr_threshold
        Likelihood ratio of the best signature above which an effect is present.
    glr_every_s
        Onsets of the signatures are this far apart, and tested this often [s].

    """

    def __init__(self, observer: Observer, *, window_s: float = 600.0, hold_s: float = 300.0,
                 threshold: float = 4.0, glr_threshold: float = 25.0,
                 glr_every_s: float = 60.0) -> None:
        self.observer = observer
        self.window_s = window_s
        self.hold_s = hold_s
        self.threshold = threshold
        self.glr_threshold = glr_threshold
        self.glr_every_s = glr_every_s
        self.candidates = candidates(observer)
        r = observer.rates.size
        self.heat_inputs = np.zeros((r, len(self.candidates)))
        for j, cand in enumerate(self.candidates):
            if cand.heat_w is not None:
                self.heat_inputs[:, j] = observer.shapes.T @ cand.heat_w / observer.capacity
        self._nis: dict[str, deque[tuple[float, float, float]]] = {
            s: deque() for s in observer.sensors}
        #: per sensor: the window's sums of NIS and of squared innovations
        self._sums: dict[str, list[float]] = {s: [0.0, 0.0] for s in observer.sensors}
        self._since: dict[str, float | None] = dict.fromkeys(observer.sensors)
        self.flags: dict[str, Flag] = {}
        self.history: list[Flag] = []
        self._banks = _Banks(self)
        self._next_bank = -math.inf
        self._glr_since: float | None = None
        self._first_s: float | None = None   # the first update since the start
        #: the last test of the signatures: (time [s], best candidate, its ratio)
        self.last_glr: tuple[float, str, float] | None = None

    def clear(self) -> None:
        """Forget everything (a restart of the model)."""
        for q in self._nis.values():
            q.clear()
        self._sums = {s: [0.0, 0.0] for s in self._sums}
        self._since = dict.fromkeys(self._since)
        self.flags = {}
        self._banks.clear()
        self._next_bank = -math.inf
        self._glr_since = None
        self._first_s = None
        self.last_glr = None

    def window(self, sensor: str) -> tuple[float, float, int]:
        """Window mean NIS, RMS innovation [K] and count of ``sensor``."""
        q = self._nis[sensor]
        if not q:
            return math.nan, math.nan, 0
        nis, squares = self._sums[sensor]
        return nis / len(q), math.sqrt(max(squares, 0.0) / len(q)), len(q)

    def add(self, stamp_s: float, innovations: Sequence[Innovation],
            rises: Mapping[str, float]) -> list[Flag]:
        """
        Take the innovations of the observer's last update; return the flags it raises.

        ``rises`` are the predicted readings above the air [K] (a gain's signature).
        """
        self._banks.step(innovations, rises)
        new = []
        for inn in innovations:
            q, sums = self._nis[inn.sensor], self._sums[inn.sensor]
            q.append((inn.stamp_s, inn.nis, inn.value_k))
            sums[0] += inn.nis
            sums[1] += inn.value_k * inn.value_k
            while q and q[0][0] <= inn.stamp_s - self.window_s:
                _, nis_out, value_out = q.popleft()
                sums[0] -= nis_out
                sums[1] -= value_out * value_out
            if len(q) == 1:  # no rounding left over from the values gone
                sums[0], sums[1] = q[0][1], q[0][2] * q[0][2]
            nis, rms, count = self.window(inn.sensor)
            full = count >= 2 and q[-1][0] - q[0][0] >= 0.5 * self.window_s
            if not (full and nis > self.threshold):
                self._since[inn.sensor] = None
                self.flags.pop(inn.sensor, None)
                continue
            since = self._since[inn.sensor]
            if since is None:
                self._since[inn.sensor] = since = inn.stamp_s
            if inn.sensor not in self.flags and inn.stamp_s - since >= self.hold_s:
                found = self.ranking(stamp_s)
                if found is not None:
                    flag = self._flag(inn.sensor, since, stamp_s, nis, rms, found[0])
                    self.flags[inn.sensor] = flag
                    self.history.append(flag)
                    new.append(flag)
        if self._first_s is None:
            self._first_s = stamp_s
        if stamp_s >= self._next_bank:
            self._next_bank = stamp_s + self.glr_every_s
            if stamp_s - self._first_s >= 2.0 * self.window_s:
                new += self._test_signatures(stamp_s)
            self._banks.start(stamp_s, self.window_s)
        return new

    def ranking(self, now_s: float) -> tuple[list[tuple[str, float, float]], str, float] | None:
        """
        Rank the candidates of the best signature with onset a window to half a window ago.

        Returns ``(ranking, sensor, onset_s)``, the ranking best first as
        ``(name, likelihood ratio, amplitude)``; None before a bank is that old.
        """
        return self._banks.ranking(now_s - self.window_s - 1e-9, now_s - 0.5 * self.window_s)

    def _test_signatures(self, now_s: float) -> list[Flag]:
        """
        Flag a library effect whose signature explains the last window's innovations.

        The step starts a window to half a window ago (the best fit of those
        onsets). The likelihood ratio of the best candidate is chi-square with
        one degree of freedom for white innovations; the threshold is far
        above that, for the correlation of quantised readings, and the test
        waits two windows after a start (the initial field's error is no effect).
        """
        found = self.ranking(now_s)
        if found is None:
            return []
        ranking, channel, _ = found
        best, ratio, _ = ranking[0]
        self.last_glr = (now_s, best, ratio)
        key = 'signature'
        if ratio <= self.glr_threshold:
            self._glr_since = None
            self.flags.pop(key, None)
            return []
        if self._glr_since is None:
            self._glr_since = now_s
        if key in self.flags or now_s - self._glr_since < self.hold_s:
            return []
        nis, rms, _ = self.window(channel)
        flag = self._flag(channel, self._glr_since, now_s, nis, rms, ranking)
        self.flags[key] = flag
        self.history.append(flag)
        return [flag]

    def _flag(self, sensor: str, since_s: float, now_s: float, nis: float, rms: float,
              ranking: list[tuple[str, float, float]]) -> Flag:
        best, _, amplitude = ranking[0]
        unit = next(c.unit for c in self.candidates if c.name == best)
        return Flag(sensor, since_s, now_s, nis, rms, best, amplitude, unit,
                    tuple((name, lr) for name, lr, _ in ranking))
