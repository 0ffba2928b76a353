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
# directory: the tests in pytest-xdist workers, then the heavy multi-process ones (marker
# serial) alone in one process; with a test path or -m, one pytest run of that selection.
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
has_marker=0
for arg in "${args[@]}"; do
  case "$arg" in -m|-m*) has_marker=1 ;; esac
done

# --import-mode=importlib: every package has its own test/test_flake8.py and so on.
# -p pytester: tests/ros/test_harness.py runs an inner pytest with the harness.
run_pytest() {
  python -m pytest --import-mode=importlib -p no:cacheprovider -p pytester -ra --timeout=900 \
    --durations=15 \
    "$@"
  local rc=$?
  if [ "$rc" = 5 ]; then
    echo "run_tests: pytest collected no test; treating this as a failure" >&2
    return 1
  fi
  return "$rc"
}

if [ "$has_path" = 1 ] || [ "$has_marker" = 1 ]; then
  run_pytest "${xdist[@]}" "${args[@]}"
  exit $?
fi
# The whole suite: the linters first, in a process of their own (flake8 forks a
# multiprocessing pool: in an xdist worker that had run in-process rclpy tests, with DDS threads
# alive, it hung once); then everything but them and the heavy multi-process runs (marker
# serial) in the xdist workers; then those alone in one process (16 nodes next to another
# test's starved it).
echo "run_tests: the linters (-m linter), one process"
run_pytest -m 'linter and not serial' "${args[@]}"
rc0=$?
run_pytest "${xdist[@]}" -m 'not serial and not linter' "${args[@]}"
rc=$?
echo "run_tests: the serial part (-m serial: soak, faults, several hosts, demo), one process"
python -m pytest --import-mode=importlib -p no:cacheprovider -p pytester -ra --timeout=900 --durations=10 \
  -m serial "${args[@]}"
rc2=$?
# With -k or the like no serial test may be selected (pytest's 5): fine here, everything else
# ran in the first part; without arguments it is a failure.
if [ "$rc2" = 5 ]; then
  if [ "$#" -gt 0 ]; then rc2=0; else echo "run_tests: no serial test collected" >&2; fi
fi
[ "$rc0" = 0 ] && [ "$rc" = 0 ] && [ "$rc2" = 0 ]
