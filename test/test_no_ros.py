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
Without rclpy: the ROS commands say what to install and exit 2; node help needs no ROS.

``sys.modules['rclpy'] = None`` makes ``import rclpy`` fail as on a venv
without the ``[ros]`` extra.
"""

from __future__ import annotations

import sys

import pytest

from ballscrew_thermal.cli import main as cli_main
from ballscrew_thermal.nodes import launch

from benchmarks import node, stress

HINT = "pip install -e '.[ros]' -c config/constraints-jazzy.txt"


@pytest.fixture
def no_ros(monkeypatch):
    for name in [m for m in sys.modules if m == 'rclpy' or m.startswith('rclpy.')]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, 'rclpy', None)


@pytest.mark.parametrize('argv', [
    ['bringup'], ['record', '-o', 'never'], ['play', 'never'],
], ids=lambda a: a[0])
def test_ros_subcommands_without_ros_say_what_to_install(no_ros, capsys, argv):
    assert cli_main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f'ERROR: ballscrew-thermal {argv[0]} needs ROS 2 (rclpy is not '
                          'installed)')
    assert HINT in err and 'source /opt/ros/jazzy/setup.bash' in err
    assert 'Traceback' not in err


@pytest.mark.parametrize('bench, argv', [(node, []), (stress, ['--load', '1'])],
                         ids=['node', 'stress'])
def test_ros_benchmarks_without_ros_say_what_to_install(no_ros, capsys, bench, argv):
    assert bench.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f'ERROR: python -m {bench.__name__} needs ROS 2 (rclpy is not '
                          'installed)')
    assert HINT in err and 'source /opt/ros/jazzy/setup.bash' in err
    assert 'Traceback' not in err


@pytest.mark.parametrize('script', [launch.thermal_model, launch.duty_cycle_sim])
def test_node_scripts_without_ros_say_what_to_install(no_ros, capsys, script):
    name = script.__name__
    assert script([name, '--ros-args', '-p', 'dx_m:=0.002']) == 2
    err = capsys.readouterr().err
    assert err.startswith(f'ERROR: {name} needs ROS 2') and HINT in err


def test_thermal_model_help_lists_parameters_with_units_and_ranges(no_ros, capsys):
    assert launch.thermal_model(['thermal_model', '--help']) == 0
    out = capsys.readouterr().out
    assert out.startswith('usage: thermal_model [--ros-args --params-file FILE]')
    assert '  dx_m (float, default 0.001, range 0.0001..0.2 m; read-only)\n' \
           '      cell size of the FDM grid\n' in out
    assert '  max_offset_m (float, default 0.0003, range 1e-06..0.01 m; dynamic)\n' in out
    assert ('example:\n  thermal_model --ros-args --params-file '
            'ballscrew_thermal/config/thermal_model.yaml') in out


def test_duty_cycle_sim_help_lists_parameters(no_ros, capsys):
    assert launch.duty_cycle_sim(['duty_cycle_sim', '-h']) == 0
    out = capsys.readouterr().out
    assert "  condition (str, default '2'; read-only)" in out
    assert '  time_scale (float, default 1.0, range ' in out
    assert '-p time_scale:=120.0' in out


def test_offline_commands_run_without_ros(no_ros, capsys):
    assert stress.main(['--bad-input-table']) == 0
    assert '| temperature NaN |' in capsys.readouterr().out
