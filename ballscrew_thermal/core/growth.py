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
Thermal growth of the screw (paper Eqs 31-32) for the installations of Fig. 6.

The growth of the free screw at screw coordinate ``s`` is
``E(s) = alpha * integral_0^s (T - T_init) ds`` (Eq 32 sums Eq 31's
``alpha dT dx`` cell by cell); with piecewise constant cell temperatures the
integral is exact at the faces and linear in between, which is how
:func:`growth_at_m` interpolates.

Fixed-fixed with pre-stretch: both ends are held, and the pre-tension takes
up the free growth of the whole length until it is used up. With a uniform
axial force the strain is ``alpha dT(s) - F / (E A)``, and the held length
gives ``u(s) = E_free(s) - (s / L) * min(E_free(L), prestretch)``: the rear
end stays put until the free growth exceeds the pre-stretch, then moves by
the excess.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from ballscrew_thermal.core.params import Installation, MachineModel

FloatArray = npt.NDArray[np.float64]


def free_growth_faces_m(delta_t_k: npt.ArrayLike, dx_m: float,
                        expansion_per_k: float) -> FloatArray:
    """Free growth at the cell faces (Eqs 31-32), shape ``(..., cells + 1)``."""
    dt = np.asarray(delta_t_k, dtype=float)
    out = np.zeros(dt.shape[:-1] + (dt.shape[-1] + 1,))
    np.cumsum(expansion_per_k * dx_m * dt, axis=-1, out=out[..., 1:])
    return out


def installed_growth_faces_m(free_faces_m: FloatArray, faces_s_m: FloatArray,
                             installation: Installation) -> FloatArray:
    """Displacement of the faces for the installation method (see module notes)."""
    if installation.method == 'fixed_supported':
        return free_faces_m
    total = free_faces_m[..., -1:]
    held = np.minimum(total, installation.prestretch_m)
    return free_faces_m - faces_s_m / faces_s_m[-1] * held


def growth_at_m(faces_growth_m: FloatArray, faces_s_m: FloatArray,
                s_m: npt.ArrayLike) -> FloatArray:
    """Growth at screw coordinates ``s_m`` (linear between faces; exact integral)."""
    g = np.asarray(faces_growth_m, dtype=float)
    s = np.asarray(s_m, dtype=float)
    if g.ndim == 1:
        return np.interp(s, faces_s_m, g)
    return np.stack([np.interp(s, faces_s_m, row) for row in g.reshape(-1, g.shape[-1])]
                    ).reshape(g.shape[:-1] + s.shape)


def deviation_positions_m(machine: MachineModel, targets_x_m: npt.ArrayLike) -> FloatArray:
    """Screw coordinate of the nut's mid-length at axis targets x (docs/data_contract.md)."""
    x = np.asarray(targets_x_m, dtype=float)
    return machine.screw.travel_start_m + x + 0.5 * machine.nut.length_m
