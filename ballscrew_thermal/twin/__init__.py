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
The live model of the axis without ROS, between :mod:`ballscrew_thermal.io` and the nodes.

:mod:`~ballscrew_thermal.twin.params` (the node's parameters),
:mod:`~ballscrew_thermal.twin.health` (input and output health),
:mod:`~ballscrew_thermal.twin.checkpoint` (the state on disk),
:mod:`~ballscrew_thermal.twin.twin` (the :class:`~ballscrew_thermal.twin.twin.Twin`)
and :mod:`~ballscrew_thermal.twin.axis_sim` (the simulated axis of ``duty_cycle_sim``).
"""
