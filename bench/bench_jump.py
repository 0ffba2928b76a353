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
(o) False jump alarms of the filter at a constant temperature, and the derivation they test.

The closed loop as it runs in the nodes (:func:`nv_core.closed_loop.simulate.simulate_loop`:
the sensor, the estimator's default filter, the sequencer's default controller, localising
then tracking with its retunes) at a constant truth, for ``--batches`` batches per run, over
``--seeds`` seeds at each of ``--shots`` (default 1000 and 10^4). Counted per run: widenings
(false alarms: the truth never moves), lost locks, suspected jumps (the CUSUM trigger) and the
largest log Bayes factor each suspicion reached (:mod:`nv_core.inference.jump`).

Against the derivation of :mod:`nv_core.inference.jump`:

* the trigger: the tracking batches' predictive z-scores (their mean, variance and skewness:
  the model-mismatch check) are run through the same two-sided CUSUM offline at lowered
  thresholds h (``--lowered``), and the measured run length between crossings is compared
  with the Wald-Siegmund ARL for the real distribution of the batch's photon count (the
  exponential tilt theta of a sum of per-shot Poisson mixtures at the working point's spin
  populations);
* the Bayes factor: suspicions whose log Bayes factor reached b', per batch, against the
  bound e^-b' of Ville's inequality, at lowered b';
* the scan (check blocks every 2 s of tracking, a scheduled hypothesis each): the check
  blocks run and the largest log Bayes factor any hypothesis reached (the z-scores above
  are the target's batches only).

``python bench/bench_jump.py`` (10^6 batches: 4 seeds x 125 000 at each shot count, two
processes; about 25 minutes on the 2-core machine); ``--batches 20000 --seeds 1`` for a quick
look. Results go to ``bench/results/bench_jump.json``.
"""

import _common  # noqa: F401  (single-threaded BLAS, import path)

import argparse  # noqa: I100
import concurrent.futures
import math

import numpy as np
from nv_core.closed_loop.simulate import simulate_loop
from nv_core.inference.jump import DEFAULT_LOG_BAYES_FACTOR
from nv_core.parameters import DEFAULT_PARAMETERS
from nv_core.response import response
from scipy.optimize import brentq

#: CUSUM slack k and threshold h of the filter's trigger.
SLACK, THRESHOLD = 0.5, 10.0
#: Siegmund's correction of the threshold for the overshoot (Gaussian increments).
OVERSHOOT = 1.166
#: Lowered log Bayes factors b' whose crossings are counted against e^-b'.
LOWERED_BAYES = (0.0, 2.0, 4.0, 6.0, 8.0)


def tilt(shots, p0, sign, params=DEFAULT_PARAMETERS):
    """
    Return theta > 0 with E exp(theta (sign Z - k)) = 1 for the standardised batch count Z.

    The batch count S of ``shots`` shots: each shot Poisson(n0) with probability p0, else
    Poisson(n1); Z = (S - E S) / sd S.
    """
    n0, n1 = params.n0_photons, params.n1_photons
    mean = shots * (p0 * n0 + (1.0 - p0) * n1)
    sd = math.sqrt(shots * (p0 * n0 + (1.0 - p0) * n1 + p0 * (1.0 - p0) * (n0 - n1) ** 2))

    def cgf(theta):
        t = sign * theta / sd
        shot = math.log(p0 * math.exp(n0 * math.expm1(t))
                        + (1.0 - p0) * math.exp(n1 * math.expm1(t)))
        return shots * shot - t * mean - theta * SLACK

    return brentq(cgf, 1e-3, 10.0)


def siegmund_arl(theta, threshold):
    """Return the Wald-Siegmund ARL of a one-sided CUSUM with tilt ``theta``."""
    b = threshold + OVERSHOOT
    return (math.exp(theta * b) - 1.0 - theta * b) / (theta * SLACK)


def derived_arl(shots, p0, threshold):
    """Return the two-sided ARL [batches] of the trigger at ``threshold`` (module docstring)."""
    up = siegmund_arl(tilt(shots, p0, 1.0), threshold)
    down = siegmund_arl(tilt(shots, p0, -1.0), threshold)
    return 1.0 / (1.0 / up + 1.0 / down)


def cusum_crossings(z, threshold):
    """Return how often the two-sided CUSUM of ``z`` crosses ``threshold`` (restart after)."""
    up = down = 0.0
    crossings = 0
    for value in z:
        up = max(0.0, up + value - SLACK)
        down = max(0.0, down - value - SLACK)
        if up > threshold or down > threshold:
            crossings += 1
            up = down = 0.0
    return crossings


def one_run(job):
    """Run the loop for one (shots, seed); return its counts and its tracking z-scores."""
    shots, seed, batches = job
    truth = 300.0 + 10.0 * np.random.default_rng([20261220, seed]).random()
    zs, bayes, working = [], [], []
    state = {'hypothesis': False, 'scan_top': -math.inf, 'checks': 0}

    def on_batch(step):
        report = step.report
        under_test = not math.isnan(report.jump_log_bayes_factor)
        if under_test and not state['hypothesis']:
            bayes.append(report.jump_log_bayes_factor)
        elif under_test:
            bayes[-1] = max(bayes[-1], report.jump_log_bayes_factor)
        state['hypothesis'] = under_test and not report.widened
        if not math.isnan(report.scan_log_bayes_factor):
            state['scan_top'] = max(state['scan_top'], report.scan_log_bayes_factor)
        state['checks'] = step.controller.checks
        # The target's batches (the check blocks' short-tau Ramsey left out).
        if (step.previous_state == 'tracking' and step.controller.state == 'tracking'
                and step.program.protocol != 'ramsey'):
            zs.append(report.predictive_z)
            if len(working) < 1 or step.new_program is not None:
                working.append(step.program)
        return False

    run = simulate_loop(truth, seed=seed, shots=shots, lab_s=1e9, max_batches=batches,
                        on_batch=on_batch)
    p0 = 0.5 * (1.0 + float(response(working[-1], truth).z)) if working else 0.5
    return {'shots': shots, 'seed': seed, 'truth_k': truth, 'batches': run.batches,
            'widened': run.widened, 'relocalised': run.relocalised,
            'locked_at_s': run.locked_at_s, 'tracking_batches': len(zs), 'p0': p0,
            'suspicions': len(bayes), 'max_log_bayes': bayes,
            'scan_max_log_bayes': state['scan_top'], 'checks': state['checks'],
            'z': np.asarray(zs, dtype=float)}


def main():
    """Run the benchmark, print the tables and write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--batches', type=int, default=125_000, help='batches per run')
    parser.add_argument('--seeds', type=int, default=4, help='runs per shot count')
    parser.add_argument('--shots', type=int, nargs='+', default=[1000, 10_000])
    parser.add_argument('--jobs', type=int, default=2, help='processes')
    parser.add_argument('--lowered', type=float, nargs='+', default=[3.0, 4.0, 5.0, 6.0],
                        help='lowered CUSUM thresholds h checked against the derivation')
    args = parser.parse_args()
    _common.header('(o) false jump alarms at a constant temperature')
    jobs = [(shots, seed, args.batches) for shots in args.shots for seed in range(args.seeds)]
    with concurrent.futures.ProcessPoolExecutor(args.jobs) as pool:
        runs = list(pool.map(one_run, jobs))
    results = {'batches_per_run': args.batches, 'log_bayes_factor': DEFAULT_LOG_BAYES_FACTOR,
               'runs': [], 'per_shots': []}
    print(f'{"shots":>6} {"seed":>4} {"truth K":>8} {"batches":>8} {"widened":>7} '
          f'{"lost":>4} {"suspected":>9} {"max log B":>9}')
    for run in runs:
        top = max(run['max_log_bayes'], default=float('nan'))
        print(f'{run["shots"]:6d} {run["seed"]:4d} {run["truth_k"]:8.3f} {run["batches"]:8d} '
              f'{run["widened"]:7d} {run["relocalised"]:4d} {run["suspicions"]:9d} {top:9.2f}')
        results['runs'].append({key: value for key, value in run.items() if key != 'z'})
    for shots in args.shots:
        mine = [run for run in runs if run['shots'] == shots]
        z = np.concatenate([run['z'] for run in mine])
        p0 = float(np.mean([run['p0'] for run in mine]))
        batches = sum(run['batches'] for run in mine)
        skew = float(np.mean((z - z.mean()) ** 3) / z.std() ** 3)
        row = {'shots': shots, 'batches': batches, 'tracking_batches': int(z.size),
               'widened': sum(run['widened'] for run in mine),
               'relocalised': sum(run['relocalised'] for run in mine),
               'suspicions': sum(run['suspicions'] for run in mine),
               'z_mean': float(z.mean()), 'z_var': float(z.var()), 'z_skew': skew,
               'model_skew': None, 'p0': p0, 'trigger': [], 'bayes': []}
        print(f'\n{shots} shots: {batches} batches ({z.size} tracking), widened '
              f'{row["widened"]}, lost locks {row["relocalised"]}, suspected jumps '
              f'{row["suspicions"]}; z mean {z.mean():+.4f}, variance {z.var():.4f}, '
              f'skewness {skew:.3f}')
        print(f'  trigger (CUSUM k = {SLACK}) at lowered h: measured ARL against the derived')
        for h in list(args.lowered) + [THRESHOLD]:
            crossings = cusum_crossings(z, h)
            derived = derived_arl(shots, p0, h)
            measured = z.size / crossings if crossings else float('inf')
            row['trigger'].append({'h': h, 'crossings': crossings, 'measured_arl': measured,
                                   'derived_arl': derived})
            print(f'    h = {h:4.1f}: {crossings:7d} crossings, ARL {measured:10.1f} measured, '
                  f'{derived:10.1f} derived (ratio {measured / derived:.3f})')
        print("  Bayes factor: suspicions reaching log B >= b' per batch, against e^-b'")
        tops = [b for run in mine for b in run['max_log_bayes']]
        for b in LOWERED_BAYES:
            reached = sum(1 for top in tops if top >= b)
            row['bayes'].append({'b': b, 'reached': reached, 'per_batch': reached / batches,
                                 'bound': math.exp(-b)})
            print(f"    b' = {b:4.1f}: {reached:5d} ({reached / batches:.2e} per batch; bound "
                  f'{math.exp(-b):.2e})')
        row['checks'] = sum(run['checks'] for run in mine)
        row['scan_max_log_bayes'] = max(run['scan_max_log_bayes'] for run in mine)
        print(f"  scan: {row['checks']} check blocks (a scheduled hypothesis each), largest "
              f"log B {row['scan_max_log_bayes']:.2f} (widening at "
              f'{DEFAULT_LOG_BAYES_FACTOR:.2f})')
        results['per_shots'].append(row)
    print(f'\npath: {_common.write_json("bench_jump", results)}')


if __name__ == '__main__':
    main()
