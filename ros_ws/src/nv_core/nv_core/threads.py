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
One BLAS thread per process: :func:`limit_blas_threads`, called once by every entry point.

nv_core's numerical work is many tiny problems (L-BFGS-B on 3(d+1) angles, matrix-vector
products on a 1024-point grid), on which a multi-threaded BLAS only oversubscribes the cores
(a d = 10 optimisation is up to 8x slower with the default 2 OpenBLAS threads on a loaded
2-core machine, bench/README.md "BLAS threads"); processes (``--jobs``) are the parallelism.

The limit is set at run time with threadpoolctl (``threadpool_limits(limits=1,
user_api='blas')``) on the BLAS libraries loaded in the process: numpy's and scipy's
OpenBLAS, which :func:`limit_blas_threads` loads first (``numpy``, ``scipy.linalg``). It is
kept for the life of the process. Nothing has to happen before numpy is imported and no
environment variable is set, so worker processes started later are not limited by
inheritance: the reproduction's process pool calls :func:`limit_blas_threads` in every worker
(its ``initializer``), whether the workers are forked or spawned.

An explicit user setting wins: when one of :data:`BLAS_THREAD_VARIABLES` is set in the
environment, the BLAS libraries have read it when they loaded and :func:`limit_blas_threads`
leaves them alone.

Callers: ``nv-core-paper`` / ``python -m nv_core.paper`` (``main()`` and the pool workers),
``python -m nv_core.control`` (``main()``), every ROS node (``nv_bridge.node_runtime.run_node``),
the benchmarks (``bench/_common.py``) and the nv_core tests (``tests/nv_core/conftest.py``).
A library user who calls :mod:`nv_core.control` from an own process should call it too.
"""

import os
from typing import Optional

import threadpoolctl

#: Environment variables that, when set, are the user's explicit choice of BLAS threads: if
#: one is set, :func:`limit_blas_threads` changes nothing.
BLAS_THREAD_VARIABLES = ('OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS', 'BLIS_NUM_THREADS',
                         'OMP_NUM_THREADS')

# The threadpoolctl limiter of this process (a reference is kept for the process's life) and
# the process it was made in (a forked child inherits the variables but applies its own).
_LIMITER: Optional[threadpoolctl.threadpool_limits] = None
_LIMITER_PID: Optional[int] = None


def user_blas_threads() -> Optional[str]:
    """Return ``'VARIABLE=value'`` of the first of :data:`BLAS_THREAD_VARIABLES` set, or None."""
    for var in BLAS_THREAD_VARIABLES:
        if os.environ.get(var, '').strip():
            return f'{var}={os.environ[var]}'
    return None


def limit_blas_threads(threads: int = 1) -> bool:
    """
    Limit the BLAS libraries of this process to ``threads`` threads, unless the user chose.

    Loads numpy's and scipy's BLAS (imports ``numpy`` and ``scipy.linalg``), then calls
    ``threadpoolctl.threadpool_limits(limits=threads, user_api='blas')`` and keeps the limiter
    for the life of the process. Call it once where a process starts its numerical work;
    later calls in the same process do nothing. Returns True when the limit is in force,
    False when one of :data:`BLAS_THREAD_VARIABLES` is set (the user's setting wins; nothing
    is changed).
    """
    global _LIMITER, _LIMITER_PID
    if user_blas_threads() is not None:
        return False
    if _LIMITER is not None and _LIMITER_PID == os.getpid():
        return True
    import numpy  # noqa: F401  (loads numpy's BLAS)
    import scipy.linalg  # noqa: F401  (loads scipy's BLAS: L-BFGS-B's)
    _LIMITER = threadpoolctl.threadpool_limits(limits=int(threads), user_api='blas')
    _LIMITER_PID = os.getpid()
    return True
