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

"""Run every benchmark of bench/ in one process: python bench/run_all.py [--quick]."""

import argparse
import datetime

import _common  # noqa: I100

import bench_gradient  # noqa: I100, I202
import bench_grid
import bench_qutip
import bench_sampler
import bench_scaling
import bench_summary


def main():
    """Print the machine and every benchmark's results."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--quick', action='store_true',
                        help='skip the one-job baseline of the summary benchmark and time (c), '
                             '(d) once after the warm-up (not the median of 5)')
    args = parser.parse_args()
    print(f'nv_core benchmarks, {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} '
          'UTC')
    for line in _common.machine():
        print('  ' + line)
    bench_qutip.main()
    bench_grid.main()
    repeats = 1 if args.quick else _common.REPEATS
    bench_gradient.main(repeats=repeats)
    bench_summary.main(baseline=not args.quick, repeats=repeats)
    bench_scaling.main()
    bench_sampler.main()


if __name__ == '__main__':
    main()
