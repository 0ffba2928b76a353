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
Settings of the nv_core tests: the ``slow`` marker, single-threaded BLAS, a clean source tree.

scipy's L-BFGS-B calls a multi-threaded OpenBLAS on tiny problems; on a loaded 2-core machine
the threads only oversubscribe the cores and an optimisation runs up to ~8x slower (see
bench/README.md). Every pytest process (each xdist worker) limits BLAS to one thread here, at
collection, with :func:`nv_core.threads.limit_blas_threads` (threadpoolctl); an explicit
setting in the environment (``OPENBLAS_NUM_THREADS`` ...) wins.

Tests do not write into the source tree: the session fixture :func:`source_tree_stays_clean`
lists the files under ``ros_ws/src`` (bytecode caches aside) before the first nv_core test of a
pytest process and fails the run at its end if new ones appeared, whichever test (of any
directory, in any xdist worker) made them. Each worker checks on its own; a file made by one
worker is seen by every worker that is still running, so the check does not depend on how
xdist distributes the tests. Run the tests in a tree that nobody edits meanwhile.
"""

import os
from pathlib import Path

from nv_core.threads import limit_blas_threads
import pytest

limit_blas_threads()

SOURCE_TREE = Path(__file__).resolve().parents[2] / 'ros_ws' / 'src'


def tree_files(root):
    """Return the set of files below root (relative paths), without bytecode caches."""
    files = set()
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = [d for d in dirnames if d != '__pycache__']
        rel = Path(dirpath).relative_to(root)
        files.update((rel / name).as_posix() for name in filenames if not name.endswith('.pyc'))
    return files


def pytest_configure(config):
    config.addinivalue_line('markers', 'slow: long reproduction checks (deselect with '
                                       '-m "not slow")')


@pytest.fixture(scope='session')
def list_tree_files():
    """Return the function that lists a tree's files (for tests of the source-tree check)."""
    return tree_files


@pytest.fixture(scope='session', autouse=True)
def source_tree_stays_clean():
    """Fail the session if files appeared under ros_ws/src while the tests ran."""
    before = tree_files(SOURCE_TREE)
    yield
    new = sorted(tree_files(SOURCE_TREE) - before)
    assert not new, (
        f'new files under {SOURCE_TREE} during the test run (a test wrote into the source '
        'tree, or the tree was edited meanwhile): ' + ', '.join(new[:20]))
