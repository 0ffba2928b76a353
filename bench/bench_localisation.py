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
(p) Localisation of the closed loop over the prior: time to lock, livelocks, alias hand-overs.

N seeded truths drawn uniformly across the prior [295, 315] K (``--truths``, default 1000;
``numpy.random.default_rng(--seed)``, run i seeded with ``--seed`` + 1 + i), each run by
:func:`nv_core.closed_loop.simulate.simulate_loop` (the loop as the nodes run it, their
defaults: the ``auto`` target for 2.3 us, 1000 shots per batch) for ``--lab-s`` (10 s) of lab
time, stopped once the controller has tracked for ``--hold-s`` (1 s; 0: never stopped
early). A run still localising at the end is a **livelock**; a run that never reached
tracking is counted as such too. Alias hand-overs as
:mod:`nv_core.closed_loop.simulate` defines them (second mode above 1e-3, or the truth
outside the target's fringe window). Printed: the time to lock and the shots used to lock
(median, p90, p99, max over the runs that locked), the counts, a table by 2 K bins of the
truth, and the CPU per run; ``--localisation ladder|design`` is passed to
:class:`~nv_core.closed_loop.LoopConfig` if it has that option (``design`` also passes the
filter's posterior to the controller). Runs in a pool of ``--jobs`` processes. Results go to
``bench/results/bench_localisation.json`` (``--out`` elsewhere).
"""

import _common  # noqa: F401  (single-threaded BLAS, import path)

import argparse  # noqa: I100, I202
from concurrent.futures import ProcessPoolExecutor
import dataclasses
import inspect
import math
import sys
import time

import numpy as np
from nv_core.closed_loop import LoopConfig, LoopController
from nv_core.closed_loop.simulate import ESTIMATOR_DEFAULTS, simulate_loop

LOW_K = ESTIMATOR_DEFAULTS['prior_low_k']
HIGH_K = ESTIMATOR_DEFAULTS['prior_high_k']
#: Whether this tree's LoopConfig has the localisation option, and the controller the
#: posterior argument.
HAS_LOCALISATION = 'localisation' in {f.name for f in dataclasses.fields(LoopConfig)}
HAS_POSTERIOR = 'posterior' in inspect.signature(LoopController.on_estimate).parameters


def build_parser():
    """Return the argument parser of the benchmark."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--truths', type=int, default=1000, help='number of truths (1000)')
    parser.add_argument('--jobs', type=int, default=2, help='worker processes (2)')
    parser.add_argument('--seed', type=int, default=0, help='seed of the truths (0)')
    parser.add_argument('--lab-s', type=float, default=10.0, help='lab time per run [s] (10)')
    parser.add_argument('--hold-s', type=float, default=1.0,
                        help='stop a run once tracking held this long [s] (1; 0: never)')
    parser.add_argument('--shots', type=int, default=None, help='shots per batch (1000)')
    parser.add_argument('--t-ovh-s', type=float, default=None,
                        help='per-shot overhead of the auto target [s] (2.3e-6)')
    parser.add_argument('--localisation', default=None,
                        help="LoopConfig.localisation ('ladder' or 'design'), if it exists")
    parser.add_argument('--posterior', choices=('auto', 'yes', 'no'), default='auto',
                        help="pass the posterior to the controller (auto: with 'design')")
    parser.add_argument('--out', default=None, help='JSON results path')
    return parser


def run_one(task):
    """Run one truth; return its record (a plain dict)."""
    index, truth, seed, options = task
    t0 = time.process_time()
    run = simulate_loop(truth, seed=seed, **options)
    cpu = time.process_time() - t0
    final = run.final
    return {'index': index, 'truth_k': truth, 'seed': seed, 'locked_at_s': run.locked_at_s,
            'shots_to_lock': run.shots_to_lock, 'state': run.state,
            'alias_handovers': run.alias_handovers, 'handovers': len(run.handovers),
            'relocalised': run.relocalised, 'widened': run.widened, 'batches': run.batches,
            'lab_time_s': run.lab_time_s, 'rejected': run.rejected,
            'covered': bool(final['credible_low_k'] <= run.truth_end_k
                            <= final['credible_high_k']),
            'error_k': final['mean_k'] - run.truth_end_k, 'cpu_s': cpu}


def quantiles(values):
    """Return median, p90, p99 and max of ``values`` (NaN for none)."""
    if not values:
        return {'median': math.nan, 'p90': math.nan, 'p99': math.nan, 'max': math.nan}
    arr = np.asarray(values, dtype=float)
    return {'median': float(np.median(arr)), 'p90': float(np.quantile(arr, 0.9)),
            'p99': float(np.quantile(arr, 0.99)), 'max': float(arr.max())}


def summarise(records):
    """Return the figures of the benchmark from the per-run records."""
    locked = [r for r in records if r['locked_at_s'] is not None]
    tracking = [r for r in records if r['state'] == 'tracking']
    return {
        'truths': len(records),
        'locked': len(locked),
        'never_locked': len(records) - len(locked),
        'livelocks': sum(r['state'] != 'tracking' for r in records),
        'alias_handovers': sum(r['alias_handovers'] for r in records),
        'runs_with_alias_handover': sum(r['alias_handovers'] > 0 for r in records),
        'handovers': sum(r['handovers'] for r in records),
        'relocalised': sum(r['relocalised'] for r in records),
        'widened': sum(r['widened'] for r in records),
        'rejected_programs': sum(r['rejected'] for r in records),
        'covered_at_end': sum(r['covered'] for r in tracking),
        'tracking_at_end': len(tracking),
        'time_to_lock_s': quantiles([r['locked_at_s'] for r in locked]),
        'shots_to_lock': quantiles([r['shots_to_lock'] for r in locked]),
        'cpu_per_run_s': quantiles([r['cpu_s'] for r in records]),
        'cpu_per_batch_us': 1e6 * sum(r['cpu_s'] for r in records)
        / max(sum(r['batches'] for r in records), 1),
    }


def print_report(summary, records):
    """Print the figures and the table by bins of the truth."""
    q, s = summary['time_to_lock_s'], summary['shots_to_lock']
    print(f"{'':24s} {'median':>10s} {'p90':>10s} {'p99':>10s} {'max':>10s}")
    print(f"{'time to lock [s]':24s} {q['median']:10.3f} {q['p90']:10.3f} {q['p99']:10.3f} "
          f"{q['max']:10.3f}")
    print(f"{'shots to lock':24s} {s['median']:10.3g} {s['p90']:10.3g} {s['p99']:10.3g} "
          f"{s['max']:10.3g}")
    c = summary['cpu_per_run_s']
    print(f"{'CPU per run [s]':24s} {c['median']:10.3f} {c['p90']:10.3f} {c['p99']:10.3f} "
          f"{c['max']:10.3f}")
    print(f"truths {summary['truths']}: locked {summary['locked']}, never locked "
          f"{summary['never_locked']}, livelocks (localising at the end) "
          f"{summary['livelocks']}; alias hand-overs {summary['alias_handovers']} (in "
          f"{summary['runs_with_alias_handover']} runs) of {summary['handovers']} hand-overs; "
          f"lost locks {summary['relocalised']}, widenings {summary['widened']}, programs "
          f"refused {summary['rejected_programs']}; truth in the final credible interval "
          f"{summary['covered_at_end']} of {summary['tracking_at_end']} tracking; CPU "
          f"{summary['cpu_per_batch_us']:.0f} us per batch")
    print(f"{'truth bin [K]':>16s} {'runs':>5s} {'median lock [s]':>16s} {'max lock [s]':>13s} "
          f"{'livelocks':>10s} {'aliases':>8s}")
    edges = np.arange(LOW_K, HIGH_K + 1e-9, 2.0)
    for lo, hi in zip(edges[:-1], edges[1:]):
        rows = [r for r in records if lo <= r['truth_k'] < hi or (hi == HIGH_K
                                                                  and r['truth_k'] == hi)]
        locks = [r['locked_at_s'] for r in rows if r['locked_at_s'] is not None]
        med = f'{np.median(locks):.3f}' if locks else '-'
        top = f'{max(locks):.3f}' if locks else '-'
        print(f"{f'[{lo:.0f}, {hi:.0f})':>16s} {len(rows):5d} {med:>16s} {top:>13s} "
              f"{sum(r['state'] != 'tracking' for r in rows):10d} "
              f"{sum(r['alias_handovers'] for r in rows):8d}")
    worst = sorted((r for r in records if r['state'] != 'tracking'),
                   key=lambda r: r['truth_k'])[:20]
    if worst:
        print('livelocked truths [K] (seed): ' + ', '.join(
            f"{r['truth_k']:.3f} ({r['seed']})" for r in worst))


def _progress(results, total, t0):
    # Collect the records in order, with a line on stderr every tenth of the runs.
    records = []
    for record in results:
        records.append(record)
        if len(records) % max(total // 10, 1) == 0 or len(records) == total:
            print(f'  {len(records)}/{total} runs, {time.perf_counter() - t0:.0f} s',
                  file=sys.stderr, flush=True)
    return records


def main(argv=None):
    """Run the benchmark, print the table and write the JSON."""
    args = build_parser().parse_args(argv)
    if args.truths < 1 or args.jobs < 1 or not args.lab_s > 0.0 or args.hold_s < 0.0:
        print('error: expected --truths, --jobs >= 1, --lab-s > 0, --hold-s >= 0',
              file=sys.stderr)
        return 2
    loop_options = {}
    if args.localisation is not None:
        if not HAS_LOCALISATION:
            print('error: --localisation: this LoopConfig has no localisation option',
                  file=sys.stderr)
            return 2
        loop_options['localisation'] = args.localisation
    localisation = loop_options.get('localisation', (
        LoopConfig.__dataclass_fields__['localisation'].default if HAS_LOCALISATION
        else 'ladder'))
    posterior = {'yes': True, 'no': False}.get(args.posterior, localisation == 'design')
    if posterior and not HAS_POSTERIOR:
        print('error: --posterior: this controller takes no posterior', file=sys.stderr)
        return 2
    options = {'lab_s': args.lab_s, 'shots': args.shots, 't_ovh_s': args.t_ovh_s,
               'loop_options': loop_options or None,
               'stop_after_tracking_s': args.hold_s or None}
    if posterior:
        options['posterior'] = True
    truths = np.random.default_rng(args.seed).uniform(LOW_K, HIGH_K, args.truths)
    tasks = [(i, float(t), args.seed + 1 + i, options) for i, t in enumerate(truths)]
    _common.header(f'(p) localisation: {args.truths} truths in [{LOW_K:g}, {HIGH_K:g}] K, '
                   f'localisation {localisation}, posterior {"on" if posterior else "off"}, '
                   f'lab {args.lab_s:g} s, hold {args.hold_s:g} s, --jobs {args.jobs}')
    t0 = time.perf_counter()
    if args.jobs == 1:
        records = _progress(map(run_one, tasks), len(tasks), t0)
    else:
        with ProcessPoolExecutor(max_workers=args.jobs,
                                 initializer=_common.limit_blas_threads) as pool:
            records = _progress(pool.map(run_one, tasks, chunksize=2), len(tasks), t0)
    wall = time.perf_counter() - t0
    summary = summarise(records)
    summary['wall_s'] = wall
    print_report(summary, records)
    print(f'wall {wall:.1f} s with {args.jobs} jobs')
    _common.write_json('bench_localisation', {
        'arguments': vars(args), 'localisation': localisation, 'posterior': posterior,
        'summary': summary, 'runs': records}, path=args.out)
    return 0


if __name__ == '__main__':
    sys.exit(main())
