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
The experiment design of the localisation: the information of a block, the program chosen.

The information of the normal approximation is checked against a Monte-Carlo estimate of the
exact histogram's (the filter's likelihood, :func:`nv_core.photons.log_count_probabilities`,
on histograms drawn by :func:`nv_core.photons.sample_histogram`), and against its analytic
limits; the choices against what a posterior needs: short taus while it is wide, long taus
or the target once narrow, a tau that tells apart two aliases of a stage.
"""

import math
import time

import numpy as np
from nv_core.angle_table import load_default_angle_table
from nv_core.closed_loop import LoopConfig, LoopController
from nv_core.closed_loop.design import (block_information_nats, block_shots, choose_program,
                                        coarse_posterior, information_nats)
from nv_core.errors import OptionError
from nv_core.photons import count_probabilities, log_count_probabilities, sample_histogram
from nv_core.response import response
from nv_core.transduction import qubit_frequency_rad_s
import pytest
import scipy.optimize
from scipy.special import logsumexp


def target_d10(shots=1000):
    """Return the shipped QSP d = 10 program at t = 3 T2*."""
    return load_default_angle_table().lookup(10, 3.0).program(shots=shots)


@pytest.fixture(scope='module')
def controller():
    """Return a controller of the d = 10 target (1000 shots), its design's candidates."""
    return LoopController(LoopConfig(target=target_d10()))


def monte_carlo_nats(z, w, shots, rng, samples):
    """Return the exact histogram's I(h; T) by Monte Carlo, and its standard error."""
    k_max = 12
    log_p = log_count_probabilities(z, k_max)                  # (points, k)
    log_w = np.log(w)
    values = np.empty(samples)
    for s in range(samples):
        j = rng.choice(z.size, p=w)
        h = sample_histogram(float(z[j]), shots, rng)
        ll = log_p[:, :h.size] @ h
        values[s] = ll[j] - logsumexp(ll + log_w)
    return values.mean(), values.std() / math.sqrt(samples)


def per_shot_nats(z, w):
    """Return the exact information of one shot, sum_j w_j KL(P(.|z_j) || P(.))."""
    p = count_probabilities(z, 12)
    marginal = w @ p
    return float(np.sum(w[:, None] * p * np.log(p / marginal)))


# ----------------------------------------------------------------------------- information
class TestInformation:

    @pytest.mark.parametrize('z, w, shots', [
        pytest.param([-0.8, 0.8], [0.5, 0.5], 20_000, id='two-points-saturating'),
        pytest.param([-0.9, -0.3, 0.2, 0.7], [0.1, 0.4, 0.3, 0.2], 5000, id='four-points'),
        pytest.param([-0.8, 0.8], [0.5, 0.5], 1000, id='one-batch'),
    ])
    def test_against_monte_carlo(self, z, w, shots):
        z, w = np.array(z), np.array(w)
        mc, err = monte_carlo_nats(z, w, shots, np.random.default_rng(7), 1500)
        approx = block_information_nats(z, w, shots)
        assert abs(approx - mc) < 3.0 * err + 0.01 * mc

    def test_saturates_at_the_entropy_of_the_points(self):
        z, w = np.array([-0.8, 0.8]), np.array([0.3, 0.7])
        entropy = -float(np.sum(w * np.log(w)))
        np.testing.assert_allclose(block_information_nats(z, w, 10**6), entropy, rtol=1e-6)
        assert block_information_nats(z, w, 1000) < block_information_nats(z, w, 10_000) \
            < entropy

    def test_no_information_where_z_is_one_value(self):
        # Two aliases: the same z at both points, whatever the shots.
        assert block_information_nats(np.array([0.3, 0.3]), np.array([0.5, 0.5]),
                                      10**6) == pytest.approx(0.0, abs=1e-12)

    def test_the_per_shot_bound_for_a_weak_block_far_below_it_for_a_strong_one(self):
        # N x the exact per-shot information: reached where the block learns little (z
        # spread 0.2, 2000 shots: N F_z Var z ~ 0.01), far off where it saturates.
        z, w = np.linspace(-0.1, 0.1, 7), np.full(7, 1.0 / 7.0)
        np.testing.assert_allclose(block_information_nats(z, w, 2000),
                                   2000 * per_shot_nats(z, w), rtol=0.02)
        z = np.linspace(-0.9, 0.9, 7)
        assert block_information_nats(z, w, 100_000) < 0.2 * 100_000 * per_shot_nats(z, w)

    def test_vectorised_over_programs_as_one_by_one(self):
        rng = np.random.default_rng(3)
        z = np.clip(rng.normal(0.0, 0.5, (3, 200)), -1.0, 1.0)
        w = rng.random(200)
        shots = np.array([1000.0, 20_000.0, 300_000.0])
        together = information_nats(z, w, shots)
        alone = [block_information_nats(z[i], w, int(shots[i])) for i in range(3)]
        # One z grid for all programs (the finest any needs): the same to its discretisation.
        np.testing.assert_allclose(together, alone, rtol=2e-3)

    def test_about_a_label(self):
        # Two groups of points with z apart: the label is learnt (up to its entropy) while
        # the spread of z within a group is not counted.
        z = np.array([-0.9, -0.3, 0.3, 0.9])          # 20 sigma apart at 1e6 shots
        w = np.full(4, 0.25)
        about_label = information_nats(z, w, 10**6, labels=np.array([0, 0, 1, 1]))[0]
        about_t = information_nats(z, w, 10**6)[0]
        np.testing.assert_allclose(about_label, math.log(2.0), rtol=1e-6)
        np.testing.assert_allclose(about_t, math.log(4.0), rtol=1e-3)

    def test_coarse_posterior_keeps_mass_and_mean(self):
        x = np.linspace(295.0, 315.0, 16_384)
        m = np.exp(-0.5 * ((x - 301.0) / 4.0) ** 2)
        xs, ms = coarse_posterior(x, m, 1024)
        assert xs.size <= 1024
        np.testing.assert_allclose(ms.sum(), 1.0)
        np.testing.assert_allclose(np.dot(xs, ms), np.dot(x, m) / m.sum(), rtol=1e-12)


class TestInformationErrors:

    def test_shapes(self):
        with pytest.raises(OptionError):
            information_nats(np.zeros((2, 5)), np.ones(4), 1000)

    def test_shots(self):
        with pytest.raises(OptionError):
            block_information_nats(np.zeros(3), np.ones(3), 0)

    def test_masses(self):
        with pytest.raises(OptionError):
            choose_program(np.arange(3.0), np.zeros(3), [target_d10()])


# ----------------------------------------------------------------------------- choice
def gaussian(centre_k, sd_k, points=1024):
    """Return a Gaussian posterior (x, mass) on points +- 6 sd around ``centre_k``."""
    x = np.linspace(centre_k - 6.0 * sd_k, centre_k + 6.0 * sd_k, points)
    m = np.exp(-0.5 * ((x - centre_k) / sd_k) ** 2)
    return x, m / m.sum()


class TestChoice:

    def test_block_is_the_batches_until_the_horizon(self):
        prog = target_d10()
        batch = prog.shots * prog.cycle_time_s
        assert block_shots(prog, 0.0) == prog.shots
        assert block_shots(prog, 2.5 * batch) == 3 * prog.shots

    def test_wide_posterior_short_tau_narrow_posterior_long(self, controller):
        picks = []
        for sd in (3.0, 0.3, 0.03):
            x, m = gaussian(305.0, sd)
            choice = choose_program(x, m, controller.design_candidates(305.0),
                                    horizon_s=0.2)
            picks.append(choice.best.program)
        taus = [p.tau_s if p.protocol == 'ramsey' else math.inf for p in picks]
        assert taus[0] < taus[1] <= taus[2]
        # Wide (sd 3 K): a fringe period (2 W) of the order of the sd, far from the
        # longest stage (the information of a block prefers a few fringes over the
        # posterior to one: the next choices tell them apart).
        assert 2.0 * controller.width(picks[0]) > 3.0
        assert taus[0] < 0.25 * controller.design_taus[-1]
        # Narrow: the longest Ramsey or the target.
        assert taus[2] >= controller.design_taus[-1]

    def test_flat_prior_one_batch_picks_a_window_over_the_prior(self, controller):
        x = np.linspace(295.0, 315.0, 1024)
        choice = choose_program(x, np.ones(x.size), controller.design_candidates(305.0),
                                horizon_s=0.0)
        assert choice.best.program.protocol == 'ramsey'
        assert controller.width(choice.best.program) > 10.0

    def test_two_aliases_of_a_stage_are_told_apart(self, controller):
        # Modes one fringe period of ladder stage 3 apart: stage 3 (and every stage 2^j
        # longer) sees them alike; the chosen tau sees them differently.
        stage = controller.stage_at(3, 305.0)
        omega0 = qubit_frequency_rad_s(305.0)
        period = scipy.optimize.brentq(
            lambda d: abs(qubit_frequency_rad_s(305.0 + d) - omega0) * stage.tau_s
            - 2.0 * math.pi, 0.5, 9.0)
        x1, m1 = gaussian(305.0, 0.01, 256)
        x2, m2 = gaussian(305.0 + period, 0.01, 256)
        x, m = np.concatenate((x1, x2)), np.concatenate((0.9 * m1, 0.1 * m2))
        z_stage = response(stage, np.array([305.0, 305.0 + period])).z
        assert abs(z_stage[0] - z_stage[1]) < 0.1
        choice = choose_program(x, m, controller.design_candidates(305.0), horizon_s=0.2,
                                labels=lambda p: (p > 305.0 + 0.5 * period).astype(int))
        best = choice.best.program
        z_best = response(best, np.array([305.0, 305.0 + period])).z
        assert abs(z_best[0] - z_best[1]) > 0.5
        assert choice.best.information_nats > 0.5 * -(0.9 * math.log(0.9)
                                                      + 0.1 * math.log(0.1))

    def test_speed(self, controller):
        # ~ 5-8 ms of CPU for the 14 default candidates on a 1024-point posterior; a loose
        # bound here (process time: a shared machine's load does not count, its caches do).
        x, m = gaussian(303.0, 1.0)
        choose_program(x, m, controller.design_candidates(303.0), horizon_s=0.2)
        start = time.process_time()
        for _ in range(5):
            choose_program(x, m, controller.design_candidates(303.0), horizon_s=0.2)
        assert (time.process_time() - start) / 5 < 0.03
