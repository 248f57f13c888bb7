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

"""Where ``simulate`` and ``reproduce`` read the deviation: the targets and the nut's range."""

from __future__ import annotations

import numpy as np

from ballscrew_thermal.core.params import Condition, MachineModel

#: Axis coordinates of the deviation [m]: the paper's targets, 0 to 800 mm every 50 mm.
DEVIATION_TARGETS_M = np.round(np.arange(0.0, 0.8001, 0.05), 3)


def moving_range_mask(machine: MachineModel, cond: Condition, s_m: np.ndarray) -> np.ndarray:
    """Cells swept by the nut in any segment of the condition."""
    start, ln = machine.screw.travel_start_m, machine.nut.length_m
    lo = min(seg.p1_m for seg in cond.segments)
    hi = max(max(seg.p1_m, seg.p2_m) for seg in cond.segments)
    return (s_m >= start + lo) & (s_m <= start + hi + ln)
