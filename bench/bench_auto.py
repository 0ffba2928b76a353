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
(k) Cost of the duty-cycle-aware choice ``auto`` (:func:`nv_core.library.choose_protocol`).

``auto`` over the paper's depths (1, 2, 3, 5, 7, 10, 15, 20; t_p = 50 ns) at the overheads
2.3 us, 100 us and 0, with t optimised continuously (default) and on the paper's grid; the
statistic is the median of 5 runs after a warm-up run. Per depth at 2.3 us, against the
strongest baseline a user would pick: :func:`nv_core.control.global_rate_optimum` (the
continuous optimum of ``nv-core-paper summary --continuous``: 16-point scan with 8 seeded
restarts each, then Brent), which ``auto`` replaces by the shipped table's optima and a Brent
search warm-started from them; both sides timed with the same statistic (median of 3 runs,
no warm-up: the baseline takes seconds), and the rates they reach compared. Results go to
``bench/results/bench_auto.json``.
"""

import _common  # noqa: F401  (single-threaded BLAS, import path)

import numpy as np  # noqa: I100, I202
from nv_core import control, library

DEPTHS = (1, 2, 3, 5, 7, 10, 15, 20)
OVERHEADS_S = (2.3e-6, 100e-6, 0.0)
T_P_S = 50e-9
BASELINE_DEPTHS = (3, 5, 10)


def main():
    """Run the benchmark, print the times and ratios and write the JSON."""
    _common.header('(k) auto: protocol, depth and t of the largest Fisher rate')
    results = {'depths': list(DEPTHS), 't_p_s': T_P_S, 'choices': [], 'per_depth': []}
    for ovh in OVERHEADS_S:
        row = {'t_ovh_s': ovh}
        for mode in library.T_SEARCH_MODES:
            choice = library.choose_protocol(ovh, T_P_S, depths=DEPTHS, t_search=mode)
            t = _common.median_time(
                lambda: library.choose_protocol(ovh, T_P_S, depths=DEPTHS, t_search=mode))
            row[mode] = {'time_s': t, 'protocol': choice.protocol, 'depth': choice.depth,
                         't_over_t2star': choice.t_over_t2star,
                         'gain_rate_over_ramsey': choice.gain_rate_over_ramsey}
            print(f't_ovh = {ovh * 1e6:5.1f} us, {mode:10s}: {t * 1e3:8.1f} ms -> '
                  f'{choice.protocol} d = {choice.depth}, t = {choice.t_over_t2star:.3f} T2*, '
                  f'gain {choice.gain_rate_over_ramsey:.4f}')
        results['choices'].append(row)
    print('per depth at 2.3 us (continuous), against control.global_rate_optimum:')
    for d in BASELINE_DEPTHS:
        ours = library.choose_protocol(2.3e-6, T_P_S, depths=[d]).candidates[1]
        t_ours = _common.median_time(
            lambda: library.choose_protocol(2.3e-6, T_P_S, depths=[d]), repeats=3, warmup=0)
        base = control.global_rate_optimum(d, t_p_s=T_P_S, rng=np.random.default_rng(0))
        t_base = _common.median_time(
            lambda: control.global_rate_optimum(d, t_p_s=T_P_S, rng=np.random.default_rng(0)),
            repeats=3, warmup=0)
        rel = ours.rate_per_k2_s / base.rate_per_k2_s - 1.0
        results['per_depth'].append({'depth': d, 'auto_time_s': t_ours, 'baseline_time_s': t_base,
                                     'ratio': t_base / t_ours, 'rate_rel_diff': rel})
        print(f'  d = {d:2d}: auto {t_ours * 1e3:7.1f} ms (incl. Ramsey), baseline '
              f'{t_base:6.2f} s ({t_base / t_ours:5.1f}x), rate ours/baseline - 1 = {rel:+.1e}')
    for line in _common.machine():
        print(line)
    _common.write_json('bench_auto', results)
    return results


if __name__ == '__main__':
    main()
