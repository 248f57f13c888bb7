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


"""Heat sources (Eqs 1-10) and convection (Eqs 11-17) against hand calculations."""

from __future__ import annotations

import math

import pytest

from ballscrew_thermal.core import convection as cv
from ballscrew_thermal.core import heat
from ballscrew_thermal.core.params import Bearing, load_machine, Nut


def test_screw_speed_of_the_paper_feed():
    # 5.4 m/min on a 12 mm lead: 450 r/min
    assert heat.screw_speed_rpm(5.4, 0.012) == pytest.approx(450.0)


def test_bearing_heat_by_hand():
    b = Bearing(width_m=0.026, pitch_diameter_m=0.05, rows=2.0, load_factor_f1=0.001,
                equivalent_load_n=1000.0, viscous_factor_f0=2.0, lubricant_viscosity_cst=20.0)
    # Eq 3: M1 = 0.001 * 1000 N * 50 mm = 50 N mm
    assert heat.bearing_load_torque_nmm(0.001, 1000.0, 0.05) == pytest.approx(50.0)
    # Eq 4, v n = 20 * 450 = 9000 >= 2000: M2 = 1e-7 * 2 * 9000^(2/3) * 50^3
    m2 = 1e-7 * 2.0 * 432.6748710922225 * 125000.0
    assert heat.bearing_viscous_torque_nmm(2.0, 20.0, 450.0, 0.05) == pytest.approx(m2)
    # below v n = 2000: the constant 160e-7 f0 dm^3
    assert heat.bearing_viscous_torque_nmm(2.0, 20.0, 50.0, 0.05) == pytest.approx(
        160e-7 * 2.0 * 125000.0)
    # Eqs 1-2 for two bearings: Q = 1.047e-4 * 450 * (50 + 10.8169) * 2 = 5.7308 W
    assert heat.bearing_heat_w(b, 450.0) == pytest.approx(1.047e-4 * 450 * (50 + m2) * 2)
    assert float(heat.bearing_heat_w(b, 450.0)) == pytest.approx(5.7308, abs=1e-4)
    assert heat.bearing_heat_w(b, 0.0) == 0.0
    # Eq 5
    assert heat.bearing_equivalent_load_n(0.5, 200.0, 1.2, 100.0) == pytest.approx(220.0)


def test_nut_heat_by_hand():
    nut = Nut(length_m=0.12, preload_n=1000.0, axial_load_n=500.0, efficiency=0.95)
    # Eq 8: 500 * 0.012 / (2 pi 0.95) * 0.05 = 0.050259 N m
    # Eq 9: 1000 * 0.012 / (2 pi 0.95) * (1 - 0.9025) = 0.196011 N m
    torque = heat.nut_torque_nm(nut, 0.012)
    assert torque == pytest.approx(0.0502594 + 0.1960119, rel=1e-5)
    # Eq 6 as power: 2 pi * 450 / 60 * M
    assert heat.nut_heat_w(nut, 0.012, 450.0) == pytest.approx(47.1238898 * torque)


def test_flux_over_the_lateral_area():
    area = heat.lateral_area_m2(0.037, 0.12)
    assert area == pytest.approx(math.pi * 0.037 * 0.12)
    assert heat.heat_flux_w_per_m2(8.45, area) == pytest.approx(8.45 / 0.0139487, rel=1e-5)


def _eqs_1_4_w(f1, load_n, dm_mm, f0, nu_cst, rows, n):
    """Return the heat [W] of a bearing set by Eqs 1-4 (v n >= 2000 here)."""
    m1 = f1 * load_n * dm_mm  # Eq 3 [N mm]
    m2 = 1e-7 * f0 * (nu_cst * n) ** (2.0 / 3.0) * dm_mm ** 3  # Eq 4 [N mm]
    return 1.047e-4 * n * (m1 + m2) * rows  # Eqs 1-2


# bearing data of the shipped dk1200_x_axis.yaml: f1, P [N], dm [mm], f0, v [cSt], rows
FRONT = (0.00027, 150.0, 42.5, 2.0, 30.0, 2.0)
REAR = (0.0002, 100.0, 38.5, 1.5, 30.0, 1.0)


def test_heat_follows_the_screw_speed():
    m = load_machine()
    assert heat.nut_speed_factor(225.0, 450.0) == pytest.approx(0.5)
    assert heat.bearing_speed_factor(m.front_bearing, 450.0, 450.0) == pytest.approx(1.0)
    # the load torque part scales with n, the viscous part with n^(5/3)
    front = _eqs_1_4_w(*FRONT, 225.0) / _eqs_1_4_w(*FRONT, 450.0)
    rear = _eqs_1_4_w(*REAR, 225.0) / _eqs_1_4_w(*REAR, 450.0)
    assert front == pytest.approx(0.34553, rel=1e-4)
    assert rear == pytest.approx(0.34032, rel=1e-4)
    assert float(heat.bearing_speed_factor(m.front_bearing, 225.0, 450.0)) == pytest.approx(
        front, rel=1e-6)
    assert float(heat.bearing_speed_factor(m.rear_bearing, 225.0, 450.0)) == pytest.approx(
        rear, rel=1e-6)
    # Eqs 1-10 at 5.4 m/min (450 r/min), q = Q / (pi d l)
    # front: M1 = 1.72125, M2 = 8.70468 N mm, Q = 0.98244 W over 26 mm
    # rear: M1 = 0.77, M2 = 4.85321 N mm, Q = 0.26494 W over 9 mm
    # nut, Eqs 6-9 with no axial load: M = 1000 * 0.012 / (2 pi 0.95) * (1 - 0.95^2)
    nut_w = 2.0 * math.pi * 450.0 / 60.0 * 1000.0 * 0.012 / (2.0 * math.pi * 0.95) * (
        1.0 - 0.95 ** 2)
    assert nut_w == pytest.approx(9.2368, rel=1e-4)
    want = {'q_front_w_per_m2': _eqs_1_4_w(*FRONT, 450.0) / (math.pi * 0.037 * 0.026),
            'q_rear_w_per_m2': _eqs_1_4_w(*REAR, 450.0) / (math.pi * 0.037 * 0.009),
            'q_nut_w_per_m2': nut_w / (math.pi * 0.037 * 0.12)}
    assert want == pytest.approx({'q_front_w_per_m2': 325.07, 'q_rear_w_per_m2': 253.25,
                                  'q_nut_w_per_m2': 662.20}, rel=1e-4)
    assert heat.computed_fluxes(m, 5.4) == pytest.approx(want, rel=1e-9)


def test_forced_convection_by_hand():
    # Eq 16: Re = pi * 450 * 0.037^2 / (60 * 1.51e-5) = 2136.18
    re = cv.rotating_reynolds(450.0, 0.037)
    assert re == pytest.approx(math.pi * 450 * 0.037 ** 2 / (60 * 1.51e-5))
    assert re == pytest.approx(2136.18, rel=1e-5)
    # Eq 15: Nu = 0.133 Re^(2/3) Pr^(1/4)
    nu = cv.forced_nusselt(re)
    assert nu == pytest.approx(0.133 * re ** (2 / 3) * 0.713 ** 0.25)
    # Eq 11 / 17: h = Nu * 0.0259 / 0.037
    assert cv.forced_convection_w_per_m2_k(450.0, 0.037) == pytest.approx(nu * 0.0259 / 0.037)
    assert cv.forced_speed_scale(900.0, 450.0) == pytest.approx(2.0 ** (2.0 / 3.0))


def test_free_convection_by_hand():
    # Eq 13: Gr = 9.81 / 293.15 * 0.037^3 * 10 / (1.51e-5)^2
    gr = cv.grashof(10.0, 0.037)
    assert gr == pytest.approx(9.81 / 293.15 * 0.037 ** 3 * 10.0 / 1.51e-5 ** 2)
    # Eqs 12 and 14
    assert cv.free_nusselt(gr) == pytest.approx(0.53 * (gr * 0.713) ** 0.25)
    h = cv.free_convection_w_per_m2_k(10.0, 0.037)
    assert h == pytest.approx(0.53 * (gr * 0.713) ** 0.25 * 0.0259 / 0.037)
    assert 3.0 < h < 9.0  # the paper's 9 W/m2K is of this order
