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

"""Setup of ballscrew_thermal: an ament_python package that also installs with plain pip."""

import os

from setuptools import find_packages, setup

package_name = 'ballscrew_thermal'


#: The shipped config files (machine, conditions, params files, layouts, the paper's data
#: sets): package data, so that importlib.resources finds them in every install.
CONFIG = os.path.join(package_name, 'config')


def config_dirs():
    """(directory, its files) under ``ballscrew_thermal/config``, in a stable order."""
    for root, dirs, files in os.walk(CONFIG):
        dirs[:] = sorted(d for d in dirs if d != '__pycache__')
        if files:
            yield root, sorted(os.path.join(root, f) for f in files)


def config_files():
    """package_data: every config file, relative to the package."""
    return [os.path.relpath(f, package_name) for _, files in config_dirs() for f in files]


def config_tree():
    """data_files: the same files under ``share/ballscrew_thermal/config``, for ROS tools."""
    return [(os.path.join('share', package_name, os.path.relpath(root, package_name)), files)
            for root, files in config_dirs()]


# ROS 2 Jazzy from PyPI wheels, for machines without a ROS install. A real ROS
# install provides these through package.xml instead, so they are an extra.
# Keep in step with config/constraints-jazzy.txt.
ROS_WHEELS = [
    'ros-rclpy[fastrtps]==7.1.6',
    'ros-sensor-msgs==5.3.6',
    'ros-std-msgs==5.3.6',
    'ros-diagnostic-msgs==5.3.6',
    'ros-rosgraph-msgs==2.0.3',
    'ros-builtin-interfaces==2.0.3',
    'ros-rcl-interfaces==2.0.3',
]

setup(
    name=package_name,
    version='0.1.0',
    # benchmarks/ is the repository's harness, run from a clone: not installed
    packages=find_packages(include=[package_name, package_name + '.*']),
    package_data={package_name: config_files()},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        *config_tree(),
    ],
    python_requires='>=3.10',
    install_requires=[
        'numpy>=1.24',
        'scipy>=1.10',
        'pyyaml>=6',
        'matplotlib>=3.7',  # the main job draws plots (docs/development.md)
        'tqdm>=4.60',
        'rosbags>=0.11,<0.12',
        'mcap>=1.1',  # recover reads cut MCAP files (it brings lz4 and zstandard)
    ],
    extras_require={
        'ros': ROS_WHEELS,
        'test': [
            'pytest>=7',
            'pytest-xdist>=3',
            'hypothesis>=6',
            'mcap-ros2-support>=0.5',
            'flake8>=7',
            'flake8-builtins',
            'flake8-comprehensions',
            'flake8-docstrings',
            'flake8-import-order',
            'flake8-quotes',
            'pydocstyle>=6.3',
            'ros-ament-flake8==0.17.3',
            'ros-ament-pep257==0.17.3',
            'mypy>=1.10',
            'types-PyYAML',
            'types-tqdm',
            'catkin_pkg>=1.0',
            'grimp>=3.4',
        ],
    },
    zip_safe=False,  # the config files are read as files (paths for YAML and bags)
    maintainer='ballscrew_thermal maintainers',
    maintainer_email='maintainers@ballscrew-thermal.invalid',
    description='Live thermal twin of a machine-tool ball-screw axis (ROS 2 Jazzy).',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'ballscrew-thermal = ballscrew_thermal.cli:main',
            'thermal_model = ballscrew_thermal.nodes.launch:thermal_model',
            'duty_cycle_sim = ballscrew_thermal.nodes.launch:duty_cycle_sim',
        ],
    },
)
