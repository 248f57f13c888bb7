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
Finite difference solvers of the screw temperature (paper Eqs 18-29).

The screw ``[0, L]`` is cut into ``N`` cells of width ``dx``; the state is the
mean temperature of each cell. Per cell, with ``A = pi d^2 / 4`` and
``P = pi d`` (Eqs 18-23)::

    rho c A dx dT/dt = lambda A / dx (T[n-1] - 2 T[n] + T[n+1])
                       + P dx (q_source - h_eff (T - T0))

The front end is adiabatic (Eq 26), the rear end face convects with ``h``
(Eq 27), the bearing seats and the nut carry their heat flux and no
convection, the rest of the shaft convects (Eq 29). Heat and forced
convection follow the screw speed of each piece of the motion
(:mod:`~ballscrew_thermal.core.heat`, :mod:`~ballscrew_thermal.core.convection`).

Two solvers share one interface, :class:`ScrewModel`:

``explicit``
    Eq 28 with Eq 29 evaluated at the cell centres, literally. Stable only for
    ``gamma = lambda dt / (rho c dx^2) <= 1/2`` (less the convection term);
    a larger step raises :class:`StabilityError` with the largest stable step.
``implicit`` (default)
    The theta method on the same cells, unconditionally stable; each step
    applies the *exact* time average of the nut's swept coverage (and of the
    speed-dependent heat and convection) over the step, so a step may span
    many strokes of the nut. One symmetric tridiagonal solve per step.

Both conserve energy exactly in their discrete balance; the model keeps the
account (heat in, convected, stored) so tests can check it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Callable, Iterable, Mapping

import numpy as np
import numpy.typing as npt
from scipy.linalg import lapack

from ballscrew_thermal.core import convection, heat
from ballscrew_thermal.core.contract import MODEL_SENSORS
from ballscrew_thermal.core.duty import (
    overlap_m, Pieces, swept_overlap_m, swept_overlap_sum_m, Trajectory)
from ballscrew_thermal.core.errors import ParameterError, StabilityError
from ballscrew_thermal.core.growth import (
    deviation_positions_m, free_growth_faces_m, growth_at_m, installed_growth_faces_m)
from ballscrew_thermal.core.params import MachineModel

FloatArray = npt.NDArray[np.float64]
#: Ambient temperature: a constant [degC] or the mean over a step ``f(ta_s, tb_s)``.
Ambient = float | Callable[[float, float], float]

SOLVERS = ('implicit', 'explicit')
DEFAULT_DX_M = 0.001
DEFAULT_DT_S = 60.0
DEFAULT_THETA = 0.5
SENSORS = MODEL_SENSORS


@dataclass(frozen=True)
class Grid:
    """Uniform cells over the screw: faces and centres in screw coordinates [m]."""

    length_m: float
    n_cells: int

    @classmethod
    def from_dx(cls, length_m: float, dx_m: float) -> 'Grid':
        """Grid with cells as close to ``dx_m`` as divides the length (within 1 %)."""
        if not (dx_m > 0.0 and math.isfinite(dx_m)):
            raise ParameterError(f'dx_m: {dx_m} must be a positive number of metres')
        n = max(1, int(round(length_m / dx_m)))
        if abs(length_m / n - dx_m) > 0.01 * dx_m:
            raise ParameterError(
                f'dx_m: {dx_m:g} m does not divide the screw length {length_m:g} m '
                f'(nearest: {length_m / n:g} m)')
        if n < 8:
            raise ParameterError(f'dx_m: {dx_m:g} m gives only {n} cells; use at most '
                                 f'{length_m / 8:g} m')
        return cls(length_m, n)

    @property
    def dx_m(self) -> float:
        """Cell width [m]."""
        return self.length_m / self.n_cells

    @property
    def faces_m(self) -> FloatArray:
        """Cell faces, ``n_cells + 1`` values from 0 to L [m]."""
        return np.linspace(0.0, self.length_m, self.n_cells + 1)

    @property
    def centres_m(self) -> FloatArray:
        """Cell centres [m]."""
        return (np.arange(self.n_cells) + 0.5) * self.dx_m


@dataclass
class EnergyAccount:
    """Running energy balance of a model [J]."""

    heat_in_j: float = 0.0
    convected_j: float = 0.0


@dataclass(frozen=True)
class StepForcing:
    """What one step applies, averaged over the step (all per cell)."""

    heat_w: FloatArray          #: heat into each cell [W]
    conductance_w_per_k: FloatArray  #: convective conductance to ambient [W/K]
    ambient_c: float            #: mean ambient temperature [degC]


class SourceRecord:
    """
    Time integrals of the three boundary heat sources and of the convection.

    Kept over the steps of an implicit model (:attr:`ScrewModel.record`) for
    an observer (Eqs 1-9 with their multipliers, Eq 29): the bearings' heat
    [J per unit of ``front_frac``, ``rear_frac``], the nut's per cell [J], the
    convection coefficient of the free shaft times time [J/m^2 K], and the
    heat of ``extra_heat_fn`` (effects) per cell [J].
    """

    def __init__(self, model: 'ScrewModel') -> None:
        self.nut_j = np.zeros(model.s_m.size)
        self.extra_j = np.zeros(model.s_m.size)
        self.clear()

    def clear(self) -> None:
        """Start the integrals afresh."""
        self.front_j = self.rear_j = self.h_j_per_m2_k = self.span_s = 0.0
        self.nut_j.fill(0.0)
        self.extra_j.fill(0.0)

    def add(self, dt_s: float, front_w: float, rear_w: float, nut_w_per_m: float,
            nut_m: FloatArray, h_w_per_m2_k: float, extra_w: FloatArray | None = None) -> None:
        """Add one step of ``dt_s``: the sources, the nut's cells, the mean h, extra heat."""
        if extra_w is not None:
            self.extra_j += dt_s * extra_w
        self.front_j += dt_s * front_w
        self.rear_j += dt_s * rear_w
        self.nut_j += (dt_s * nut_w_per_m) * nut_m
        self.h_j_per_m2_k += dt_s * h_w_per_m2_k
        self.span_s += dt_s


#: Multipliers of the three heat sources from the field and the step [s].
HeatScale = Callable[[FloatArray, float, FloatArray], tuple[float, float, float]]


@dataclass(frozen=True)
class _StepMotion:
    """What the motion gives one step, computed ahead (:meth:`ScrewModel.prepare`)."""

    t_s: bytes                  #: the step's knots, as the trajectory must hold them
    x_m: bytes
    means: tuple[float, float, float]  #: mean front, rear heat factor; mean h [W/m2K]
    lo: int                     #: the cells the nut touches: lo:hi
    hi: int
    nut_heat: FloatArray        #: mean overlap weighted by the nut's heat factor [m]
    nut_conv: FloatArray        #: mean overlap weighted by h [m W/m2K]

    def fits(self, trajectory: Trajectory) -> bool:
        """Whether ``trajectory`` is the step's own motion (knot for knot)."""
        return trajectory.t_s.tobytes() == self.t_s and trajectory.x_m.tobytes() == self.x_m


class ScrewModel:
    """
    Temperature field of one screw, advanced in time along a trajectory.

    Parameters
    ----------
    machine
        The validated machine parameters.
    solver
        ``'implicit'`` (default) or ``'explicit'``.
    dx_m, dt_s
        Cell size [m] and largest time step [s]; the explicit solver takes its
        largest stable step when ``dt_s`` is None.
    theta
        Implicitness of the implicit solver (0.5 Crank-Nicolson, 1 backward
        Euler).
    heat_scale
        Optional ``f(temperature_c, dt_s, nut_heat) -> (front, rear, nut)``
        multipliers of the three heat sources, called once at the start of
        each step of ``dt_s`` (effects); ``nut_heat`` (cells) is where the
        nut's heat of the step goes, per unit flux.
    extra_heat_fn
        Optional ``f(ta_s, tb_s) -> heat per cell [W]``, the mean over the
        step (effects).

    """

    def __init__(self, machine: MachineModel, *, solver: str = 'implicit',
                 dx_m: float = DEFAULT_DX_M, dt_s: float | None = None,
                 theta: float = DEFAULT_THETA,
                 heat_scale: HeatScale | None = None,
                 extra_heat_fn: Callable[[float, float], FloatArray] | None = None
                 ) -> None:
        if solver not in SOLVERS:
            raise ParameterError(f"solver: '{solver}' is not one of {', '.join(SOLVERS)}")
        if not 0.5 <= theta <= 1.0:
            raise ParameterError(f'theta: {theta} must lie in [0.5, 1] for stability')
        self.machine = machine
        self.solver = solver
        self.theta = theta
        self.grid = Grid.from_dx(machine.screw.length_m, dx_m)
        sc, mat = machine.screw, machine.material
        self.dx_m = self.grid.dx_m
        self.faces_m = self.grid.faces_m
        self.s_m = self.grid.centres_m
        n = self.grid.n_cells
        d = sc.diameter_m
        self.area_m2 = math.pi * d * d / 4.0
        self.perimeter_m = math.pi * d
        self.capacity_j_per_k = mat.density_kg_per_m3 * mat.specific_heat_j_per_kg_k \
            * self.area_m2 * self.dx_m
        self.conductance_w_per_k = mat.conductivity_w_per_m_k * self.area_m2 / self.dx_m
        a, b = self.faces_m[:-1], self.faces_m[1:]
        lf, lr = machine.front_bearing.width_m, machine.rear_bearing.width_m
        if solver == 'implicit':
            self.front_frac = overlap_m(0.0, lf, a, b) / self.dx_m
            self.rear_frac = overlap_m(sc.length_m - lr, lr, a, b) / self.dx_m
        else:  # Eq 29 at the cell centres
            self.front_frac = (self.s_m <= lf).astype(float)
            self.rear_frac = (self.s_m >= sc.length_m - lr).astype(float)
        self.free_frac = np.clip(1.0 - self.front_frac - self.rear_frac, 0.0, 1.0)
        #: weights of the cells in the mean temperature under each bearing (sensors T1, T2)
        self.bearing_weights = {name: w / w.sum() for name, w in (
            ('front_bearing', overlap_m(0.0, lf, a, b)),
            ('rear_bearing', overlap_m(sc.length_m - lr, lr, a, b)))}
        self.rpm_ref = heat.screw_speed_rpm(machine.boundary.reference_feed_m_per_min,
                                            sc.lead_m)
        #: the bearings' heat at the reference speed, which every step's speed factors divide by
        self._ref_heat_w = tuple(float(heat.bearing_heat_w(b, self.rpm_ref))
                                 for b in (machine.front_bearing, machine.rear_bearing))
        self.heat_scale = heat_scale
        self.extra_heat_fn = extra_heat_fn
        self.temperature_c = np.full(n, machine.initial_temperature_c)
        self.initial_c = machine.initial_temperature_c
        self.time_s = 0.0
        self.energy = EnergyAccount()
        self._terms_cache: tuple[Trajectory, FloatArray] | None = None
        self._overlap_cache: dict[tuple[float, float], tuple[int, int, FloatArray]] = {}
        self._cache_lookups = self._cache_hits = 0
        self._prepared: dict[tuple[float, float], _StepMotion] = {}
        self._laplace_diag = np.full(n, 2.0 * self.conductance_w_per_k)
        self._laplace_diag[0] = self._laplace_diag[-1] = self.conductance_w_per_k
        self.dt_s = self._check_dt(dt_s)
        #: what the steps applied, kept for an observer (None: not kept)
        self.record: SourceRecord | None = None

    # ------------------------------------------------------------ time step
    def stable_dt_s(self) -> float:
        """Largest explicit step [s]: every coefficient of Eq 28 stays >= 0."""
        bc = self.machine.boundary
        h_max = max(bc.h_forced_w_per_m2_k, bc.h_free_w_per_m2_k)
        mat = self.machine.material
        rc = mat.density_kg_per_m3 * mat.specific_heat_j_per_kg_k
        gamma_per_s = mat.conductivity_w_per_m_k / (rc * self.dx_m ** 2)
        beta_h = 4.0 * h_max / (rc * self.machine.screw.diameter_m)
        end = gamma_per_s + h_max / (rc * self.dx_m)
        return 1.0 / max(2.0 * gamma_per_s + beta_h, end)

    def _check_dt(self, dt_s: float | None) -> float:
        if self.solver == 'explicit':
            limit = self.stable_dt_s()
            if dt_s is None:
                return limit
            if not dt_s > 0.0:
                raise ParameterError(f'dt_s: {dt_s} must be positive')
            if dt_s > limit * (1.0 + 1e-9):
                mat = self.machine.material
                gamma = mat.conductivity_w_per_m_k * dt_s / (
                    mat.density_kg_per_m3 * mat.specific_heat_j_per_kg_k * self.dx_m ** 2)
                raise StabilityError(
                    f'dt_s: explicit step {dt_s:g} s with dx_m = {self.dx_m:g} m is unstable '
                    f'(gamma = {gamma:.3g}, must be <= 0.5 less the convection term); the '
                    f'largest stable step is dt_s = {limit:.6g} s, or use solver implicit')
            return float(dt_s)
        dt = DEFAULT_DT_S if dt_s is None else dt_s
        if not dt > 0.0:
            raise ParameterError(f'dt_s: {dt} must be positive')
        return float(dt)

    # ------------------------------------------------------------ state
    def reset(self, temperature_c: FloatArray | float | None = None,
              time_s: float = 0.0) -> None:
        """Set the state (default: uniform initial temperature) and clear the account."""
        t0 = self.initial_c if temperature_c is None else temperature_c
        self.temperature_c = np.broadcast_to(np.asarray(t0, dtype=float),
                                             self.s_m.shape).copy()
        self.time_s = float(time_s)
        self.energy = EnergyAccount()

    def stored_j(self) -> float:
        """Heat stored since the initial state [J]."""
        return float(self.capacity_j_per_k * np.sum(self.temperature_c - self.initial_c))

    # ------------------------------------------------------------ forcing
    def _speed_terms(self, speed_m_per_s: FloatArray
                     ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Front, rear and nut heat factors and convection coefficient at some speeds."""
        m = self.machine
        rpm = np.abs(speed_m_per_s) * 60.0 / m.screw.lead_m
        front = heat.bearing_speed_factor(m.front_bearing, rpm, self.rpm_ref, self._ref_heat_w[0])
        rear = heat.bearing_speed_factor(m.rear_bearing, rpm, self.rpm_ref, self._ref_heat_w[1])
        nut = heat.nut_speed_factor(rpm, self.rpm_ref)
        bc = m.boundary
        forced = bc.h_forced_w_per_m2_k * convection.forced_speed_scale(rpm, self.rpm_ref)
        h = np.where(rpm > 0.0, np.maximum(forced, bc.h_free_w_per_m2_k), bc.h_free_w_per_m2_k)
        return front, rear, nut, h

    def _interval_terms(self, trajectory: Trajectory) -> FloatArray:
        """Speed terms of every interval of a trajectory, shape (4, knots + 1), cached."""
        cached = self._terms_cache
        if cached is not None and cached[0] is trajectory:
            return cached[1]
        terms = np.array(self._speed_terms(trajectory.interval_speeds_m_per_s()))
        self._terms_cache = (trajectory, terms)
        return terms

    def _mean_overlap(self, u0: FloatArray, u1: FloatArray) -> tuple[int, int, FloatArray]:
        """Mean nut overlap [m] of the cells over linear pieces: (lo, hi, (pieces, hi-lo))."""
        ln = self.machine.nut.length_m
        lo = max(0, int(math.floor(min(u0.min(), u1.min()) / self.dx_m)) - 1)
        hi = min(self.s_m.size, int(math.ceil((max(u0.max(), u1.max()) + ln) / self.dx_m)) + 1)
        return lo, hi, swept_overlap_m(u0, u1, ln, self.faces_m[lo:hi],
                                       self.faces_m[lo + 1:hi + 1])

    def _cache_full_pieces(self, keys: Iterable[tuple[float, float]]) -> None:
        """
        Cache the mean overlaps of whole trajectory intervals ``(x0, x1)``.

        A triangle wave repeats two strokes, so most intervals are hits; the
        misses (every interval of a live update: measured positions never
        repeat) are computed together in one call, each keeping its own cells.
        """
        wanted = list(dict.fromkeys(keys))
        missing = [key for key in wanted if key not in self._overlap_cache]
        self._cache_lookups += len(wanted)
        self._cache_hits += len(wanted) - len(missing)
        if not missing:
            return
        if len(self._overlap_cache) + len(missing) > 512:
            self._overlap_cache.clear()  # bounded memory; the step's own keys are all redone
            missing = wanted
        start, ln = self.machine.screw.travel_start_m, self.machine.nut.length_m
        u0 = start + np.array([key[0] for key in missing])
        u1 = start + np.array([key[1] for key in missing])
        lo_all, _, mo_all = self._mean_overlap(u0, u1)
        for j, key in enumerate(missing):
            lo = max(0, int(math.floor(min(u0[j], u1[j]) / self.dx_m)) - 1)
            hi = min(self.s_m.size, int(math.ceil((max(u0[j], u1[j]) + ln) / self.dx_m)) + 1)
            self._overlap_cache[key] = (lo, hi, mo_all[j, lo - lo_all:hi - lo_all].copy())

    def forcing(self, trajectory: Trajectory, ta_s: float, tb_s: float,
                ambient: Ambient) -> StepForcing:
        """Heat and convection over ``[ta, tb]``, exactly averaged over the motion."""
        dt = tb_s - ta_s
        bc = self.machine.boundary
        ahead = self._prepared.pop((ta_s, tb_s), None) if self._prepared else None
        if ahead is not None and not ahead.fits(trajectory):
            ahead = None
        if ahead is None:
            pcs = trajectory.pieces(ta_s, tb_s)
            f_front, f_rear, f_nut, h = self._interval_terms(trajectory)[:, pcs.interval + 1]
            w = pcs.duration_s / dt
            means = (float(w @ f_front), float(w @ f_rear), float(w @ h))
        else:
            means = ahead.means
        pdx = self.perimeter_m * self.dx_m
        h_mean = means[2]
        cond = pdx * h_mean * self.free_frac
        # the nut per unit flux: exact mean overlap of each cell over each linear piece
        nut = np.zeros(self.s_m.size)
        if ahead is not None:
            nut[ahead.lo:ahead.hi] = ahead.nut_heat
            cond[ahead.lo:ahead.hi] -= self.perimeter_m * ahead.nut_conv
        else:
            self._add_nut(pcs, w * f_nut, self.perimeter_m * w * h, nut, cond)
        scale = (1.0, 1.0, 1.0) if self.heat_scale is None else self.heat_scale(
            self.temperature_c, dt, nut)
        heat_w = pdx * (means[0] * scale[0] * bc.q_front_w_per_m2 * self.front_frac
                        + means[1] * scale[1] * bc.q_rear_w_per_m2 * self.rear_frac)
        extra = None if self.extra_heat_fn is None else self.extra_heat_fn(ta_s, tb_s)
        if extra is not None:
            heat_w += extra
        heat_w += (self.perimeter_m * bc.q_nut_w_per_m2 * scale[2]) * nut
        cond[-1] += h_mean * self.area_m2  # rear end face, Eq 27
        if self.record is not None:
            self.record.add(dt, pdx * means[0] * scale[0] * bc.q_front_w_per_m2,
                            pdx * means[1] * scale[1] * bc.q_rear_w_per_m2,
                            self.perimeter_m * bc.q_nut_w_per_m2 * scale[2], nut, h_mean,
                            extra)
        amb = ambient(ta_s, tb_s) if callable(ambient) else float(ambient)
        return StepForcing(heat_w, np.maximum(cond, 0.0), amb)

    def _add_nut(self, pcs: Pieces, w_heat: FloatArray, w_conv: FloatArray,
                 heat: FloatArray, cond: FloatArray) -> None:
        """Add the nut's share of the pieces (weights per piece) to ``heat`` and ``cond``."""
        full = np.flatnonzero(pcs.full)
        # measured positions never repeat: once the cache has shown that (fewer than a
        # quarter hits), all pieces go through one call, as the partial ones do
        caching = self._cache_lookups < 512 or 4 * self._cache_hits >= self._cache_lookups
        part = np.flatnonzero(~pcs.full) if caching else np.arange(pcs.full.size)
        if full.size and caching:
            groups: dict[tuple[float, float], list[float]] = {}
            for j in full:
                acc = groups.setdefault((pcs.x0_m[j], pcs.x1_m[j]), [0.0, 0.0])
                acc[0] += w_heat[j]
                acc[1] += w_conv[j]
            self._cache_full_pieces(groups)
            for key, (wh, wc) in groups.items():
                lo, hi, mo = self._overlap_cache[key]
                heat[lo:hi] += wh * mo
                cond[lo:hi] -= wc * mo
        if part.size:
            start = self.machine.screw.travel_start_m
            share = swept_overlap_sum_m(start + pcs.x0_m[part], start + pcs.x1_m[part],
                                        (w_heat[part], w_conv[part]),
                                        self.machine.nut.length_m, self.faces_m)
            heat += share[0]
            cond -= share[1]

    def prepare(self, trajectory: Trajectory, edges_s: npt.ArrayLike) -> None:
        """
        Compute ahead what the motion gives the steps between consecutive ``edges_s``.

        The edges are knots of ``trajectory``, strictly increasing. The speed
        terms and the nut's mean overlaps of all those steps are computed in
        a few array passes instead of a few dozen per step; :meth:`forcing`
        takes a step's share once, when it is asked for exactly that step
        along a trajectory of exactly its knots (a live update of the twin),
        and computes anything else as before. Replaces what an earlier call
        prepared.
        """
        self._prepared = {}
        t, x = trajectory.t_s, trajectory.x_m
        edges = np.asarray(edges_s, dtype=float)
        knots = np.searchsorted(t, edges)
        if (self.solver != 'implicit' or edges.size < 2 or knots[-1] >= t.size
                or not np.array_equal(t[knots], edges) or np.any(np.diff(knots) < 1)):
            return
        for k0 in range(0, edges.size - 1, 256):  # bounded temporaries
            self._prepare_steps(t, x, knots[k0:k0 + 257])

    def _prepare_steps(self, t: FloatArray, x: FloatArray, knots: npt.NDArray[np.int_]
                       ) -> None:
        """:meth:`prepare` for the steps between the knots of indices ``knots``."""
        j = np.arange(knots[0], knots[-1])                   # the intervals
        starts = knots[:-1] - knots[0]
        step = np.searchsorted(knots, j, side='right') - 1   # the step of each interval
        dur = t[j + 1] - t[j]
        dt = np.diff(t[knots])
        w = dur / dt[step]
        f_front, f_rear, f_nut, h = self._speed_terms((x[j + 1] - x[j]) / dur)
        means = [np.add.reduceat(w * f, starts) for f in (f_front, f_rear, h)]
        start, ln, n = self.machine.screw.travel_start_m, self.machine.nut.length_m, self.s_m.size
        u0, u1 = start + x[j], start + x[j + 1]
        lo = np.maximum(0, np.floor(np.minimum(u0, u1) / self.dx_m).astype(int) - 1)
        hi = np.minimum(n, np.ceil((np.maximum(u0, u1) + ln) / self.dx_m).astype(int) + 1)
        lo_k, hi_k = np.minimum.reduceat(lo, starts), np.maximum.reduceat(hi, starts)
        cells = np.minimum(lo_k[step][:, None] + np.arange(int(np.max(hi_k - lo_k))), n - 1)
        mo = swept_overlap_m(u0, u1, ln, self.faces_m[cells], self.faces_m[cells + 1])
        heat = np.add.reduceat((w * f_nut)[:, None] * mo, starts, axis=0)
        conv = np.add.reduceat((w * h)[:, None] * mo, starts, axis=0)
        for k in range(starts.size):
            a, b = knots[k], knots[k + 1] + 1
            width = hi_k[k] - lo_k[k]
            self._prepared[(float(t[a]), float(t[b - 1]))] = _StepMotion(
                t[a:b].tobytes(), x[a:b].tobytes(),
                (float(means[0][k]), float(means[1][k]), float(means[2][k])),
                int(lo_k[k]), int(hi_k[k]), heat[k, :width].copy(), conv[k, :width].copy())

    # ------------------------------------------------------------ stepping
    def advance(self, trajectory: Trajectory, t_end_s: float,
                ambient: Ambient | None = None) -> None:
        """Advance the state from ``time_s`` to ``t_end_s`` along the trajectory."""
        span = t_end_s - self.time_s
        if span < 0.0:
            raise ParameterError(f't_end_s: {t_end_s} s is before the model time '
                                 f'{self.time_s} s')
        if span == 0.0:
            return
        amb = self.machine.ambient_c if ambient is None else ambient
        steps = max(1, int(math.ceil(span / self.dt_s - 1e-9)))
        if self.solver == 'explicit':
            self._advance_explicit(trajectory, t_end_s, steps, amb)
            return
        edges = self.time_s + span * np.arange(steps + 1) / steps
        edges[-1] = t_end_s
        for ta, tb in zip(edges[:-1], edges[1:]):
            self._implicit_step(self.forcing(trajectory, float(ta), float(tb), amb),
                                float(tb - ta))
        self.time_s = float(t_end_s)

    def _implicit_step(self, f: StepForcing, dt: float) -> None:
        th = self.theta
        t0 = self.temperature_c
        g = self.conductance_w_per_k
        cdt = self.capacity_j_per_k / dt
        kdiag = self._laplace_diag + f.conductance_w_per_k
        rhs = cdt * t0 + f.heat_w + f.conductance_w_per_k * f.ambient_c
        if th < 1.0:
            kt = kdiag * t0
            kt[1:] -= g * t0[:-1]
            kt[:-1] -= g * t0[1:]
            rhs -= (1.0 - th) * kt
        diag = cdt + th * kdiag
        off = np.full(t0.size - 1, -th * g)
        _, _, t1, info = lapack.dptsv(diag, off, rhs)
        if info != 0:  # pragma: no cover - the matrix is SPD by construction
            raise ParameterError(f'implicit solve failed (LAPACK dptsv info {info})')
        t_mid = th * t1 + (1.0 - th) * t0
        self.energy.heat_in_j += dt * float(f.heat_w.sum())
        self.energy.convected_j += dt * float(
            f.conductance_w_per_k @ (t_mid - f.ambient_c))
        self.temperature_c = t1

    def _advance_explicit(self, trajectory: Trajectory, t_end_s: float, steps: int,
                          ambient: Ambient) -> None:
        """Eq 28 with Eq 29 at the cell centres, forward in time."""
        m, bc = self.machine, self.machine.boundary
        dt = (t_end_s - self.time_s) / steps
        mat = m.material
        rc = mat.density_kg_per_m3 * mat.specific_heat_j_per_kg_k
        gamma = mat.conductivity_w_per_m_k * dt / (rc * self.dx_m ** 2)
        beta = 4.0 * dt / (rc * m.screw.diameter_m)
        end_face = beta * m.screw.diameter_m / (4.0 * self.dx_m)
        s = self.s_m
        n = s.size
        start, ln = m.screw.travel_start_m, m.nut.length_m
        pdx_dt = self.perimeter_m * self.dx_m * dt
        t = self.temperature_c.copy()
        t0 = self.time_s
        chunk = 4096
        for c0 in range(0, steps, chunk):
            idx = np.arange(c0, min(steps, c0 + chunk))
            times = t0 + idx * dt
            pos = trajectory.position_m(times)
            f_front, f_rear, f_nut, h = self._speed_terms(trajectory.speed_m_per_s(times))
            amb = np.array([ambient(tt, tt + dt) if callable(ambient) else ambient
                            for tt in times]) if callable(ambient) else np.full(
                times.size, float(ambient))
            lo = np.ceil((start + pos) / self.dx_m - 0.5).astype(int)
            hi = np.floor((start + pos + ln) / self.dx_m - 0.5).astype(int) + 1
            for j in range(times.size):
                i0, i1 = max(lo[j], 0), min(hi[j], n)
                scale = (1.0, 1.0, 1.0)
                if self.heat_scale is not None:
                    nut = np.zeros(n)
                    nut[i0:i1] = f_nut[j]
                    scale = self.heat_scale(t, dt, nut)
                q = (f_front[j] * scale[0] * bc.q_front_w_per_m2) * self.front_frac \
                    + (f_rear[j] * scale[1] * bc.q_rear_w_per_m2) * self.rear_frac
                lat = self.free_frac.copy()
                lat[i0:i1] = 0.0
                q[i0:i1] += f_nut[j] * scale[2] * bc.q_nut_w_per_m2
                if self.extra_heat_fn is not None:
                    q += self.extra_heat_fn(times[j], times[j] + dt) / (
                        self.perimeter_m * self.dx_m)
                self.energy.heat_in_j += pdx_dt * float(np.sum(q))
                loss = h[j] * lat * (t - amb[j])
                self.energy.convected_j += pdx_dt * float(np.sum(loss)) + (
                    dt * h[j] * self.area_m2 * (t[-1] - amb[j]))
                q -= loss
                new = (1.0 - 2.0 * gamma) * t
                new[1:-1] += gamma * (t[:-2] + t[2:])
                new[0] = (1.0 - gamma) * t[0] + gamma * t[1]
                new[-1] = gamma * t[-2] + (1.0 - gamma) * t[-1] \
                    + end_face * h[j] * (amb[j] - t[-1])
                new += beta * q
                t = new
        self.temperature_c = t
        self.time_s = float(t_end_s)

    # ------------------------------------------------------------ outputs
    def growth_faces_m(self, temperature_c: FloatArray | None = None) -> FloatArray:
        """Growth at the cell faces for the installation method (Eqs 31-32) [m]."""
        temp = self.temperature_c if temperature_c is None else temperature_c
        free = free_growth_faces_m(temp - self.initial_c, self.dx_m,
                                   self.machine.material.expansion_per_k)
        return installed_growth_faces_m(free, self.faces_m, self.machine.installation)

    def growth_m(self, s_m: npt.ArrayLike | None = None) -> FloatArray:
        """Growth at screw coordinates (default: the cell centres) [m]."""
        return growth_at_m(self.growth_faces_m(), self.faces_m,
                           self.s_m if s_m is None else s_m)

    def deviation_m(self, targets_x_m: npt.ArrayLike) -> FloatArray:
        """Positioning deviation at axis targets x: growth at the nut's mid-length [m]."""
        return self.growth_m(deviation_positions_m(self.machine, targets_x_m))

    def sensors_c(self, nut_x_m: float) -> dict[str, float]:
        """Model temperatures of the bearings (T1, T2) and of the nut at ``nut_x_m`` (T3)."""
        return sensor_temperatures(self, self.temperature_c, nut_x_m)


def sensor_temperatures(model: ScrewModel, temperature_c: FloatArray,
                        nut_x_m: float) -> dict[str, float]:
    """Mean temperature under the front bearing, the rear bearing and the nut [degC]."""
    out = {name: float(w @ temperature_c) for name, w in model.bearing_weights.items()}
    lo, hi, w = nut_window(model, nut_x_m)
    out['nut'] = float(w @ temperature_c[lo:hi])
    return out


def nut_window(model: ScrewModel, nut_x_m: float) -> tuple[int, int, FloatArray]:
    """Return the cells ``lo:hi`` under the nut at axis position x, their weights (sum 1)."""
    m = model.machine
    u, ln = m.screw.travel_start_m + nut_x_m, m.nut.length_m
    lo = max(0, int(np.searchsorted(model.faces_m, u)) - 1)
    hi = int(np.searchsorted(model.faces_m, u + ln)) + 1
    w = overlap_m(u, ln, model.faces_m[lo:hi], model.faces_m[lo + 1:hi + 1])
    return lo, hi, w / w.sum()


@dataclass(frozen=True)
class SimulationResult:
    """Temperature and growth of the screw at the output times."""

    machine: MachineModel
    t_s: FloatArray                 #: output times [s]
    s_m: FloatArray                 #: cell centres [m]
    faces_m: FloatArray             #: cell faces [m]
    temperature_c: FloatArray       #: (times, cells) [degC]
    growth_faces_m: FloatArray      #: (times, cells + 1) growth at the faces [m]
    nut_x_m: FloatArray             #: nut axis coordinate at the output times [m]
    sensors_c: Mapping[str, FloatArray] = field(default_factory=dict)  #: model sensors
    energy: Mapping[str, float] = field(default_factory=dict)  #: heat in/convected/stored

    @property
    def growth_m(self) -> FloatArray:
        """Growth at the cell centres, (times, cells) [m]."""
        return growth_at_m(self.growth_faces_m, self.faces_m, self.s_m)

    def deviation_um(self, targets_x_m: npt.ArrayLike) -> FloatArray:
        """Positioning deviation at axis targets, (times, targets) [um]."""
        pos = deviation_positions_m(self.machine, targets_x_m)
        return 1e6 * growth_at_m(self.growth_faces_m, self.faces_m, pos)


def simulate(machine: MachineModel, trajectory: Trajectory, times_s: Iterable[float], *,
             solver: str = 'implicit', dx_m: float = DEFAULT_DX_M, dt_s: float | None = None,
             theta: float = DEFAULT_THETA, ambient: Ambient | None = None,
             progress: bool | None = False, model: ScrewModel | None = None
             ) -> SimulationResult:
    """
    Run the model along a trajectory and keep the state at the output times.

    ``times_s`` are absolute times on the trajectory's clock, increasing, not
    before the model's start (time 0, or ``model.time_s`` when a prepared
    model is passed). ``progress``: True shows a progress bar, None shows one
    when stderr is a terminal.
    """
    mdl = model if model is not None else ScrewModel(
        machine, solver=solver, dx_m=dx_m, dt_s=dt_s, theta=theta)
    times = np.asarray(list(times_s), dtype=float)
    if times.size == 0 or np.any(np.diff(times) < 0.0) or times[0] < mdl.time_s:
        raise ParameterError('times: output times must be increasing and not before the '
                             f'start ({mdl.time_s:g} s)')
    temps, grow = [], []
    sensors: dict[str, list[float]] = {k: [] for k in SENSORS}
    nut_x = trajectory.position_m(times)
    bar = _progress(times.size, progress, f'{mdl.solver} {machine.name}'.strip())
    for t, x in zip(times, nut_x):
        mdl.advance(trajectory, float(t), ambient)
        temps.append(mdl.temperature_c.copy())
        grow.append(mdl.growth_faces_m())
        for k, v in mdl.sensors_c(float(x)).items():
            sensors[k].append(v)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    stored = mdl.stored_j()
    return SimulationResult(
        machine=machine, t_s=times, s_m=mdl.s_m, faces_m=mdl.faces_m,
        temperature_c=np.array(temps), growth_faces_m=np.array(grow), nut_x_m=nut_x,
        sensors_c={k: np.array(v) for k, v in sensors.items()},
        energy={'heat_in_j': mdl.energy.heat_in_j, 'convected_j': mdl.energy.convected_j,
                'stored_j': stored})


def _progress(total: int, enabled: bool | None, desc: str):  # noqa: ANN202 - tqdm or None
    if enabled is False:
        return None
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit='output', leave=False,
                disable=None if enabled is None else False)
