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

# Create .venv when missing (or broken) and install requirements/dev.txt with the pinned versions
# of requirements/constraints.txt. Does nothing when the installed set matches the files.
# First checks the prerequisites (scripts/check_prereqs.sh: the Python version the pins were
# resolved for, cmake, C and C++ compilers) and stops with one line naming what is missing.
#   bash scripts/setup_venv.sh [--check-only]     (PYTHON=python3.11 to choose the interpreter)
set -euo pipefail

here="${BASH_SOURCE[0]}"
case "$here" in */*) here="${here%/*}" ;; *) here=. ;; esac
root="$(cd "$here/.." && pwd)"
cd "$root"
python="${PYTHON:-python3}"
venv=.venv
stamp="$venv/.nv-requirements.sha256"

# The interpreter that matters: the venv's when it works, else the one that will create it.
check_python="$python"
if [ -x "$venv/bin/python" ] && "$venv/bin/python" -c 'pass' 2>/dev/null; then
  check_python="$root/$venv/bin/python"
fi
PYTHON="$check_python" bash "$root/scripts/check_prereqs.sh" || exit 1
if [ "${1:-}" = --check-only ]; then
  exit 0
elif [ $# -gt 0 ]; then
  echo "setup: unknown argument $1 (usage: setup_venv.sh [--check-only])" >&2
  exit 2
fi

wanted="$(cat requirements/dev.txt requirements/constraints.txt | sha256sum | cut -d' ' -f1)"

if [ -x "$venv/bin/python" ] && ! "$venv/bin/python" -c 'pass' 2>/dev/null; then
  echo "setup: $venv is broken; recreating it"
  rm -rf "$venv"
fi
if [ ! -x "$venv/bin/python" ]; then
  echo "setup: creating $venv with $("$python" --version 2>&1)"
  "$python" -m venv "$venv"
fi
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$wanted" ]; then
  exit 0
fi
echo "setup: installing requirements/dev.txt (pinned by requirements/constraints.txt)"
"$venv/bin/python" -m pip install --disable-pip-version-check --no-input -q \
  -r requirements/dev.txt -c requirements/constraints.txt
"$venv/bin/python" -c 'import rclpy, colcon_core, flake8, pytest'
echo "$wanted" > "$stamp"
echo "setup: done"
