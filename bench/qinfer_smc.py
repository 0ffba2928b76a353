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
QInfer 1.0's ``SMCUpdater`` on batch histograms, z(T) given as a table (runs in its own venv).

Runs inside ``bench/.venv-qinfer`` (``bash bench/setup_qinfer_venv.sh``) and imports only
numpy, scipy and qinfer: no part of nv_core. ``bench/bench_inference_vs_qinfer.py`` writes the
input and runs this script through ``subprocess``::

    bench/.venv-qinfer/bin/python bench/qinfer_smc.py INPUT.json [--particles 2000]
        [--seed 1] [--output OUT.json]

Input (JSON): ``n0_photons``, ``n1_photons`` (mean counts of the bright and the dark state),
``prior_low_k``, ``prior_high_k`` (uniform prior), ``programs``: ``{name: {"temperatures_k":
[...], "z": [...]}}`` (z(T) on a grid, linearly interpolated) and ``runs``: a list of
``{"program": name, "histograms": [[n_0, n_1, ...], ...]}`` (one histogram per batch).

The model (:class:`BatchHistogramModel`, a ``qinfer.Model``): one experiment is one whole
batch, its outcome the batch's count histogram. A histogram is not a small finite outcome, so
the outcome is an integer label, the index of the histogram in the model's list of observed
histograms (:meth:`BatchHistogramModel.observe`); the experiment parameters name the program
(index into the tables) and the shots. The likelihood is the exact one of the readout model::

    log L(T) = sum_k n_k log P(k | z(T)),  P(k | z) = p0 Pois(k; n0) + (1 - p0) Pois(k; n1),
    p0 = (1 + z) / 2,

returned as L / max over the particles (a factor common to all particles: the posterior is
unchanged, and exp(log L) of 10^4 shots would underflow). The updater is QInfer's
``SMCUpdater`` with its defaults (``LiuWestResampler(a=0.98)``, resampling when
n_ess < 0.5 n_particles), prior ``UniformDistribution``. QInfer draws from numpy's global RNG:
``--seed`` seeds it.

Output (JSON): per run the posterior mean and variance after all batches, the number of
resamplings and the median time per update; over all runs the median and mean time per
update (``observe`` + ``SMCUpdater.update``, ``time.perf_counter``), after a warm-up: the
first run is run once untimed before all runs.
"""

import argparse
import json
import platform
import sys
import time
import warnings

import numpy as np
from scipy.special import gammaln

with warnings.catch_warnings():
    # QInfer 1.0 warns at import that matplotlib and ipyparallel are missing.
    warnings.simplefilter('ignore')
    import qinfer
    from qinfer.domains import IntegerDomain


def poisson_pmf(k, mean):
    """Return Pois(k; mean) for integer counts ``k`` (an array) and a mean > 0."""
    k = np.asarray(k, dtype=float)
    return np.exp(k * np.log(mean) - mean - gammaln(k + 1.0))


class BatchHistogramModel(qinfer.Model):
    """
    One parameter, the temperature T [K]; one experiment = one batch's count histogram.

    ``tables`` is a list of (temperatures_k, z) pairs, one per program (expparams field
    ``program``); z(T) is their linear interpolation. Outcomes are indices into
    :attr:`histograms` (see :meth:`observe`).
    """

    def __init__(self, tables, n0_photons, n1_photons, low_k, high_k):
        super().__init__()
        self._tables = [(np.asarray(t, dtype=float), np.asarray(z, dtype=float))
                        for t, z in tables]
        self._n0 = float(n0_photons)
        self._n1 = float(n1_photons)
        self._low = float(low_k)
        self._high = float(high_k)
        #: Observed histograms, each as (counts k with n_k > 0, n_k, (a_k + b_k)/2, (a_k - b_k)/2)
        #: with a_k = Pois(k; n0), b_k = Pois(k; n1).
        self.histograms = []

    # ------------------------------------------------------------------ the data
    def observe(self, histogram):
        """Register an observed histogram [n_0, n_1, ...]; return its outcome label."""
        n = np.asarray(histogram, dtype=float)
        k = np.nonzero(n)[0]
        a = poisson_pmf(k, self._n0)
        b = poisson_pmf(k, self._n1)
        self.histograms.append((k, n[k], 0.5 * (a + b), 0.5 * (a - b)))
        return len(self.histograms) - 1

    def clear_data(self):
        """Forget the observed histograms (between independent runs)."""
        self.histograms = []

    def interpolate_z(self, temperature_k, program):
        """Return the z of table ``program`` at ``temperature_k``, linearly interpolated."""
        temps, zs = self._tables[int(program)]
        return np.interp(temperature_k, temps, zs)

    def log_likelihood(self, outcome, temperature_k, program):
        """Return log L(T) = sum_k n_k log P(k | z(T)) of observed histogram ``outcome``."""
        _, n, mean_ab, half_diff = self.histograms[int(outcome)]
        z = self.interpolate_z(temperature_k, program)
        prob = mean_ab[None, :] + z[:, None] * half_diff[None, :]   # p0 a + (1 - p0) b
        return np.log(prob) @ n

    # ------------------------------------------------------------- qinfer.Model
    @property
    def n_modelparams(self):
        """One model parameter: T [K]."""
        return 1

    @property
    def modelparam_names(self):
        """Name of the model parameter (for QInfer's displays)."""
        return ['T']

    @property
    def expparams_dtype(self):
        """Return the fields of an experiment: program (index of its z table), shots."""
        return [('program', 'i8'), ('shots', 'i8')]

    @property
    def is_n_outcomes_constant(self):
        """Return True: the outcomes (histograms) do not depend on the experiment."""
        return True

    def n_outcomes(self, expparams):
        """Histograms are intractably many: the number of outcomes QInfer would sample."""
        return 100

    def domain(self, expparams):
        """Outcome labels: non-negative integers (indices of observed histograms)."""
        n = 1 if expparams is None else max(np.size(expparams), 1)
        return [IntegerDomain(min=0, max=np.iinfo(np.int64).max)] * n

    def are_models_valid(self, modelparams):
        """Particles inside the prior range (the z table covers it)."""
        temp = modelparams[:, 0]
        return (temp >= self._low) & (temp <= self._high)

    def likelihood(self, outcomes, modelparams, expparams):
        """Return L[i, j, k] = Pr(histogram i | T_j; experiment k) / max_j (see the module)."""
        super().likelihood(outcomes, modelparams, expparams)
        outcomes = np.atleast_1d(outcomes)
        expparams = np.atleast_1d(expparams)
        temp = modelparams[:, 0]
        out = np.empty((outcomes.size, temp.size, expparams.size))
        for j, exp in enumerate(expparams):
            for i, outcome in enumerate(outcomes):
                log_l = self.log_likelihood(outcome, temp, exp['program'])
                out[i, :, j] = np.exp(log_l - np.max(log_l))
        return out

    def simulate_experiment(self, modelparams, expparams, repeat=1):
        """Sample batch histograms (registered with :meth:`observe`); return their labels."""
        super().simulate_experiment(modelparams, expparams, repeat)
        expparams = np.atleast_1d(expparams)
        temp = modelparams[:, 0]
        labels = np.empty((repeat, temp.size, expparams.size), dtype=np.int64)
        for k, exp in enumerate(expparams):
            p0 = 0.5 * (1.0 + self.interpolate_z(temp, exp['program']))
            for r in range(repeat):
                for j in range(temp.size):
                    bright = np.random.binomial(int(exp['shots']), p0[j])
                    counts = np.concatenate([
                        np.random.poisson(self._n0, bright),
                        np.random.poisson(self._n1, int(exp['shots']) - bright)])
                    labels[r, j, k] = self.observe(np.bincount(counts))
        return labels[0, 0, 0] if labels.size == 1 else labels


# --------------------------------------------------------------------------- the runs
def run_one(model, program, histograms, particles, prior):
    """Filter one run from the prior; return (mean, variance, resamplings, update times)."""
    model.clear_data()
    updater = qinfer.SMCUpdater(model, particles, prior)
    times = []
    for hist in histograms:
        exp = np.array([(program, int(np.sum(hist)))], dtype=model.expparams_dtype)
        t0 = time.perf_counter()
        label = model.observe(hist)
        updater.update(label, exp)
        times.append(time.perf_counter() - t0)
    mean = float(updater.est_mean()[0])
    var = float(updater.est_covariance_mtx()[0, 0])
    return mean, var, int(updater.resample_count), times


def run(data, particles, seed):
    """Run every run of the input ``data``; return the output dict."""
    names = list(data['programs'])
    tables = [(data['programs'][n]['temperatures_k'], data['programs'][n]['z']) for n in names]
    low, high = float(data['prior_low_k']), float(data['prior_high_k'])
    model = BatchHistogramModel(tables, data['n0_photons'], data['n1_photons'], low, high)
    prior = qinfer.UniformDistribution([low, high])
    np.random.seed(seed)
    runs = data['runs']
    if runs:    # warm-up: the first run once, untimed
        run_one(model, names.index(runs[0]['program']), runs[0]['histograms'], particles,
                prior)
    out_runs = []
    by_program = {}
    for r in runs:
        mean, var, resamples, times = run_one(model, names.index(r['program']),
                                              r['histograms'], particles, prior)
        by_program.setdefault(r['program'], []).extend(times)
        out_runs.append({'program': r['program'], 'mean_k': mean, 'variance_k2': var,
                         'resample_count': resamples, 'batches': len(times),
                         'update_s_median': float(np.median(times))})
    all_times = [t for ts in by_program.values() for t in ts]
    stats = {name: {'update_s_median': float(np.median(ts)), 'update_s_mean': float(np.mean(ts)),
                    'updates': len(ts)} for name, ts in by_program.items()}
    return {'qinfer': qinfer.__version__, 'numpy': np.__version__,
            'scipy': __import__('scipy').__version__, 'python': platform.python_version(),
            'particles': int(particles), 'seed': int(seed),
            'resampler': 'LiuWestResampler(a=0.98) (SMCUpdater default)',
            'resample_thresh': 0.5, 'prior': [low, high],
            'update_s_median': float(np.median(all_times)) if all_times else None,
            'update_s_mean': float(np.mean(all_times)) if all_times else None,
            'by_program': stats, 'runs': out_runs}


def main(argv=None):
    """Parse the arguments, run, write the JSON (stdout by default)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('input', help='input JSON (see the module doc)')
    parser.add_argument('--particles', type=int, default=2000, help='SMC particles')
    parser.add_argument('--seed', type=int, default=1, help="seed of numpy's global RNG")
    parser.add_argument('--output', help='output JSON path (default: stdout)')
    args = parser.parse_args(argv)
    with open(args.input, encoding='utf-8') as fh:
        data = json.load(fh)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', DeprecationWarning)
        result = run(data, args.particles, args.seed)
    if args.output:
        with open(args.output, 'w', encoding='utf-8') as fh:
            json.dump(result, fh, indent=1)
    else:
        json.dump(result, sys.stdout, indent=1)
        sys.stdout.write('\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
