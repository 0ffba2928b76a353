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
Shared helpers of the benchmarks that run node executables (need ``source scripts/env.sh``).

Where ``ros2 run`` finds an executable, a process's CPU time, spinning an executor until a
condition or for a time, and the child processes of a benchmark (stopped by their own ids).
"""

import os
import subprocess
import time

from ament_index_python.packages import get_package_prefix


def executable_path(package, name):
    """Return the path where ``ros2 run`` finds an executable (the ament index)."""
    return os.path.join(get_package_prefix(package), 'lib', package, name)


def cpu_seconds(pid):
    """Return utime + stime [s] of process ``pid`` from ``/proc/<pid>/stat``."""
    with open(f'/proc/{pid}/stat', encoding='ascii') as fh:
        fields = fh.read().rsplit(')', 1)[1].split()
    # Fields 14 and 15 of proc(5); fields[0] here is field 3 (the state).
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def spin_until(executor, condition, timeout, what=None, period=0.01):
    """
    Spin ``executor`` until ``condition()``; return whether it held within ``timeout`` s.

    With ``what`` a timeout raises ``RuntimeError`` naming it instead of returning False.
    """
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            if what is not None:
                raise RuntimeError(f'timed out after {timeout} s waiting for {what}')
            return False
        executor.spin_once(timeout_sec=period)
    return True


def spin_for(executor, seconds, period=0.01):
    """Spin ``executor`` for ``seconds`` of wall time."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=period)


class Children:
    """The child processes of a benchmark: started with this environment, stopped at the end."""

    def __init__(self):
        self.processes = []

    def start(self, argv, log=subprocess.DEVNULL, **popen):
        """Start ``argv`` (stdout and stderr to ``log`` unless ``popen`` says otherwise)."""
        options = {'stdin': subprocess.DEVNULL, 'stdout': log, 'stderr': log,
                   'env': dict(os.environ)}
        options.update(popen)
        process = subprocess.Popen(argv, **options)
        self.processes.append(process)
        return process

    def close(self, timeout=10.0):
        """SIGTERM every child still running, SIGKILL after ``timeout`` s; return the codes."""
        for process in self.processes:
            if process.poll() is None:
                process.terminate()
                try:
                    process.wait(timeout=timeout)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait()
        return [process.returncode for process in self.processes]
