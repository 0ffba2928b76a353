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
Tests of nv_core.simulation: the exact sampler, trajectories, lab clock, interlock, limits, CLI.

Every random check is seeded. The goodness-of-fit tests pool the histograms of many batches
(the sampler's cost does not grow with the shots, so 1e9 shots are cheap) and compare them with
the exact model's probabilities (:func:`nv_core.photons.count_probabilities` at z from
:func:`nv_core.response.response`) by a chi-square test; the same test rejects a z off by 0.02.
"""

import json
import math
import os
import subprocess
import sys

import numpy as np
import nv_core
from nv_core.analysis import detuned_response, scale_amplitude
from nv_core.angle_table import load_default_angle_table
from nv_core.errors import (InterlockError, LimitError, NotArmedError, NVCoreError, OptionError,
                            ProgramError, SimulationError, UnknownOptionError)
from nv_core.information import cycle_time_s
from nv_core.parameters import DEFAULT_PARAMETERS
from nv_core.photons import count_probabilities, histogram_mean, mean_photons
from nv_core.programs import ramsey
from nv_core.response import response
from nv_core.simulation import (apply_limits, Backend, BackendLimits, ConstantTrajectory,
                                ExternalTrajectory, Imperfections, make_trajectory,
                                microwave_duty, optical_duty, ProgramRateLimiter,
                                RampTrajectory, RandomWalkTrajectory, SimulatedSensor,
                                SinusoidTrajectory, StepTrajectory, TRAJECTORIES)
from nv_core.simulation.trajectories import PiecewiseTrajectory
import pytest
from scipy.stats import chi2

RAMSEY = ramsey(1.0e-6, phase_rad=math.pi / 2)
QSP = load_default_angle_table().lookup(5, 2.5).program()
SHOTS = 100_000_000
BATCHES = 100
#: A correct model passes at this p-value; a wrong one must fall far below it.
ALPHA = 1e-3


def sensor_at(temperature_k, seed, **kwargs):
    return SimulatedSensor(ConstantTrajectory(temperature_k), np.random.default_rng(seed),
                           **kwargs)


def pooled(sensor, program, batches=BATCHES, shots=SHOTS):
    sensor.arm(program)
    total = np.zeros(64, dtype=np.int64)
    for _ in range(batches):
        h = sensor.run(shots).histogram
        assert h.sum() == shots
        total[:h.size] += h
    return total


def chi_square_p(observed, probabilities, min_expected=20.0):
    """P-value of observed counts against probabilities, tail bins lumped (expected >= 20)."""
    n = observed.sum()
    probs = np.zeros(observed.size)
    k = min(probabilities.size, observed.size)
    probs[:k] = probabilities[:k]
    expected = n * probs
    # Lump the tail: the last bin holds every k with fewer expected counts.
    last = int(np.flatnonzero(expected >= min_expected)[-1])
    obs = np.append(observed[:last], observed[last:].sum())
    exp = np.append(expected[:last], n - expected[:last].sum())
    stat = float(np.sum((obs - exp) ** 2 / exp))
    return float(chi2.sf(stat, obs.size - 1)), obs.size


def model_probabilities(program, temperature_k, background=0.0, params=DEFAULT_PARAMETERS):
    z = float(response(program, temperature_k, params).z)
    readout = params.replace(n0_photons=params.n0_photons + background,
                             n1_photons=params.n1_photons + background)
    return z, count_probabilities(z, 40, readout)


FIT_CASES = [
    pytest.param(RAMSEY, 305.0, 0.0, id='ramsey-305K'),
    pytest.param(RAMSEY, 300.0, 0.0, id='ramsey-300K'),
    pytest.param(QSP, 305.0, 0.0, id='qsp5-305K'),
    pytest.param(QSP, 307.5, 0.0, id='qsp5-307.5K'),
    pytest.param(RAMSEY, 305.0, 0.5, id='ramsey-305K-background'),
    pytest.param(QSP, 307.5, 0.5, id='qsp5-307.5K-background'),
]


class TestExactSampling:

    @pytest.mark.parametrize('program, temperature_k, background', FIT_CASES)
    def test_chi_square_accepts_the_exact_model(self, program, temperature_k, background):
        imp = Imperfections(background_photons=background)
        observed = pooled(sensor_at(temperature_k, 11, imperfections=imp), program)
        z, probs = model_probabilities(program, temperature_k, background)
        p, bins = chi_square_p(observed, probs)
        assert bins >= 3
        assert p > ALPHA, (z, p, observed[:6])

    @pytest.mark.parametrize('program, temperature_k, background', FIT_CASES)
    def test_chi_square_rejects_a_wrong_z(self, program, temperature_k, background):
        imp = Imperfections(background_photons=background)
        observed = pooled(sensor_at(temperature_k, 11, imperfections=imp), program)
        z, _ = model_probabilities(program, temperature_k, background)
        wrong = z + 0.02 if z < 0.9 else z - 0.02
        readout = DEFAULT_PARAMETERS.replace(n0_photons=0.03 + background,
                                             n1_photons=0.02 + background)
        p, _ = chi_square_p(observed, count_probabilities(wrong, 40, readout))
        assert p < 1e-12

    def test_chi_square_rejects_a_missing_background(self):
        observed = pooled(sensor_at(305.0, 3, imperfections=Imperfections(
            background_photons=0.01)), RAMSEY)
        _, probs = model_probabilities(RAMSEY, 305.0)
        assert chi_square_p(observed, probs)[0] < 1e-12

    def test_each_batch_is_at_the_true_z(self):
        sensor = sensor_at(305.0, 5)
        sensor.arm(QSP)
        batch = sensor.run(1000)
        np.testing.assert_allclose(batch.true_z, float(response(QSP, 305.0).z), atol=1e-14)
        assert batch.true_temperature_k == 305.0
        assert batch.program_hash == QSP.content_hash()
        assert batch.histogram.dtype == np.int64
        assert not batch.histogram.flags.writeable

    def test_same_seed_same_histograms(self):
        first, second = sensor_at(305.0, 9), sensor_at(305.0, 9)
        first.arm(QSP)
        second.arm(QSP)
        for _ in range(5):
            np.testing.assert_array_equal(first.run(10_000).histogram,
                                          second.run(10_000).histogram)

    def test_default_shots_are_the_programs(self):
        sensor = sensor_at(305.0, 1)
        sensor.arm(RAMSEY.replace(shots=1234))
        assert sensor.run().shots == 1234


class TestTrajectories:

    def test_constant(self):
        traj = make_trajectory('constant', temperature_k=301.0)
        assert [traj.temperature_k(t) for t in (0.0, 1.0, 1e6)] == [301.0] * 3

    def test_ramp(self):
        traj = make_trajectory('ramp', temperature_k=300.0, rate_k_per_s=0.5, start_s=2.0)
        t = np.array([0.0, 2.0, 10.0])
        np.testing.assert_allclose([traj.temperature_k(x) for x in t], 300.0 + 0.5 * (t - 2.0),
                                   rtol=1e-15)

    def test_step(self):
        traj = make_trajectory('step', temperature_k=305.0, step_at_s=1.0, step_to_k=306.0)
        values = [traj.temperature_k(t) for t in (0.0, 0.999, 1.0, 5.0)]
        assert values == [305.0, 305.0, 306.0, 306.0]

    def test_sinusoid(self):
        traj = make_trajectory('sinusoid', temperature_k=305.0, amplitude_k=0.7, period_s=4.0,
                               phase_rad=0.3)
        t = np.linspace(0.0, 9.0, 13)
        np.testing.assert_allclose([traj.temperature_k(x) for x in t],
                                   305.0 + 0.7 * np.sin(2 * np.pi * t / 4.0 + 0.3), rtol=1e-15)

    def test_random_walk_variance_grows_as_2dt(self):
        rng = np.random.default_rng(2024)
        d, times, walks = 0.04, (0.5, 1.0, 2.0, 4.0), 4000
        values = np.empty((walks, len(times)))
        for i in range(walks):
            traj = RandomWalkTrajectory(305.0, d, rng)
            values[i] = [traj.temperature_k(t) for t in times]
        var = ((values - 305.0) ** 2).mean(axis=0)
        expected = 2.0 * d * np.array(times)
        # Relative sampling error of a variance from n normal draws: sqrt(2 / n).
        np.testing.assert_allclose(var, expected, rtol=4.0 * math.sqrt(2.0 / walks))
        np.testing.assert_allclose(values.mean(axis=0), 305.0,
                                   atol=4.0 * math.sqrt(expected[-1] / walks))

    def test_random_walk_repeats_a_time_and_rejects_the_past(self):
        traj = RandomWalkTrajectory(305.0, 1.0, np.random.default_rng(0))
        first = traj.temperature_k(1.0)
        assert traj.temperature_k(1.0) == first
        with pytest.raises(SimulationError, match='non-decreasing'):
            traj.temperature_k(0.5)

    def test_external_set_temperature(self):
        traj = make_trajectory('external', temperature_k=305.0)
        traj.set_temperature(306.0, at_lab_time_s=2.0)
        assert traj.temperature_k(1.0) == 305.0
        assert traj.temperature_k(2.0) == 306.0
        traj.set_temperature(304.0, at_lab_time_s=3.0)
        assert traj.temperature_k(2.5) == 306.0
        assert traj.temperature_k(3.5) == 304.0

    def test_external_drives_the_sensor(self):
        traj = ExternalTrajectory(305.0)
        sensor = SimulatedSensor(traj, np.random.default_rng(0))
        sensor.arm(RAMSEY)
        assert sensor.run(100).true_temperature_k == 305.0
        traj.set_temperature(310.0, sensor.lab_time_s)
        batch = sensor.run(100)
        assert batch.true_temperature_k == 310.0
        np.testing.assert_allclose(batch.true_z, float(response(RAMSEY, 310.0).z), atol=1e-14)

    def test_registry(self):
        assert sorted(TRAJECTORIES) == ['constant', 'external', 'piecewise', 'ramp',
                                        'random_walk', 'sinusoid', 'step']

    def test_piecewise_is_linear_between_waypoints_and_constant_outside(self):
        traj = make_trajectory('piecewise', waypoints=[(1.0, 304.5), (5.0, 306.5),
                                                       (7.0, 306.5), (9.0, 305.5)])
        t = np.array([0.0, 1.0, 2.0, 4.5, 5.0, 6.0, 7.0, 8.5, 9.0, 100.0])
        expected = np.interp(t, [1.0, 5.0, 7.0, 9.0], [304.5, 306.5, 306.5, 305.5])
        np.testing.assert_allclose([traj.temperature_k(x) for x in t], expected, rtol=1e-15)
        assert traj.temperature_k(0.0) == 304.5 and traj.temperature_k(100.0) == 305.5

    def test_piecewise_repeated_time_is_a_step(self):
        # 305 K until 2 s, a step to 306 K at 2 s (as StepTrajectory), then a ramp to 307 K.
        traj = PiecewiseTrajectory([(0.0, 305.0), (2.0, 305.0), (2.0, 306.0), (4.0, 307.0)])
        step = StepTrajectory(305.0, 2.0, 306.0)
        for t in (1.999, 2.0):
            assert traj.temperature_k(t) == step.temperature_k(t)
        np.testing.assert_allclose(traj.temperature_k(3.0), 306.5, rtol=1e-15)
        assert traj.temperature_k(4.0) == 307.0

    def test_piecewise_step_at_the_end_holds_the_last_value(self):
        traj = PiecewiseTrajectory([(0.0, 305.0), (3.0, 305.0), (3.0, 304.0)])
        assert [traj.temperature_k(t) for t in (2.9, 3.0, 50.0)] == [305.0, 304.0, 304.0]

    def test_piecewise_single_waypoint_is_constant(self):
        traj = PiecewiseTrajectory([(2.0, 303.0)])
        assert [traj.temperature_k(t) for t in (-1.0, 2.0, 9.0)] == [303.0] * 3

    def test_piecewise_from_flat(self):
        traj = PiecewiseTrajectory.from_flat([0.0, 305.0, 2.0, 307.0])
        assert traj.times_s == (0.0, 2.0) and traj.temperatures_k == (305.0, 307.0)
        np.testing.assert_allclose(traj.temperature_k(0.5), 305.5, rtol=1e-15)

    def test_piecewise_drives_the_sensor(self):
        traj = PiecewiseTrajectory([(0.0, 305.0), (1e-3, 305.0), (1e-3, 306.0)])
        sensor = SimulatedSensor(traj, np.random.default_rng(0))
        sensor.arm(RAMSEY)
        first = sensor.run(100)
        assert first.true_temperature_k == 305.0
        while sensor.lab_time_s < 1e-3:
            sensor.run(100)
        assert sensor.run(100).true_temperature_k == 306.0


class TestTrajectoryErrors:

    def test_unknown_kind(self):
        with pytest.raises(SimulationError, match='kind'):
            make_trajectory('bogus', temperature_k=305.0)

    def test_unknown_parameter(self):
        with pytest.raises(UnknownOptionError):
            make_trajectory('constant', temperature_k=305.0, rate_k_per_s=1.0)

    @pytest.mark.parametrize('make', [
        pytest.param(lambda: ConstantTrajectory(float('nan')), id='nan'),
        pytest.param(lambda: ConstantTrajectory(-1.0), id='negative'),
        pytest.param(lambda: SinusoidTrajectory(305.0, 400.0, 1.0), id='amplitude'),
        pytest.param(lambda: SinusoidTrajectory(305.0, 1.0, 0.0), id='period'),
        pytest.param(lambda: StepTrajectory(305.0, 1.0, 0.0), id='step-to'),
        pytest.param(lambda: RandomWalkTrajectory(305.0, -1.0, np.random.default_rng(0)),
                     id='diffusion'),
        pytest.param(lambda: RandomWalkTrajectory(305.0, 1.0, 42), id='rng'),
    ])
    def test_bad_parameters(self, make):
        with pytest.raises(SimulationError):
            make()

    @pytest.mark.parametrize('waypoints, reason', [
        pytest.param([], 'at least one', id='empty'),
        pytest.param(305.0, 'sequence of', id='not-a-sequence'),
        pytest.param('0,305', 'sequence of', id='string'),
        pytest.param([(0.0, 305.0, 1.0)], 'waypoint 0: expected a pair', id='triple'),
        pytest.param([(0.0, 305.0), (float('nan'), 306.0)], 'waypoint 1 t_s', id='nan-time'),
        pytest.param([(0.0, 305.0), (1.0, -2.0)], 'waypoint 1 temperature_k', id='negative'),
        pytest.param([(0.0, 305.0), (1.0, True)], 'waypoint 1 temperature_k', id='bool'),
        pytest.param([(2.0, 305.0), (1.0, 306.0)], 'non-decreasing', id='decreasing'),
        pytest.param([(1.0, 305.0), (1.0, 306.0), (1.0, 307.0)], 'three times', id='triple-time'),
    ])
    def test_bad_piecewise(self, waypoints, reason):
        with pytest.raises(SimulationError, match=reason) as info:
            PiecewiseTrajectory(waypoints)
        assert info.value.field == 'waypoints'

    @pytest.mark.parametrize('flat', [
        pytest.param([], id='empty'),
        pytest.param([0.0, 305.0, 1.0], id='odd'),
        pytest.param(3.0, id='scalar'),
    ])
    def test_bad_piecewise_flat(self, flat):
        with pytest.raises(SimulationError, match='waypoints'):
            PiecewiseTrajectory.from_flat(flat)

    def test_ramp_below_zero_kelvin(self):
        traj = RampTrajectory(10.0, -1.0)
        with pytest.raises(SimulationError, match='temperature_k'):
            traj.temperature_k(20.0)


class TestLabClock:

    def test_batches_are_contiguous_and_span_shots_times_cycle(self):
        sensor = sensor_at(305.0, 0, lab_time_s=5.0)
        program = QSP.replace(t_dose_s=50e-6)        # the dose floor sets the cycle
        report = sensor.arm(program)
        assert report.cycle_time_s == 50e-6 == program.cycle_time_s
        start = 5.0
        for shots in (1, 10, 10_000, 777):
            batch = sensor.run(shots)
            assert batch.lab_start_s == start
            # The span from the differences of times near 5 s: a few ulp of 5 s.
            np.testing.assert_allclose(batch.lab_end_s - batch.lab_start_s, shots * 50e-6,
                                       rtol=1e-12, atol=4 * np.spacing(batch.lab_end_s))
            start = batch.lab_end_s
        assert sensor.lab_time_s == start
        assert sensor.batch_seq == 4

    def test_cycle_includes_pulses_and_overhead(self):
        sensor = sensor_at(305.0, 0)
        report = sensor.arm(QSP)
        busy = (QSP.t_init_s + QSP.t_read_s + QSP.t_dead_s + QSP.depth * QSP.tau_s
                + (QSP.depth + 1) * QSP.t_p_s)
        np.testing.assert_allclose(report.cycle_time_s, busy, rtol=1e-15)
        np.testing.assert_allclose(report.cycle_time_s, cycle_time_s(
            QSP.interrogation_time_s, QSP.n_pulses, t_p_s=QSP.t_p_s, overhead_s=QSP.overhead_s,
            t_dose_s=QSP.t_dose_s), rtol=1e-15)
        batch = sensor.run(1000)
        np.testing.assert_allclose(batch.lab_end_s, 1000 * busy, rtol=1e-12)

    def test_trajectory_is_read_at_the_batch_midpoint(self):
        traj = RampTrajectory(305.0, 100.0)
        sensor = SimulatedSensor(traj, np.random.default_rng(0))
        report = sensor.arm(RAMSEY)
        batch = sensor.run(10_000)
        mid = 0.5 * 10_000 * report.cycle_time_s
        np.testing.assert_allclose(batch.true_temperature_k, 305.0 + 100.0 * mid, rtol=1e-14)

    def test_substeps_follow_the_trajectory_within_a_batch(self):
        traj = RampTrajectory(300.0, 1e4)           # 1e4 K/s: ~68 K over the batch
        sensor = SimulatedSensor(traj, np.random.default_rng(0), substeps=4)
        report = sensor.arm(RAMSEY)
        batch = sensor.run(2000)
        t_cyc = report.cycle_time_s
        mids = (np.arange(4) + 0.5) * 500 * t_cyc
        np.testing.assert_allclose(batch.true_z,
                                   np.mean(response(RAMSEY, 300.0 + 1e4 * mids).z), atol=1e-13)
        np.testing.assert_allclose(batch.true_temperature_k, 300.0 + 1e4 * 1000 * t_cyc,
                                   rtol=1e-12)

    def test_program_replaced_at_the_batch_boundary(self):
        sensor = sensor_at(305.0, 0)
        sensor.arm(RAMSEY)
        first = sensor.run(100)
        sensor.arm(QSP)
        second = sensor.run(100)
        assert first.program_hash == RAMSEY.content_hash()
        assert second.program_hash == QSP.content_hash()
        assert second.lab_start_s == first.lab_end_s


def long_ramsey():
    # t_cyc = 2.3 us + 1 us + 2 x 50 ns = 3.4 us; optical duty 2.3/3.4, microwave 0.1/3.4.
    return ramsey(1.0e-6)


class TestInterlock:

    def test_duties(self):
        program = long_ramsey()
        np.testing.assert_allclose(optical_duty(program), 2.3 / 3.4, rtol=1e-12)
        np.testing.assert_allclose(microwave_duty(program), 0.1 / 3.4, rtol=1e-12)

    @pytest.mark.parametrize('ceilings, field', [
        pytest.param({'optical_duty_max': 0.5}, 'optical_duty', id='optical'),
        pytest.param({'microwave_duty_max': 0.01}, 'microwave_duty', id='microwave'),
    ])
    def test_reject_names_the_duty(self, ceilings, field):
        sensor = sensor_at(305.0, 0, limits=BackendLimits(**ceilings))
        with pytest.raises(InterlockError) as info:
            sensor.arm(long_ramsey())
        assert info.value.field == field
        assert 'ceiling' in info.value.reason
        assert isinstance(info.value, ProgramError)
        assert sensor.armed is None

    @pytest.mark.parametrize('ceilings', [
        pytest.param({'optical_duty_max': 0.5}, id='optical'),
        pytest.param({'microwave_duty_max': 0.01}, id='microwave'),
        pytest.param({'optical_duty_max': 0.3, 'microwave_duty_max': 0.02}, id='both'),
    ])
    def test_stretch_meets_the_ceilings_exactly(self, ceilings):
        limits = BackendLimits(on_duty_violation='stretch', **ceilings)
        program = long_ramsey()
        report = sensor_at(305.0, 0, limits=limits).arm(program)
        run = report.program
        assert report.stretched and report.requested is program
        assert run.replace(t_dose_s=program.t_dose_s) == program    # only t_dose_s changed
        assert optical_duty(run) <= limits.optical_duty_max
        assert microwave_duty(run) <= limits.microwave_duty_max
        binding = max(optical_duty(run) / limits.optical_duty_max,
                      microwave_duty(run) / limits.microwave_duty_max)
        np.testing.assert_allclose(binding, 1.0, rtol=0, atol=1e-12)
        np.testing.assert_allclose(report.stretch_factor,
                                   run.cycle_time_s / program.cycle_time_s, rtol=1e-15)
        assert report.stretch_factor > 1.0
        assert report.content_hash == run.content_hash() != program.content_hash()

    def test_stretched_cycle_drives_the_lab_clock(self):
        limits = BackendLimits(on_duty_violation='stretch', optical_duty_max=0.5)
        sensor = sensor_at(305.0, 0, limits=limits)
        sensor.arm(long_ramsey())
        batch = sensor.run(1000)
        np.testing.assert_allclose(batch.lab_end_s, 1000 * 4.6e-6, rtol=1e-12)

    def test_within_ceilings_nothing_changes(self):
        limits = BackendLimits(on_duty_violation='stretch', optical_duty_max=0.9)
        report = apply_limits(long_ramsey(), limits)
        assert not report.stretched and report.stretch_factor == 1.0

    def test_a_rejection_keeps_the_running_program(self):
        sensor = sensor_at(305.0, 0, limits=BackendLimits(optical_duty_max=0.5))
        sensor.arm(ramsey(4.0e-6))                  # duty 2.3 / 6.4: accepted
        with pytest.raises(InterlockError):
            sensor.arm(long_ramsey())
        assert sensor.run(10).program_hash == ramsey(4.0e-6).content_hash()


class TestLimits:

    def test_depth(self):
        sensor = sensor_at(305.0, 0, limits=BackendLimits(max_depth=4))
        with pytest.raises(LimitError) as info:
            sensor.arm(QSP)
        assert info.value.field == 'depth'

    def test_program_shots(self):
        sensor = sensor_at(305.0, 0, limits=BackendLimits(max_shots_per_batch=1000))
        with pytest.raises(LimitError) as info:
            sensor.arm(RAMSEY.replace(shots=1001))
        assert info.value.field == 'shots'

    @pytest.mark.parametrize('shots', [
        pytest.param(0, id='zero'), pytest.param(-3, id='negative'),
        pytest.param(1001, id='above'), pytest.param(2.5, id='float'),
        pytest.param(True, id='bool')])
    def test_run_shots(self, shots):
        sensor = sensor_at(305.0, 0, limits=BackendLimits(max_shots_per_batch=1000))
        sensor.arm(RAMSEY)
        with pytest.raises(LimitError) as info:
            sensor.run(shots)
        assert info.value.field == 'shots'

    def test_programs_per_second(self):
        now = [0.0]
        sensor = sensor_at(305.0, 0, limits=BackendLimits(max_programs_per_s=2),
                           clock=lambda: now[0])
        sensor.arm(RAMSEY)
        sensor.arm(QSP)
        with pytest.raises(LimitError) as info:
            sensor.arm(RAMSEY)
        assert info.value.field == 'program'
        assert sensor.armed.program == QSP
        now[0] = 1.0
        assert sensor.arm(RAMSEY).program == RAMSEY

    def test_below_one_program_per_second_one_per_period(self):
        # 0.25 programs/s: one program within any 4 s (not none at all).
        now = [10.0]
        sensor = sensor_at(305.0, 0, limits=BackendLimits(max_programs_per_s=0.25),
                           clock=lambda: now[0])
        assert sensor.arm(RAMSEY).program == RAMSEY
        for at in (10.0, 11.0, 13.999):
            now[0] = at
            with pytest.raises(LimitError) as info:
                sensor.arm(QSP)
            assert info.value.field == 'program'
            assert 'max_programs_per_s 0.25' in info.value.reason
            assert 'at most 1 program within 4 s' in info.value.reason
        assert sensor.armed.program == RAMSEY
        now[0] = 14.0
        assert sensor.arm(QSP).program == QSP
        now[0] = 17.5
        with pytest.raises(LimitError):
            sensor.arm(RAMSEY)
        assert sensor.armed.program == QSP

    @pytest.mark.parametrize('rate, allowed', [
        pytest.param(1.0, 1, id='one'),
        pytest.param(2.5, 2, id='non-integer'),
        pytest.param(3.0, 3, id='integer'),
    ])
    def test_at_least_one_per_second_floor_of_the_rate(self, rate, allowed):
        now = [0.0]
        limiter = ProgramRateLimiter(rate, clock=lambda: now[0])
        for k in range(allowed):
            now[0] = 0.1 * k
            limiter.record(limiter.check())
        now[0] = 0.999
        with pytest.raises(LimitError) as info:
            limiter.check()
        noun = 'program' if allowed == 1 else 'programs'
        assert f'at most {allowed} {noun} within 1 s' in info.value.reason
        assert f'max_programs_per_s {rate:g}' in info.value.reason
        now[0] = 1.0                         # the first one left the window
        assert limiter.check() == 1.0

    def test_an_infinite_rate_sets_no_limit(self):
        limiter = ProgramRateLimiter(math.inf, clock=lambda: 0.0)
        for _ in range(1000):
            limiter.record(limiter.check())

    def test_not_a_program(self):
        with pytest.raises(ProgramError):
            sensor_at(305.0, 0).arm(RAMSEY.to_dict())

    def test_run_before_arm(self):
        with pytest.raises(NotArmedError):
            sensor_at(305.0, 0).run(10)

    @pytest.mark.parametrize('kwargs', [
        pytest.param({'max_depth': 0}, id='depth'),
        pytest.param({'max_shots_per_batch': 10 ** 12}, id='shots'),
        pytest.param({'max_programs_per_s': 0.0}, id='rate'),
        pytest.param({'optical_duty_max': 1.5}, id='optical'),
        pytest.param({'microwave_duty_max': 0.0}, id='microwave'),
        pytest.param({'on_duty_violation': 'ignore'}, id='policy'),
    ])
    def test_bad_limits(self, kwargs):
        with pytest.raises(OptionError):
            BackendLimits(**kwargs)

    def test_is_a_backend(self):
        assert isinstance(sensor_at(305.0, 0), Backend)
        with pytest.raises(TypeError):
            Backend()


class TestImperfections:

    def test_background_raises_the_mean_count_by_b(self):
        b, shots, batches = 0.05, 10_000_000, 20
        observed = pooled(sensor_at(305.0, 4, imperfections=Imperfections(
            background_photons=b)), RAMSEY, batches=batches, shots=shots)
        z = float(response(RAMSEY, 305.0).z)
        n = shots * batches
        sd = math.sqrt((float(mean_photons(z)) + b) / n) * 1.1
        mean = histogram_mean(observed)
        np.testing.assert_allclose(mean, float(mean_photons(z)) + b, atol=5 * sd)
        assert abs(mean - float(mean_photons(z))) > 100 * sd

    def test_detuning_follows_the_engine(self):
        delta = 2.0e5
        sensor = sensor_at(305.0, 0, imperfections=Imperfections(detuning_hz=delta))
        sensor.arm(QSP)
        expected = float(detuned_response(QSP, [delta], temperature_k=305.0)[0][0])
        np.testing.assert_allclose(sensor.true_z(305.0), expected, atol=1e-14)
        assert abs(expected - float(response(QSP, 305.0).z)) > 1e-3

    def test_true_z_is_the_armed_programs_at_each_temperature(self):
        # true_z keeps the last value (a constant truth): exact after a new temperature, a
        # new program, new true parameters.
        sensor = sensor_at(305.0, 0)
        sensor.arm(QSP)
        for program, temperature in ((QSP, 305.0), (QSP, 305.0), (QSP, 306.5),
                                     (RAMSEY, 306.5), (QSP, 306.5)):
            if sensor.armed.program is not program:
                sensor.arm(program)
            assert sensor.true_z(temperature) == float(response(program, temperature).z)
        sensor.true_params = DEFAULT_PARAMETERS.replace(t2_star_s=1.0e-6)
        assert sensor.true_z(306.5) == float(response(QSP, 306.5, sensor.true_params).z)

    def test_amplitude_error_follows_scale_amplitude(self):
        sensor = sensor_at(305.0, 0, imperfections=Imperfections(amplitude_error=-0.05))
        sensor.arm(QSP)
        expected = float(response(scale_amplitude(QSP, -0.05), 305.0).z)
        np.testing.assert_allclose(sensor.true_z(305.0), expected, atol=1e-14)
        assert abs(expected - float(response(QSP, 305.0).z)) > 1e-3
        assert sensor.run(10).program_hash == QSP.content_hash()   # the program as sent

    def test_true_t2star_reduces_the_ramsey_contrast(self):
        program = ramsey(1.0e-6)             # resonant: z = -lambda-ish, |z| set by T2
        sensor = sensor_at(305.0, 0, imperfections=Imperfections(t2_star_s=1.0e-6))
        sensor.arm(program)
        params = DEFAULT_PARAMETERS.replace(t2_star_s=1.0e-6)
        expected = float(response(program, 305.0, params).z)
        np.testing.assert_allclose(sensor.true_z(305.0), expected, atol=1e-14)
        assert abs(expected) < abs(float(response(program, 305.0).z)) - 0.05

    def test_linear_efficiency_drift_scales_n0_and_n1(self):
        sensor = sensor_at(305.0, 0, imperfections=Imperfections(
            efficiency_drift='linear', efficiency_rate_per_s=-0.1, background_photons=0.01))
        params = sensor.readout_parameters(2.0)
        np.testing.assert_allclose(params.n0_photons, 0.8 * 0.03 + 0.01, rtol=1e-14)
        np.testing.assert_allclose(params.n1_photons, 0.8 * 0.02 + 0.01, rtol=1e-14)

    def test_random_walk_efficiency_drift_spreads(self):
        sensor = sensor_at(305.0, 1, imperfections=Imperfections(
            efficiency_drift='random_walk', efficiency_diffusion_per_s=0.01))
        logs = np.diff(np.log([sensor.efficiency(t) for t in np.arange(0.0, 2001.0)]))
        np.testing.assert_allclose(logs.var(), 2 * 0.01, rtol=4 * math.sqrt(2 / logs.size))

    def test_drift_lowers_the_counts(self):
        imp = Imperfections(efficiency_drift='linear', efficiency_rate_per_s=-0.01)
        sensor = sensor_at(305.0, 2, imperfections=imp)
        sensor.arm(RAMSEY)
        first = sensor.run(10_000_000)        # 34 s each: eta 0.83, then 0.49
        second = sensor.run(10_000_000)
        assert histogram_mean(second.histogram) < histogram_mean(first.histogram)

    @pytest.mark.parametrize('kwargs', [
        pytest.param({'background_photons': -0.1}, id='background'),
        pytest.param({'efficiency_drift': 'sideways'}, id='drift-kind'),
        pytest.param({'detuning_hz': float('inf')}, id='detuning'),
        pytest.param({'amplitude_error': -1.0}, id='amplitude'),
        pytest.param({'t2_star_s': 0.0}, id='t2star'),
    ])
    def test_bad_imperfections(self, kwargs):
        with pytest.raises(SimulationError):
            Imperfections(**kwargs)


SOURCE_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(nv_core.__file__)))


def run_cli(*args):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [SOURCE_ROOT] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]))
    return subprocess.run([sys.executable, '-m', 'nv_core.simulation', *args], env=env,
                          capture_output=True, text=True, timeout=120, check=False)


@pytest.fixture(scope='module')
def program_file(tmp_path_factory):
    path = tmp_path_factory.mktemp('cli') / 'program.json'
    path.write_text(QSP.to_json(), encoding='utf-8')
    return str(path)


class TestCli:

    def test_output_shape_and_determinism(self, program_file):
        args = ('sample', '--program', program_file, '--temperature-k', '305.0', '--shots',
                '20000', '--batches', '3', '--seed', '7')
        first = run_cli(*args)
        assert first.returncode == 0, first.stderr
        data = json.loads(first.stdout)
        assert list(data) == ['histograms']
        assert len(data['histograms']) == 3
        assert all(sum(h) == 20000 and all(isinstance(n, int) for n in h)
                   for h in data['histograms'])
        assert run_cli(*args).stdout == first.stdout
        # The same draws as the library at that seed.
        sensor = sensor_at(305.0, 7)
        sensor.arm(QSP)
        assert data['histograms'] == [sensor.run(20000).histogram.tolist() for _ in range(3)]

    def test_flags_change_the_draws(self, program_file):
        base = ('sample', '--program', program_file, '--temperature-k', '305.0', '--shots',
                '100000', '--seed', '7')
        plain = json.loads(run_cli(*base).stdout)['histograms'][0]
        bright = json.loads(run_cli(*base, '--background-photons', '1.0').stdout)
        assert sum(k * n for k, n in enumerate(bright['histograms'][0])) > 5 * sum(
            k * n for k, n in enumerate(plain))


class TestCliErrors:

    @pytest.mark.parametrize('args', [
        pytest.param(['--program', '/nonexistent/p.json'], id='missing-file'),
        pytest.param(['--program', '{bad}'], id='malformed-json'),
        pytest.param(['--program', '{unknown}'], id='unknown-protocol'),
        pytest.param(['--shots', '-5'], id='negative-shots'),
        pytest.param(['--batches', '0'], id='zero-batches'),
        pytest.param(['--temperature-k', 'nan'], id='nan-temperature'),
        pytest.param(['--seed', 'x'], id='bad-seed'),
        pytest.param(['--no-such-flag'], id='unknown-flag'),
    ])
    def test_one_line_error_exit_2(self, args, program_file, tmp_path):
        base = {'--program': program_file, '--temperature-k': '305.0', '--shots': '100',
                '--batches': '1', '--seed': '1'}
        extra = []
        if args[0] in base:
            value = args[1]
            if value in ('{bad}', '{unknown}'):
                path = tmp_path / 'p.json'
                text = '{"protocol": ' if value == '{bad}' else json.dumps(
                    dict(QSP.to_dict(), protocol='bogus'))
                path.write_text(text, encoding='utf-8')
                value = str(path)
            base[args[0]] = value
        else:
            extra = args
        argv = ['sample'] + [x for kv in base.items() for x in kv] + extra
        out = run_cli(*argv)
        assert out.returncode == 2
        assert out.stdout == ''
        lines = out.stderr.splitlines()
        assert len(lines) == 1 and lines[0].startswith('error: '), out.stderr

    def test_missing_seed(self, program_file):
        out = run_cli('sample', '--program', program_file, '--temperature-k', '305')
        assert out.returncode == 2
        assert out.stderr.splitlines() == ['error: the following arguments are required: --seed']


class TestErrorsAreTyped:

    def test_field_errors_under_the_root(self):
        for cls in (InterlockError, LimitError):
            assert issubclass(cls, ProgramError)
        assert issubclass(SimulationError, NVCoreError)
        assert issubclass(NotArmedError, NVCoreError)
