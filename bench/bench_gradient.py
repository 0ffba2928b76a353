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
(c) One (d = 10, t = 3 T2*) optimisation with 32 restarts: analytic vs finite-difference gradient.

Both runs use the same seeded starts and L-BFGS-B options; the baseline is scipy's
finite-difference gradient (gradient='numeric'). Both are timed with the same statistic (a
warm-up run, then the median of ``repeats`` runs, 5 by default). Aim: analytic >= 5x faster,
same optimum. Results also go to ``bench/results/bench_gradient.json``.
"""

import _common  # noqa: F401  (single-threaded BLAS, import path)

import numpy as np  # noqa: I100, I202
from nv_core import control
from nv_core.parameters import DEFAULT_PARAMETERS

RESTARTS = 32
AIM = 5.0


def main(repeats=_common.REPEATS):
    """Run the benchmark, print the ratio and write the JSON."""
    _common.header('(c) d = 10, t = 3 T2*, 32 restarts: analytic vs finite-difference gradient')
    t = 3.0 * DEFAULT_PARAMETERS.t2_star_s

    def run(gradient):
        return control.optimize_qsp(10, t, restarts=RESTARTS, rng=np.random.default_rng(0),
                                    gradient=gradient)
    res_a, res_n = run('analytic'), run('numeric')       # also the warm-up runs
    t_a = _common.median_time(lambda: run('analytic'), repeats=repeats, warmup=0)
    t_n = _common.median_time(lambda: run('numeric'), repeats=repeats, warmup=0)
    print(f'analytic (adjoint): {t_a:7.2f} s, {res_a.n_evaluations:7d} evaluations, '
          f'best F = {res_a.value:.6f} /K^2, chi = {res_a.chi_per_k:.5f} /K')
    print(f'numeric (scipy FD): {t_n:7.2f} s, {res_n.n_evaluations:7d} evaluations, '
          f'best F = {res_n.value:.6f} /K^2, chi = {res_n.chi_per_k:.5f} /K')
    ratio = t_n / t_a
    print(f'speed-up {ratio:.1f}x (aim >= {AIM:.0f}x: {"met" if ratio >= AIM else "MISSED"}); '
          f'optima differ by {abs(res_a.value - res_n.value) / res_a.value:.1e} relative')
    out = {'analytic_s': t_a, 'numeric_s': t_n, 'ratio': ratio, 'f_analytic': res_a.value,
           'f_numeric': res_n.value, 'repeats': repeats}
    _common.write_json('bench_gradient', out)
    return out


if __name__ == '__main__':
    main()
