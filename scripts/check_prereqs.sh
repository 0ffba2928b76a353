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

# Check what the set-up needs before anything is installed, and stop with one line naming all
# that is missing (exit 1):
#  - the Python of $PYTHON (default python3) in the version recorded in
#    requirements/constraints.txt as "# python X.Y" (the version the pins were resolved for),
#    with its venv module (Debian packages it separately: python3-venv);
#  - cmake, a C compiler and a C++ compiler (colcon builds the interfaces with them;
#    $CC and $CXX are honoured when set).
# Prints nothing and exits 0 when all is there. Uses bash built-ins only, besides the tools it
# checks. Called by scripts/setup_venv.sh; run it on its own as: bash scripts/check_prereqs.sh
set -uo pipefail

here="${BASH_SOURCE[0]}"
case "$here" in */*) here="${here%/*}" ;; *) here=. ;; esac
root="$(cd "$here/.." && pwd)"
python="${PYTHON:-python3}"
constraints="$root/requirements/constraints.txt"
missing=()

wanted=''
if [ -r "$constraints" ]; then
  while IFS= read -r line; do
    case "$line" in
      '# python '*) wanted="${line#'# python '}"; wanted="${wanted%%[!0-9.]*}"; break ;;
    esac
  done < "$constraints"
fi

if ! command -v "$python" > /dev/null 2>&1; then
  missing+=("Python ${wanted:-3} ($python not found; set PYTHON=...)")
else
  have="$("$python" -c 'import sys; print("%d.%d" % sys.version_info[:2])' 2>/dev/null)"
  if [ -z "$have" ]; then
    missing+=("a working Python ($python does not run)")
  elif [ -z "$wanted" ]; then
    missing+=("the Python version in requirements/constraints.txt (a '# python X.Y' line)")
  elif [ "$have" != "$wanted" ]; then
    missing+=("Python $wanted ($python is Python $have; the pins were resolved for $wanted; set PYTHON=python$wanted)")
  elif ! "$python" -c 'import venv, ensurepip' > /dev/null 2>&1; then
    missing+=("the venv module of $python (e.g. apt-get install python3-venv)")
  fi
fi

if ! command -v cmake > /dev/null 2>&1; then
  missing+=('cmake')
fi

first_of() {
  local tool
  for tool in "$@"; do
    if [ -n "$tool" ] && command -v "$tool" > /dev/null 2>&1; then
      return 0
    fi
  done
  return 1
}
if [ -n "${CC:-}" ]; then
  first_of "${CC%% *}" || missing+=("the C compiler \$CC=$CC")
else
  first_of cc gcc clang || missing+=('a C compiler (cc, gcc or clang)')
fi
if [ -n "${CXX:-}" ]; then
  first_of "${CXX%% *}" || missing+=("the C++ compiler \$CXX=$CXX")
else
  first_of c++ g++ clang++ || missing+=('a C++ compiler (c++, g++ or clang++)')
fi

if [ "${#missing[@]}" -gt 0 ]; then
  message="${missing[0]}"
  for item in "${missing[@]:1}"; do
    message+="; $item"
  done
  echo "setup: missing $message" >&2
  exit 1
fi
exit 0
