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
(e) Scaling of z + dz/dT (nv_core.response) with depth d = 1..20 and grid size 256..65536.

Prints the time per call (a warm-up run, then the median of 5 runs) and the exponent p of a
least-squares fit time ~ size^p (linear scaling: p = 1; p < 1 where a fixed per-call cost
still dominates). Results also go to ``bench/results/bench_scaling.json``.
"""

import _common  # noqa: F401  (single-threaded BLAS, import path)

import numpy as np  # noqa: I100, I202
from nv_core.programs import qsp
from nv_core.response import response


def _program(depth):
    angles = np.random.default_rng(depth).uniform(-np.pi, np.pi, (depth + 1, 3))
    return qsp(angles.tolist(), 6e-6 / depth)


def _fit(x, y):
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def _affine(x, y):
    # t = a + b x; returns a, b, the largest relative residual and the exponent of t - a.
    b, a = np.polyfit(x, y, 1)
    resid = float(np.max(np.abs(a + b * x - y) / y))
    return float(a), float(b), resid, _fit(x, y - a) if a > 0 and np.all(y > a) else float('nan')


def main():
    """Run the benchmark and print the fitted exponents."""
    _common.header('(e) scaling of z + dz/dT with depth and grid size')
    temps = np.linspace(300.0, 310.0, 4096)
    depths = np.arange(1, 21)
    t_d = np.array([_common.median_time(lambda p=_program(int(d)): response(p, temps),
                                        number=10) for d in depths])
    print('depth  ' + ' '.join(f'{d:6d}' for d in depths[::3]))
    print('ms     ' + ' '.join(f'{t * 1e3:6.2f}' for t in t_d[::3]))
    p_d = _fit(depths, t_d)
    p_d_tail = _fit(depths[4:], t_d[4:])
    print(f'exponent vs depth (4096 points): {p_d:.2f} over d = 1..20, '
          f'{p_d_tail:.2f} over d = 5..20')
    a, b, resid, p_inc = _affine(depths, t_d)
    print(f'affine fit t = {a * 1e3:.3f} ms + d x {b * 1e3:.3f} ms (max residual '
          f'{resid:.0%}); exponent of the depth-dependent part t - {a * 1e3:.3f} ms: {p_inc:.2f}')
    sizes = 2 ** np.arange(8, 17)
    prog = _program(10)
    t_n = np.array([_common.median_time(lambda t=np.linspace(300.0, 310.0, int(n)):
                                        response(prog, t), number=max(1, 8192 // int(n)))
                    for n in sizes])
    print('points ' + ' '.join(f'{n:7d}' for n in sizes))
    print('ms     ' + ' '.join(f'{t * 1e3:7.2f}' for t in t_n))
    p_n = _fit(sizes, t_n)
    p_n_tail = _fit(sizes[4:], t_n[4:])
    print(f'exponent vs grid size (d = 10): {p_n:.2f} over 256..65536, '
          f'{p_n_tail:.2f} over 4096..65536')
    out = {'depths': depths.tolist(), 'depth_times_s': t_d.tolist(),
           'sizes': sizes.tolist(), 'size_times_s': t_n.tolist(),
           'affine_fixed_s': a, 'affine_per_depth_s': b,
           'exponent_depth': p_d, 'exponent_depth_increment': p_inc, 'exponent_size': p_n,
           'exponent_size_tail': p_n_tail}
    _common.write_json('bench_scaling', out)
    return out


if __name__ == '__main__':
    main()
