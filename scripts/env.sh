# shellcheck shell=bash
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

# Environment of the pip-only ROS 2 set-up. Source it from bash:  source scripts/env.sh
# It activates .venv (ROS 2 Jazzy from PyPI wheels), puts the venv on AMENT_PREFIX_PATH (the
# wheels' ament index lives there; CMake needs it to find rosidl) and, once the workspace is
# built, sources ros_ws/install/setup.bash and puts the suite's executables on PATH (nv-demo,
# nv-suite, nv-replay, nv-sequencer, ...: ros2 run finds them in install/<pkg>/lib/<pkg>).

NV_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export NV_ROOT
if [ ! -x "$NV_ROOT/.venv/bin/python" ]; then
  echo "env.sh: $NV_ROOT/.venv is missing; run 'make setup' first" >&2
  return 1
fi
# shellcheck disable=SC1091
source "$NV_ROOT/.venv/bin/activate"
case ":${AMENT_PREFIX_PATH:-}:" in
  *":$VIRTUAL_ENV:"*) ;;
  *) export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
esac
if [ -f "$NV_ROOT/ros_ws/install/setup.bash" ]; then
  # colcon's setup scripts read unset variables: source them without 'set -u'.
  _nv_nounset=0
  case $- in *u*) _nv_nounset=1; set +u ;; esac
  # shellcheck disable=SC1091
  source "$NV_ROOT/ros_ws/install/setup.bash"
  [ "$_nv_nounset" = 1 ] && set -u
  unset _nv_nounset
  for _nv_lib in "$NV_ROOT"/ros_ws/install/nv_*/lib/nv_*; do
    if [ -d "$_nv_lib" ]; then
      case ":$PATH:" in
        *":$_nv_lib:"*) ;;
        *) PATH="$_nv_lib:$PATH" ;;
      esac
    fi
  done
  export PATH
  unset _nv_lib
fi
