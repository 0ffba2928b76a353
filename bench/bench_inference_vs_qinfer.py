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
(h) nv_core.inference.TemperatureFilter against QInfer's SMCUpdater, on the same batches.

Seeded batches from the core sampler (:class:`nv_core.simulation.SimulatedSensor`, constant
true temperature 305 K, 10^4 shots per batch) for two programs at t = T2* = 2 us: the
phase-optimised Ramsey (``control.optimize_ramsey(2e-6)``; the phase-0 ``ramsey(2e-6)`` sits
at an extremum of z(T) at 305 K, where the Fisher information vanishes) and the QSP d = 5
program ``lookup(5, 1.0)`` of the shipped angle table. Prior: uniform on [304.95, 305.05] K,
inside one monotonic branch of z(T) of both programs (their neighbouring extrema are at
304.94 / 305.06 K and 304.93 / 305.07 K), so the posterior is unimodal; ``--prior-k LOW
HIGH`` sets another (a wider one spans several periods of z(T): a multimodal posterior).

Both filters see the same batches of every run, each run from the prior:

* ours: ``TemperatureFilter(prior_low_k, prior_high_k)`` with its defaults, one ``update`` per
  batch;
* QInfer 1.0: ``bench/qinfer_smc.py`` in ``bench/.venv-qinfer`` (``bash
  bench/setup_qinfer_venv.sh``), run through ``subprocess``: ``SMCUpdater`` with its default
  Liu-West resampler, 2000 particles (``--particles``), a model with the same exact batch
  likelihood, z(T) given as a table (``response(program, T).z`` every 25 uK of the prior
  range, 4001 points for the default one; linear interpolation) so that it needs no part of
  nv_core.

Reported for both, per program: efficiency = MSE of the posterior mean x accumulated Fisher
information (``photons.fisher_photon_exact`` at the true T x total shots; 1.0 is the
Cramér-Rao bound; below 1 the uniform prior's information shows), its standard error over the
runs, bias in units of the Cramér-Rao sigma, the mean posterior variance against the
Cramér-Rao variance, the coverage of mean +- 1.96 posterior sigma, and the time per update
(``time.perf_counter`` around each update; median and mean over all updates, after a warm-up
run). Results go to ``bench/results/inference_vs_qinfer.json``.

    python bench/bench_inference_vs_qinfer.py [--runs 200 --batches 50 --shots 10000
        --particles 2000 --qinfer-only]
"""

import _common  # noqa: F401  (single-threaded BLAS, import path)

import argparse  # noqa: I100, I202
import json
import math
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
from nv_core import angle_table, control, photons, programs
from nv_core.parameters import DEFAULT_PARAMETERS
from nv_core.response import response
from nv_core.simulation import SimulatedSensor
from nv_core.simulation.trajectories import ConstantTrajectory

HERE = os.path.dirname(os.path.abspath(__file__))
#: The QInfer venv (``NV_QINFER_VENV`` selects another, as in setup_qinfer_venv.sh).
QINFER_VENV = os.environ.get('NV_QINFER_VENV', os.path.join(HERE, '.venv-qinfer'))
QINFER_PYTHON = os.path.join(QINFER_VENV, 'bin', 'python')
QINFER_SCRIPT = os.path.join(HERE, 'qinfer_smc.py')

TRUE_T_K = 305.0
PRIOR_K = (304.95, 305.05)
#: Spacing of the z(T) table given to QInfer [K] (4001 points on the default prior).
TABLE_STEP_K = 2.5e-5
RUNS = 200
BATCHES = 50
SHOTS = 10_000
PARTICLES = 2000
SEED = 8


def make_programs():
    """Return {name: (description, PulseProgram)} of the two programs compared."""
    opt = control.optimize_ramsey(2e-6, temperature_k=TRUE_T_K)
    phase = float(opt.phase_rad)
    entry = angle_table.load_default_angle_table().lookup(5, 1.0)
    return {'ramsey': (f'ramsey(2e-6, phase {phase:.4f} rad) (optimize_ramsey at 305 K)',
                       programs.ramsey(2e-6, phase)),
            'qsp5': (f'QSP d = 5, lookup(5, 1.0), tau {entry.tau_s:.3g} s', entry.program())}


def sample_runs(program, runs, batches, shots, seed):
    """Return runs x batches histograms (lists) of the core sampler at the true T."""
    sensor = SimulatedSensor(ConstantTrajectory(TRUE_T_K), np.random.default_rng(seed))
    sensor.arm(program)
    return [[sensor.run(shots).histogram.tolist() for _ in range(batches)]
            for _ in range(runs)]


def run_ours(program, runs, prior):
    """Run TemperatureFilter on every run; return (means, variances, coverage, times [s])."""
    from nv_core.inference import TemperatureFilter

    filt = TemperatureFilter(prior[0], prior[1])

    def one(batches, times):
        filt.reset()
        for hist in batches:
            t0 = time.perf_counter()
            filt.update(program, hist)
            times.append(time.perf_counter() - t0)
        return filt.summary()

    one(runs[0], [])                                    # warm-up, untimed
    means, variances, inside, times, own_eff, modes = [], [], [], [], [], []
    for batches in runs:
        s = one(batches, times)
        means.append(s.mean_k)
        variances.append(s.posterior_variance_k2)
        inside.append(s.credible_low_k <= TRUE_T_K <= s.credible_high_k)
        own_eff.append(s.efficiency)
        modes.append(s.modes)
    extra = {'credible_coverage': float(np.mean(inside)),
             'reported_efficiency_mean': float(np.mean(own_eff)),
             'modes_mean': float(np.mean(modes)), 'grid_points': 'default'}
    return np.array(means), np.array(variances), extra, np.array(times)


def run_qinfer(tables, runs_by_program, prior, particles, seed, python=QINFER_PYTHON):
    """Run bench/qinfer_smc.py in the QInfer venv; return its output dict."""
    if not os.path.exists(python):
        sys.exit(f'{python} is missing: run  bash bench/setup_qinfer_venv.sh')
    data = {'n0_photons': DEFAULT_PARAMETERS.n0_photons,
            'n1_photons': DEFAULT_PARAMETERS.n1_photons,
            'prior_low_k': prior[0], 'prior_high_k': prior[1],
            'programs': tables,
            'runs': [{'program': name, 'histograms': batches}
                     for name, runs in runs_by_program.items() for batches in runs]}
    with tempfile.TemporaryDirectory() as tmp:
        inp = os.path.join(tmp, 'input.json')
        out = os.path.join(tmp, 'output.json')
        with open(inp, 'w', encoding='utf-8') as fh:
            json.dump(data, fh)
        subprocess.run([python, QINFER_SCRIPT, inp, '--particles', str(particles),
                        '--seed', str(seed), '--output', out], check=True)
        with open(out, encoding='utf-8') as fh:
            return json.load(fh)


def metrics(means, variances, fisher_k2):
    """Efficiency (MSE x F) with its standard error, bias, variances and coverage."""
    err = np.asarray(means) - TRUE_T_K
    var = np.asarray(variances)
    sq = err ** 2
    crb = 1.0 / fisher_k2
    return {'runs': int(err.size), 'efficiency': float(np.mean(sq) * fisher_k2),
            'efficiency_stderr': float(np.std(sq, ddof=1) / math.sqrt(sq.size) * fisher_k2),
            'rmse_k': float(math.sqrt(np.mean(sq))), 'cramer_rao_sigma_k': math.sqrt(crb),
            'bias_k': float(np.mean(err)), 'bias_over_cr_sigma': float(np.mean(err))
            / math.sqrt(crb), 'mean_posterior_variance_k2': float(np.mean(var)),
            'posterior_variance_over_crb': float(np.mean(var) / crb),
            'coverage_1p96_sigma': float(np.mean(np.abs(err) <= 1.96 * np.sqrt(var))),
            'means_k': [float(m) for m in means]}


def main(argv=None):
    """Run the comparison, print it and write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--runs', type=int, default=RUNS)
    parser.add_argument('--batches', type=int, default=BATCHES)
    parser.add_argument('--shots', type=int, default=SHOTS)
    parser.add_argument('--particles', type=int, default=PARTICLES)
    parser.add_argument('--seed', type=int, default=SEED)
    parser.add_argument('--prior-k', type=float, nargs=2, default=PRIOR_K,
                        metavar=('LOW', 'HIGH'), help='uniform prior range [K]')
    parser.add_argument('--qinfer-only', action='store_true',
                        help='skip TemperatureFilter (e.g. before nv_core.inference exists)')
    parser.add_argument('--name', default='inference_vs_qinfer', help='results file name')
    args = parser.parse_args(argv)
    prior = tuple(args.prior_k)

    _common.header(f'(h) TemperatureFilter vs QInfer SMCUpdater: {args.runs} runs x '
                   f'{args.batches} batches x {args.shots} shots, true T {TRUE_T_K} K, prior '
                   f'{prior} K, {args.particles} particles')
    progs = make_programs()
    points = int(round((prior[1] - prior[0]) / TABLE_STEP_K)) + 1
    grid = np.linspace(prior[0], prior[1], points)
    tables, runs_by_program, fisher = {}, {}, {}
    for i, (name, (_, program)) in enumerate(progs.items()):
        tables[name] = {'temperatures_k': grid.tolist(),
                        'z': np.asarray(response(program, grid).z, dtype=float).tolist()}
        r0 = response(program, TRUE_T_K)
        per_shot = float(photons.fisher_photon_exact(r0.z, r0.dz_dt_per_k))
        fisher[name] = {'per_shot_k2': per_shot,
                        'accumulated_k2': per_shot * args.batches * args.shots}
        runs_by_program[name] = sample_runs(program, args.runs, args.batches, args.shots,
                                            args.seed + 1000 * i)

    results = {'true_temperature_k': TRUE_T_K, 'prior_k': list(prior),
               'runs': args.runs, 'batches': args.batches, 'shots_per_batch': args.shots,
               'z_table_points': points, 'seed': args.seed,
               'efficiency': 'MSE of the posterior mean x accumulated Fisher information '
                             '(fisher_photon_exact at the true T x total shots)',
               'programs': {}}
    qi = run_qinfer(tables, runs_by_program, prior, args.particles, args.seed)
    results['qinfer'] = {k: qi[k] for k in ('qinfer', 'numpy', 'scipy', 'python', 'particles',
                                            'resampler', 'resample_thresh')}
    have_ours = not args.qinfer_only
    if have_ours:
        try:
            import nv_core.inference  # noqa: F401
        except ImportError as exc:
            print(f'nv_core.inference not importable ({exc}): QInfer side only')
            have_ours = False
    for name, (desc, program) in progs.items():
        f_acc = fisher[name]['accumulated_k2']
        q_runs = [r for r in qi['runs'] if r['program'] == name]
        entry = {'program': desc, 'content_hash': program.content_hash(), **fisher[name]}
        q = metrics([r['mean_k'] for r in q_runs], [r['variance_k2'] for r in q_runs], f_acc)
        q.update(update_s_median=qi['by_program'][name]['update_s_median'],
                 update_s_mean=qi['by_program'][name]['update_s_mean'],
                 resample_count_mean=float(np.mean([r['resample_count'] for r in q_runs])))
        entry['qinfer'] = q
        print(f'\n{name}: {desc}; F {fisher[name]["per_shot_k2"]:.4g} /K^2/shot, '
              f'accumulated {f_acc:.4g} /K^2 (CR sigma {q["cramer_rao_sigma_k"] * 1e3:.3f} mK)')
        rows = [('QInfer SMC', q)]
        if have_ours:
            means, variances, extra, times = run_ours(program, runs_by_program[name],
                                                      prior)
            o = metrics(means, variances, f_acc)
            o.update(extra, update_s_median=float(np.median(times)),
                     update_s_mean=float(np.mean(times)))
            entry['ours'] = o
            entry['qinfer_over_ours_update_median'] = q['update_s_median'] / o['update_s_median']
            entry['qinfer_over_ours_update_mean'] = q['update_s_mean'] / o['update_s_mean']
            diff = np.array(q['means_k']) - np.array(o['means_k'])
            entry['mean_difference_rms_over_cr_sigma'] = float(
                math.sqrt(np.mean(diff ** 2)) / o['cramer_rao_sigma_k'])
            rows.insert(0, ('TemperatureFilter', o))
        for label, m in rows:
            print(f'  {label:18s} efficiency {m["efficiency"]:.3f} +- '
                  f'{m["efficiency_stderr"]:.3f}, bias {m["bias_over_cr_sigma"]:+.3f} sigma, '
                  f'post. var / CRB {m["posterior_variance_over_crb"]:.3f}, coverage '
                  f'{m["coverage_1p96_sigma"]:.3f}; update median '
                  f'{m["update_s_median"] * 1e6:.1f} us, mean {m["update_s_mean"] * 1e6:.1f} us')
        if have_ours:
            print(f'  QInfer / ours, time per update: median '
                  f'{entry["qinfer_over_ours_update_median"]:.1f}x, mean '
                  f'{entry["qinfer_over_ours_update_mean"]:.1f}x; rms difference of the '
                  f'means {entry["mean_difference_rms_over_cr_sigma"]:.3f} CR sigma')
        results['programs'][name] = entry
    results['ours_measured'] = have_ours
    _common.write_json(args.name, results)


if __name__ == '__main__':
    main()
