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
The Bayesian temperature filter, checked against statistics, a brute-force posterior and itself.

Data come from the backend's sampler (:class:`nv_core.simulation.SimulatedSensor`) with seeded
generators. The programs: the phase-optimised Ramsey program at tau = 1 us and the shipped QSP
d = 5 program, each with a prior inside the window around 305 K where its z(T) is monotonic
(the response is periodic in T: outside such a window the data cannot tell aliases apart, and
the posterior is multimodal, which is tested separately).
"""

import json
import math
import subprocess
import sys

import numpy as np
from nv_core.analysis import optimize_readout_phase
from nv_core.angle_table import load_default_angle_table
from nv_core.errors import FieldError, HistogramError, OptionError, ProgramError
from nv_core.inference import recommended_drift_k2_per_s, TemperatureFilter
from nv_core.inference.cli import OUTPUT_KEYS
import nv_core.inference.filter as filter_module
from nv_core.information import figures_of_merit
from nv_core.photons import log_likelihood
from nv_core.programs import ramsey
from nv_core.response import response
from nv_core.simulation import make_trajectory, SimulatedSensor
import pytest

TRUE_K = 305.0


def ramsey_program(shots):
    return optimize_readout_phase(ramsey(1e-6)).program.replace(shots=shots)


def qsp_program(shots):
    return load_default_angle_table().lookup(5).program().replace(shots=shots)


#: Program, prior (inside the monotonic window of z(T) around 305 K).
CASES = {
    'ramsey': (ramsey_program, (304.886, 305.111)),
    'qsp-d5': (qsp_program, (304.948, 305.137)),
}


def sensor(program, seed, trajectory=None):
    s = SimulatedSensor(trajectory or make_trajectory('constant', temperature_k=TRUE_K),
                        np.random.default_rng(seed))
    s.arm(program)
    return s


def fisher_per_shot(program, temperature_k=TRUE_K):
    return float(figures_of_merit(program, temperature_k).fisher_photon_exact)


def brute_force(program, histograms, prior, points=400_001):
    # The exact posterior of the summed histogram on a fine uniform grid.
    total = np.zeros(max(len(h) for h in histograms), dtype=np.int64)
    for h in histograms:
        total[:len(h)] += h
    x = np.linspace(prior[0], prior[1], points)
    log_p = log_likelihood(total, np.clip(response(program, x).z, -1.0, 1.0))
    p = np.exp(log_p - log_p.max())
    p /= p.sum()
    mean = float(np.dot(p, x))
    cdf = np.cumsum(p)
    return {'mean': mean, 'std': math.sqrt(float(np.dot(p, (x - mean) ** 2))),
            'low': float(np.interp(0.025, cdf, x)), 'high': float(np.interp(0.975, cdf, x)),
            'outer_low': float(np.interp(0.0005, cdf, x)),
            'outer_high': float(np.interp(0.9995, cdf, x))}


def validation_runs(program, prior, runs, batches, seed, **options):
    errors, stds, covered = [], [], 0
    for run in range(runs):
        s = sensor(program, [seed, run])
        filt = TemperatureFilter(*prior, **options)
        for _ in range(batches):
            filt.update(program, s.run().histogram)
        summary = filt.summary()
        errors.append(summary.mean_k - TRUE_K)
        stds.append(summary.std_k)
        covered += summary.credible_low_k <= TRUE_K <= summary.credible_high_k
    errors = np.array(errors)
    info = fisher_per_shot(program) * program.shots * batches
    return {'efficiency': float(np.mean(errors ** 2) * info), 'coverage': covered / runs,
            'bias_sd': float(np.mean(errors) / np.mean(stds))}


# ----------------------------------------------------------------------- statistics
@pytest.mark.parametrize('case', list(CASES))
def test_efficiency_coverage_and_bias_over_2000_runs(case):
    # 2000 runs of 8e5 shots (sigma ~ 3-4 mK): MSE x accumulated Fisher information has a
    # sampling error of ~0.03; the 95 % intervals' coverage one of 0.005.
    make, prior = CASES[case]
    stats = validation_runs(make(80_000), prior, runs=2000, batches=10, seed=11)
    assert 0.9 <= stats['efficiency'] <= 1.15, stats
    assert 0.93 <= stats['coverage'] <= 0.97, stats
    assert abs(stats['bias_sd']) < 0.1, stats


def test_a_wrong_sensor_model_fails_the_validation():
    # The same check with the filter's bright-state photon mean 3 % off (0.031 for 0.03): it
    # reads z ~0.09 low, ~7 mK (2 sigma) off, so coverage and efficiency leave their bands.
    make, prior = CASES['qsp-d5']
    params = filter_module.DEFAULT_PARAMETERS.replace(n0_photons=0.031)
    stats = validation_runs(make(80_000), prior, runs=200, batches=10, seed=12, params=params)
    assert stats['coverage'] < 0.8 and stats['efficiency'] > 2.0, stats


# ----------------------------------------------------------------- exact posterior
@pytest.mark.parametrize('case', list(CASES))
def test_the_adaptive_grid_reproduces_the_brute_force_posterior(case):
    make, prior = CASES[case]
    program = make(20_000)
    s = sensor(program, 5)
    histograms = [s.run().histogram for _ in range(100)]
    filt = TemperatureFilter(*prior)
    reports = [filt.update(program, h) for h in histograms]
    assert any(r.regridded for r in reports)           # the grid followed the posterior
    got, ref = filt.summary(), brute_force(program, histograms, prior)
    tol = 2e-3 * ref['std']
    assert abs(got.mean_k - ref['mean']) < tol
    assert abs(got.std_k - ref['std']) < tol
    assert abs(got.credible_low_k - ref['low']) < tol
    assert abs(got.credible_high_k - ref['high']) < tol
    assert got.modes == 1 and got.main_mode_probability > 0.999999
    assert got.shots_used == 100 * 20_000 and got.batches_used == 100
    assert math.isclose(got.lab_time_used_s, 100 * 20_000 * program.cycle_time_s,
                        rel_tol=1e-12)


def test_one_huge_batch_is_resolved_on_a_refined_grid():
    # 1e8 shots in one batch (sigma ~ 0.3 mK, ~1/700 of the prior grid's span per point):
    # the filter refines the grid and evaluates the batch again on it.
    program = qsp_program(100_000)
    s = sensor(program, 21)
    histograms = [s.run().histogram for _ in range(1000)]
    total = np.zeros(max(len(h) for h in histograms), dtype=np.int64)
    for h in histograms:
        total[:len(h)] += h
    prior = CASES['qsp-d5'][1]
    one = TemperatureFilter(*prior)
    report = one.update(program, total)
    assert report.regridded
    ref = brute_force(program, [total], prior, points=2_000_001)
    got = one.summary()
    assert got.std_k < 5e-4
    assert abs(got.mean_k - ref['mean']) < 2e-3 * ref['std']
    assert abs(got.std_k - ref['std']) < 2e-3 * ref['std']


def test_the_outer_interval_holds_all_but_a_thousandth_of_a_skewed_posterior():
    # Far from T_c (296 K: kappa small, the window lopsided) a short Ramsey leaves a skewed
    # posterior cut by the prior's edge: its 99.9 % interval is the exact quantiles, not a
    # Gaussian widening of the 95 % one (which would reach below the prior here).
    temp = 296.0
    program = optimize_readout_phase(ramsey(4e-7, operating_temperature_k=temp)).program
    program = program.replace(shots=2000)
    s = sensor(program, 21, make_trajectory('constant', temperature_k=temp))
    histograms = [s.run().histogram for _ in range(10)]
    filt = TemperatureFilter(295.0, 315.0)
    for h in histograms:
        filt.update(program, h)
    got, ref = filt.summary(), brute_force(program, histograms, (295.0, 315.0), 400_001)
    assert got.outer_low_k < got.credible_low_k < got.credible_high_k < got.outer_high_k
    for name in ('outer_low', 'outer_high'):
        assert abs(getattr(got, name + '_k') - ref[name]) < 2e-3 * ref['std'], name
    centre = 0.5 * (got.credible_low_k + got.credible_high_k)
    widened = 1.68 * 0.5 * (got.credible_high_k - got.credible_low_k)
    assert centre - widened < 295.0 < got.outer_low_k      # the Gaussian reach is wrong
    x, masses = filt.masses()
    assert float(masses[x < got.outer_low_k].sum()) < 1e-3


def test_a_wide_prior_gives_a_multimodal_posterior_reported_in_full():
    # Over [304, 306] K the Ramsey response repeats: the aliases stay, the summary says so,
    # and mean / std are those of the whole posterior.
    program = ramsey_program(20_000)
    s = sensor(program, 8)
    histograms = [s.run().histogram for _ in range(20)]
    filt = TemperatureFilter(304.0, 306.0)
    for h in histograms:
        filt.update(program, h)
    got, ref = filt.summary(), brute_force(program, histograms, (304.0, 306.0), 2_000_001)
    assert got.modes >= 3
    assert got.main_mode_probability < 0.9
    assert abs(got.mean_k - ref['mean']) < 1e-3 * ref['std']
    assert abs(got.std_k - ref['std']) < 1e-3 * ref['std']
    assert got.std_k > 0.1                     # the aliases, not one mode's width
    x, masses = filt.masses()
    assert math.isclose(float(masses.sum()), 1.0, rel_tol=1e-12)


def test_many_narrow_modes_are_resolved_at_one_propagation_per_grid(monkeypatch):
    # ~20 aliases over [304, 306] K narrowing in one grid segment: the grid grows to resolve
    # them (once this ran the refinement's 20 iterations, a propagation each, every batch).
    program = optimize_readout_phase(ramsey(2e-6)).program.replace(shots=10_000)
    s = sensor(program, 1)
    histograms = [s.run().histogram for _ in range(50)]
    filt = TemperatureFilter(304.0, 306.0)
    calls = []
    real = filter_module.response
    monkeypatch.setattr(filter_module, 'response',
                        lambda *a, **k: calls.append(np.size(a[1])) or real(*a, **k))
    per_update = []
    for h in histograms:
        before = len([c for c in calls if c > 1])
        filt.update(program, h)
        per_update.append(len([c for c in calls if c > 1]) - before)
    assert max(per_update) <= 3 and sum(per_update) <= 8, per_update
    got = filt.summary()
    assert got.modes >= 15
    assert filt.grid.size <= 16 * filt.grid_points
    ref = brute_force(program, histograms, (304.0, 306.0), 2_000_001)
    assert abs(got.mean_k - ref['mean']) < 1e-3 * ref['std']
    assert abs(got.std_k - ref['std']) < 1e-3 * ref['std']


def test_a_cluster_cut_by_the_prior_does_not_inflate_the_grid():
    # A prior past the d = 10 window leaves an alias tail cut off at its upper bound: narrow
    # because it is cut, not sharp (once it sized the grid at ~4700 points).
    program = load_default_angle_table().lookup(10, 3.0).program().replace(shots=10_000)
    s = sensor(program, 3)
    filt = TemperatureFilter(304.95, 305.10)
    sizes, cut = [], 0
    for _ in range(300):
        filt.update(program, s.run().histogram)
        sizes.append(filt.grid.size)
        cut += filt._clusters()[-1][1] == 305.10 and len(filt._clusters()) > 1
    assert cut >= 5                          # the cut-off tail was there for a while
    assert max(sizes) <= 1.1 * filt.grid_points


def test_an_enlarged_grid_shrinks_once_its_narrow_cluster_has_gone():
    # A grid enlarged 16x for a narrow alias (its points spread by length, most of them on
    # the main mode's segment) goes back to the ideal grid at the next update, the
    # posterior unchanged: before, nothing shrank it and a run paid 16x per batch for life.
    from nv_core.inference.grid import Grid, interpolate, MAX_GRID_FACTOR, OVERSIZE_FACTOR
    program = ramsey_program(10_000)
    s, control = sensor(program, 5), None
    filt = TemperatureFilter(*CASES['ramsey'][1])
    control = TemperatureFilter(*CASES['ramsey'][1])
    for _ in range(30):
        histogram = s.run().histogram
        filt.update(program, histogram)
        control.update(program, histogram)
    ideal = filt._ideal()[1]
    assert filt.grid.size <= OVERSIZE_FACTOR * ideal
    # Enlarge it as an alias would have: 16x the points over 4x the span around the mode.
    mean, sd = filt.summary().mean_k, filt.summary().std_k
    wide = Grid([(mean - 40 * sd, mean + 40 * sd)], MAX_GRID_FACTOR * filt.grid_points)
    log_p = interpolate(filt._grid, filt._log_p, wide)
    filt._set_grid(wide, log_p - log_p.max())
    assert filt.grid.size == MAX_GRID_FACTOR * filt.grid_points
    histogram = s.run().histogram
    report = filt.update(program, histogram)
    control.update(program, histogram)
    assert report.regridded
    assert filt.grid.size <= OVERSIZE_FACTOR * filt._ideal()[1]
    assert filt.grid.size < 2 * filt.grid_points
    a, b = filt.summary(), control.summary()
    assert abs(a.mean_k - b.mean_k) < 1e-3 * b.std_k
    assert abs(a.std_k - b.std_k) < 1e-3 * b.std_k


def test_a_seen_program_costs_no_propagation(monkeypatch):
    program = qsp_program(10_000)
    s = sensor(program, 3)
    filt = TemperatureFilter(304.948, 305.137, jump_scan_s=0.0)    # the scan's own table off
    calls = []
    real = filter_module.response
    monkeypatch.setattr(filter_module, 'response',
                        lambda *a, **k: calls.append(np.size(a[1])) or real(*a, **k))
    first = filt.update(program, s.run().histogram)
    assert not first.cache_hit and calls == [filt.grid.size]
    hits = 0
    for _ in range(30):
        before = len(calls)
        report = filt.update(program, s.run().histogram)
        if not report.regridded:
            assert report.cache_hit and len(calls) == before
            hits += 1
    assert hits >= 20
    # The same program rebuilt from its JSON form hits the cache too (content_hash).
    copy = type(program).from_json(program.to_json())
    before = len(calls)
    report = filt.update(copy, s.run().histogram)
    assert report.cache_hit or report.regridded
    assert len(calls) == before + (0 if report.cache_hit else 1)


# --------------------------------------------------------------------------- drift
@pytest.mark.parametrize('sigma_over_h', [0.2, 3.0], ids=['3-point', 'gaussian'])
def test_diffusion_adds_exactly_2_d_dt_to_the_variance(sigma_over_h):
    program = qsp_program(40_000)
    filt = TemperatureFilter(304.948, 305.137, drift_k2_per_s=1e-6)
    s = sensor(program, 4)
    for _ in range(5):
        filt.update(program, s.run().histogram, lab_time_end_s=0.0)
    before = filt.summary()
    h = filt._grid.segments[0][4]
    dt = (sigma_over_h * h) ** 2 / (2 * filt.drift_k2_per_s)
    filt._summary = None
    filt._diffuse(dt)
    after = filt.summary()
    assert math.isclose(after.mean_k, before.mean_k, abs_tol=1e-6 * before.std_k)
    assert math.isclose(after.std_k ** 2, before.std_k ** 2 + 2 * 1e-6 * dt, rel_tol=1e-4)


def ramp_coverage(drift, seeds=range(4), rate=0.005, batches=100):
    program = qsp_program(16_000)
    inside = []
    for seed in seeds:
        s = sensor(program, [31, seed],
                   make_trajectory('ramp', temperature_k=304.99, rate_k_per_s=rate))
        filt = TemperatureFilter(304.948, 305.137, drift_k2_per_s=drift)
        for _ in range(batches):
            batch = s.run()
            filt.update(program, batch.histogram, lab_time_end_s=batch.lab_end_s)
            truth = 304.99 + rate * batch.lab_end_s
            summary = filt.summary()
            inside.append(summary.credible_low_k <= truth <= summary.credible_high_k)
    return float(np.mean(inside))


def test_a_ramp_is_tracked_with_the_recommended_drift():
    # 5 mK/s over 12 s of lab time (0.06 K, ~20 posterior widths at D = 0).
    program = qsp_program(16_000)
    info_rate = float(figures_of_merit(program, TRUE_K).rate_photon_per_k2_s)
    drift = recommended_drift_k2_per_s(0.005, info_rate)
    assert ramp_coverage(drift) >= 0.9
    # Without the drift model the posterior falls behind the truth.
    assert ramp_coverage(0.0) < 0.6


@pytest.mark.parametrize('walking', [False, True], ids=['fixed-truth', 'random-walk-truth'])
def test_with_drift_the_bound_is_the_random_walk_recursion_and_the_posterior_meets_it(walking):
    # D > 0: the information of old batches fades; the filter's bound must be the random-walk
    # recursion J_k = J_{k-1} / (1 + 2 D dt J_{k-1}) + n F_k (steady at a fixed temperature:
    # J = nF/2 + sqrt((nF/2)^2 + nF/(2 D dt))), not the sum of all the batches (that would put
    # the efficiency at ~J / (N n F) << 1). The posterior variance meets it (efficiency ~1)
    # either way. The error of the mean: for a truth that walks with that D, mean squared
    # error x J ~ 1; for a fixed truth the filter (gain K = nF / J) only
    # averages noise, and the error variance is P / (2 - K) (e_k = (1 - K) e_{k-1} + K noise).
    program = qsp_program(16_000)
    n_f = program.shots * fisher_per_shot(program)
    dt = program.shots * program.cycle_time_s
    drift = 0.005 / (n_f * dt)                # steady information ~10 batches' worth
    steady = n_f / 2 + math.sqrt((n_f / 2) ** 2 + n_f / (2 * drift * dt))
    assert 9 * n_f < steady < 0.1 * n_f * 120  # far below the no-drift sum of 120 batches
    bounds, efficiencies, errors = [], [], []
    for seed in range(12):
        trajectory = make_trajectory('random_walk', temperature_k=TRUE_K,
                                     diffusion_k2_per_s=drift,
                                     rng=np.random.default_rng([53, seed])) if walking else None
        s = sensor(program, [47, seed], trajectory)
        filt = TemperatureFilter(304.948, 305.137, drift_k2_per_s=drift)
        ideal = 0.0              # the recursion with F at the true temperature of each batch
        for index in range(120):
            batch = s.run()
            filt.update(program, batch.histogram, lab_time_end_s=batch.lab_end_s)
            ideal = ideal / (1 + 2 * drift * dt * ideal) + program.shots * fisher_per_shot(
                program, batch.true_temperature_k)
            if index >= 40:
                summary = filt.summary()
                bounds.append(summary.fisher_information_k2 / ideal)
                efficiencies.append(summary.efficiency)
                errors.append(summary.mean_k - batch.true_temperature_k)
    # The filter evaluates F at its posterior mean, the ideal recursion at the truth.
    np.testing.assert_allclose(np.median(bounds), 1.0, rtol=0.03)
    assert 0.85 < float(np.mean(efficiencies)) < 1.15
    expected = 1.0 if walking else 1.0 / (2.0 - n_f / steady)
    np.testing.assert_allclose(float(np.mean(np.square(errors))) * steady, expected, rtol=0.3)


def test_recommended_drift_formula():
    assert math.isclose(recommended_drift_k2_per_s(0.01, 2e4),
                        0.5 * 0.02 ** (4 / 3) * 2e4 ** (-1 / 3), rel_tol=1e-14)
    assert recommended_drift_k2_per_s(-0.01, 2e4) == recommended_drift_k2_per_s(0.01, 2e4)
    with pytest.raises(OptionError):
        recommended_drift_k2_per_s(0.01, 0.0)


# ---------------------------------------------------------------------------- jumps
STEP_PROGRAM = optimize_readout_phase(ramsey(0.2e-6)).program.replace(shots=100_000)
#: Monotonic window of STEP_PROGRAM's z(T): [304.39, 305.53] K.
STEP_PRIOR = (304.4, 305.5)
#: Batches after the step by which the filter has recovered (see the filter's docstring:
#: a 0.2 K step shifts the predictive Z by ~4-5 per batch, so the CUSUM (h = 10, k = 0.5)
#: crosses in 2-3 batches, plus jump_batches - 1 = 1).
RECOVERY_BATCHES = 5


def step_run(seed, **options):
    at = 50 * STEP_PROGRAM.shots * STEP_PROGRAM.cycle_time_s
    s = sensor(STEP_PROGRAM, [41, seed], make_trajectory(
        'step', temperature_k=TRUE_K, step_to_k=TRUE_K + 0.2, step_at_s=at))
    filt = TemperatureFilter(*STEP_PRIOR, **options)
    inside, widened = [], []
    for _ in range(100):
        batch = s.run()
        report = filt.update(STEP_PROGRAM, batch.histogram, lab_time_end_s=batch.lab_end_s)
        summary = filt.summary()
        inside.append(summary.credible_low_k <= batch.true_temperature_k
                      <= summary.credible_high_k)
        widened.append(report.widened)
    return inside, widened


def test_a_step_of_0p2_k_is_recovered_within_the_documented_batches():
    # 20 runs: every one widens within RECOVERY_BATCHES of the step (and never before it);
    # from then on the 95 % intervals cover the new truth in >= 90 % of the updates (the
    # posterior accumulates, so a run can stay outside for a stretch, as at any time).
    after = []
    for seed in range(20):
        inside, widened = step_run(seed)
        assert not any(widened[:50]), seed
        assert any(widened[50:50 + RECOVERY_BATCHES]), seed
        after.append(inside[50 + RECOVERY_BATCHES:])
    assert np.mean(after) >= 0.9
    assert np.mean([run[0] for run in after]) >= 0.85


def test_without_the_jump_check_a_step_is_not_recovered():
    inside, widened = step_run(0, jump_threshold=1e9, jump_scan_s=0.0)
    assert not any(widened)
    assert not any(inside[50 + RECOVERY_BATCHES:70])


def test_the_scheduled_hypotheses_alone_find_the_step_and_its_time():
    # The CUSUM off: the scheduled jump hypotheses (one every ~4 batches of 1e5 shots here)
    # find the step; the jump's time is located, so the widened posterior holds no batch of
    # the old temperature and covers the new truth as the CUSUM's does.
    after = []
    for seed in range(10):
        inside, widened = step_run(seed, jump_threshold=1e9)
        assert not any(widened[:50]), seed
        assert any(widened[50:50 + 2 * RECOVERY_BATCHES]), seed
        after.append(inside[50 + 2 * RECOVERY_BATCHES:])
    assert np.mean(after) >= 0.9


def test_the_log_evidence_of_the_batches_is_the_marginal_likelihood():
    # The chain rule: the batches' log evidence, summed, is log of the prior-averaged
    # likelihood of all of them (the Bayes factor's two terms are such sums), here on a
    # wide prior where the grid refines several times, against a fine brute-force grid.
    program = STEP_PROGRAM.replace(shots=2000)
    s = sensor(program, 7)
    filt = TemperatureFilter(*STEP_PRIOR)
    histograms = [s.run().histogram for _ in range(40)]
    total = sum(filt.update(program, h).log_evidence for h in histograms)
    x = np.linspace(*STEP_PRIOR, 400_001)
    z = np.clip(response(program, x).z, -1.0, 1.0)
    log_l = sum(log_likelihood(h, z) for h in histograms)
    top = float(log_l.max())
    brute = top + math.log(float(np.mean(np.exp(log_l - top))))
    assert math.isclose(total, brute, abs_tol=1e-3)


def false_suspicions(seed, **options):
    # A constant truth, a trigger lowered to h = 3 (a suspected jump every ~60 batches):
    # every suspicion is false. Return (suspicions, widenings, largest log Bayes factor).
    program = STEP_PROGRAM.replace(shots=2000)
    s = sensor(program, [43, seed])
    # The CUSUM's suspicions alone (the scan, whose factor is reported too, off).
    filt = TemperatureFilter(*STEP_PRIOR, jump_threshold=3.0, jump_scan_s=0.0, **options)
    suspicions, widened, top, testing = 0, 0, -math.inf, False
    for _ in range(1500):
        report = filt.update(program, s.run().histogram)
        under_test = not math.isnan(report.jump_log_bayes_factor)
        suspicions += under_test and not testing
        testing = under_test and not report.widened
        widened += report.widened
        if under_test:
            top = max(top, report.jump_log_bayes_factor)
    return suspicions, widened, top


def test_the_bayes_factor_throws_out_false_suspicions():
    # With the default b = ln 10^8 none of the ~10 false suspicions widens (their largest
    # log Bayes factors are 4-5); with b = 0 (widen whenever the jump model is the likelier:
    # the CUSUM alone, nearly) each of them does.
    suspicions, widened, top = false_suspicions(0)
    assert suspicions >= 5 and widened == 0
    assert top < filter_module.DEFAULT_LOG_BAYES_FACTOR
    _, widened_at_zero, _ = false_suspicions(0, jump_log_bayes_factor=0.0)
    assert widened_at_zero >= 1


def test_the_report_carries_no_bayes_factor_without_a_suspicion():
    program = STEP_PROGRAM.replace(shots=2000)
    s = sensor(program, 3)
    filt = TemperatureFilter(*STEP_PRIOR)
    reports = [filt.update(program, s.run().histogram) for _ in range(20)]
    assert all(math.isnan(r.jump_log_bayes_factor) and math.isfinite(r.log_evidence)
               for r in reports)


# ------------------------------------------------------------------------ bad input
def test_bad_batches_are_rejected_and_leave_the_filter_unchanged():
    program = qsp_program(10_000)
    filt = TemperatureFilter(304.948, 305.137)
    filt.update(program, sensor(program, 1).run().histogram)
    before = filt.summary()
    bad = [
        (ProgramError, {'program': program.to_dict(), 'histogram': [10, 1]}),
        (HistogramError, {'program': program, 'histogram': [1.0, float('nan')]}),
        (HistogramError, {'program': program, 'histogram': [5, -1]}),
        (HistogramError, {'program': program, 'histogram': []}),
        (HistogramError, {'program': program, 'histogram': [0, 0, 0]}),
        (HistogramError, {'program': program, 'histogram': [[1, 2], [3, 4]]}),
        (FieldError, {'program': program, 'histogram': [10, 1], 'lab_span_s': -1.0}),
        (FieldError, {'program': program, 'histogram': [10, 1],
                      'lab_time_end_s': float('inf')}),
    ]
    for error, kwargs in bad:
        with pytest.raises(error):
            filt.update(**kwargs)
    after = filt.summary()
    assert after == before


@pytest.mark.parametrize('kwargs', [
    pytest.param({'prior_low_k': 306.0, 'prior_high_k': 305.0}, id='reversed-prior'),
    pytest.param({'prior_low_k': float('nan')}, id='nan-prior'),
    pytest.param({'grid_points': 10}, id='few-points'),
    pytest.param({'grid_points': 100.0}, id='float-points'),
    pytest.param({'drift_k2_per_s': -1.0}, id='negative-drift'),
    pytest.param({'credible_level': 1.0}, id='level-1'),
    pytest.param({'jump_batches': 0}, id='jump-batches-0'),
    pytest.param({'jump_log_bayes_factor': -1.0}, id='negative-bayes-factor'),
    pytest.param({'jump_log_bayes_factor': float('nan')}, id='nan-bayes-factor'),
    pytest.param({'params': 'paper'}, id='params'),
])
def test_bad_options_are_rejected(kwargs):
    with pytest.raises(OptionError):
        TemperatureFilter(**kwargs)


def test_reset_returns_to_the_prior():
    program = qsp_program(100_000)
    filt = TemperatureFilter(304.948, 305.137)
    fresh = filt.summary()
    s = sensor(program, 2)
    for _ in range(10):
        filt.update(program, s.run().histogram)
    assert filt.summary().std_k < 0.2 * fresh.std_k
    filt.reset()
    assert filt.summary() == fresh
    assert math.isclose(fresh.std_k, (305.137 - 304.948) / math.sqrt(12), rel_tol=1e-5)


# -------------------------------------------------------------------------- command
def write_batches(path, runs):
    program = qsp_program(20_000)
    lines = []
    for run, seed in runs:
        s = sensor(program, seed)
        for _ in range(5):
            lines.append(json.dumps({'run': run, 'program': program.to_dict(),
                                     'histogram': s.run().histogram.tolist()}))
    path.write_text('\n'.join(lines) + '\n')
    return program


def run_cli(*args, stdin=None):
    return subprocess.run([sys.executable, '-m', 'nv_core.inference', 'estimate', *args],
                          capture_output=True, text=True, input=stdin, timeout=120)


def test_the_command_prints_one_line_per_run(tmp_path):
    path = tmp_path / 'batches.jsonl'
    program = write_batches(path, [(0, 1), ('b', 2), (2, 1)])
    proc = run_cli('--batches', str(path), '--grid-low-k', '304.948', '--grid-high-k',
                   '305.137')
    assert proc.returncode == 0, proc.stderr
    lines = [json.loads(line) for line in proc.stdout.splitlines()]
    assert [line['run'] for line in lines] == [0, 'b', 2]
    assert all(tuple(line) == OUTPUT_KEYS for line in lines)
    # Runs are independent: runs 0 and 2 have the same batches, so the same estimate.
    assert lines[0] == dict(lines[2], run=0)
    # ... which is the library's.
    filt = TemperatureFilter(304.948, 305.137)
    s = sensor(program, 1)
    for _ in range(5):
        filt.update(program, s.run().histogram)
    expected = filt.summary()
    assert lines[0]['mean_k'] == expected.mean_k and lines[0]['shots_used'] == 100_000
    assert abs(lines[0]['mean_k'] - TRUE_K) < 4 * lines[0]['std_k']


def test_every_batch_prints_the_running_estimates(tmp_path):
    path = tmp_path / 'batches.jsonl'
    write_batches(path, [(7, 1)])
    proc = run_cli('--batches', str(path), '--every-batch', '--grid-low-k', '304.948',
                   '--grid-high-k', '305.137', '--drift-k2-per-s', '1e-6')
    assert proc.returncode == 0, proc.stderr
    lines = [json.loads(line) for line in proc.stdout.splitlines()]
    assert [line.get('batch') for line in lines] == [0, 1, 2, 3, 4, None]
    assert [line['shots_used'] for line in lines[:5]] == [20_000 * k for k in range(1, 6)]
    assert {k: v for k, v in lines[4].items() if k != 'batch'} == lines[5]


@pytest.mark.parametrize('content, args, needle', [
    pytest.param(None, ('--batches', '/nonexistent/b.jsonl'), 'cannot read', id='no-file'),
    pytest.param('{"run": 1,\n', (), 'line 1: invalid JSON', id='bad-json'),
    pytest.param('[1, 2]\n', (), 'expected an object', id='not-object'),
    pytest.param('{"run": 1}\n', (), "missing ['program', 'histogram']", id='missing-keys'),
    pytest.param('{"run": 1, "program": {"protocol": "x"}, "histogram": [1]}\n', (),
                 'line 1', id='bad-program'),
    pytest.param('GOOD{"run": 1, "program": PROGRAM, "histogram": [1, -2]}\n', (),
                 'line 2: histogram: negative count', id='bad-histogram'),
    pytest.param('GOOD', ('--grid-low-k', '306', '--grid-high-k', '305'), 'prior_low_k',
                 id='bad-prior'),
    pytest.param('GOOD', ('--grid-points', '3'), 'grid_points', id='bad-points'),
])
def test_the_command_rejects_bad_input_with_one_line(tmp_path, content, args, needle):
    program = qsp_program(1000)
    good = json.dumps({'run': 0, 'program': program.to_dict(), 'histogram': [900, 100]})
    path = tmp_path / 'b.jsonl'
    if content is not None:
        path.write_text(content.replace('GOOD', good + '\n').replace(
            'PROGRAM', json.dumps(program.to_dict())))
    proc = run_cli(*(args if args and args[0] == '--batches' else ('--batches', str(path),
                                                                   *args)))
    assert proc.returncode == 2
    assert proc.stdout == ''
    assert len(proc.stderr.splitlines()) == 1 and proc.stderr.startswith('error: ')
    assert needle in proc.stderr


# ----------------------------------------------------------------------------- the scan
#: A short-tau check program over the default prior [295, 315] K (the ladder's stage 0 and
#: stage 2 of the sequencer's loop, 1000 shots) and a long one (its target's tau).
SCAN_STAGES = tuple(optimize_readout_phase(ramsey(tau, operating_temperature_k=305.0)).program
                    .replace(shots=1000) for tau in (12.9e-9, 51.6e-9))
SCAN_LONG = optimize_readout_phase(ramsey(1e-6, operating_temperature_k=305.0)).program


def narrow_filter(seed, truth_k=305.0, **options):
    """Return a filter at the default prior narrowed by 1 us Ramsey batches, and a sensor."""
    s = SimulatedSensor(make_trajectory('constant', temperature_k=truth_k),
                        np.random.default_rng(seed))
    filt = TemperatureFilter(295.0, 315.0, **options)
    ladder = tuple(optimize_readout_phase(ramsey(tau, operating_temperature_k=truth_k)).program
                   for tau in (206e-9, 413e-9))
    for program in SCAN_STAGES + ladder + (SCAN_LONG,):
        s.arm(program.replace(shots=20_000))
        for _ in range(4):
            batch = s.run()
            filt.update(s.armed.program, batch.histogram, lab_time_end_s=batch.lab_end_s)
    assert filt.summary().std_k < 0.05
    return filt, s


def test_the_scans_bayes_factor_is_the_marginal_likelihood_ratio():
    # After a jump (305 -> 309 K, the CUSUM off) the scan's log Bayes factor of the
    # hypothesis started at the first check batch is log of the prior-averaged likelihood of
    # the check batches since, less the filter's log evidence of them (brute force on a fine
    # grid), while no long-tau batch enters it.
    filt, s = narrow_filter(3, jump_threshold=1e9, jump_log_bayes_factor=1e9)
    s.trajectory = make_trajectory('constant', temperature_k=309.0)
    histograms, evidence = [], 0.0
    for block in range(3):
        program = SCAN_STAGES[block % 2].replace(operating_temperature_k=305.0 + 1e-3 * block)
        s.arm(program)
        for _ in range(20):
            batch = s.run()
            report = filt.update(program, batch.histogram, lab_time_end_s=batch.lab_end_s)
            histograms.append((program, batch.histogram))
            evidence += report.log_evidence
        s.arm(SCAN_LONG)                       # a long-tau batch: not taken by the scan
        batch = s.run()
        filt.update(SCAN_LONG, batch.histogram, lab_time_end_s=batch.lab_end_s)
    x = np.linspace(295.0, 315.0, 200_001)
    log_l = sum(log_likelihood(h, np.clip(response(p, x).z, -1.0, 1.0)) for p, h in histograms)
    top = float(log_l.max())
    brute = top + math.log(float(np.mean(np.exp(log_l - top)))) - evidence
    assert brute > 10.0                        # the jump is plain
    assert math.isclose(filt._scan_bayes, brute, abs_tol=0.02)


def test_false_widenings_of_the_scan_stay_below_villes_bound():
    # A constant truth; check blocks of 40 batches, each starting a hypothesis; the widening
    # factor lowered to b = 2: each start may cross e^b with probability <= e^-b = 0.135
    # (Ville), the count of widenings per start is bounded by it (binomial, 3 sd).
    starts = 150
    b = 2.0
    filt, s = narrow_filter(5, jump_threshold=1e9, jump_log_bayes_factor=b)
    widened = 0
    for block in range(starts):
        program = SCAN_STAGES[block % 2].replace(
            operating_temperature_k=filt.summary().mean_k)
        s.arm(program)
        for _ in range(40):
            batch = s.run()
            widened += filt.update(program, batch.histogram,
                                   lab_time_end_s=batch.lab_end_s).widened
    bound = math.exp(-b) * starts
    assert widened <= bound + 3.0 * math.sqrt(bound)


def test_a_jump_far_outside_the_window_is_found_by_the_scan_alone():
    # The CUSUM off: three check blocks after a 4 K jump widen the filter, and the widened
    # posterior (the prior and the check batches since the jump) covers the new truth.
    filt, s = narrow_filter(7, jump_threshold=1e9)
    s.trajectory = make_trajectory('constant', temperature_k=301.0)
    widened = []
    for block in range(4):
        s.arm(SCAN_LONG)
        for _ in range(5):
            batch = s.run()
            widened.append(filt.update(SCAN_LONG, batch.histogram,
                                       lab_time_end_s=batch.lab_end_s).widened)
        program = SCAN_STAGES[block % 2].replace(operating_temperature_k=305.0 + 1e-3 * block)
        s.arm(program)
        for _ in range(80):
            batch = s.run()
            widened.append(filt.update(program, batch.histogram,
                                       lab_time_end_s=batch.lab_end_s).widened)
    assert sum(widened) == 1
    summary = filt.summary()
    assert summary.credible_low_k <= 301.0 <= summary.credible_high_k
    assert summary.std_k > 0.05                # honest: only the check batches since


def test_the_scan_can_be_turned_off():
    with pytest.raises(OptionError, match='jump_scan_s'):
        TemperatureFilter(jump_scan_s=-1.0)
    filt, s = narrow_filter(7, jump_threshold=1e9, jump_scan_s=0.0)
    s.trajectory = make_trajectory('constant', temperature_k=301.0)
    s.arm(SCAN_STAGES[0])
    for _ in range(200):
        batch = s.run()
        assert not filt.update(SCAN_STAGES[0], batch.histogram,
                               lab_time_end_s=batch.lab_end_s).widened
