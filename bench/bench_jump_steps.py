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
(t) Jumps after the lock: how soon the loop finds a step far outside the target's window.

N seeded runs (``--runs``, default 48; run i seeded with ``--seed`` + i): the loop of
:func:`nv_core.closed_loop.simulate.simulate_loop` at the nodes' defaults (the ``auto``
target, 1000 shots, check blocks of stages (0, 2, 4) every 2 s, the filter's scan), locked
at T0 (305.3 K for even i, drawn in [297, 313] K for odd i), then a step at ``--step-at-s``
(4 s) to T1 drawn in [295.5, 314.5] K with |T1 - T0| > 0.3 K, run for ``--lab-s`` (16 s).
Per run: the lab time from the step to the first widening (the jump found), to the next
hand-over (tracking the new fringe), whether the last estimate holds the new truth (within
5 posterior sd), and the CPU per batch. ``--check-interval-s 0`` runs the loop without
check blocks (the baseline: the target alone). Printed: the counts, the delays (median,
p90, max), the runs not found, by |T1 - T0|; JSON in ``bench/results/bench_jump_steps.json``.
"""

import _common  # noqa: F401  (single-threaded BLAS, import path)

import argparse  # noqa: I100, I202
from concurrent.futures import ProcessPoolExecutor
import math
import sys
import time

import numpy as np
from nv_core.closed_loop.simulate import simulate_loop


def build_parser():
    """Return the argument parser of the benchmark."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--runs', type=int, default=48, help='number of runs (48)')
    parser.add_argument('--jobs', type=int, default=2, help='worker processes (2)')
    parser.add_argument('--seed', type=int, default=1000, help='seed of run 0 (1000)')
    parser.add_argument('--lab-s', type=float, default=16.0, help='lab time per run [s] (16)')
    parser.add_argument('--step-at-s', type=float, default=4.0, help='lab time of the step (4)')
    parser.add_argument('--check-interval-s', type=float, default=None,
                        help="LoopConfig.check_interval_s (default: the loop's, 2 s)")
    parser.add_argument('--out', default=None, help='JSON results path')
    return parser


def draw(index, seed):
    """Return (T0, T1) of run ``index``."""
    rng = np.random.default_rng(seed + index)
    t0 = 305.3 if index % 2 == 0 else float(rng.uniform(297.0, 313.0))
    while True:
        t1 = float(rng.uniform(295.5, 314.5))
        if abs(t1 - t0) > 0.3:
            return t0, t1


def run_one(task):
    """Run one step; return its record (a plain dict)."""
    index, seed, options = task
    t0, t1 = draw(index, seed)
    cpu = time.process_time()
    run = simulate_loop(t0, seed=seed + index, lab_s=options['lab_s'],
                        step_at_s=options['step_at_s'], step_to_k=t1, record=True,
                        loop_options=options['loop_options'])
    cpu = time.process_time() - cpu
    rows = run.rows
    times = rows['lab_end_s']
    after = times > options['step_at_s']
    widened = np.flatnonzero(after & (rows['widened'] > 0))
    found = float(times[widened[0]] - options['step_at_s']) if widened.size else None
    tracking = rows['state'] == 2
    relock = None
    if widened.size:
        back = np.flatnonzero(tracking & (np.arange(times.size) > widened[0]))
        relock = float(times[back[0]] - options['step_at_s']) if back.size else None
    final = run.final
    return {'index': index, 't0_k': t0, 't1_k': t1, 'found_s': found, 'relocked_s': relock,
            'state': run.state, 'widened': run.widened, 'relocalised': run.relocalised,
            'alias_handovers': run.alias_handovers,
            'right': bool(abs(final['mean_k'] - run.truth_end_k)
                          < 5.0 * final['std_k'] + 1e-3),
            'batches': run.batches, 'cpu_s': cpu}


def quantiles(values):
    """Return median, p90 and max of ``values`` (NaN for none)."""
    if not values:
        return {'median': math.nan, 'p90': math.nan, 'max': math.nan}
    arr = np.asarray(values, dtype=float)
    return {'median': float(np.median(arr)), 'p90': float(np.quantile(arr, 0.9)),
            'max': float(arr.max())}


def summarise(records):
    """Return the figures of the benchmark."""
    found = [r['found_s'] for r in records if r['found_s'] is not None]
    relocked = [r['relocked_s'] for r in records if r['relocked_s'] is not None]
    bins = {}
    for low, high in ((0.3, 1.0), (1.0, 3.0), (3.0, 20.0)):
        rows = [r for r in records if low <= abs(r['t1_k'] - r['t0_k']) < high]
        bins[f'{low:g}-{high:g} K'] = {
            'runs': len(rows), 'found': sum(r['found_s'] is not None for r in rows),
            'right_at_end': sum(r['right'] for r in rows),
            'found_s': quantiles([r['found_s'] for r in rows if r['found_s'] is not None])}
    return {'runs': len(records), 'found': len(found), 'relocked': len(relocked),
            'right_at_end': sum(r['right'] for r in records),
            'alias_handovers': sum(r['alias_handovers'] for r in records),
            'widened': sum(r['widened'] for r in records),
            'found_s': quantiles(found), 'relocked_s': quantiles(relocked), 'by_step': bins,
            'cpu_per_batch_us': 1e6 * sum(r['cpu_s'] for r in records)
            / max(sum(r['batches'] for r in records), 1)}


def print_report(summary, records):
    """Print the figures."""
    f, r = summary['found_s'], summary['relocked_s']
    print(f"runs {summary['runs']}: jump found in {summary['found']} (after the step: median "
          f"{f['median']:.2f} s, p90 {f['p90']:.2f} s, max {f['max']:.2f} s), tracking the "
          f"new fringe in {summary['relocked']} (median {r['median']:.2f} s, max "
          f"{r['max']:.2f} s); the last estimate right in {summary['right_at_end']}; alias "
          f"hand-overs {summary['alias_handovers']}; CPU {summary['cpu_per_batch_us']:.0f} us "
          'per batch')
    for name, row in summary['by_step'].items():
        q = row['found_s']
        print(f"  |T1 - T0| {name:>9s}: {row['runs']:3d} runs, found {row['found']:3d} "
              f"(median {q['median']:.2f} s, max {q['max']:.2f} s), right at the end "
              f"{row['right_at_end']:3d}")
    missed = [x for x in records if x['found_s'] is None]
    if missed:
        print('not found: ' + ', '.join(
            f"{x['t0_k']:.2f} -> {x['t1_k']:.2f} K ({'right' if x['right'] else 'wrong'} "
            'at the end)' for x in missed))


def main(argv=None):
    """Run the benchmark, print the figures and write the JSON."""
    args = build_parser().parse_args(argv)
    if args.runs < 1 or args.jobs < 1 or not args.lab_s > args.step_at_s > 0.0:
        print('error: expected --runs, --jobs >= 1 and --lab-s > --step-at-s > 0',
              file=sys.stderr)
        return 2
    loop_options = None
    if args.check_interval_s is not None:
        loop_options = {'check_interval_s': args.check_interval_s}
    options = {'lab_s': args.lab_s, 'step_at_s': args.step_at_s, 'loop_options': loop_options}
    tasks = [(i, args.seed, options) for i in range(args.runs)]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.jobs, initializer=_common.limit_blas_threads) as pool:
        records = list(pool.map(run_one, tasks))
    summary = summarise(records)
    _common.header('(t) jumps after the lock')
    print_report(summary, records)
    print(f'wall time {time.perf_counter() - t0:.0f} s')
    _common.write_json('bench_jump_steps', {'options': vars(args), 'summary': summary,
                                            'records': records}, args.out)
    return 0


if __name__ == '__main__':
    sys.exit(main())
