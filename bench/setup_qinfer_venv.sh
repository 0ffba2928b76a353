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

# Create bench/.venv-qinfer (gitignored) with the pins of bench/qinfer_requirements.txt:
# QInfer 1.0 with the numpy/scipy it imports with, for bench/bench_inference_vs_qinfer.py.
# Does nothing when the installed set matches the file.
#   bash bench/setup_qinfer_venv.sh        (PYTHON=python3.11 to choose the interpreter,
#                                           NV_QINFER_VENV=DIR to put the venv elsewhere)
set -euo pipefail

here="${BASH_SOURCE[0]}"
case "$here" in */*) here="${here%/*}" ;; *) here=. ;; esac
bench="$(cd "$here" && pwd)"
python="${PYTHON:-python3.11}"
command -v "$python" >/dev/null 2>&1 || python=python3
venv="${NV_QINFER_VENV:-$bench/.venv-qinfer}"
reqs="$bench/qinfer_requirements.txt"
stamp="$venv/.nv-requirements.sha256"

version="$("$python" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
if [ "$version" != 3.11 ]; then
  echo "setup_qinfer_venv: need Python 3.11 (numpy 1.23.5 and scipy 1.10.1 wheels), got" \
       "$version from $python; set PYTHON=" >&2
  exit 1
fi
wanted="$(sha256sum "$reqs" | cut -d' ' -f1)"
if [ -x "$venv/bin/python" ] && ! "$venv/bin/python" -c 'pass' 2>/dev/null; then
  echo "setup_qinfer_venv: $venv is broken; recreating it"
  rm -rf "$venv"
fi
if [ ! -x "$venv/bin/python" ]; then
  echo "setup_qinfer_venv: creating $venv with $("$python" --version 2>&1)"
  "$python" -m venv "$venv"
fi
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$wanted" ]; then
  exit 0
fi
echo "setup_qinfer_venv: installing $reqs"
"$venv/bin/python" -m pip install --disable-pip-version-check --no-input -q -r "$reqs"
"$venv/bin/python" -W ignore -c \
  'import numpy, qinfer, scipy; print("qinfer", qinfer.__version__, numpy.__version__, scipy.__version__)'
echo "$wanted" > "$stamp"
