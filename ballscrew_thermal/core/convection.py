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
Convection coefficients of the screw (paper Eqs 11-17).

Air properties default to air at 20 degC. The model uses the calibrated
coefficients of Table 3 (forced, at the reference speed) and 9 W/(m^2 K)
(free); :func:`forced_speed_scale` carries the forced value to another screw
speed with the ``Re^(2/3)`` law of Eq 15, i.e. ``h ~ n^(2/3)``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

#: Air at 20 degC: conductivity [W/(m K)], kinematic viscosity [m^2/s], Prandtl [1].
AIR_CONDUCTIVITY_W_PER_M_K = 0.0259
AIR_VISCOSITY_M2_PER_S = 1.51e-5
AIR_PRANDTL = 0.713
GRAVITY_M_PER_S2 = 9.81


def convection_coefficient(nusselt: float, fluid_conductivity_w_per_m_k: float,
                           feature_size_m: float) -> float:
    """H = Nu lambda_f / L [W/(m^2 K)] (Eq 11)."""
    return nusselt * fluid_conductivity_w_per_m_k / feature_size_m


def grashof(delta_t_k: float, feature_size_m: float, *, beta_per_k: float = 1.0 / 293.15,
            viscosity_m2_per_s: float = AIR_VISCOSITY_M2_PER_S) -> float:
    """Grashof number g beta L^3 dT / nu^2 (Eq 13)."""
    return (GRAVITY_M_PER_S2 * beta_per_k * feature_size_m ** 3 * abs(delta_t_k)
            / viscosity_m2_per_s ** 2)


def free_nusselt(grashof_number: float, prandtl: float = AIR_PRANDTL,
                 constant: float = 0.53) -> float:
    """Nu = C (Gr Pr)^(1/4) (Eq 12); C = 0.53 for a horizontal cylinder, laminar."""
    return constant * (grashof_number * prandtl) ** 0.25


def free_convection_w_per_m2_k(delta_t_k: float, diameter_m: float, *,
                               constant: float = 0.53) -> float:
    """Free convection coefficient of a horizontal shaft (Eq 14)."""
    nu = free_nusselt(grashof(delta_t_k, diameter_m), constant=constant)
    return convection_coefficient(nu, AIR_CONDUCTIVITY_W_PER_M_K, diameter_m)


def rotating_reynolds(speed_rpm: float, diameter_m: float,
                      viscosity_m2_per_s: float = AIR_VISCOSITY_M2_PER_S) -> float:
    """Re = pi n d^2 / (60 nu) of a rotating shaft (Eq 16)."""
    return math.pi * abs(speed_rpm) * diameter_m ** 2 / (60.0 * viscosity_m2_per_s)


def forced_nusselt(reynolds: float, prandtl: float = AIR_PRANDTL) -> float:
    """Nu = 0.133 Re^(2/3) Pr^(1/4) (Eq 15)."""
    return 0.133 * reynolds ** (2.0 / 3.0) * prandtl ** 0.25


def forced_convection_w_per_m2_k(speed_rpm: float, diameter_m: float) -> float:
    """Return the forced convection coefficient of a rotating shaft (Eq 17)."""
    nu = forced_nusselt(rotating_reynolds(speed_rpm, diameter_m))
    return convection_coefficient(nu, AIR_CONDUCTIVITY_W_PER_M_K, diameter_m)


def forced_speed_scale(speed_rpm: ArrayLike, reference_rpm: float) -> Any:
    """Scale forced convection from the reference speed to ``speed_rpm`` (Eq 17)."""
    return (np.abs(np.asarray(speed_rpm, dtype=float)) / reference_rpm) ** (2.0 / 3.0)
