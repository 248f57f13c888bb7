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
A Kalman filter on the screw model: the field corrected from the sensors.

The model (Eqs 18-29) advances the field as it always does; the filter
keeps the covariance of its error in a reduced space and, at each set of
sensor readings, corrects the field, the sensor lags and (``state+fluxes``)
the multipliers of the three boundary fluxes. The mean error is zero after
each correction (the correction is applied to the model), so only the
covariance is carried: an error-state filter.

Reduced model. With ``C = c I`` the cells' capacity and ``K0`` the
conduction and free convection matrix of Eqs 28-29 (the axis at rest), the
modes ``K0 phi_i = c lambda_i phi_i`` (orthonormal) decouple the field. The
filter keeps the ``r`` slowest. The convection of each update (forced while
the axis moves; its mean coefficient over the free shaft and the end face)
enters as ``Phi^T diag(G - G0) Phi / c`` (the cells under the nut, which do
not convect, are taken to: 0.12 m of the shaft's 1.8). For a heat input
``b`` [W per cell] and a sensor's weights ``w``, the impulse response of the
neglected modes is ``sum_{i>r} (w.phi_i)(phi_i.b) exp(-lambda_i t) / c``;
its L1 norm bounds the peak error of the reduced response to any input
of peak 1 (:func:`truncation_bound`).

Error state: ``[z (r modes) | lag stages of the lagged sensors | flux
multipliers (state+fluxes): x1..x3 and, when the machine file has effects
that heat the screw (``motor_heat``, ``unexplained_source``), one on their
heat]``. Process noise is heat at the bearings
(``heat_sd`` of each one's heat at the reference feed, moving or not: heat
the model lacks, a motor's, stays after the axis stops), at the nut
(``heat_sd`` of its heat, where it went) and on the whole shaft
(``floor_w``), white over ``heat_time_s``; the multipliers walk at
``flux_walk_per_sqrt_h``. Readings are taken one sensor at a time (scalar
updates, symmetrised).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Mapping, Sequence

import numpy as np
import numpy.typing as npt
from scipy.linalg import eigh_tridiagonal, expm

from ballscrew_thermal.core.duty import overlap_m
from ballscrew_thermal.core.errors import ParameterError
from ballscrew_thermal.core.solver import nut_window, ScrewModel, SourceRecord

FloatArray = npt.NDArray[np.float64]

MODES = ('off', 'state', 'state+fluxes')
#: The boundary fluxes the filter can adapt, in the order of the model's heat multipliers.
FLUXES = ('q_front_w_per_m2', 'q_rear_w_per_m2', 'q_nut_w_per_m2')
#: Multipliers of the fluxes are kept within these bounds.
FLUX_BOUNDS = (0.1, 10.0)


@dataclass(frozen=True)
class ObserverSettings:
    """Tuning of the filter (SI units; relative values are fractions)."""

    mode: str = 'state+fluxes'      #: the filter's full form (the twin's default: its params')
    n_modes: int = 16               #: slow modes kept
    initial_sd_k: float = 0.5       #: sd of the initial field [K] (uniform part)
    heat_sd: float = 0.1            #: relative sd of each source's heat
    heat_time_s: float = 600.0      #: correlation time of that error [s]
    floor_w: float = 0.5            #: sd of unmodelled heat spread over the shaft [W]
    flux_sd: float = 0.3            #: initial relative sd of the flux multipliers
    flux_walk_per_sqrt_h: float = 0.1  #: random walk of the multipliers [1/sqrt(h)]
    noise_sd_c: float = 0.05        #: sensor noise when a reading carries no variance [K]

    def __post_init__(self) -> None:
        """Check the settings."""
        if self.mode not in MODES[1:]:
            raise ParameterError(f"observer: '{self.mode}' is not one of {', '.join(MODES)}")
        if not 1 <= self.n_modes <= 200:
            raise ParameterError(f'observer_modes: {self.n_modes} must lie in 1..200')
        for name in ('initial_sd_k', 'heat_sd', 'heat_time_s', 'floor_w', 'flux_sd',
                     'flux_walk_per_sqrt_h', 'noise_sd_c'):
            value = getattr(self, name)
            if not (value >= 0.0 and math.isfinite(value)):
                raise ParameterError(f'observer {name}: {value} must be a number >= 0')

    @property
    def fluxes(self) -> bool:
        """Return whether the flux multipliers are estimated."""
        return self.mode == 'state+fluxes'


def convection_per_h(model: ScrewModel) -> FloatArray:
    """Return each cell's convecting area: free shaft, rear end face (Eqs 27, 29) [m^2]."""
    area = model.perimeter_m * model.dx_m * model.free_frac
    area[-1] += model.area_m2
    return area


def rest_conductance_w_per_k(model: ScrewModel) -> FloatArray:
    """Return the convective conductance of each cell at rest (Eqs 27, 29) [W/K]."""
    return model.machine.boundary.h_free_w_per_m2_k * convection_per_h(model)


#: Below this norm of ``A dt`` the exponential is its Taylor series to the fourth power
#: (error < TAYLOR_NORM^5 / 120, 3e-9); above, scipy's Pade approximant.
TAYLOR_NORM = 0.05


def _exp_and_integral(a: FloatArray, span_s: float) -> tuple[FloatArray, FloatArray]:
    """``exp(-A dt)`` and its integral over ``[0, dt]`` (A symmetric positive definite)."""
    m = a * span_s
    if np.abs(m).sum(axis=0).max() < TAYLOR_NORM:  # one-second steps: a few products
        eye = np.eye(a.shape[0])
        m2 = m @ m
        m3 = m2 @ m
        fzz = eye - m + m2 / 2.0 - m3 / 6.0 + m3 @ m / 24.0
        return fzz, span_s * (eye - m / 2.0 + m2 / 6.0 - m3 / 24.0 + m3 @ m / 120.0)
    fzz = expm(-m)
    return fzz, np.linalg.solve(a, np.eye(a.shape[0]) - fzz)


def _noise_integral(a: FloatArray, psd: FloatArray, span_s: float, gain: FloatArray
                    ) -> FloatArray:
    """
    Return ``int_0^dt exp(-A s) W exp(-A s) ds`` for white noise of PSD ``W`` (A symmetric).

    A short step takes ``G W G / dt`` with ``G`` the integral of ``exp(-A s)``
    (equal to first order); a long one the exact integral in A's eigenbasis
    (the short form falls towards 0 as the step grows: 56 % of it at 1 h).
    """
    if np.abs(a * span_s).sum(axis=0).max() < TAYLOR_NORM:
        return gain @ psd @ gain.T / span_s
    rates, vectors = np.linalg.eigh(a)
    w = vectors.T @ psd @ vectors
    total = rates[:, None] + rates[None, :]
    return vectors @ (w * (-np.expm1(-total * span_s) / total)) @ vectors.T


def reference_heat_w(model: ScrewModel) -> FloatArray:
    """
    Return the heat of the three sources at the reference feed, (3, cells) [W].

    The bearings' under their seats; the nut's spread over the cells its
    travel sweeps (Eqs 1-9 with Table 3's fluxes).
    """
    m, bc = model.machine, model.machine.boundary
    pdx = model.perimeter_m * model.dx_m
    lo = m.screw.travel_start_m
    hi = lo + m.screw.travel_m + m.nut.length_m
    faces = model.faces_m
    swept = overlap_m(lo, hi - lo, faces[:-1], faces[1:])
    nut = bc.q_nut_w_per_m2 * model.perimeter_m * m.nut.length_m * swept / swept.sum()
    return np.array([pdx * bc.q_front_w_per_m2 * model.front_frac,
                     pdx * bc.q_rear_w_per_m2 * model.rear_frac, nut])


def _modes(model: ScrewModel, count: int | None) -> tuple[FloatArray, FloatArray]:
    """Return rates [1/s] and orthonormal shapes of the slowest ``count`` modes (None: all)."""
    c = model.capacity_j_per_k
    diag = (model._laplace_diag + rest_conductance_w_per_k(model)) / c
    off = np.full(diag.size - 1, -model.conductance_w_per_k / c)
    n = diag.size if count is None else min(count, diag.size)
    rates, shapes = eigh_tridiagonal(diag, off, select='i', select_range=(0, n - 1))
    return rates, shapes


def truncation_bound(model: ScrewModel, n_modes: int, heat_w: FloatArray,
                     weights: FloatArray) -> tuple[float, float]:
    """
    Bound the reduced model's error; return it with the full model's gain.

    Returns ``(bound, gain)`` [K per unit input]: the L1 norm bound of the
    neglected modes' impulse response from heat ``heat_w`` [W per cell] to
    the sensor ``weights . T``, and the full model's steady gain.
    """
    rates, shapes = _modes(model, None)
    c = model.capacity_j_per_k
    residue = (weights @ shapes) * (shapes.T @ heat_w) / c
    gain = float(np.sum(residue / rates))
    return float(np.sum(np.abs(residue[n_modes:]) / rates[n_modes:])), gain


@dataclass(frozen=True)
class Reading:
    """One sensor reading and what the model predicts for it."""

    value_c: float                  #: measured [degC]
    predicted_c: float              #: the model's sensor, lag and gain applied [degC]
    variance_c2: float = 0.0        #: reading's variance (0: the settings' noise) [K^2]


@dataclass(frozen=True)
class Innovation:
    """A sensor's innovation and its variance."""

    sensor: str
    stamp_s: float
    value_k: float                  #: reading minus prediction (before this update) [K]
    variance_k2: float              #: its predicted variance [K^2]

    @property
    def nis(self) -> float:
        """Return the normalised innovation squared (1 on average when consistent)."""
        return self.value_k * self.value_k / self.variance_k2


@dataclass(frozen=True)
class Correction:
    """What one update changes in the model."""

    field_k: FloatArray             #: added to each cell [K]
    lag_k: Mapping[str, FloatArray]  #: added to each rise stage of a lagged sensor [K]
    flux: FloatArray                #: the new flux multipliers
    innovations: tuple[Innovation, ...]


class Observer:
    """
    The error covariance of a model and the corrections of its readings.

    Parameters
    ----------
    model
        The implicit model the twin advances; the observer sets its
        :attr:`~ScrewModel.record` and reads it at each :meth:`predict`.
    sensors
        The sensors assimilated (``front_bearing``, ``rear_bearing``, ``nut``).
    lags
        Per lagged sensor: its stage time constants [s] and gain (``sensor_lag``).
    settings
        The tuning.

    """

    def __init__(self, model: ScrewModel, sensors: Sequence[str],
                 lags: Mapping[str, tuple[Sequence[float], float]] | None = None,
                 settings: ObserverSettings = ObserverSettings(), *,
                 extra_heat: bool = False) -> None:
        if model.solver != 'implicit':
            raise ParameterError('observer: needs solver implicit')
        unknown = [s for s in sensors if s not in ('front_bearing', 'rear_bearing', 'nut')]
        if unknown:
            raise ParameterError(f'observer: sensor {unknown[0]!r} is not one the model predicts')
        self.model = model
        self.settings = settings
        self.sensors = tuple(sensors)
        self.rates, self.shapes = _modes(model, settings.n_modes)
        r = self.rates.size
        self.capacity = model.capacity_j_per_k
        per_h = convection_per_h(model)
        self.convection_projection = self.shapes.T @ (per_h[:, None] * self.shapes) / self.capacity
        self.convection_column = self.shapes.T @ per_h / self.capacity
        self.front_column = self.shapes.T @ model.front_frac / self.capacity
        self.rear_column = self.shapes.T @ model.rear_frac / self.capacity
        self.h_free = model.machine.boundary.h_free_w_per_m2_k
        self.lags = {k: (tuple(float(t) for t in taus), float(gain))
                     for k, (taus, gain) in (lags or {}).items() if k in self.sensors}
        self.lag_index: dict[str, slice] = {}
        n = r
        for name in self.sensors:
            if name in self.lags:
                self.lag_index[name] = slice(n, n + len(self.lags[name][0]))
                n += len(self.lags[name][0])
        #: multipliers: x1..x3 and, with ``extra_heat``, the machine file's extra heat
        self.multipliers = 3 + int(extra_heat)
        self.flux_index = slice(n, n + self.multipliers) if settings.fluxes else slice(n, n)
        self.size = n + (self.multipliers if settings.fluxes else 0)
        self.bearing_rows = {k: w @ self.shapes for k, w in model.bearing_weights.items()}
        floor = self.shapes.T @ np.full(model.s_m.size, 1.0 / model.s_m.size) / self.capacity
        bearings = self.shapes.T @ reference_heat_w(model)[:2].T / self.capacity
        s = settings
        #: the process noise's heat PSD in the modes [K^2/s]: the bearings and the floor
        self.heat_psd = s.heat_time_s * (s.heat_sd ** 2 * bearings @ bearings.T
                                         + s.floor_w ** 2 * np.outer(floor, floor))
        self.record = model.record = SourceRecord(model)
        self.flux = np.ones(self.multipliers)
        self.covariance = self.initial_covariance()
        #: the last prediction's transition, its integral over the span (modes), the
        #: sources' and the air's columns (per unit multiplier, per K), for the monitor
        self.last_transition = np.eye(self.size)
        self.last_gain = np.zeros((r, r))
        self.last_source_columns = np.zeros((r, 3))
        self.last_ambient_column = np.zeros(r)
        #: per sensor of the last update: its measurement row and gain
        self.last_gains: dict[str, tuple[FloatArray, FloatArray]] = {}

    # -- state --------------------------------------------------------------------

    def initial_covariance(self) -> FloatArray:
        """Return the covariance of a cold start: uniform field error, fluxes as filed."""
        s = self.settings
        p = np.zeros((self.size, self.size))
        uniform = self.shapes.T @ np.ones(self.model.s_m.size)  # the modes of 1 K everywhere
        r = self.rates.size
        p[:r, :r] = s.initial_sd_k ** 2 * np.outer(uniform, uniform) + np.diag(
            np.full(r, 1e-4 * s.initial_sd_k ** 2))
        if s.fluxes:
            p[self.flux_index, self.flux_index] = np.eye(self.multipliers) * s.flux_sd ** 2
        return p

    def reset(self, flux: Sequence[float] | None = None) -> None:
        """Start again: a cold covariance and the given (default: filed) multipliers."""
        self.flux = np.ones(self.multipliers) if flux is None else np.clip(
            np.array(flux, dtype=float), *FLUX_BOUNDS)
        self.covariance = self.initial_covariance()
        self.record.clear()

    def state(self) -> dict[str, list[float] | list[list[float]]]:
        """Return what is carried (multipliers and covariance), for a checkpoint."""
        return {'flux': self.flux.tolist(), 'covariance': self.covariance.tolist()}

    def restore(self, state: Mapping[str, object] | None) -> None:
        """Set the carried state from :meth:`state` (None or a misfit: a cold start)."""
        try:
            flux = np.array(state['flux'], dtype=float)  # type: ignore[index]
            cov = np.array(state['covariance'], dtype=float)  # type: ignore[index]
        except (TypeError, KeyError, ValueError):
            self.reset()
            return
        if flux.shape != (self.multipliers,) or cov.shape != (self.size, self.size) \
                or not np.all(np.isfinite(cov)):
            self.reset()
            return
        self.reset(flux.tolist())
        self.covariance = cov

    def flux_sd(self) -> FloatArray:
        """Return the standard deviations of the multipliers (0 when not estimated)."""
        if not self.settings.fluxes:
            return np.zeros(self.multipliers)
        return np.sqrt(np.maximum(np.diag(self.covariance)[self.flux_index], 0.0))

    def field_sd_k(self) -> FloatArray:
        """Return the standard deviation of each cell's temperature in the reduced space [K]."""
        r = self.rates.size
        pz = self.covariance[:r, :r]
        return np.sqrt(np.maximum(np.einsum('ij,jk,ik->i', self.shapes, pz, self.shapes), 0.0))

    # -- rows -----------------------------------------------------------------------

    def shaft_row(self, sensor: str, nut_x_m: float) -> FloatArray:
        """Return the modes' contribution to a sensor's shaft temperature (no lag)."""
        if sensor != 'nut':
            return self.bearing_rows[sensor]
        lo, hi, w = nut_window(self.model, nut_x_m)
        return w @ self.shapes[lo:hi]

    def measurement_row(self, sensor: str, nut_x_m: float) -> FloatArray:
        """Return the error state's contribution to a sensor's reading."""
        h = np.zeros(self.size)
        if sensor in self.lags:
            h[self.lag_index[sensor].stop - 1] = self.lags[sensor][1]
        else:
            h[:self.rates.size] = self.shaft_row(sensor, nut_x_m)
        return h

    # -- filter ---------------------------------------------------------------------

    def transition(self, span_s: float, record: SourceRecord, nut_x_m: float
                   ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """
        Return the transition, its integral, source columns and process noise over ``span_s``.

        The modes move with the convection of the span (exact for inputs
        constant over it); a lag stage follows its input of the span's start.
        """
        s = self.settings
        r = self.rates.size
        c = self.capacity
        h = record.h_j_per_m2_k / span_s
        a = np.diag(self.rates) + (h - self.h_free) * self.convection_projection
        fzz, gain = _exp_and_integral(a, span_s)
        columns = np.empty((r, self.multipliers))    # K/s per unit multiplier
        columns[:, 0] = (record.front_j / (span_s * self.flux[0])) * self.front_column
        columns[:, 1] = (record.rear_j / (span_s * self.flux[1])) * self.rear_column
        columns[:, 2] = self.shapes.T @ record.nut_j / (span_s * self.flux[2] * c)
        if self.multipliers > 3:
            columns[:, 3] = self.shapes.T @ record.extra_j / (span_s * self.flux[3] * c)
        f = np.eye(self.size)
        f[:r, :r] = fzz
        for name, index in self.lag_index.items():
            taus = self.lags[name][0]
            row = self.shaft_row(name, nut_x_m)
            prev: FloatArray | int = -1
            for k, tau in enumerate(taus):
                i = index.start + k
                decay = math.exp(-span_s / tau)
                f[i, :] = 0.0
                f[i, i] = decay
                if k == 0:
                    f[i, :r] = (1.0 - decay) * row
                else:
                    f[i, int(prev)] = 1.0 - decay
                prev = i
        if s.fluxes:
            f[:r, self.flux_index] = gain @ columns
        q = np.zeros((self.size, self.size))
        nut = columns[:, 2] * self.flux[2]          # the nut's heat where it went
        psd = self.heat_psd + s.heat_sd ** 2 * s.heat_time_s * np.outer(nut, nut)
        q[:r, :r] = _noise_integral(a, psd, span_s, gain)
        if s.fluxes:
            q[self.flux_index, self.flux_index] = np.eye(self.multipliers) * (
                s.flux_walk_per_sqrt_h ** 2 * span_s / 3600.0)
        return f, gain, columns, q

    def predict(self, nut_x_m: float) -> None:
        """Carry the covariance over what the model stepped since the last call."""
        record = self.record
        span = record.span_s
        if span <= 0.0:
            r = self.rates.size
            self.last_transition = np.eye(self.size)
            self.last_gain = np.zeros((r, r))
            self.last_source_columns = np.zeros((r, 3))
            self.last_ambient_column = np.zeros(r)
            return
        f, gain, columns, q = self.transition(span, record, nut_x_m)
        self.covariance = f @ self.covariance @ f.T + q
        self.last_transition = f
        self.last_gain = gain
        self.last_source_columns = gain @ columns
        self.last_ambient_column = (record.h_j_per_m2_k / span) * (gain @ self.convection_column)
        record.clear()

    def update(self, stamp_s: float, readings: Mapping[str, Reading], nut_x_m: float
               ) -> Correction:
        """Take the readings (sensor by sensor) and return the correction of the model."""
        p = self.covariance
        dx = np.zeros(self.size)
        innovations = []
        self.last_gains = {}
        for name in self.sensors:
            reading = readings.get(name)
            if reading is None or not math.isfinite(reading.value_c):
                continue
            h = self.measurement_row(name, nut_x_m)
            var = reading.variance_c2 if reading.variance_c2 > 0.0 else \
                self.settings.noise_sd_c ** 2
            ph = p @ h
            s = float(h @ ph) + var
            nu = reading.value_c - reading.predicted_c - float(h @ dx)
            k = ph / s
            dx += k * nu
            p = p - np.outer(k, ph)  # (I - k h) P; kept symmetric below
            innovations.append(Innovation(name, stamp_s, nu, s))
            self.last_gains[name] = (h, k)
        self.covariance = 0.5 * (p + p.T)
        r = self.rates.size
        flux = self.flux
        if self.settings.fluxes:
            flux = np.clip(self.flux + dx[self.flux_index], *FLUX_BOUNDS)
            self.flux = flux
        return Correction(self.shapes @ dx[:r],
                          {name: dx[index] for name, index in self.lag_index.items()},
                          flux.copy(), tuple(innovations))
