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
Settings shared by the whole test suite (kept light: ROS fixtures live in tests/ros/).

Registers the markers used by the packages' lint tests (ROS 2 style) and by the ROS tests, so
that one pytest run over tests/ and ros_ws/src/*/test knows them all.
"""

MARKERS = {
    'linter': 'a lint check of a package (flake8, pep257, copyright)',
    'flake8': 'flake8 with the ROS 2 settings',
    'pep257': 'docstring style with the ROS 2 settings',
    'copyright': 'the project copyright header',
    'ros': 'needs the built ROS 2 workspace (multi-process tests start node executables)',
    'serial': 'a heavy multi-process run (many nodes, timing-sensitive): scripts/run_tests.sh '
              'runs these alone, after the parallel part',
    'soak': 'a long run of the whole suite (an hour of lab time; deselect with -m "not soak")',
}


def pytest_configure(config):
    for name, description in MARKERS.items():
        config.addinivalue_line('markers', f'{name}: {description}')
