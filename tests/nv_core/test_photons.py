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
Tests of nv_core.photons: exact sampling of count histograms and their likelihood.

Statistical tests use seeded generators and 5-sigma (or p > 1e-6) acceptance, so each has a
false-alarm probability below ~1e-6 for a correct sampler; the seeds make them deterministic.
"""

import math

import numpy as np
from nv_core import photons
from nv_core.errors import NVCoreError
from nv_core.parameters import DEFAULT_PARAMETERS, NVParameters
from nv_core.photons import (count_probabilities, fisher_photon_exact, fisher_photon_poisson,
                             HistogramError, poisson_pmf, ReadoutError)
from nv_core.programs import ramsey
from nv_core.response import response
import pytest
from scipy.stats import chi2

N0 = DEFAULT_PARAMETERS.n0_photons
N1 = DEFAULT_PARAMETERS.n1_photons
NBAR0 = DEFAULT_PARAMETERS.nbar0_photons
CONTRAST = DEFAULT_PARAMETERS.contrast


def pois(k, m):
    """Poisson pmf from the definition, with math.factorial."""
    return math.exp(-m) * m ** k / math.factorial(k)


def first_order_ratio(z, a, b):
    """
    F_exact / F_Poisson - 1 to first order in the photon means a = n0, b = n1.

    Expanding the k = 0, 1, 2 terms of sum_k (dP_k)^2 / P_k with p = (1 + z)/2, q = 1 - p,
    m = p a + q b, s2 = p a^2 + q b^2 gives m - 2 (a + b) + s2 / m + m (a + b)^2 / (2 s2).
    """
    p = 0.5 * (1.0 + z)
    q = 1.0 - p
    m = p * a + q * b
    s2 = p * a * a + q * b * b
    return m - 2.0 * (a + b) + s2 / m + m * (a + b) ** 2 / (2.0 * s2)


def exact_moments(z, params=DEFAULT_PARAMETERS):
    """Mean, variance and fourth central moment of the exact mixture, from its pmf."""
    k = np.arange(40, dtype=float)
    p = count_probabilities(z, 39, params)
    mean = np.dot(k, p)
    var = np.dot((k - mean) ** 2, p)
    mu4 = np.dot((k - mean) ** 4, p)
    return mean, var, mu4


def poisson_moments(z, params=DEFAULT_PARAMETERS):
    """Mean, variance and fourth central moment of Pois(n̄0 (1 + C z))."""
    m = params.nbar0_photons * (1.0 + params.contrast * z)
    return m, m, m + 3.0 * m ** 2


def g_test_pvalue(hist, prob_full, lump_from):
    """G-test p-value of a histogram against probabilities, bins >= lump_from lumped."""
    observed = np.zeros(lump_from + 1)
    h = np.asarray(hist, dtype=float)
    observed[:min(h.size, lump_from)] = h[:lump_from]
    observed[lump_from] = h[lump_from:].sum()
    expected = np.empty(lump_from + 1)
    expected[:lump_from] = prob_full[:lump_from]
    expected[lump_from] = 1.0 - prob_full[:lump_from].sum()
    expected *= h.sum()
    mask = observed > 0
    g = 2.0 * np.sum(observed[mask] * np.log(observed[mask] / expected[mask]))
    return float(chi2.sf(g, lump_from))


class TestSampleHistogram:
    """Shape, exactness and statistics of :func:`sample_histogram`."""

    @pytest.mark.parametrize('model', ['exact', 'poisson'])
    @pytest.mark.parametrize('shots', [
        pytest.param(1, id='one'),
        pytest.param(1000, id='1e3'),
        pytest.param(10 ** 9, id='1e9'),
    ])
    def test_counts_all_shots(self, shots, model):
        h = photons.sample_histogram(0.2, shots, np.random.default_rng(1), model=model)
        assert h.dtype == np.int64
        assert h.ndim == 1
        assert int(h.sum()) == shots
        assert h[-1] > 0

    def test_zero_shots_give_single_empty_bin(self):
        h = photons.sample_histogram(0.0, 0, np.random.default_rng(0))
        np.testing.assert_array_equal(h, [0])

    def test_seeded_reproducible(self):
        a = photons.sample_histogram(-0.3, 10 ** 6, np.random.default_rng(7))
        b = photons.sample_histogram(-0.3, 10 ** 6, np.random.default_rng(7))
        np.testing.assert_array_equal(a, b)

    @pytest.mark.parametrize('z', [
        pytest.param(1.0, id='bright'),
        pytest.param(-1.0, id='dark'),
    ])
    def test_pole_is_a_pure_poisson(self, z):
        # At z = +-1 the mixture collapses to Pois(n0) or Pois(n1).
        shots = 10 ** 8
        mean = N0 if z > 0 else N1
        h = photons.sample_histogram(z, shots, np.random.default_rng(3))
        sigma = math.sqrt(mean / shots)
        assert abs(photons.histogram_mean(h) - mean) < 5.0 * sigma

    @pytest.mark.parametrize('model, moments', [
        pytest.param('exact', exact_moments, id='exact'),
        pytest.param('poisson', poisson_moments, id='poisson'),
    ])
    @pytest.mark.parametrize('z', [-0.7, 0.0, 0.45])
    def test_mean_and_variance(self, z, model, moments):
        # Sample mean within 5 sigma = 5 sqrt(var / N); sample variance within
        # 5 sqrt((mu4 - var^2) / N) (large-N standard error of the variance).
        shots = 10 ** 9
        h = photons.sample_histogram(z, shots, np.random.default_rng(11), model=model)
        mean, var, mu4 = moments(z)
        np.testing.assert_allclose(mean, NBAR0 * (1.0 + CONTRAST * z), rtol=1e-12)
        assert abs(photons.histogram_mean(h) - mean) < 5.0 * math.sqrt(var / shots)
        assert abs(photons.histogram_variance(h) - var) < 5.0 * math.sqrt(
            (mu4 - var ** 2) / shots)

    def test_exact_variance_excess_is_resolved(self):
        # The mixture's variance exceeds the Poisson one by p0 p1 (n0 - n1)^2 = 2.5e-5 at z = 0
        # (0.1 % of n̄). With 1e12 shots the standard error of the variance is 1.6e-7, so the
        # exact sampler matches the mixture within 5 sigma and is > 100 sigma from Poisson.
        shots = 10 ** 12
        h = photons.sample_histogram(0.0, shots, np.random.default_rng(5))
        mean, var, mu4 = exact_moments(0.0)
        np.testing.assert_allclose(var - mean, 0.25 * (N0 - N1) ** 2, rtol=1e-10)
        se = math.sqrt((mu4 - var ** 2) / shots)
        v = photons.histogram_variance(h)
        assert abs(v - var) < 5.0 * se
        assert abs(v - mean) > 100.0 * se

    @pytest.mark.parametrize('z', [-0.5, 0.0, 0.8])
    def test_exact_model_matches_count_probabilities(self, z):
        # G-test (asymptotically chi-square) against the exact mixture with 1e10 shots,
        # bins k >= 5 lumped (expected count there ~ 1).
        shots = 10 ** 10
        h = photons.sample_histogram(z, shots, np.random.default_rng(21))
        assert g_test_pvalue(h, count_probabilities(z, 10), 5) > 1e-6

    def test_exact_sample_rejects_poisson_hypothesis(self):
        # The same test rejects the Poisson approximation: P(k = 2) differs by ~4 %.
        shots = 10 ** 10
        h = photons.sample_histogram(0.0, shots, np.random.default_rng(21))
        prob = poisson_pmf(np.arange(11), NBAR0)
        assert g_test_pvalue(h, prob, 5) < 1e-12

    @pytest.mark.parametrize('z', [-0.5, 0.3])
    def test_poisson_model_matches_poisson_pmf(self, z):
        shots = 10 ** 10
        h = photons.sample_histogram(z, shots, np.random.default_rng(22), model='poisson')
        prob = poisson_pmf(np.arange(11), NBAR0 * (1.0 + CONTRAST * z))
        assert g_test_pvalue(h, prob, 5) > 1e-6

    def test_bright_dark_split_is_binomial(self):
        # With n1 = 0 a shot with photons is necessarily bright: P(k > 0) = p0 (1 - e^-n0).
        params = DEFAULT_PARAMETERS.replace(n0_photons=2.0, n1_photons=0.0)
        shots, z = 10 ** 8, 0.2
        h = photons.sample_histogram(z, shots, np.random.default_rng(4), params)
        p = 0.5 * (1.0 + z) * (1.0 - math.exp(-2.0))
        frac = 1.0 - h[0] / shots
        assert abs(frac - p) < 5.0 * math.sqrt(p * (1.0 - p) / shots)


class TestHistogramStatistics:
    """Hand-computed statistics of small histograms."""

    @pytest.mark.parametrize('hist, shots, photons_, mean', [
        pytest.param([5], 5, 0, 0.0, id='no-photons'),
        pytest.param([2, 3, 1], 6, 5, 5.0 / 6.0, id='small'),
        pytest.param(np.array([0.0, 4.0]), 4, 4, 1.0, id='integral-floats'),
        pytest.param([0, 0, 0, 2], 2, 6, 3.0, id='leading-zeros'),
    ])
    def test_totals_and_mean(self, hist, shots, photons_, mean):
        assert photons.total_shots(hist) == shots
        assert photons.total_photons(hist) == photons_
        np.testing.assert_allclose(photons.histogram_mean(hist), mean, rtol=1e-15)

    def test_variance(self):
        # Counts 0, 0, 1, 1, 1, 2: mean 5/6, variance 17/36.
        np.testing.assert_allclose(photons.histogram_variance([2, 3, 1]), 17.0 / 36.0,
                                   rtol=1e-14)

    def test_validate_returns_int64_copy(self):
        h = photons.validate_histogram([1.0, 2.0, 3.0])
        assert h.dtype == np.int64
        np.testing.assert_array_equal(h, [1, 2, 3])


class TestProbabilities:
    """Log pmf helpers and the readout Fisher information."""

    def test_log_poisson_pmf_matches_poisson_pmf(self):
        k = np.arange(30)
        for mean in (0.0, 0.02, 0.5, 3.0):
            expected = np.log(poisson_pmf(k, mean)) if mean > 0 else np.where(k == 0, 0.0,
                                                                              -np.inf)
            np.testing.assert_allclose(photons.log_poisson_pmf(k, mean), expected, rtol=1e-12)

    def test_log_poisson_pmf_no_underflow(self):
        # Pois(200; 0.03) ~ 1e-680 underflows; its log does not.
        expected = 200 * math.log(0.03) - 0.03 - math.lgamma(201)
        np.testing.assert_allclose(photons.log_poisson_pmf(200, 0.03), expected, rtol=1e-14)

    @pytest.mark.parametrize('z', [-1.0, -0.4, 0.0, 0.9, 1.0])
    def test_log_probabilities_exact(self, z):
        np.testing.assert_allclose(
            np.exp(photons.log_count_probabilities(z, 12)), count_probabilities(z, 12),
            rtol=1e-12)

    def test_count_probabilities_poisson(self):
        z = np.array([-0.2, 0.6])
        np.testing.assert_allclose(
            photons.count_probabilities(z, 6, model='poisson'),
            poisson_pmf(np.arange(7), NBAR0 * (1.0 + CONTRAST * z)[:, None]), rtol=1e-14)

    @pytest.mark.parametrize('z', [-0.9, 0.0, 0.5])
    def test_fisher_z_exact_is_direct_sum(self, z):
        k = np.arange(20)
        pois0 = np.array([math.exp(-N0) * N0 ** j / math.factorial(j) for j in k])
        pois1 = np.array([math.exp(-N1) * N1 ** j / math.factorial(j) for j in k])
        p = 0.5 * (1 + z) * pois0 + 0.5 * (1 - z) * pois1
        dp = 0.5 * (pois0 - pois1)
        np.testing.assert_allclose(photons.fisher_information_z(z), np.sum(dp ** 2 / p),
                                   rtol=1e-12)
        np.testing.assert_allclose(photons.fisher_information_z(z),
                                   fisher_photon_exact(z, 1.0), rtol=1e-14)

    def test_fisher_z_poisson(self):
        z = np.linspace(-0.9, 0.9, 7)
        np.testing.assert_allclose(photons.fisher_information_z(z, model='poisson'),
                                   (NBAR0 * CONTRAST) ** 2 / (NBAR0 * (1 + CONTRAST * z)),
                                   rtol=1e-14)


class TestMeanPhotons:
    """Eqs. nbar, nbar0-C: n̄(z) = n0 p0 + n1 p1 = n̄0 (1 + C z), n̄0 = (n0 + n1) / 2."""

    def test_paper_constants(self):
        # n0 = 0.03, n1 = 0.02 give n̄0 = 0.025 and C = 0.20.
        np.testing.assert_allclose([NBAR0, CONTRAST], [0.025, 0.2], rtol=1e-14)

    @pytest.mark.parametrize('z', [-1.0, -0.2, 0.0, 0.6, 1.0])
    def test_mean_photons(self, z):
        p0 = 0.5 * (1 + z)
        np.testing.assert_allclose(photons.mean_photons(z), N0 * p0 + N1 * (1 - p0), rtol=1e-14)
        np.testing.assert_allclose(photons.mean_photons(z), NBAR0 * (1 + CONTRAST * z),
                                   rtol=1e-14)

    def test_at_zero_is_nbar0(self):
        assert photons.mean_photons(0.0) == DEFAULT_PARAMETERS.nbar0_photons

    @pytest.mark.parametrize('model', ['exact', 'poisson'])
    def test_is_the_mean_of_both_models(self, model):
        z = np.array([-0.8, 0.1, 0.7])
        prob = count_probabilities(z, 30, model=model)
        np.testing.assert_allclose(prob @ np.arange(31), photons.mean_photons(z), rtol=1e-13)

    def test_rounding_outside_the_interval_is_clipped(self):
        z = np.array([1.0 + 1e-15, -1.0 - 1e-13])
        np.testing.assert_allclose(photons.mean_photons(z), [N0, N1], rtol=1e-15)


class TestCountProbabilities:
    """The exact spin-projection mixture and its Poisson approximation."""

    @pytest.mark.parametrize('z', [-1.0, -0.5, 0.0, 0.3, 1.0])
    def test_exact_mixture(self, z):
        p0 = 0.5 * (1 + z)
        expected = [p0 * pois(k, N0) + (1 - p0) * pois(k, N1) for k in range(8)]
        np.testing.assert_allclose(count_probabilities(z, 7), expected, rtol=1e-13)

    @pytest.mark.parametrize('model', ['exact', 'poisson'])
    @pytest.mark.parametrize('scale', [
        pytest.param(1.0, id='paper-means'),
        pytest.param(100.0, id='bright-means'),
    ])
    def test_sums_to_one_at_default_cutoff(self, model, scale):
        # The default k_max (photon_cutoff) leaves less than 1e-18 per bin beyond it.
        params = DEFAULT_PARAMETERS.replace(n0_photons=N0 * scale, n1_photons=N1 * scale)
        prob = count_probabilities(np.array([-1.0, -0.4, 0.0, 0.9, 1.0]), params=params,
                                   model=model)
        assert prob.shape == (5, photons.photon_cutoff(params) + 1)
        np.testing.assert_allclose(prob.sum(axis=-1), 1.0, rtol=0, atol=1e-15)

    def test_cutoff_of_paper_means(self):
        k = photons.photon_cutoff()
        assert pois(k - 1, N0) <= 1e-18 < pois(k - 2, N0)

    def test_poisson_pmf_at_zero_mean(self):
        np.testing.assert_array_equal(poisson_pmf(np.arange(4), 0.0), [1, 0, 0, 0])

    @pytest.mark.parametrize('z', [-0.6, 0.0, 0.5])
    def test_poisson_approximation_limit(self, z):
        # The mixture is E[Pois(k; N)] with N = n0 or n1, of mean n̄ and variance
        # s2 = p0 p1 (n0 - n1)^2, so P_exact - P_Poisson = (s2 / 2) d2Pois/dm2 + O(delta^3),
        # delta = n0 - n1: the Poisson approximation is the limit of vanishing contrast.
        nbar0, k = 0.025, np.arange(6)
        p0 = 0.5 * (1 + z)
        errors = []
        for delta in (4e-3, 2e-3, 1e-3):
            params = DEFAULT_PARAMETERS.replace(n0_photons=nbar0 + delta / 2,
                                                n1_photons=nbar0 - delta / 2)
            diff = (count_probabilities(z, 5, params)
                    - count_probabilities(z, 5, params, model='poisson'))
            m = float(photons.mean_photons(z, params))
            second = poisson_pmf(k, m) * (((k - m) / m) ** 2 - k / m ** 2)
            leading = 0.5 * p0 * (1 - p0) * delta ** 2 * second
            # Measured remainder: below 1.3e-3 of the leading term's largest entry.
            np.testing.assert_allclose(diff, leading, rtol=0,
                                       atol=2e-3 * np.max(np.abs(leading)))
            errors.append(np.max(np.abs(diff - leading)))
        # The remainder is third order (fourth at z = 0): halving delta divides it by >= 8.
        assert errors[0] / errors[1] > 7.5 and errors[1] / errors[2] > 7.5


class TestPhotonFisherPoisson:
    """Eq. FCph: F_ph = (n̄0 C z')^2 / n̄; Eq. eta-photon: n̄0 C^2 z'^2 at z = 0."""

    @pytest.mark.parametrize('z, dz', [(0.0, 10.0), (0.4, -7.0), (-0.8, 1.5)])
    def test_formula(self, z, dz):
        np.testing.assert_allclose(fisher_photon_poisson(z, dz),
                                   (NBAR0 * CONTRAST * dz) ** 2 / (NBAR0 * (1 + CONTRAST * z)),
                                   rtol=1e-14)

    def test_at_zero_crossing(self):
        # At z = 0: F_ph = n̄0 C^2 z'^2.
        np.testing.assert_allclose(fisher_photon_poisson(0.0, 10.27),
                                   NBAR0 * CONTRAST ** 2 * 10.27 ** 2, rtol=1e-14)

    def test_is_fisher_z_times_slope_squared(self):
        z = np.array([-0.3, 0.0, 0.8])
        np.testing.assert_allclose(fisher_photon_poisson(z, 3.0),
                                   9.0 * photons.fisher_information_z(z, model='poisson'),
                                   rtol=1e-15)

    def test_eta_photon_at_the_ramsey_working_point(self):
        # Eq. eta-photon: near z = 0, F_ph ~ n̄0 C^2 (dz/dT)^2. Ramsey at t = T2* with the
        # readout phase -pi/2 works at z ~ 0 (the paper's chi = 10.27 /K); there the Poisson
        # form equals it up to the factor 1 / (1 + C z) and the exact mixture is 9.2e-4 lower.
        res = response(ramsey(2e-6, -math.pi / 2), DEFAULT_PARAMETERS.t_target_k)
        z, dz = float(res.z), float(res.dz_dt_per_k)
        assert abs(z) < 1e-3
        np.testing.assert_allclose(abs(dz), 10.27, atol=5e-3)
        paper = NBAR0 * CONTRAST ** 2 * dz ** 2
        np.testing.assert_allclose(fisher_photon_poisson(z, dz), paper / (1 + CONTRAST * z),
                                   rtol=1e-14)
        np.testing.assert_allclose(fisher_photon_poisson(z, dz), paper, rtol=CONTRAST * 1e-3)
        np.testing.assert_allclose(fisher_photon_exact(z, dz) / paper, 1 - 9.22e-4, atol=2e-4)


class TestPhotonFisherExact:
    """Exact spin-projection mixture: F = sum_k (dP(k)/dT)^2 / P(k)."""

    @pytest.mark.parametrize('z', [-0.9, 0.0, 0.5, 1.0])
    def test_direct_sum(self, z):
        dz = 7.5
        p0 = 0.5 * (1 + z)
        total = 0.0
        for k in range(25):
            prob = p0 * pois(k, N0) + (1 - p0) * pois(k, N1)
            dprob = 0.5 * dz * (pois(k, N0) - pois(k, N1))
            total += dprob ** 2 / prob
        np.testing.assert_allclose(fisher_photon_exact(z, dz), total, rtol=1e-12)

    def test_cutoff_converged(self):
        kmax = photons.photon_cutoff()
        np.testing.assert_allclose(fisher_photon_exact(0.2, 3.0, k_max=kmax),
                                   fisher_photon_exact(0.2, 3.0, k_max=60), rtol=1e-15)

    def test_broadcasts_z_with_slope(self):
        z = np.array([[0.0], [0.5]])
        dz = np.array([1.0, 2.0, 3.0])
        out = fisher_photon_exact(z, dz)
        assert out.shape == (2, 3)
        np.testing.assert_allclose(out[1, 2], fisher_photon_exact(0.5, 3.0), rtol=1e-15)

    @pytest.mark.parametrize('z', [-0.9, -0.5, 0.0, 0.5, 0.9])
    @pytest.mark.parametrize('scale', [
        pytest.param(1.0, id='paper-means'),
        pytest.param(0.1, id='dimmer'),
        pytest.param(0.01, id='dimmest'),
    ])
    def test_close_to_poisson_for_small_means(self, z, scale):
        # F_exact / F_Poisson - 1 is first order in the means (-9.2e-4 at the paper's
        # n0 = 0.03, n1 = 0.02 and z = 0); the remainder is below 1e-3 (n0 + n1)^2
        # (measured ~5e-4 (n0 + n1)^2 at every z and scale).
        a, b = N0 * scale, N1 * scale
        params = DEFAULT_PARAMETERS.replace(n0_photons=a, n1_photons=b)
        ratio = fisher_photon_exact(z, 1.0, params) / fisher_photon_poisson(z, 1.0, params)
        np.testing.assert_allclose(ratio - 1.0, first_order_ratio(z, a, b),
                                   rtol=0, atol=1e-3 * (a + b) ** 2)

    def test_paper_means_differ_by_under_one_permille(self):
        ratio = fisher_photon_exact(0.0, 1.0) / fisher_photon_poisson(0.0, 1.0)
        np.testing.assert_allclose(ratio, 1 - 9.22e-4, atol=5e-6)

    def test_bright_dark_limit(self):
        # With n1 = 0 and n0 -> large, a single shot reveals the projection: F -> z'^2/(1-z^2).
        params = DEFAULT_PARAMETERS.replace(n0_photons=60.0, n1_photons=0.0)
        np.testing.assert_allclose(fisher_photon_exact(0.3, 2.0, params, k_max=200),
                                   2.0 ** 2 / (1 - 0.3 ** 2), rtol=1e-12)


class TestLogLikelihood:
    """:func:`log_likelihood` against direct sums, at the poles, vectorised over T."""

    HIST = np.array([9700, 280, 18, 2])

    def test_direct_sum_exact(self):
        z = np.linspace(-0.9, 0.9, 12).reshape(3, 4)
        expected = (self.HIST * np.log(count_probabilities(z, 3))).sum(axis=-1)
        out = photons.log_likelihood(self.HIST, z)
        assert out.shape == (3, 4)
        np.testing.assert_allclose(out, expected, rtol=1e-12)

    def test_direct_sum_poisson(self):
        z = np.linspace(-0.9, 0.9, 5)
        nbar = NBAR0 * (1 + CONTRAST * z)
        expected = (self.HIST * np.log(poisson_pmf(np.arange(4), nbar[:, None]))).sum(-1)
        np.testing.assert_allclose(photons.log_likelihood(self.HIST, z, model='poisson'),
                                   expected, rtol=1e-12)

    def test_scalar_z_gives_scalar(self):
        assert np.shape(photons.log_likelihood(self.HIST, 0.1)) == ()

    @pytest.mark.parametrize('z, mean', [
        pytest.param(1.0, N0, id='bright'),
        pytest.param(-1.0, N1, id='dark'),
    ])
    def test_finite_and_exact_at_poles(self, z, mean):
        k = np.arange(4)
        expected = np.sum(self.HIST * (k * math.log(mean) - mean
                                       - np.array([math.lgamma(j + 1) for j in k])))
        out = photons.log_likelihood(self.HIST, z)
        assert np.isfinite(out)
        np.testing.assert_allclose(out, expected, rtol=1e-13)

    def test_impossible_count_is_minus_infinity(self):
        # With n1 = 0 a dark spin gives no photons: one photon at z = -1 is impossible.
        params = DEFAULT_PARAMETERS.replace(n1_photons=0.0)
        assert photons.log_likelihood([10, 1], -1.0, params) == -np.inf
        np.testing.assert_allclose(photons.log_likelihood([10], -1.0, params), 0.0, atol=0)

    def test_vectorised_over_temperature(self):
        temps = np.linspace(304.9, 305.1, 41)
        prog = ramsey(2e-6, 0.3)
        z = response(prog, temps).z
        out = photons.log_likelihood(self.HIST, z)
        loop = [float(photons.log_likelihood(self.HIST, float(zi))) for zi in z]
        assert out.shape == temps.shape
        np.testing.assert_allclose(out, loop, rtol=1e-13)

    @pytest.mark.parametrize('model', ['exact', 'poisson'])
    def test_score_is_derivative(self, model):
        h = np.array([970000, 28000, 1900, 90, 10])
        z, eps = 0.2, 1e-6
        numeric = (photons.log_likelihood(h, z + eps, model=model)
                   - photons.log_likelihood(h, z - eps, model=model)) / (2 * eps)
        np.testing.assert_allclose(photons.score_z(h, z, model=model), numeric, rtol=1e-6)


class TestMaximumLikelihood:
    """The likelihood maximum recovers z within its Cramér-Rao error 1 / sqrt(N F_z)."""

    @pytest.mark.parametrize('model', ['exact', 'poisson'])
    @pytest.mark.parametrize('z_true', [-0.4, 0.0, 0.6])
    def test_grid_maximum_within_crb(self, z_true, model):
        shots = 10 ** 9
        h = photons.sample_histogram(z_true, shots, np.random.default_rng(31), model=model)
        grid = np.linspace(-1.0, 1.0, 400001)
        ll = photons.log_likelihood(h, grid, model=model)
        z_grid = grid[int(np.argmax(ll))]
        sigma = 1.0 / math.sqrt(shots * float(photons.fisher_information_z(z_true,
                                                                           model=model)))
        assert abs(z_grid - z_true) < 5.0 * sigma
        z_hat, err = photons.estimate_z(h, model=model)
        assert abs(z_hat - z_grid) <= 5e-6          # grid step
        np.testing.assert_allclose(err, sigma, rtol=1e-3)

    @pytest.mark.parametrize('model', ['exact', 'poisson'])
    def test_spread_of_estimates_is_crb(self, model):
        # 400 replicate batches of 1e6 shots: the standard deviation of z_hat equals the CRB
        # within 5 x its relative standard error 1 / sqrt(2 (n - 1)) = 3.5 %; this checks the
        # Fisher information sum_k (dP/dz)^2 / P itself.
        rng = np.random.default_rng(41)
        shots, z_true, n = 10 ** 6, 0.1, 400
        est = np.array([photons.estimate_z(photons.sample_histogram(z_true, shots, rng,
                                                                    model=model),
                                           model=model)[0] for _ in range(n)])
        sigma = 1.0 / math.sqrt(shots * float(photons.fisher_information_z(z_true,
                                                                           model=model)))
        assert abs(est.mean() - z_true) < 5.0 * sigma / math.sqrt(n)
        assert abs(est.std(ddof=1) / sigma - 1.0) < 5.0 / math.sqrt(2.0 * (n - 1))

    def test_boundary_estimate(self):
        # All shots dark with n1 = 0 and no photons at all: the likelihood increases towards
        # z = -1 (no photons is most likely for the dark state).
        params = DEFAULT_PARAMETERS.replace(n1_photons=0.0)
        z_hat, _ = photons.estimate_z([1000], params)
        assert z_hat == -1.0


class TestHistogramErrors:
    """Each malformed histogram raises HistogramError with the reason."""

    def test_is_nvcore_and_value_error(self):
        assert issubclass(HistogramError, NVCoreError)
        assert issubclass(HistogramError, ValueError)

    def test_negative(self):
        with pytest.raises(HistogramError, match='negative'):
            photons.validate_histogram([3, -1, 0])

    def test_non_integer(self):
        with pytest.raises(HistogramError, match='non-integer'):
            photons.validate_histogram([3.0, 1.5])

    def test_nan(self):
        with pytest.raises(HistogramError, match='NaN'):
            photons.validate_histogram([3.0, float('nan')])

    def test_infinite(self):
        with pytest.raises(HistogramError, match='infinite'):
            photons.validate_histogram([3.0, float('inf')])

    def test_empty(self):
        with pytest.raises(HistogramError, match='empty'):
            photons.validate_histogram([])

    def test_two_dimensional(self):
        with pytest.raises(HistogramError, match='1-D'):
            photons.validate_histogram([[1, 2], [3, 4]])

    def test_scalar(self):
        with pytest.raises(HistogramError, match='1-D'):
            photons.validate_histogram(5)

    def test_boolean(self):
        with pytest.raises(HistogramError, match='dtype'):
            photons.validate_histogram([True, False])

    def test_strings(self):
        with pytest.raises(HistogramError, match='dtype'):
            photons.validate_histogram(['1', '2'])

    def test_unsigned_beyond_int64(self):
        # What a uint64[] message field can hold: refused, not wrapped to a negative count.
        with pytest.raises(HistogramError, match='too large for int64'):
            photons.validate_histogram(np.array([3, 2 ** 63], dtype=np.uint64))

    @pytest.mark.parametrize('dtype', [np.uint8, np.uint32, np.uint64, np.int32, np.int64])
    def test_integer_arrays_as_int64(self, dtype):
        h = photons.validate_histogram(np.array([5, 0, 2 ** 7 - 1], dtype=dtype))
        assert h.dtype == np.int64 and h.tolist() == [5, 0, 127]

    def test_mean_without_shots(self):
        with pytest.raises(HistogramError, match='without shots'):
            photons.histogram_mean([0, 0])

    def test_estimate_without_shots(self):
        with pytest.raises(HistogramError, match='without shots'):
            photons.estimate_z([0])

    def test_log_likelihood_validates(self):
        with pytest.raises(HistogramError, match='negative'):
            photons.log_likelihood([-1], 0.0)


class TestReadoutErrors:
    """Bad arguments of the sampler and the likelihood raise ReadoutError."""

    def test_is_nvcore_and_value_error(self):
        assert issubclass(ReadoutError, NVCoreError)
        assert issubclass(ReadoutError, ValueError)

    def test_z_above_one(self):
        with pytest.raises(ReadoutError, match=r'\[-1, 1\]'):
            photons.sample_histogram(1.01, 10, np.random.default_rng(0))

    def test_z_nan(self):
        with pytest.raises(ReadoutError, match='finite'):
            photons.sample_histogram(float('nan'), 10, np.random.default_rng(0))

    def test_z_array(self):
        with pytest.raises(ReadoutError, match='scalar'):
            photons.sample_histogram([0.1, 0.2], 10, np.random.default_rng(0))

    def test_negative_shots(self):
        with pytest.raises(ReadoutError, match='shots'):
            photons.sample_histogram(0.0, -1, np.random.default_rng(0))

    def test_float_shots(self):
        with pytest.raises(ReadoutError, match='shots'):
            photons.sample_histogram(0.0, 10.0, np.random.default_rng(0))

    def test_legacy_random_state(self):
        with pytest.raises(ReadoutError, match='Generator'):
            photons.sample_histogram(0.0, 10, np.random.RandomState(0))

    def test_unknown_model(self):
        with pytest.raises(ReadoutError, match='model'):
            photons.sample_histogram(0.0, 10, np.random.default_rng(0), model='gauss')

    def test_likelihood_z_out_of_range(self):
        with pytest.raises(ReadoutError, match=r'\[-1, 1\]'):
            photons.log_likelihood([10, 1], np.array([0.0, -1.5]))

    def test_likelihood_unknown_model(self):
        with pytest.raises(ReadoutError, match='model'):
            photons.log_likelihood([10, 1], 0.0, model='binomial')

    def test_z_beyond_rounding(self):
        with pytest.raises(ReadoutError, match=r'\[-1, 1\]') as info:
            photons.mean_photons(1.0 + 1e-9)
        assert info.value.field == 'z'

    def test_fisher_z_out_of_range(self):
        with pytest.raises(ReadoutError, match=r'\[-1, 1\]'):
            fisher_photon_poisson(-1.2, 1.0)

    @pytest.mark.parametrize('k_max', [
        pytest.param(-1, id='negative'),
        pytest.param(2.0, id='float'),
        pytest.param(True, id='bool'),
    ])
    def test_bad_k_max(self, k_max):
        with pytest.raises(ReadoutError, match='k_max') as info:
            count_probabilities(0.0, k_max)
        assert info.value.field == 'k_max'

    def test_params_are_validated_upstream(self):
        # Photon means come from validated NVParameters (n0 > n1 >= 0).
        with pytest.raises(NVCoreError):
            NVParameters(n0_photons=0.01, n1_photons=0.02)


class TestScalarPoissonPmf:
    """The sampler's per-bin pmf on Python floats is poisson_pmf's formula."""

    @pytest.mark.parametrize('mean', [
        pytest.param(0.0, id='zero'),
        pytest.param(0.02, id='dark'),
        pytest.param(0.03, id='bright'),
        pytest.param(0.5, id='background'),
        pytest.param(30.0, id='large'),
    ])
    def test_equals_the_array_pmf(self, mean):
        for k in range(60):
            expected = float(photons.poisson_pmf(k, mean))
            # exp() turns a rounding of its argument k log(mean) - mean - log k! into a
            # relative error of (the size of those terms) x eps.
            terms = k * abs(math.log(mean)) + mean + math.lgamma(k + 1.0) if mean else 0.0
            rtol = 1e-15 * (1.0 + terms)
            np.testing.assert_allclose(photons._scalar_poisson_pmf(k, mean), expected,
                                       rtol=rtol, atol=1e-300)
