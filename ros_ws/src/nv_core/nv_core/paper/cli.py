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
slower on a loaded 2-core machine, see bench/README.md). :func:`main` therefore limits BLAS
to one thread first (:func:`nv_core.threads.limit_blas_threads`, threadpoolctl; an explicit
``OPENBLAS_NUM_THREADS`` or similar wins), and the process pool of
:func:`nv_core.paper.runner.run_tasks` does the same in every worker (its initializer).
"""

from typing import Optional, Sequence

from nv_core.threads import limit_blas_threads


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run ``nv-core-paper``; returns the exit code (0, or 2 on bad input / a failed step)."""
    limit_blas_threads()
    from nv_core.paper import commands     # on first use: the package imports light
    return commands.run(argv)
