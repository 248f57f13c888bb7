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


"""The offset guard: clamping, slew limit, and withholding a diverged model's offset."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ballscrew_thermal.core.errors import ParameterError
from ballscrew_thermal.core.guard import GuardLimits, OffsetGuard


def test_plain_offset_passes():
    guard = OffsetGuard()
    assert guard.check(0.0, 25e-6, np.full(10, 22.0)) == (25e-6, 'ok', 'ok')


def test_magnitude_is_clamped():
    guard = OffsetGuard(GuardLimits(max_offset_m=100e-6))
    value, level, reason = guard.check(0.0, 150e-6)
    assert value == pytest.approx(100e-6) and level == 'warn'
    assert 'clamped to 100.0 um' in reason
    assert guard.check(1000.0, -150e-6)[0] == pytest.approx(-100e-6)


def test_rate_of_change_is_limited():
    guard = OffsetGuard(GuardLimits(max_rate_m_per_s=1e-6))
    guard.check(0.0, 10e-6)
    value, level, reason = guard.check(2.0, 30e-6)  # 10 um/s asked, 1 um/s allowed
    assert value == pytest.approx(12e-6) and level == 'warn' and 'um/s' in reason
    value, level, _ = guard.check(100.0, 30e-6)  # time enough: the target is reached
    assert value == pytest.approx(30e-6) and level == 'ok'


@pytest.mark.parametrize('temps, offset, why', [
    (np.array([20.0, math.nan]), 10e-6, 'not finite'),
    (np.array([20.0, 900.0]), 10e-6, 'implausible'),
    (np.array([20.0, 21.0]), math.inf, 'offset is not finite'),
])
def test_a_diverged_model_publishes_nothing(temps, offset, why):
    guard = OffsetGuard()
    guard.check(0.0, 5e-6)
    value, level, reason = guard.check(1.0, offset, temps)
    assert value is None and level == 'error' and why in reason
    # the last good value is kept for the slew limit once the model recovers
    assert guard.check(2.0, 5e-6, np.array([20.0]))[0] == pytest.approx(5e-6)


def test_a_state_checked_once_gives_the_same_verdicts():
    """``state_error`` (one check per model state) stands for the temperatures."""
    guard = OffsetGuard()
    for temps in (np.array([20.0, 21.0]), np.array([20.0, math.nan]), np.array([-60.0])):
        error = guard.state_error(temps)
        assert (error == '') == bool(np.isfinite(temps).all() and temps.min() >= -50.0)
        a = OffsetGuard().check(1.0, 5e-6, temps)
        b = OffsetGuard().check(1.0, 5e-6, state_error=error)
        assert a == b


def test_state_error_is_the_check_of_every_cell():
    """The min and max stand for np.isfinite over all cells: a NaN or an inf anywhere."""
    guard, nan, inf = OffsetGuard(), math.nan, math.inf
    lim = guard.limits
    for temps in ([20.0, 21.0], [20.0, nan], [nan, 20.0], [inf, 20.0], [20.0, -inf],
                  [-60.0, nan], [inf, -60.0], [nan, inf], [-60.0], [300.0], [20.0] * 5):
        temp = np.array(temps)
        if not np.all(np.isfinite(temp)):  # the check as it was: every cell, then the range
            want = 'model state is not finite: no offset'
        elif temp.min() < lim.min_temperature_c or temp.max() > lim.max_temperature_c:
            want = (f'model state implausible ({temp.min():.1f}..{temp.max():.1f} degC outside '
                    f'{lim.min_temperature_c:g}..{lim.max_temperature_c:g}): no offset')
        else:
            want = ''
        assert guard.state_error(temp) == want, temps


def test_bad_limits_are_refused():
    with pytest.raises(ParameterError, match='max_rate_m_per_s'):
        GuardLimits(max_rate_m_per_s=0.0)
