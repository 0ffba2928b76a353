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
Settings of the nv_core tests: the ``slow`` marker, single-threaded BLAS.

scipy's L-BFGS-B calls a multi-threaded OpenBLAS on tiny problems; on a loaded 2-core machine
the threads only oversubscribe the cores and an optimisation runs up to ~8x slower (see
bench/README.md). The limit takes effect only before numpy/scipy are first imported, which is
why it is set here, at collection; an explicit setting in the environment wins.
"""

import os

for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_var, '1')


def pytest_configure(config):
    config.addinivalue_line('markers', 'slow: long reproduction checks (deselect with '
                                       '-m "not slow")')
