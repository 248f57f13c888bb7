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
Names of the data contract (docs/data_contract.md) that core and io share.

Topics, message types, sensor names and the columns of ``deviation.csv``:
one place, so the numerical core can name a topic in an error message
without importing the bag reader.
"""

#: Topic of the axis joint states.
JOINT_TOPIC = '/axis/joint_states'
#: Prefix of the temperature topics; the rest of the name is the sensor.
TEMPERATURE_PREFIX = '/axis/temperature/'
JOINT_STATE_TYPE = 'sensor_msgs/msg/JointState'
TEMPERATURE_TYPE = 'sensor_msgs/msg/Temperature'
#: Sensors the paper's model predicts (Table 6): housings of the bearings and the nut.
MODEL_SENSORS = ('front_bearing', 'rear_bearing', 'nut')
#: Context sensors that drive effects: the motor housing, the slide and the bed (beam).
DRIVER_SENSORS = ('motor', 'slide', 'beam')
#: Sensor names of the contract; others are allowed (``ambient*`` are all ambient).
KNOWN_SENSORS = MODEL_SENSORS + DRIVER_SENSORS + ('ambient_1', 'ambient_2')
#: Columns of deviation.csv: sweep stamp [s], target position x [m], deviation [um].
DEVIATION_COLUMNS = ('stamp_s', 'target_m', 'deviation_um')
