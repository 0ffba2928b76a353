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
(d) The whole Table "summary" for d <= 10 (paper grid, 16 restarts) with --jobs 2.

Uses the paper CLI's function (nv_core.paper.summary_table). Baseline in the same process:
the same table with one job. Both timed with the same statistic (a warm-up run, then the
median of ``repeats`` runs, 5 by default). Aim: <= 120 s with two jobs. Results also go to
``bench/results/bench_summary.json``.
"""

import _common  # noqa: F401  (single-threaded BLAS, import path)

from nv_core import paper  # noqa: I100, I202

DEPTHS = (1, 2, 3, 5, 7, 10)
AIM_S = 120.0


def main(baseline=True, repeats=_common.REPEATS):
    """Run the benchmark, print the ratio and write the JSON."""
    _common.header('(d) Table summary, d <= 10, --jobs 2')
    rows = paper.summary_table(paper.Study(jobs=2), DEPTHS)          # also the warm-up
    print(paper.format_table(rows, paper._SUMMARY_COLUMNS))
    t2 = _common.median_time(lambda: paper.summary_table(paper.Study(jobs=2), DEPTHS),
                             repeats=repeats, warmup=0)
    print(f'--jobs 2: {t2:.1f} s (aim <= {AIM_S:.0f} s: {"met" if t2 <= AIM_S else "MISSED"})')
    out = {'time_s': t2, 'repeats': repeats}
    if baseline:
        t1 = _common.median_time(lambda: paper.summary_table(paper.Study(jobs=1), DEPTHS),
                                 repeats=repeats, warmup=0)
        print(f'--jobs 1: {t1:.1f} s -> two jobs {t1 / t2:.2f}x faster')
        out['jobs1_s'] = t1
    _common.write_json('bench_summary', out)
    return out


if __name__ == '__main__':
    main()
