# Copyright 2026 The NV Thermometry Suite Authors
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
Launch the three nodes of the NV thermometry suite under one sensor namespace.

Usage (full ROS 2 Jazzy installation)::

    ros2 launch nv_sequencer nv_suite.launch.py namespace:=nv
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    """Sequencer, simulated backend and estimator, parameters from config/nv_suite.yaml."""
    config = os.path.join(get_package_share_directory('nv_sequencer'), 'config',
                          'nv_suite.yaml')
    namespace = LaunchConfiguration('namespace')
    nodes = [
        Node(package=package, executable=executable, namespace=namespace,
             parameters=[config], output='screen')
        for package, executable in (('nv_sequencer', 'sequencer'),
                                    ('nv_sim_backend', 'sim_backend'),
                                    ('nv_estimator', 'estimator'))
    ]
    return LaunchDescription([
        DeclareLaunchArgument('namespace', default_value='nv',
                              description='Sensor namespace of the topics.'),
        *nodes,
    ])
