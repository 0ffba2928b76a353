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
Entry point of ``nv-core-paper`` and ``python -m nv_core.paper``.

The work is many tiny problems parallelised over processes; scipy's L-BFGS-B calls a
multi-threaded OpenBLAS that only oversubscribes the cores (a d = 10 optimisation is ~8x
slower on a loaded 2-core machine, see bench/README.md). BLAS reads its thread count when
numpy is first imported, so :func:`main` sets OPENBLAS/OMP/MKL_NUM_THREADS=1 (an explicit
user setting wins) BEFORE it imports the numpy-heavy :mod:`nv_core.paper.commands`. This
module itself imports only the standard library, and importing :mod:`nv_core.paper` does not
load numpy either, so nothing is set at import time.
"""

import logging
import os
import sys
from typing import Optional, Sequence

#: The BLAS thread variables :func:`limit_blas_threads` sets.
BLAS_THREAD_VARIABLES = ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS')


def limit_blas_threads() -> bool:
    """
    Set the BLAS thread variables to 1 unless already set (``os.environ.setdefault``).

    Returns whether they can still take effect in this process, i.e. numpy is not yet
    imported (they always apply to worker processes started later with a fresh interpreter).
    """
    for var in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(var, '1')
    return 'numpy' not in sys.modules


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run ``nv-core-paper``; returns the exit code (0, or 2 on bad input / a failed step)."""
    effective = limit_blas_threads()
    from nv_core.paper import commands     # numpy, scipy: only after the thread limit
    if not effective:
        logging.getLogger(__name__).debug(
            'numpy was imported before nv-core-paper main(): the BLAS thread limit applies '
            'to new processes only')
    return commands.run(argv)
