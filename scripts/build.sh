#!/usr/bin/env bash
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

# Build ros_ws with colcon on the pip-only set-up (ROS 2 Jazzy from PyPI wheels).
# The two workarounds this needs (not needed, and not used, with a regular ROS 2 installation):
#  - the venv is put on AMENT_PREFIX_PATH (scripts/env.sh), or CMake does not find rosidl;
#  - scripts/cmake/pip_ros_include_fix.cmake rewrites the Python include paths that the wheels'
#    CMake targets hard-code (see the comment in that file).
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck disable=SC1091
source "$root/scripts/env.sh"
cd "$root/ros_ws"
colcon build \
  --parallel-workers "${NV_BUILD_JOBS:-2}" \
  --event-handlers console_cohesion- summary+ status- \
  --cmake-args \
    "-DCMAKE_PROJECT_INCLUDE=$root/scripts/cmake/pip_ros_include_fix.cmake" \
    "-DPython3_EXECUTABLE=$VIRTUAL_ENV/bin/python3" \
    -DBUILD_TESTING=OFF \
  "$@"
