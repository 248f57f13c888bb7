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
Fault scenarios of the live nodes, each returning the figures it measured.

Used by ``ballscrew-thermal stress`` (real durations) and by
``test/reliability`` (shortened, on sim time where the scenario allows).
"""

from __future__ import annotations

import os
import random
import tempfile


def isolate_ros_graph() -> None:
    """Give this process (and its children) a ROS graph of its own: domain, localhost, logs."""
    os.environ['ROS_DOMAIN_ID'] = str(random.randint(1, 101))
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('ROS_LOG_DIR', tempfile.mkdtemp(prefix='ros-log-'))
    os.environ['ROS_HOME'] = tempfile.mkdtemp(prefix='ros-home-')
