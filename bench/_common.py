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

"""Shared helpers of the benchmarks: single-threaded BLAS, import path, timing, machine info."""

import os

# Many tiny problems: multi-threaded BLAS only oversubscribes the cores (see README.md).
for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_var, '1')

import platform  # noqa: E402, I100, I202
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

_SRC = os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'ros_ws', 'src',
                    'nv_core')
if _SRC not in sys.path:
    sys.path.insert(0, _SRC)


def best_of(func, repeats=5, number=1):
    """Best wall time [s] of number calls of func, over repeats runs."""
    best = float('inf')
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            func()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def timed(func):
    """Call ``func`` once; return (its result, the wall time [s])."""
    t0 = time.perf_counter()
    out = func()
    return out, time.perf_counter() - t0


def machine():
    """Describe the machine in a few lines (lscpu | head, nproc, load, versions)."""
    lines = []
    try:
        out = subprocess.run(['lscpu'], capture_output=True, text=True, check=False).stdout
        lines += [ln for ln in out.splitlines() if ln.split(':')[0].strip() in (
            'Architecture', 'CPU(s)', 'Model name', 'Thread(s) per core', 'Core(s) per socket',
            'Hypervisor vendor')]
    except OSError:
        pass
    lines.append(f'nproc: {os.cpu_count()}')
    try:
        lines.append('load average: ' + ' '.join(f'{v:.2f}' for v in os.getloadavg()))
    except OSError:
        pass
    import numpy
    import scipy
    lines.append(f'python {platform.python_version()}, numpy {numpy.__version__}, '
                 f'scipy {scipy.__version__}')
    return lines


def header(title):
    """Print a benchmark title."""
    print(f'\n=== {title} ===', flush=True)
