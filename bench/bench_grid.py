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
(b) z and dz/dT of a d = 10 program on a 4096-point temperature grid (aim <= 5 ms).

Baseline in the same process: the same grid evaluated one temperature at a time.
"""

import _common  # noqa: F401  (single-threaded BLAS, import path)

import numpy as np  # noqa: I100, I202
from nv_core import control
from nv_core.response import response

N_POINTS = 4096
AIM_S = 5e-3


def main():
    """Run the benchmark and print the ratio."""
    _common.header('(b) z and dz/dT on a 4096-point temperature grid, d = 10')
    program = control.load_default_angle_table().lookup(10, 3.0).program()
    temps = np.linspace(300.0, 310.0, N_POINTS)
    t_vec = _common.best_of(lambda: response(program, temps), repeats=30)
    t_loop = _common.best_of(lambda: [response(program, float(t)) for t in temps], repeats=1)
    print(f'vectorised over {N_POINTS} temperatures: {t_vec * 1e3:.2f} ms '
          f'(aim <= {AIM_S * 1e3:.0f} ms: {"met" if t_vec <= AIM_S else "MISSED"})')
    print(f'baseline, one temperature at a time:  {t_loop * 1e3:.1f} ms '
          f'-> vectorisation gains {t_loop / t_vec:.0f}x')
    return {'time_s': t_vec, 'loop_ratio': t_loop / t_vec}


if __name__ == '__main__':
    main()
