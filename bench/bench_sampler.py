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
(f) Batches per second of the core sampler, d = 10, a new true temperature every batch.

:class:`nv_core.simulation.SimulatedSensor` runs the shipped d = 10 program (angle table
``lookup(10, 3.0)``) on a random-walk trajectory (D = 0.01 K^2/s, so the temperature, and with
it the cached decoherence rates, changes every batch), 10^4 shots per batch: per batch one z
from the engine and one exact histogram (:func:`nv_core.photons.sample_histogram`, cost
independent of the shots). Baseline, same trajectory and engine, same statistic (a warm-up
run, then the median of 5 runs): the per-shot sampler a user would write with numpy -- N spin
projections ``rng.random(N) < p0``, a Poisson count per shot with the bright or dark mean,
``np.bincount``. Also: the core sampler at 10^2 ... 10^8 shots per batch (the naive one up to
10^6). Results go to ``bench/results/bench_sampler.json``.
"""

import _common  # noqa: F401  (single-threaded BLAS, import path)

import numpy as np  # noqa: I100, I202
from nv_core import angle_table
from nv_core.simulation import RandomWalkTrajectory, SimulatedSensor

SHOTS = 10_000
BATCHES = 2000
DIFFUSION_K2_PER_S = 0.01


def make_core(program, seed=1):
    """Return a function that runs one batch of the core sampler."""
    rng = np.random.default_rng(seed)
    sensor = SimulatedSensor(RandomWalkTrajectory(305.0, DIFFUSION_K2_PER_S, rng), rng)
    sensor.arm(program)
    return sensor, sensor.run


def make_naive(program, seed=2):
    """Return a function that runs one batch of the naive per-shot sampler."""
    rng = np.random.default_rng(seed)
    sensor, _ = make_core(program, seed)
    traj = RandomWalkTrajectory(305.0, DIFFUSION_K2_PER_S, rng)
    t_cyc = program.cycle_time_s
    n0, n1 = sensor.true_params.n0_photons, sensor.true_params.n1_photons
    clock = [0.0]

    def batch(shots=SHOTS):
        start = clock[0]
        clock[0] = start + shots * t_cyc
        z = sensor.true_z(traj.temperature_k(0.5 * (start + clock[0])))
        bright = rng.random(shots) < 0.5 * (1.0 + z)
        counts = rng.poisson(np.where(bright, n0, n1))
        return np.bincount(counts)
    return batch


def main(batches=BATCHES):
    """Run the benchmark, print the ratios and write the JSON."""
    _common.header('(f) core sampler: batches/s, d = 10, new T every batch, 1e4 shots')
    program = angle_table.load_default_angle_table().lookup(10, 3.0).program()
    sensor, core = make_core(program)
    naive = make_naive(program)
    t_core = _common.median_time(lambda: core(SHOTS), number=batches)
    t_naive = _common.median_time(lambda: naive(SHOTS), number=max(batches // 10, 20))
    # Where the time of a core batch goes: one z, one histogram.
    temps = 305.0 + 0.01 * np.arange(batches)
    it = iter(np.tile(temps, 20))
    t_z = _common.median_time(lambda: sensor.true_z(float(next(it))), number=batches)
    results = {'program': 'lookup(10, 3.0)', 'shots_per_batch': SHOTS,
               'diffusion_k2_per_s': DIFFUSION_K2_PER_S,
               'core_batch_s': t_core, 'core_batches_per_s': 1.0 / t_core,
               'naive_batch_s': t_naive, 'naive_batches_per_s': 1.0 / t_naive,
               'ratio': t_naive / t_core, 'z_only_s': t_z, 'by_shots': []}
    print(f'core sampler : {t_core * 1e6:8.1f} us/batch = {1 / t_core:9.0f} batches/s '
          f'(z alone {t_z * 1e6:.1f} us)')
    print(f'naive numpy  : {t_naive * 1e6:8.1f} us/batch = {1 / t_naive:9.0f} batches/s')
    print(f'ratio        : {t_naive / t_core:.1f}x')
    for shots in (100, 10_000, 1_000_000, 100_000_000):
        tc = _common.median_time(lambda: core(shots), number=200)
        tn = (_common.median_time(lambda: naive(shots), number=max(2, 200 * 100 // shots))
              if shots <= 1_000_000 else None)
        results['by_shots'].append({'shots': shots, 'core_batch_s': tc, 'naive_batch_s': tn})
        naive_text = f'{tn * 1e6:10.1f} us ({tn / tc:8.1f}x)' if tn else '        --'
        print(f'  {shots:>11d} shots: core {tc * 1e6:7.1f} us, naive {naive_text}')
    _common.write_json('bench_sampler', results)
    return results


if __name__ == '__main__':
    main()
