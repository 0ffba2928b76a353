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
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
python="${PYTHON:-python3}"
venv=.venv
stamp="$venv/.nv-requirements.sha256"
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
