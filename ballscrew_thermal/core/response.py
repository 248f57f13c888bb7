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
Measured channels and unit responses of the model by superposition.

For a fixed forced convection coefficient ``h`` (x4) the model of Eqs 18-32
is linear in the temperature rise: the rise is the sum of the responses to
each heat source (x1..x3, Eq 29), to the measured ambient course, to an
ambient offset and to any extra heat (effects). :class:`Responses` computes
the per-step heat of :class:`~ballscrew_thermal.core.solver.ScrewModel` once
per data set (heat does not depend on ``h``) and the conductance at each
``h`` it marches at, then marches many right-hand sides at once with the same theta
step as the solver (one tridiagonal solve with several columns per step), and
evaluates the measured channels as linear functionals: bearing and nut
sensors at their sample times (the nut where it is at each sample) and the
deviation at the sweep targets (growth at the nut mid-length), one sparse
matrix over the field history (:class:`RowSet`). Responses at other ``h``
are cubic Lagrange interpolants between marches on a 5 W/(m^2 K) grid
(``H_NODES``, wide enough for a calibration box beyond Eq 35); the responses
with a time constant likewise in log tau.

Fits use a compressed row set (:meth:`RowSet.binned`: two rows per model step
for each bearing sensor, exact; every 5th nut sample); reports use every
sample.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import functools
import math
from typing import Callable, Hashable, Mapping, Protocol, Sequence, TYPE_CHECKING, TypeVar

import numpy as np
import numpy.typing as npt
from scipy import sparse
from scipy.linalg import lapack

from ballscrew_thermal.core import heat
from ballscrew_thermal.core.contract import (
    DRIVER_SENSORS, JOINT_TOPIC, MODEL_SENSORS, TEMPERATURE_PREFIX)
from ballscrew_thermal.core.convection import forced_speed_scale
from ballscrew_thermal.core.duty import overlap_m, Trajectory
from ballscrew_thermal.core.effect_specs import COURSE_KNOTS_S, SOURCE_ON_MAX_S
from ballscrew_thermal.core.effects import (
    Activity, course_means, front_end_cells, hat_basis, Measured)
from ballscrew_thermal.core.errors import CalibrationError, DatasetError
from ballscrew_thermal.core.growth import deviation_positions_m
from ballscrew_thermal.core.guard import GuardLimits
from ballscrew_thermal.core.params import MachineModel
from ballscrew_thermal.core.solver import ScrewModel, SENSORS

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

FloatArray = npt.NDArray[np.float64]
_Dataclass = TypeVar('_Dataclass', bound='DataclassInstance')

#: x1..x4 names of the boundary (paper Table 3).
BOUNDARY_KEYS = ('q_front_w_per_m2', 'q_rear_w_per_m2', 'q_nut_w_per_m2',
                 'h_forced_w_per_m2_k')
#: Bounds of x1..x4 (paper Eq 35).
EQ35_BOUNDS = ((1500.0, 2500.0), (1000.0, 1800.0), (400.0, 1000.0), (50.0, 100.0))
#: Forced convection coefficients the responses are marched at [W/(m^2 K)]; others interpolate.
H_NODES = np.arange(5.0, 500.0 + 1e-9, 5.0)
#: Switch-on times of the unexplained source's responses [s]; others interpolate linearly.
ON_NODES = np.arange(0.0, SOURCE_ON_MAX_S + 1e-9, 300.0)
#: Nut samples per fitted nut row (:meth:`RowSet.binned`).
NUT_STRIDE = 5
#: Time constants the responses with one are marched at [s] (log grid, ratio 1.35).
TAU_NODES = np.exp(np.arange(math.log(36.0), math.log(50000.0), math.log(1.35)))
CHANNELS = MODEL_SENSORS + ('deviation',)
#: Components of 1 W/K times a measured driver into the front end, not lagged (``node``).
MEASURED_HEAT = {'motor_now': 'motor', 'gap_now': 'motor_gap'}
#: Without ambient sensors, a first-minute sensor mean this far from ambient_c is noted [K].
START_TOLERANCE_K = 1.0
#: Typical noise of the contract's sensors, used where the data do not tell.
DEFAULT_SIGMA = {'temperature': 0.042, 'deviation': 0.5}
#: Positions this far outside the travel pass (the default of the node's travel_margin_m) [m].
TRAVEL_MARGIN_M = 0.005


class SeriesLike(Protocol):
    """One sensor's samples of a data set (``io.dataset.TemperatureSeries``)."""

    @property
    def stamp_s(self) -> FloatArray:
        """Stamps [s since the epoch]."""

    @property
    def temperature_c(self) -> FloatArray:
        """Temperatures [degC]."""

    @property
    def variance_c2(self) -> FloatArray:
        """Variances [degC^2], 0 if unknown."""


class SweepLike(Protocol):
    """One interferometer sweep of a data set (``io.dataset.Sweep``)."""

    @property
    def stamp_s(self) -> float:
        """Time of the sweep [s since the epoch]."""

    @property
    def target_m(self) -> FloatArray:
        """Target axis coordinates x [m]."""

    @property
    def deviation_um(self) -> FloatArray:
        """Positioning deviation at each target [um]."""


class DatasetLike(Protocol):
    """
    What the core reads of a data set (``io.dataset.Dataset``).

    The core does not import io; a ``path`` and ``velocity_derived`` are
    used where the data set has them.
    """

    @property
    def joint_stamp_s(self) -> FloatArray:
        """Joint trajectory stamps [s since the epoch]."""

    @property
    def position_m(self) -> FloatArray:
        """Axis coordinate x [m]."""

    @property
    def velocity_m_per_s(self) -> FloatArray:
        """Axis velocity [m/s]."""

    @property
    def temperatures(self) -> Mapping[str, SeriesLike]:
        """Temperature series per sensor name."""

    @property
    def sweeps(self) -> Sequence[SweepLike]:
        """Sweeps in time order."""


@dataclass(frozen=True)
class Observations:
    """One data set on the model's clock (0 at the first sample)."""

    name: str
    t0_epoch_s: float
    trajectory: Trajectory
    initial_c: float                       #: cold machine and ambient at the start
    t_end_s: float
    sensors: Mapping[str, tuple[FloatArray, FloatArray]]  #: (t, degC) per model sensor
    sweep_t_s: FloatArray                  #: time of each sweep
    targets_m: tuple[FloatArray, ...]      #: targets of each sweep
    deviation_um: tuple[FloatArray, ...]   #: deviation of each sweep
    sigma: Mapping[str, float] = field(default_factory=dict)  #: noise per channel
    measured: Measured | None = None       #: measured ambient T0(t) and effect drivers
    notes: tuple[str, ...] = ()            #: what the data lack and what stands in for it

    @property
    def channels(self) -> tuple[str, ...]:
        """Measured channels the model predicts."""
        out = tuple(c for c in SENSORS if c in self.sensors)
        return out + (('deviation',) if self.sweep_t_s.size else ())

    def values(self, channel: str) -> FloatArray:
        """Measured values of a channel (sensors relative to ``initial_c``)."""
        if channel == 'deviation':
            return np.concatenate(self.deviation_um) if self.deviation_um else np.empty(0)
        return self.sensors[channel][1] - self.initial_c

    def times(self, channel: str) -> FloatArray:
        """Sample times of a channel [s]."""
        if channel == 'deviation':
            return np.concatenate([np.full(x.size, t) for t, x in
                                   zip(self.sweep_t_s, self.targets_m)])
        return self.sensors[channel][0]


def observations_from_dataset(dataset: DatasetLike, machine: MachineModel,
                              deviation_sigma_um: float | None = None) -> Observations:
    """
    Put a loaded data set (``io.dataset.Dataset``) on the model's clock.

    The initial temperature is the measured ambient at the start (the filter's
    local regression at t = 0; without ambient sensors the machine's
    ``ambient_c``, the contract's cold machine, noted if the sensors' first
    minute is more than ``START_TOLERANCE_K`` from it). The
    measured ambient T0(t) (mean of the ambient sensors; without them the
    machine's ``ambient_c``, constant) is the model's
    boundary temperature and the motor, slide and
    beam sensors drive the effects that have them (:class:`Measured`); what
    is missing is said in ``notes``. Temperature noise is estimated from
    second differences of the bearing sensors (without them: the declared
    variance of the sensors, else 0.042 degC); the deviation noise is
    ``deviation_sigma_um`` (default 0.5 um, the contract's interferometer).
    Positions and temperatures in other units are refused
    (:func:`check_positions`, :func:`check_temperatures`).
    """
    ds = dataset
    temps = ds.temperatures
    check_positions(ds, machine)
    check_temperatures(ds, [k for k in temps if k in SENSORS or k in DRIVER_SENSORS
                            or k.startswith('ambient')])
    starts = [float(ds.joint_stamp_s[0])] + [float(s.stamp_s[0]) for s in temps.values()
                                             if s.stamp_s.size]
    t0 = min(starts)
    derived = getattr(ds, 'velocity_derived', None)
    vel = ds.velocity_m_per_s.copy()
    if derived is not None:
        vel[np.asarray(derived, dtype=bool)] = np.nan
    traj = trajectory_from_joint(ds.joint_stamp_s - t0, ds.position_m, vel)
    sensors = {k: (temps[k].stamp_s - t0, temps[k].temperature_c)
               for k in SENSORS if k in temps and temps[k].stamp_s.size}
    early = [v[t < 60.0] for t, v in sensors.values() if np.any(t < 60.0)]
    start_c = float(np.mean(np.concatenate(early))) if early else machine.ambient_c
    sweeps = list(ds.sweeps)
    t_end = max([float(ds.joint_stamp_s[-1] - t0)] + [float(t[-1]) for t, _ in
                                                      sensors.values()]
                + [s.stamp_s - t0 for s in sweeps])
    noise = [_noise(v) for k, (_, v) in sensors.items() if k != 'nut' and v.size > 10]
    if not noise:  # no bearing series to estimate it from: the declared variance
        noise = [math.sqrt(float(np.median(temps[k].variance_c2))) for k in sensors
                 if np.median(temps[k].variance_c2) > 0.0]
    sigma_t = float(np.median(noise)) if noise else DEFAULT_SIGMA['temperature']
    sigma_t = max(sigma_t, 0.005)
    sig = {k: sigma_t for k in sensors}
    sig['deviation'] = deviation_sigma_um or DEFAULT_SIGMA['deviation']
    inputs = {k: (temps[k].stamp_s - t0, temps[k].temperature_c) for k in temps
              if (k.startswith('ambient') or k in DRIVER_SENSORS + ('front_bearing',))
              and temps[k].stamp_s.size >= 2}
    measured = Measured.from_series(t_end, inputs, machine.ambient_c)
    notes = []
    if measured.ambient_measured:
        assert measured.ambient_c is not None  # from_series fills it, measured or not
        # the cold start is the ambient at t = 0: the local regression of the filter gives
        # it without the lag of a mean over the first minutes (0.18 K on a falling ambient)
        initial = float(measured.ambient_c[0])
    else:
        # the contract's cold machine, at the hall's temperature of the machine file; not
        # the housing sensors' first minute, which the bearings warm within seconds (0.5 K)
        initial = machine.ambient_c
        notes.append(f'no ambient sensors: the air and the cold machine at the start are at '
                     f'ambient_c of the machine file, {initial:.2f} degC')
        if abs(start_c - initial) > START_TOLERANCE_K:
            notes.append(f'the housing sensors read {start_c:.2f} degC in the first minute, '
                         f'{start_c - initial:+.2f} K from ambient_c: if the machine was not '
                         'cold or the hall not at ambient_c, set ambient_c in the machine file')
    if not sweeps:
        notes.append('no deviation.csv: the deviation was not measured; temperatures only')
    return Observations(
        name=str(getattr(ds, 'path', 'dataset')), t0_epoch_s=t0, trajectory=traj,
        initial_c=initial, t_end_s=t_end, sensors=sensors,
        sweep_t_s=np.array([s.stamp_s - t0 for s in sweeps]),
        targets_m=tuple(s.target_m for s in sweeps),
        deviation_um=tuple(s.deviation_um for s in sweeps), sigma=sig, measured=measured,
        notes=tuple(notes))


def check_positions(dataset: DatasetLike, machine: MachineModel,
                    margin_m: float = TRAVEL_MARGIN_M) -> None:
    """
    Refuse a data set whose axis positions leave the travel ``[0, screw.travel_m]``.

    ``margin_m`` is the tolerance; positions in mm otherwise pass silently
    into a fit (the nut runs off the screw) or a replay (the twin rejects
    every sample).
    """
    x = dataset.position_m[np.isfinite(dataset.position_m)]
    travel = machine.screw.travel_m
    bad = (x < -margin_m) | (x > travel + margin_m)
    if np.any(bad):
        raise DatasetError(f'{getattr(dataset, "path", "dataset")}: {JOINT_TOPIC}: positions '
                           f'{x.min():g}..{x.max():g} m ({int(bad.sum())} of {x.size} samples) '
                           f'are outside the travel 0..{travel:g} m of the machine '
                           '(screw.travel_m); positions are axis coordinates x in metres '
                           '(REP-103), not mm')


def check_temperatures(dataset: DatasetLike, sensors: Sequence[str],
                       limits_c: tuple[float, float] = (GuardLimits.min_temperature_c,
                                                        GuardLimits.max_temperature_c)) -> None:
    """Refuse temperatures of ``sensors`` outside the node's plausible range (-50..200 degC)."""
    lo, hi = limits_c
    for sensor in sensors:
        v = dataset.temperatures[sensor].temperature_c
        v = v[np.isfinite(v)]
        bad = (v < lo) | (v > hi)
        if np.any(bad):
            raise DatasetError(f'{getattr(dataset, "path", "dataset")}: {TEMPERATURE_PREFIX}'
                               f'{sensor}: temperatures {v.min():g}..{v.max():g} degC '
                               f'({int(bad.sum())} of {v.size} samples) are outside the '
                               f'plausible {lo:g}..{hi:g} degC; temperatures are in degC '
                               '(sensor_msgs/Temperature), not K')


def trajectory_from_joint(t_s: FloatArray, x_m: FloatArray, v_m_per_s: FloatArray
                          ) -> Trajectory:
    """
    Piecewise linear motion through joint samples, with the reversals restored.

    Between two samples whose measured velocities have opposite signs the nut
    turned: the turning point is put where the two constant-speed lines
    meet, so the strokes keep their speed (heat and convection follow the
    speed, Eqs 1-17) instead of being cut short by the chord.
    """
    t, x, v = (np.asarray(a, dtype=float) for a in (t_s, x_m, v_m_per_s))
    ok = np.isfinite(t) & np.isfinite(x)
    t, x, v = t[ok], x[ok], v[ok]
    order = np.argsort(t, kind='stable')
    t, x, v = t[order], x[order], v[order]
    v0, v1 = v[:-1], v[1:]
    turn = np.isfinite(v0) & np.isfinite(v1) & (v0 * v1 < 0.0)
    idx = np.flatnonzero(turn)
    if idx.size:
        a0, a1 = v0[idx], v1[idx]
        xr = (t[idx + 1] - t[idx] + x[idx] / a0 - x[idx + 1] / a1) / (1.0 / a0 - 1.0 / a1)
        tr = t[idx] + (xr - x[idx]) / a0
        inside = (tr > t[idx]) & (tr < t[idx + 1])
        t = np.concatenate((t, tr[inside]))
        x = np.concatenate((x, xr[inside]))
    return Trajectory.from_samples(t, x)


def _noise(values: FloatArray) -> float:
    """
    Noise of a slowly varying series from its second differences.

    The standard deviation of the second differences over sqrt(6), with
    outliers beyond 5 of it clipped away (twice); a median-based estimate
    would be quantised with the readings (a 0.1 K quantum gives 0 or 0.06 K).
    """
    d2 = values[2:] - 2.0 * values[1:-1] + values[:-2]
    d2 = d2[np.isfinite(d2)]
    for _ in range(2):
        s = float(np.std(d2))
        if s == 0.0:
            break
        d2 = d2[np.abs(d2 - np.mean(d2)) <= 5.0 * s]
    return float(np.std(d2) / math.sqrt(6.0))


@dataclass(frozen=True)
class RowSet:
    """
    Measured rows of one data set and the model's rows as linear functionals.

    ``functional @ field`` gives the model's rows from a field history
    (edges x cells, flattened): bearing sensors are the mean over the bearing
    width, the nut sensor the mean under the nut where it is at each sample,
    the deviation the growth from ``s = 0`` to the nut mid-length (Eqs
    31-32), all linear in time between model steps. A row is a value row or,
    in a binned set, the slope row of a bin (``slope_of`` >= 0: index of the
    bin's value row).
    """

    functional: sparse.csr_matrix          #: (rows, edges * cells)
    slices: Mapping[str, slice]            #: rows of each channel
    times_s: FloatArray                    #: time of each row [s]
    values: FloatArray                     #: measured value (sensors relative to initial_c)
    weight: FloatArray                     #: squared weight of each row (samples behind it)
    samples: Mapping[str, int]             #: samples of each channel
    scatter: Mapping[str, float]           #: squares of the samples not in the rows
    dev_x: FloatArray                      #: target of each deviation row [m]
    slope_of: npt.NDArray[np.int_]         #: value row of a slope row, else -1
    agg: sparse.csr_matrix | None = None   #: rows of the full set behind each row

    @property
    def n_rows(self) -> int:
        """Count the rows."""
        return int(self.times_s.size)

    def times(self, channel: str) -> FloatArray:
        """Time of each row of a channel [s]."""
        return self.times_s[self.slices[channel]]

    def aggregate(self, full: FloatArray) -> FloatArray:
        """Rows of this set from per-sample values of the full set."""
        return full if self.agg is None else np.asarray(self.agg @ full)

    def binned(self, edges: FloatArray) -> RowSet:
        """
        Compress the bearing samples of each model step into a value and a slope row.

        The model's bearing rows are linear in time over a step, so the
        samples' sum of squares splits exactly into the bin mean (weight: the
        samples), the regression slope (weight: sum of squared time offsets)
        and a constant (``scatter``); a fit then costs two rows per step
        instead of thirty. The nut sensor reads where the nut is, so its
        rows vary within a step: every ``NUT_STRIDE``-th sample is kept, weighted
        by the stride (an unbiased estimate of its sum of squares; the
        strokes of conditions 1-5 take 4-18 s, so the kept samples still
        cover the travel). The deviation keeps its rows.
        """
        #: (full row, binned row, coefficient) of each entry of the aggregation
        parts: list[tuple[npt.NDArray[np.int_], npt.NDArray[np.int_], FloatArray]] = []
        slices, scatter, slope_of, stride = {}, {}, [], {}
        offset = 0
        for ch, sl in self.slices.items():
            t, y = self.times_s[sl], self.values[sl]
            idx = np.arange(sl.start, sl.stop)
            if ch in ('deviation', 'nut'):
                keep = np.arange(0, t.size, NUT_STRIDE if ch == 'nut' else 1)
                parts.append((idx[keep], np.arange(keep.size) + offset, np.ones(keep.size)))
                slope_of.append(np.full(keep.size, -1))
                scatter[ch] = 0.0
                slices[ch] = slice(offset, offset + keep.size)
                stride[ch] = t.size / max(keep.size, 1)
                offset += keep.size
                continue
            key = np.clip(np.searchsorted(edges, t, side='right') - 1, 0, edges.size - 2)
            _, inv, count = np.unique(key, return_inverse=True, return_counts=True)
            nb = count.size
            tm = np.bincount(inv, t) / count
            dt = t - tm[inv]
            stt = np.bincount(inv, dt * dt, nb)
            ym = np.bincount(inv, y) / count
            dy = y - ym[inv]
            sty = np.bincount(inv, dt * dy, nb)
            syy = np.bincount(inv, dy * dy, nb)
            has = stt > 1e-9
            rank = np.cumsum(has) - 1
            n_slope = int(has.sum())
            parts.append((idx, offset + inv, 1.0 / count[inv]))
            ok = has[inv]
            parts.append((idx[ok], offset + nb + rank[inv[ok]], dt[ok] / stt[inv[ok]]))
            slope_of.append(np.concatenate((np.full(nb, -1), offset + np.flatnonzero(has))))
            scatter[ch] = float(np.sum(syy) - np.sum(sty[has] ** 2 / stt[has]))
            slices[ch] = slice(offset, offset + nb + n_slope)
            offset += nb + n_slope
        cols = np.concatenate([p[0] for p in parts])
        rows = np.concatenate([p[1] for p in parts])
        agg = sparse.csr_matrix((np.concatenate([p[2] for p in parts]), (rows, cols)),
                                shape=(offset, self.n_rows))
        slope = np.concatenate(slope_of)
        times = agg @ self.times_s
        # weight of a row: 1 / sum of its squared coefficients (samples of a mean,
        # sum of squared time offsets of a slope)
        weight = 1.0 / np.asarray(agg.multiply(agg).sum(axis=1)).ravel()
        for ch, factor in stride.items():
            weight[slices[ch]] *= factor
        is_slope = slope >= 0
        times[is_slope] = times[slope[is_slope]]
        return RowSet(agg @ self.functional, slices, times, agg @ self.values, weight,
                      dict(self.samples), scatter, self.dev_x, slope, agg)


class Responses:
    """
    Unit responses of the model on one data set (see module notes).

    Parameters
    ----------
    machine
        The machine; its boundary and effects are ignored (they are what is
        fitted).
    obs
        The data set on the model clock.
    dx_m, dt_s, theta
        Model grid, largest step and implicitness, as in ``ScrewModel``.

    """

    def __init__(self, machine: MachineModel, obs: Observations, *, dx_m: float = 0.005,
                 dt_s: float = 30.0, theta: float = 0.5) -> None:
        if machine.installation.method != 'fixed_supported':
            raise CalibrationError('installation.method: calibration by superposition needs '
                                   "'fixed_supported' (free growth is linear in T)")
        self.machine = dataclass_replace(machine, ambient_c=obs.initial_c, initial_c=None,
                                         effects={})
        self.obs = obs
        self.theta = theta
        steps = max(1, int(math.ceil(obs.t_end_s / dt_s - 1e-9)))
        self.edges = obs.t_end_s * np.arange(steps + 1) / steps
        self._grid = (dx_m, dt_s, theta)
        units = []
        for k in range(3):
            q = [0.0, 0.0, 0.0]
            q[k] = 1.0
            units.append(ScrewModel(self.machine.with_boundary(
                **dict(zip(BOUNDARY_KEYS, q + [75.0]))), dx_m=dx_m, dt_s=dt_s, theta=theta))
        mdl = units[0]
        self.model = mdl
        n = mdl.s_m.size
        self.heat = np.empty((3, steps, n))
        moving = np.empty(steps)
        speeds = np.abs(obs.trajectory.interval_speeds_m_per_s()) > 0.0
        for s, (ta, tb) in enumerate(zip(self.edges[:-1], self.edges[1:])):
            for k, u in enumerate(units):
                self.heat[k, s] = u.forcing(obs.trajectory, float(ta), float(tb), 0.0).heat_w
            pcs = obs.trajectory.pieces(float(ta), float(tb))
            moving[s] = float(pcs.duration_s @ speeds[pcs.interval + 1]) / (tb - ta)
        self.moving = moving
        self._cond: dict[float, FloatArray] = {}
        self._cond_exact: dict[float, FloatArray] = {}
        meas = obs.measured
        #: measured ambient T0 per step, relative to the initial temperature [K] (or None)
        self.ambient_rise = None if meas is None or meas.ambient_c is None else \
            meas.ambient_mean(self.edges[:-1], self.edges[1:]) - obs.initial_c
        self._functionals()
        #: node responses per (component key, h) and the heat per ('tau_heat', kind)
        self._cache: dict[tuple[Hashable, float | str], FloatArray] = {}

    # ------------------------------------------------------------ functionals
    def _functionals(self) -> None:
        mdl, obs, m = self.model, self.obs, self.machine
        a, b = mdl.faces_m[:-1], mdl.faces_m[1:]
        self.weights: dict[str, FloatArray] = {}
        lf, lr = m.front_bearing.width_m, m.rear_bearing.width_m
        for name, seat_m, length in (('front_bearing', 0.0, lf),
                                     ('rear_bearing', m.screw.length_m - lr, lr)):
            w = overlap_m(seat_m, length, a, b)
            self.weights[name] = w / w.sum()
        n = a.size
        rows, cols, vals = [], [], []
        slices: dict[str, slice] = {}
        start = 0
        for ch in obs.channels:
            t = obs.times(ch)
            i, w = self._time_weights(t)
            if ch in self.weights:
                nz = np.flatnonzero(self.weights[ch])
                cells = np.broadcast_to(nz, (t.size, nz.size))
                cw = np.broadcast_to(self.weights[ch][nz], cells.shape)
            elif ch == 'nut':
                u = m.screw.travel_start_m + obs.trajectory.position_m(t)
                width = int(math.ceil(m.nut.length_m / mdl.dx_m)) + 2
                first = np.clip(np.floor(u / mdl.dx_m).astype(int) - 1, 0, n - width)
                cells = first[:, None] + np.arange(width)[None, :]
                cw = overlap_m(u, m.nut.length_m, a[cells], b[cells])
                cw = cw / cw.sum(axis=1, keepdims=True)
            else:
                pos = deviation_positions_m(m, np.concatenate(obs.targets_m))
                cw = 1e6 * m.material.expansion_per_k * (np.clip(pos[:, None], a, b) - a)
                cells = np.broadcast_to(np.arange(n), cw.shape)
            r = np.broadcast_to((start + np.arange(t.size))[:, None], cells.shape)
            for step, f in ((i, 1.0 - w), (i + 1, w)):
                rows.append(r.ravel())
                cols.append((step[:, None] * n + cells).ravel())
                vals.append((f[:, None] * cw).ravel())
            slices[ch] = slice(start, start + t.size)
            start += t.size
        shape = (start, self.edges.size * n)
        if rows:
            full = sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows),
                                                             np.concatenate(cols))), shape)
            full.eliminate_zeros()
        else:
            full = sparse.csr_matrix(shape)
        times = np.concatenate([obs.times(ch) for ch in obs.channels]) if start else np.empty(0)
        values = np.concatenate([obs.values(ch) for ch in obs.channels]) if start else \
            np.empty(0)
        dev_x = np.concatenate(obs.targets_m) if obs.targets_m else np.empty(0)
        self.full = RowSet(full, slices, times, values, np.ones(start),
                           {ch: sl.stop - sl.start for ch, sl in slices.items()},
                           dict.fromkeys(slices, 0.0), dev_x, np.full(start, -1))
        self.fit = self.full.binned(self.edges)

    def _time_weights(self, t: FloatArray) -> tuple[npt.NDArray[np.int_], FloatArray]:
        e = self.edges
        i = np.clip(np.searchsorted(e, t) - 1, 0, e.size - 2)
        return i, np.clip((t - e[i]) / (e[i + 1] - e[i]), 0.0, 1.0)

    def rowset(self, which: str) -> RowSet:
        """Rows of one resolution: ``'fit'`` (binned) or ``'full'`` (every sample)."""
        return self.fit if which == 'fit' else self.full

    def rows_from_field(self, fld: FloatArray, which: str = 'full') -> FloatArray:
        """Channel rows (rows, K) from a field history (edges, cells, K)."""
        return np.asarray(self.rowset(which).functional @ fld.reshape(-1, fld.shape[2]))

    # ------------------------------------------------------------ marching
    def conductance(self, h: float) -> FloatArray:
        """
        Convective conductance per step and cell at forced coefficient h [W/K] (Eqs 11-17, 27).

        Affine in h where forced convection exceeds free convection on every
        moving piece of the trajectory (interpolated between two exact
        anchors there), exact below that.
        """
        hit = self._cond.get(h)
        if hit is not None:
            return hit
        a, b = self._affine_anchors
        if h >= a:
            ca, cb = self._exact_conductance(a), self._exact_conductance(b)
            hit = np.maximum(ca + (h - a) / (b - a) * (cb - ca), 0.0)
        else:
            hit = self._exact_conductance(h)
        if len(self._cond) > 64:
            self._cond.clear()
        self._cond[h] = hit
        return hit

    @functools.cached_property
    def _affine_anchors(self) -> tuple[float, float]:
        """Two x4 values above which every moving piece is forced (cond affine in x4)."""
        m = self.machine
        speed = np.abs(self.obs.trajectory.interval_speeds_m_per_s())
        moving = speed[speed > 0.0]
        if moving.size == 0:
            return 1e9, 2e9
        rpm_ref = heat.screw_speed_rpm(m.boundary.reference_feed_m_per_min, m.screw.lead_m)
        scale = forced_speed_scale(moving.min() * 60.0 / m.screw.lead_m, rpm_ref)
        low = m.boundary.h_free_w_per_m2_k / max(float(scale), 1e-12)
        return max(low, 5.0), max(low, 5.0) + 100.0

    def _exact_conductance(self, h: float) -> FloatArray:
        hit = self._cond_exact.get(h)
        if hit is None:
            dx, dt, theta = self._grid
            unit = ScrewModel(self.machine.with_boundary(
                **dict(zip(BOUNDARY_KEYS, (0.0, 0.0, 0.0, h)))), dx_m=dx, dt_s=dt, theta=theta)
            hit = np.array([unit.forcing(self.obs.trajectory, float(ta), float(tb),
                                         0.0).conductance_w_per_k
                            for ta, tb in zip(self.edges[:-1], self.edges[1:])])
            if len(self._cond_exact) > 16:
                self._cond_exact.clear()
            self._cond_exact[h] = hit
        return hit

    def march(self, h: float, heat: Callable[[int], FloatArray],
              ambient: FloatArray | None = None,
              scale: Callable[[int, FloatArray | None], FloatArray] | None = None,
              first: int = 0) -> FloatArray:
        """
        Rise of the field for several right-hand sides, (edges, cells, K).

        ``heat(step) -> (cells, K)`` is the heat of each column; ``ambient``
        (steps, K) its ambient offset. ``scale(step, rise) -> (cells, K)``, if
        given, replaces ``heat`` for nonlinear heat (friction feedback); its
        first call, for the columns, has ``rise`` None. ``first``: the step
        before which heat and ambient are zero (the rise is zero up to it).
        """
        mdl, th = self.model, self.theta
        cond = self.conductance(float(h))
        g = mdl.conductance_w_per_k
        k0 = heat(0) if scale is None else scale(0, None)
        ncol = k0.shape[1]
        n = mdl.s_m.size
        # The theta step (C/dt + th K) t1 = (C/dt - (1 - th) K) t0 + q is marched as
        # A y = C/dt t0 / th + q, t1 = y - (1 - th) / th t0 with A = C/dt + th K: the
        # same scheme without forming K t0 (K's diagonal holds the convection cond).
        cdt = mdl.capacity_j_per_k / np.diff(self.edges)  # (steps,) the cells are equal
        diag = cdt[:, None] + th * (mdl._laplace_diag[None, :] + cond)
        cdt /= th
        off = np.full(n - 1, -th * g)
        back = (1.0 - th) / th
        t = np.zeros((n, ncol))
        out = np.empty((self.edges.size, n, ncol))
        out[:first + 1] = 0.0
        for s in range(first, self.edges.size - 1):
            q = heat(s) if scale is None else scale(s, t)
            rhs = cdt[s] * t + q
            if ambient is not None:
                rhs += cond[s][:, None] * ambient[s][None, :]
            _, _, y, info = lapack.dptsv(diag[s], off, rhs)
            if info != 0:  # pragma: no cover - SPD by construction
                raise CalibrationError(f'tridiagonal solve failed (info {info})')
            if back:
                y -= back * t
            out[s + 1] = t = y
        return out

    # ------------------------------------------------------------ components
    def _at_node(self, key: object, h: float, build: Callable[[float], FloatArray]
                 ) -> FloatArray:
        hit = self._cache.get((key, h))
        if hit is None:
            hit = build(h)
            self._cache[(key, h)] = hit
        return hit

    def component(self, key: object, h: float, which: str = 'fit') -> FloatArray:
        """Rows (rows, K) of a named linear component at h (interpolated)."""
        return self.interpolated((key, which), h,
                                 lambda hh: self.rows_from_field(self._builder(key)(hh), which))

    def interpolated(self, key: object, h: float, build: Callable[[float], FloatArray],
                     pick: Callable[[FloatArray], FloatArray] | None = None) -> FloatArray:
        """Cubic Lagrange interpolation in h of cached node responses ``pick(build(h))``."""
        j, lag = lagrange(H_NODES, h)
        out: FloatArray | None = None
        for i, w in enumerate(lag.tolist()):
            node = self._at_node(key, float(H_NODES[j + i]), build)
            part = node if pick is None else pick(node)
            if out is None:
                out = w * part  # a new array: the cached node stays as it is
            else:
                out += w * part
        assert out is not None  # lagrange gives at least one weight
        return out

    def tau_component(self, kind: str, h: float, tau_s: float, which: str = 'fit'
                      ) -> FloatArray:
        """
        Rows (rows, 1) of a component with a time constant, interpolated in log tau.

        ``motor``: 1 W into the front end times the warm-up a(t); ``powered``:
        1 W times ``1 - exp(-t / tau)``; ``motor_driven``: 1 W/K times the
        lagged measured motor rise; ``motor_coupled``: 1 W/K times the lagged
        motor-to-front-bearing difference (``component`` gives both without
        the lag: ``motor_now``, ``gap_now``); ``saturating``: an ambient offset of
        ``1 - exp(-t / tau)`` K; ``running``: an ambient offset of the warm-up
        a(t) K (TAU_NODES marched at once).
        """
        j, lag = lagrange(np.log(TAU_NODES), math.log(tau_s))
        return self.interpolated((kind, which), h,
                                 lambda hh: self.rows_from_field(self._builder(kind)(hh),
                                                                 which),
                                 lambda node: node[:, j:j + lag.size] @ lag[:, None])

    def source(self, knots: tuple[float, ...], h: float, on_s: float = 0.0,
               which: str = 'fit') -> FloatArray:
        """Rows of the unexplained source's hats switched on at ``on_s`` (linear in ON_NODES)."""
        j = int(np.clip(np.searchsorted(ON_NODES, on_s, side='right') - 1, 0, ON_NODES.size - 2))
        w = float(np.clip((on_s - ON_NODES[j]) / (ON_NODES[j + 1] - ON_NODES[j]), 0.0, 1.0))
        out = (1.0 - w) * self.component(('basis', knots, float(ON_NODES[j])), h, which)
        if w > 0.0:
            out = out + w * self.component(('basis', knots, float(ON_NODES[j + 1])), h, which)
        return out

    def motor(self, h: float, tau_s: float, which: str = 'fit') -> FloatArray:
        """Rows (rows, 1) of 1 W into the front end with warm-up ``tau_s`` (``motor_heat``)."""
        return self.tau_component('motor', h, tau_s, which)

    def saturating_offset(self, tau_s: float, which: str = 'fit') -> FloatArray:
        """Ambient offset ``1 - exp(-t / tau)`` at the sensor rows [K per K]."""
        return self._sensor_offset(lambda t: -np.expm1(-t / tau_s), which)

    def running_offset(self, tau_s: float, which: str = 'fit') -> FloatArray:
        """Ambient offset a(t), the warm-up while the axis runs, at the sensor rows [K per K]."""
        act = Activity(self.obs.trajectory, tau_s)
        return self._sensor_offset(act.value, which)

    def ambient_offset(self, which: str = 'fit') -> FloatArray:
        """Measured ambient T0 - initial at the sensor rows [K] (0 without ambient sensors)."""
        hit = self._cache.get(('ambient_offset', which))
        if hit is None:
            meas = self.obs.measured
            if meas is None or meas.ambient_c is None:
                hit = np.zeros(self.rowset(which).n_rows)
            else:
                grid, ambient = meas.t_s, meas.ambient_c
                hit = self._sensor_offset(
                    lambda t: np.interp(t, grid, ambient) - self.obs.initial_c, which)
            hit.flags.writeable = False  # shared by every design built from here
            self._cache[('ambient_offset', which)] = hit
        return hit

    def _builder(self, key: object) -> Callable[[float], FloatArray]:
        """Field history (edges, cells, K) of a named component at h."""
        kind = key[0] if isinstance(key, tuple) else key
        n = self.model.s_m.size
        if kind == 'sources':
            return lambda h: self.march(h, lambda s: self.heat[:, s].T)
        if kind == 'ramp':
            mid = 0.5 * (self.edges[:-1] + self.edges[1:]) / 3600.0
            return lambda h: self.march(h, lambda s: np.zeros((n, 1)), ambient=mid[:, None])
        if kind == 'course':
            hats = course_means(self.edges[:-1], self.edges[1:])
            return lambda h: self.march(h, lambda s: np.zeros((n, hats.shape[1])), ambient=hats)
        if kind in ('motor', 'powered', 'motor_driven', 'motor_coupled'):
            heat = self._tau_heat(kind)
            return lambda h: self.march(h, lambda s: heat[s])
        if kind in MEASURED_HEAT:
            cells = front_end_cells(self.model.faces_m)[:, None]
            driver = MEASURED_HEAT[kind]
            means = self._measured(driver).mean(driver, self.edges[:-1], self.edges[1:])
            return lambda h: self.march(h, lambda s: cells * means[s])
        if kind in ('saturating', 'running'):
            if kind == 'saturating':
                amb = -np.expm1(-np.outer(0.5 * (self.edges[:-1] + self.edges[1:]),
                                          1.0 / TAU_NODES))
            else:
                amb = np.array([Activity(self.obs.trajectory, tau).mean(
                    self.edges[:-1], self.edges[1:]) for tau in TAU_NODES]).T
            return lambda h: self.march(h, lambda s: np.zeros((n, TAU_NODES.size)), ambient=amb)
        if kind == 'ambient':
            rise = np.zeros(self.edges.size - 1) if self.ambient_rise is None \
                else self.ambient_rise
            return lambda h: self.march(h, lambda s: np.zeros((n, 1)), ambient=rise[:, None])
        if kind == 'basis':
            assert isinstance(key, tuple)  # ('basis', knots[, on_s])
            basis = hat_basis(self.model.faces_m, np.asarray(key[1])).T  # (cells, K)
            # the share of each step the axis moves, from the switch-on key[2] on
            on = key[2] if len(key) > 2 else 0.0
            ta, tb = self.edges[:-1], self.edges[1:]
            after = np.clip((tb - np.maximum(ta, on)) / (tb - ta), 0.0, 1.0) * self.moving
            first = int(np.argmax(after > 0.0)) if np.any(after > 0.0) else after.size
            return lambda h: self.march(h, lambda s: basis * after[s], first=first)
        raise CalibrationError(f'unknown response component {key!r}')

    def _tau_heat(self, kind: str) -> FloatArray:
        """Heat of a TAU_NODES component into the front end per step, (steps, cells, K)."""
        hit = self._cache.get(('tau_heat', kind))
        if hit is not None:
            return hit
        ta, tb = self.edges[:-1], self.edges[1:]
        if kind == 'motor':
            means = np.array([Activity(self.obs.trajectory, tau).mean(ta, tb)
                              for tau in TAU_NODES]).T  # (steps, K)
        elif kind == 'powered':
            span = (tb - ta)[:, None]
            means = 1.0 - TAU_NODES[None, :] * (np.exp(-ta[:, None] / TAU_NODES)
                                                - np.exp(-tb[:, None] / TAU_NODES)) / span
        else:
            driver = 'motor' if kind == 'motor_driven' else 'motor_gap'
            meas = self._measured(driver)
            means = np.array([meas.lagged_mean(driver, tau, ta, tb) for tau in TAU_NODES]).T
        hit = front_end_cells(self.model.faces_m)[None, :, None] * means[:, None, :]
        self._cache[('tau_heat', kind)] = hit
        return hit

    def _measured(self, driver: str) -> Measured:
        """Return the measured inputs, which must have ``driver``."""
        meas = self.obs.measured
        if meas is None or driver not in meas.drivers:
            raise CalibrationError(f'{self.obs.name}: no motor (and front bearing) sensor '
                                   'for the driven motor_heat')
        return meas

    def _sensor_offset(self, fn: Callable[[FloatArray], FloatArray], which: str) -> FloatArray:
        """Return an ambient offset fn(t) [K] at the sensor rows of a row set."""
        full = self.full
        out = np.zeros(full.n_rows)
        for ch, sl in full.slices.items():
            if ch != 'deviation':
                out[sl] = fn(full.times_s[sl])
        return self.rowset(which).aggregate(out)

    def course_offset(self, which: str = 'fit') -> FloatArray:
        """Ambient offset of each hat of the ``course`` drift at the sensor rows, (rows, K)."""
        hit = self._cache.get(('course_offset', which))
        if hit is None:
            def hat(j: int) -> Callable[[FloatArray], FloatArray]:
                return lambda t: course_means(t, t)[..., j]

            hit = np.column_stack([self._sensor_offset(hat(j), which)
                                   for j in range(len(COURSE_KNOTS_S))])
            hit.flags.writeable = False  # shared by every design built from here
            self._cache[('course_offset', which)] = hit
        return hit

    def ramp_offset(self, which: str = 'fit') -> FloatArray:
        """Ambient offset of the unit ramp at the sensor rows [degC per degC/h]."""
        return self._sensor_offset(lambda t: t / 3600.0, which)


def lagrange(nodes: FloatArray, x: float) -> tuple[int, FloatArray]:
    """First node and weights of cubic Lagrange interpolation at x (one weight on a node)."""
    j = min(max(int(np.searchsorted(nodes, x)) - 2, 0), nodes.size - 4)
    xs = nodes[j:j + 4].tolist()  # floats: four weights are cheaper without numpy
    for i, xi in enumerate(xs):
        if abs(xi - x) <= 1e-9:
            return j + i, np.ones(1)
    weights = []
    for i, xi in enumerate(xs):
        w = 1.0
        for m, xm in enumerate(xs):
            if m != i:
                w *= (x - xm) / (xi - xm)
        weights.append(w)
    return j, np.array(weights)


def dataclass_replace(obj: _Dataclass, **changes: object) -> _Dataclass:
    """``dataclasses.replace`` (kept here so the effects mapping may be emptied)."""
    import dataclasses
    return dataclasses.replace(obj, **changes)
