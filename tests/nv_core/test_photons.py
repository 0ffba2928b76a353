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
from nv_core.information import count_distribution, fisher_photon_exact, poisson_pmf
from nv_core.parameters import DEFAULT_PARAMETERS, NVParameters
from nv_core.photons import HistogramError, ReadoutError
from nv_core.programs import ramsey
from nv_core.response import response
import pytest
from scipy.stats import chi2

N0 = DEFAULT_PARAMETERS.n0_photons
N1 = DEFAULT_PARAMETERS.n1_photons
NBAR0 = DEFAULT_PARAMETERS.mean_photons
CONTRAST = DEFAULT_PARAMETERS.contrast


def exact_moments(z, params=DEFAULT_PARAMETERS):
    """Mean, variance and fourth central moment of the exact mixture, from its pmf."""
    k = np.arange(40, dtype=float)
    p = count_distribution(z, params, 39)
    mean = np.dot(k, p)
    var = np.dot((k - mean) ** 2, p)
    mu4 = np.dot((k - mean) ** 4, p)
    return mean, var, mu4


def poisson_moments(z, params=DEFAULT_PARAMETERS):
    """Mean, variance and fourth central moment of Pois(n̄0 (1 + C z))."""
    m = params.mean_photons * (1.0 + params.contrast * z)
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
    def test_exact_model_matches_count_distribution(self, z):
        # G-test (asymptotically chi-square) against the exact mixture with 1e10 shots,
        # bins k >= 5 lumped (expected count there ~ 1).
        shots = 10 ** 10
        h = photons.sample_histogram(z, shots, np.random.default_rng(21))
        assert g_test_pvalue(h, count_distribution(z, k_max=10)[:], 5) > 1e-6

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
            np.exp(photons.log_count_probabilities(z, 12)), count_distribution(z, k_max=12),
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


class TestLogLikelihood:
    """:func:`log_likelihood` against direct sums, at the poles, vectorised over T."""

    HIST = np.array([9700, 280, 18, 2])

    def test_direct_sum_exact(self):
        z = np.linspace(-0.9, 0.9, 12).reshape(3, 4)
        expected = (self.HIST * np.log(count_distribution(z, k_max=3))).sum(axis=-1)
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

    def test_params_are_validated_upstream(self):
        # Photon means come from validated NVParameters (n0 > n1 >= 0).
        with pytest.raises(NVCoreError):
            NVParameters(n0_photons=0.01, n1_photons=0.02)
