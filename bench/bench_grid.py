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

Baselines in the same process, timed with the same statistic (a warm-up run, then the median
of 5 runs): the same grid one temperature at a time with nv_core, and the fair QuTiP baseline
(exact superoperator propagator per temperature, :class:`bench_qutip.QutipSuperoperator`,
z only) -- the strongest a user would pick without nv_core. Results also go to
``bench/results/bench_grid.json``.
"""

import _common  # noqa: F401  (single-threaded BLAS, import path)

import bench_qutip  # noqa: I100, I202
import numpy as np
from nv_core import angle_table
from nv_core.response import response

N_POINTS = 4096
AIM_S = 5e-3


def main():
    """Run the benchmark, print the ratios and write the JSON."""
    _common.header('(b) z and dz/dT on a 4096-point temperature grid, d = 10')
    program = angle_table.load_default_angle_table().lookup(10, 3.0).program()
    temps = np.linspace(300.0, 310.0, N_POINTS)
    t_vec = _common.median_time(lambda: response(program, temps), number=20)
    t_loop = _common.median_time(lambda: [response(program, float(t)) for t in temps])
    superop = bench_qutip.QutipSuperoperator(program)
    t_qutip = _common.median_time(lambda: superop(temps))
    print(f'vectorised over {N_POINTS} temperatures: {t_vec * 1e3:.2f} ms '
          f'(aim <= {AIM_S * 1e3:.0f} ms: {"met" if t_vec <= AIM_S else "MISSED"})')
    print(f'nv_core one temperature at a time:    {t_loop * 1e3:.1f} ms '
          f'-> vectorisation gains {t_loop / t_vec:.0f}x')
    print(f'QuTiP superoperator, per temperature:  {t_qutip * 1e3:.1f} ms '
          f'-> {t_qutip / t_vec:.0f}x (the strongest baseline)')
    out = {'n_points': N_POINTS, 'time_s': t_vec, 'loop_s': t_loop, 'qutip_superop_s': t_qutip,
           'loop_ratio': t_loop / t_vec, 'speedup_vs_superop': t_qutip / t_vec}
    _common.write_json('bench_grid', out)
    return out


if __name__ == '__main__':
    main()
