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
(i) One posterior update of the temperature filter, d = 10, default grid: cached and uncached.

:class:`nv_core.inference.TemperatureFilter` with its defaults (1024 grid points) and a prior
inside the working window of the shipped d = 10 program (angle table ``lookup(10, 3.0)``),
batches of 10^4 shots drawn by the backend's sampler at 305 K, after 20 batches (so that the
grid has followed the posterior). *Cached*: the same program every batch (its likelihood
table on the grid is reused: one matrix-vector product, the predictive check, the grid check).
*Uncached*: a new program every batch (its content hash differs by the shots), so every update
also propagates z(T) on the whole grid. Baseline, same data and statistic (a warm-up run, then
the median of 5 runs): the grid update a user would write with the suite's readout model, a
fixed uniform grid of 1024 points with z(T) precomputed once,
``log_p += photons.log_likelihood(h, z_grid)`` and the normalisation; it has neither the
predictive check nor a grid that follows the posterior. Results go to
``bench/results/bench_inference.json``.
"""

import _common  # noqa: F401  (single-threaded BLAS, import path)

import numpy as np  # noqa: I100, I202
from nv_core import angle_table
from nv_core.inference import TemperatureFilter
from nv_core.photons import log_likelihood
from nv_core.response import response
from nv_core.simulation import make_trajectory, SimulatedSensor

SHOTS = 10_000
UPDATES = 2000
PRIOR = (304.95, 305.05)


def batches(program, count, seed=3):
    """Return ``count`` histograms of ``program`` at 305 K from the backend's sampler."""
    sensor = SimulatedSensor(make_trajectory('constant', temperature_k=305.0),
                             np.random.default_rng(seed))
    sensor.arm(program)
    return [sensor.run().histogram for _ in range(count)]


def main(updates=UPDATES):
    """Run the benchmark, print the ratios and write the JSON."""
    _common.header('(i) posterior update, d = 10, 1024-point grid, 1e4 shots per batch')
    program = angle_table.load_default_angle_table().lookup(10, 3.0).program().replace(
        shots=SHOTS)
    data = batches(program, updates + 20)
    filt = TemperatureFilter(*PRIOR)
    for h in data[:20]:
        filt.update(program, h)
    stream = iter(data[20:] * 40)
    t_cached = _common.median_time(lambda: filt.update(program, next(stream)),
                                   number=updates // 4)
    assert filt.update(program, next(stream)).cache_hit
    t_summary = _common.median_time(lambda: filt._summarise(), number=200)
    variants = [program.replace(shots=SHOTS + k) for k in range(1, 400)]
    fresh = iter(variants * 40)
    t_uncached = _common.median_time(lambda: filt.update(next(fresh), next(stream)),
                                     number=50)
    summary = filt.summary()
    grid = np.linspace(*PRIOR, 1024)
    z_grid = response(program, grid).z
    log_p = np.zeros(grid.size)

    def baseline(h):
        nonlocal log_p
        log_p = log_p + log_likelihood(h, z_grid)
        log_p -= log_p.max()
    t_base = _common.median_time(lambda: baseline(next(stream)), number=updates // 4)
    results = {'program': 'lookup(10, 3.0)', 'shots_per_batch': SHOTS,
               'grid_points': filt.grid_points, 'prior_k': PRIOR,
               'cached_update_s': t_cached, 'uncached_update_s': t_uncached,
               'summary_s': t_summary, 'baseline_update_s': t_base,
               'posterior_std_k': summary.std_k, 'efficiency': summary.efficiency}
    print(f'cached update   : {t_cached * 1e6:8.1f} us ({1 / t_cached:7.0f} updates/s)')
    print(f'uncached update : {t_uncached * 1e6:8.1f} us (a new program: z(T) on the grid)')
    print(f'summary         : {t_summary * 1e6:8.1f} us (mean, sd, interval, modes, Fisher; '
          'one program)')
    print(f'baseline        : {t_base * 1e6:8.1f} us (fixed grid, photons.log_likelihood)')
    print(f'ratio baseline / cached: {t_base / t_cached:.2f}x')
    _common.write_json('bench_inference', results)
    return results


if __name__ == '__main__':
    main()
