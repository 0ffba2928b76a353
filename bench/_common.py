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
Shared helpers of the benchmarks: import paths, single-threaded BLAS, timing, JSON output.

Importing this module puts the nv_core source tree first on ``sys.path`` (``NV_BENCH_SRC``
selects another), the pure-Python ``nv_pulse_streamer`` source last (bench (n); a built
workspace's copy wins), and limits BLAS to one thread with threadpoolctl (many tiny problems:
a multi-threaded BLAS only oversubscribes the cores, see README.md "BLAS threads"); an
explicit ``OPENBLAS_NUM_THREADS`` or similar in the environment wins.
"""

import datetime
import json
import os
import platform
import subprocess
import sys
import time

_HERE = os.path.dirname(os.path.abspath(__file__))
_ROOT = os.path.dirname(_HERE)
#: nv_core source tree to benchmark (``NV_BENCH_SRC`` selects another, e.g. an old copy).
_SRC = os.environ.get('NV_BENCH_SRC', os.path.join(_ROOT, 'ros_ws', 'src', 'nv_core'))
if _SRC not in sys.path:
    sys.path.insert(0, _SRC)
_PULSE_STREAMER_SRC = os.path.join(_ROOT, 'ros_ws', 'src', 'nv_pulse_streamer')
if _PULSE_STREAMER_SRC not in sys.path:
    sys.path.append(_PULSE_STREAMER_SRC)


def limit_blas_threads():
    """
    Limit BLAS to one thread (threadpoolctl) unless the environment sets the threads.

    :func:`nv_core.threads.limit_blas_threads` of the benchmarked tree; a tree older than
    that module (``NV_BENCH_SRC``) gets the same call here. Returns whether the limit is set.
    """
    try:
        from nv_core.threads import limit_blas_threads as limit
    except ImportError:             # an nv_core without nv_core.threads
        return _limit_blas_threads_here()
    return limit()


_LIMITER = []


def _limit_blas_threads_here():
    if any(os.environ.get(var, '').strip() for var in
           ('OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS', 'BLIS_NUM_THREADS', 'OMP_NUM_THREADS')):
        return False
    import numpy  # noqa: F401
    import scipy.linalg  # noqa: F401
    import threadpoolctl
    _LIMITER.append(threadpoolctl.threadpool_limits(limits=1, user_api='blas'))
    return True


limit_blas_threads()


#: Runs of every timing (after one warm-up run): the statistic is their median.
REPEATS = 5


def median_time(func, repeats=REPEATS, number=1, warmup=1):
    """
    Median wall time [s] per call of ``func``: ``warmup`` untimed runs, then ``repeats`` runs.

    Each run calls ``func`` ``number`` times; the run's time is divided by ``number``. Both
    sides of every comparison are timed with this function (same statistic).
    """
    for _ in range(warmup):
        for _ in range(number):
            func()
    runs = []
    for _ in range(max(int(repeats), 1)):
        t0 = time.perf_counter()
        for _ in range(number):
            func()
        runs.append((time.perf_counter() - t0) / number)
    runs.sort()
    mid = len(runs) // 2
    return runs[mid] if len(runs) % 2 else 0.5 * (runs[mid - 1] + runs[mid])


def timed(func):
    """Call ``func`` once; return (its result, the wall time [s])."""
    t0 = time.perf_counter()
    out = func()
    return out, time.perf_counter() - t0


def _run(cmd):
    try:
        return subprocess.run(cmd, capture_output=True, text=True, check=False,
                              cwd=_ROOT).stdout
    except OSError:
        return ''


def git_info():
    """
    Return the commit (``git rev-parse HEAD``) and whether the work tree is dirty.

    Dirty means uncommitted changes to tracked files other than the results themselves
    (``bench/results/``, which every run rewrites).
    """
    commit = _run(['git', 'rev-parse', 'HEAD']).strip() or None
    status = _run(['git', 'status', '--porcelain', '--untracked-files=no', '--', '.',
                   ':(exclude)bench/results'])
    return {'commit': commit, 'dirty': bool(status.strip()) if commit else None}


def machine_info():
    """Return the machine as a dict: lscpu model name, CPU(s), cores, load, versions."""
    info = {}
    for line in _run(['lscpu']).splitlines():
        key, _, value = line.partition(':')
        key = key.strip()
        if key in ('Model name', 'CPU(s)', 'Core(s) per socket', 'Socket(s)',
                   'Thread(s) per core', 'Architecture', 'Hypervisor vendor'):
            info.setdefault(key, value.strip())
    info['nproc'] = os.cpu_count()
    try:
        info['load_average'] = [round(v, 2) for v in os.getloadavg()]
    except OSError:
        pass
    import numpy
    import scipy
    info['python'] = platform.python_version()
    info['numpy'] = numpy.__version__
    info['scipy'] = scipy.__version__
    import threadpoolctl
    info['blas_threads'] = sorted({lib['num_threads'] for lib in threadpoolctl.threadpool_info()
                                   if lib['user_api'] == 'blas'})
    return info


def machine():
    """Describe the machine in a few lines (lscpu model, cores, load, versions)."""
    info = machine_info()
    return [f'{k}: {v}' for k, v in info.items()]


def write_json(name, results, path=None):
    """
    Write ``results`` of benchmark ``name`` as JSON with commit, dirty flag, date, machine.

    Default path: ``bench/results/<name>.json`` (directory ``NV_BENCH_RESULTS`` if set).
    Returns the path written.
    """
    if path is None:
        folder = os.environ.get('NV_BENCH_RESULTS', os.path.join(_HERE, 'results'))
        os.makedirs(folder, exist_ok=True)
        path = os.path.join(folder, f'{name}.json')
    payload = {'benchmark': name,
               'date_utc': datetime.datetime.now(datetime.timezone.utc).isoformat(
                   timespec='seconds'),
               **git_info(), 'machine': machine_info(), 'statistic':
               f'median of {REPEATS} runs after a warm-up run', 'results': results}
    with open(path, 'w', encoding='utf-8') as fh:
        json.dump(payload, fh, indent=1)
    print(f'results written to {path}')
    return path


def header(title):
    """Print a benchmark title."""
    print(f'\n=== {title} ===', flush=True)
