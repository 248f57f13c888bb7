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
Error hierarchy of ballscrew_thermal.

Every error a user can cause (a bad file, key, topic or column) is one of
these, with a message that names what is wrong; the CLI prints it as
``ERROR: ...`` and exits 1 instead of showing a traceback.
"""

from __future__ import annotations


class ThermalModelError(Exception):
    """Base class of all errors raised by ballscrew_thermal."""


class ParameterError(ThermalModelError, ValueError):
    """A parameter file, key or value is invalid."""


class StabilityError(ParameterError):
    """An explicit time step is above the stability limit."""


class DatasetError(ThermalModelError, ValueError):
    """A measured data set breaks the data contract."""


class BagError(DatasetError):
    """A rosbag2 directory cannot be read or written."""


class CalibrationError(ThermalModelError):
    """A calibration could not be carried out."""
