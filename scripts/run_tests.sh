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

# Run the test suite in the built workspace's environment: tests/ and every package's test/
# directory, in one pytest run (so the output ends with pytest's summary line).
# Arguments replace the default selection, e.g.  scripts/run_tests.sh tests/ros -k roundtrip
# TEST_JOBS=N runs N pytest-xdist workers (0: one process). Exit code 5 (no test ran) fails.
set -uo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck disable=SC1091
source "$root/scripts/env.sh" || exit 1
cd "$root"

args=("$@")
has_path=0
for arg in "${args[@]}"; do
  # A test path (file, directory, or file::test) replaces the default selection.
  case "$arg" in -*) continue ;; esac
  if [ -e "${arg%%::*}" ]; then has_path=1; fi
done
if [ "$has_path" = 0 ]; then
  args+=(tests ros_ws/src/*/test)
fi
jobs=${TEST_JOBS:-2}
xdist=()
if [ "$jobs" != 0 ]; then
  xdist=(-n "$jobs")
fi

# --import-mode=importlib: every package has its own test/test_flake8.py and so on.
# -p pytester: tests/ros/test_harness.py runs an inner pytest with the harness.
python -m pytest --import-mode=importlib -p no:cacheprovider -p pytester -ra --timeout=900 \
  "${xdist[@]}" "${args[@]}"
rc=$?
if [ "$rc" = 5 ]; then
  echo "run_tests: pytest collected no test; treating this as a failure" >&2
  exit 1
fi
exit "$rc"
