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
Friction heat of the bearings and the nut (paper Eqs 1-10).

Units follow the paper's sources (Harris, *Rolling bearing analysis*):
bearing torques in N mm with the pitch diameter in mm inside Eqs 3-4, speeds
in r/min, heat in W. The public functions take SI lengths (m) and convert.

Eq 6 prints the nut heat as ``0.12 pi n M``; the power of a torque ``M``
[N m] at ``n`` [r/min] is ``2 pi n M / 60 = 0.1047 n M``, the same factor as
Eq 1 (``1.047e-4`` for N mm). We take the power, and say so here.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ballscrew_thermal.core.params import Bearing, MachineModel, Nut


def screw_speed_rpm(feed_m_per_min: float, lead_m: float) -> float:
    """Screw (and nut) speed n [r/min] for a feed [m/min] and lead [m]."""
    return abs(feed_m_per_min) / lead_m


def bearing_load_torque_nmm(f1: float, load_n: float, pitch_diameter_m: float) -> float:
    """Load torque M_b1 = f_b1 P_b1 d_bm [N mm] (Eq 3)."""
    return f1 * load_n * pitch_diameter_m * 1e3


def bearing_equivalent_load_n(a: float, radial_n: float, b: float, axial_n: float) -> float:
    """Equivalent load P_b1 = a F_br + b F_ba [N] (Eq 5)."""
    return a * radial_n + b * axial_n


def bearing_viscous_torque_nmm(f0: float, viscosity_cst: float, speed_rpm: ArrayLike,
                               pitch_diameter_m: float) -> Any:
    """Viscous torque M_b2 [N mm] (Eq 4), Palmgren's two regimes; array-aware."""
    dm_mm = pitch_diameter_m * 1e3
    vn = viscosity_cst * np.abs(np.asarray(speed_rpm, dtype=float))
    return np.where(vn >= 2000.0, 1e-7 * f0 * vn ** (2.0 / 3.0) * dm_mm ** 3,
                    160e-7 * f0 * dm_mm ** 3)


def bearing_heat_w(bearing: Bearing, speed_rpm: ArrayLike) -> Any:
    """Heat of a bearing set Q_b = 1.047e-4 n (M_b1 + M_b2) [W] (Eqs 1-2); array-aware."""
    n = np.abs(np.asarray(speed_rpm, dtype=float))
    torque = bearing_load_torque_nmm(bearing.load_factor_f1, bearing.equivalent_load_n,
                                     bearing.pitch_diameter_m)
    torque = torque + bearing_viscous_torque_nmm(bearing.viscous_factor_f0,
                                                 bearing.lubricant_viscosity_cst, n,
                                                 bearing.pitch_diameter_m)
    return 1.047e-4 * n * torque * bearing.rows


def nut_torque_nm(nut: Nut, lead_m: float) -> float:
    """Nut friction torque M_nut = M_nut_a + M_nut_b [N m] (Eqs 7-9)."""
    eta = nut.efficiency
    axial = nut.axial_load_n * lead_m / (2.0 * math.pi * eta) * (1.0 - eta)
    preload = nut.preload_n * lead_m / (2.0 * math.pi * eta) * (1.0 - eta ** 2)
    return axial + preload


def nut_heat_w(nut: Nut, lead_m: float, speed_rpm: float) -> float:
    """Nut friction heat Q_nut = 2 pi n M_nut / 60 [W] (Eq 6, see module notes)."""
    return 2.0 * math.pi * abs(speed_rpm) / 60.0 * nut_torque_nm(nut, lead_m)


def heat_flux_w_per_m2(heat_w: float, area_m2: float) -> float:
    """Heat flux q = Q / A [W/m^2] (Eq 10)."""
    return heat_w / area_m2


def lateral_area_m2(diameter_m: float, length_m: float) -> float:
    """Lateral shaft surface pi d l [m^2] under a bearing or the nut (Eq 20)."""
    return math.pi * diameter_m * length_m


def computed_fluxes(machine: MachineModel, feed_m_per_min: float) -> dict[str, float]:
    """
    Heat fluxes of Eqs 1-10 from the catalogue data at one feed [W/m^2].

    This is the paper's 'before optimisation' route (Section 3.2); the model
    itself uses the calibrated fluxes of ``machine.boundary``.
    """
    n = screw_speed_rpm(feed_m_per_min, machine.screw.lead_m)
    d = machine.screw.diameter_m
    return {
        'q_front_w_per_m2': heat_flux_w_per_m2(
            float(bearing_heat_w(machine.front_bearing, n)),
            lateral_area_m2(d, machine.front_bearing.width_m)),
        'q_rear_w_per_m2': heat_flux_w_per_m2(
            float(bearing_heat_w(machine.rear_bearing, n)),
            lateral_area_m2(d, machine.rear_bearing.width_m)),
        'q_nut_w_per_m2': heat_flux_w_per_m2(
            nut_heat_w(machine.nut, machine.screw.lead_m, n),
            lateral_area_m2(d, machine.nut.length_m)),
    }


def bearing_speed_factor(bearing: Bearing, speed_rpm: ArrayLike, reference_rpm: float,
                         reference_w: float | None = None) -> Any:
    """
    Bearing heat at ``speed_rpm`` relative to the reference speed (Eqs 1-4).

    ``reference_w``: the bearing's heat at ``reference_rpm`` when the caller
    keeps it (a model asks at every step).
    """
    ref = float(bearing_heat_w(bearing, reference_rpm)) if reference_w is None else reference_w
    if ref <= 0.0:
        return nut_speed_factor(speed_rpm, reference_rpm)
    return bearing_heat_w(bearing, speed_rpm) / ref


def nut_speed_factor(speed_rpm: ArrayLike, reference_rpm: float) -> Any:
    """Nut heat at ``speed_rpm`` relative to the reference speed: Eq 6 is linear in n."""
    return np.abs(np.asarray(speed_rpm, dtype=float)) / reference_rpm
