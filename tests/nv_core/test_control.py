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
Tests of nv_core.control against the paper's numbers.

Table "summary" (tab:summary) at T = 305.0 K: chi_T^peak and G_F^peak at each depth's own
t_opt; the Ramsey benchmark chi = 10.27 /K at t = T2*; the d = 1 sequence reproduces
phase-optimised Ramsey; the optimizer-reliability appendix (box and periodic bounds, DE).
The grid-wide gains (G_rate) are tested through the CLI in test_paper.py, the angle tables in
test_angle_table.py. The paper's numbers come from nv_core.paper.reference and are checked to
half a unit of the last printed digit (known deviations: reference.KNOWN_DEVIATIONS).
"""

import math

import numpy as np
from nv_core import control
from nv_core.errors import NVCoreError, OptionError, UnknownOptionError
from nv_core.paper import reference
from nv_core.parameters import DEFAULT_PARAMETERS, T_TARGET_K
from nv_core.response import BlockModel, response
import pytest

T2STAR = DEFAULT_PARAMETERS.t2_star_s


def _check(key, value, printed):
    # The paper's printed precision (half a unit of the last digit) or a known deviation.
    tol = reference.tolerance(key, printed)
    assert abs(value - printed.value) <= tol * (1.0 + 1e-12), (key, value, printed, tol)


def _summary(depth, column):
    return reference.SUMMARY[('qsp', depth)][column]


def _rng(seed=0):
    return np.random.default_rng(seed)


@pytest.fixture(scope='module')
def ramsey_peak():
    return control.optimize_ramsey(T2STAR)


class TestRamsey:
    """Phase-optimised Ramsey benchmark (Sec. Ramsey Benchmark)."""

    def test_peak_value_at_t2star(self, ramsey_peak):
        _check('ramsey', float(ramsey_peak.chi_per_k), reference.RAMSEY_CHI[1.0])

    def test_peak_is_at_t2star_on_the_paper_grid(self):
        grid = np.array(control.PAPER_GRID_T_OVER_T2STAR)
        chi = control.optimize_ramsey(grid * T2STAR).chi_per_k
        assert grid[int(np.argmax(chi))] == 1.0

    @pytest.mark.parametrize('t_over', [pytest.param(t, id=f't={t}T2*') for t in (5.0, 10.0)])
    def test_decay(self, t_over):
        chi = float(control.optimize_ramsey(t_over * T2STAR).chi_per_k)
        _check('ramsey', chi, reference.RAMSEY_CHI[t_over])

    def test_phase_is_optimal(self, ramsey_peak):
        from nv_core.programs import ramsey
        phi = float(ramsey_peak.phase_rad)
        chis = [abs(float(response(ramsey(T2STAR, phi + dp), T_TARGET_K).dz_dt_per_k))
                for dp in (-1e-3, 0.0, 1e-3)]
        assert chis[1] >= max(chis[0], chis[2])
        np.testing.assert_allclose(chis[1], float(ramsey_peak.chi_per_k), rtol=1e-12)


class TestGradients:
    """The analytic (adjoint) gradient of every objective against central differences."""

    @pytest.mark.parametrize('objective', [
        pytest.param(o, id=o) for o in control.OBJECTIVES])
    @pytest.mark.parametrize('depth', [pytest.param(d, id=f'd={d}') for d in (1, 3, 10)])
    def test_objective_gradient(self, objective, depth):
        model = BlockModel(depth, 2.0 * T2STAR / depth, T_TARGET_K)
        fun = control._Objective(model, objective, DEFAULT_PARAMETERS, 6.0e-6)
        x = _rng(depth).uniform(-math.pi, math.pi, 3 * (depth + 1))
        val, grad = fun(x)
        h = 1e-6
        fd = np.array([(fun.value_only(x + h * e) - fun.value_only(x - h * e)) / (2 * h)
                       for e in np.eye(x.size)])
        np.testing.assert_allclose(val, fun.value_only(x), rtol=1e-14)
        np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-7 * max(1.0, abs(val)))

    def test_batched_values_match_single_evaluations(self):
        model = BlockModel(5, 0.8e-6, T_TARGET_K)
        fun = control._Objective(model, 'fisher', DEFAULT_PARAMETERS, 6.0e-6)
        xs = _rng(1).uniform(-math.pi, math.pi, (18, 40))
        single = [fun.value_only(x) for x in xs.T]
        np.testing.assert_allclose(fun.values_batch(xs), single, rtol=1e-12)


class TestDepthOne:
    """The d = 1 sequence contains phase-optimised Ramsey (Sec. Ramsey Benchmark)."""

    @pytest.mark.parametrize('t_over', [pytest.param(t, id=f't={t}') for t in (0.5, 1.0, 2.0)])
    def test_chi_optimum_equals_ramsey(self, t_over):
        res = control.optimize_qsp(1, t_over * T2STAR, objective='chi', restarts=8, rng=_rng())
        ram = control.optimize_ramsey(t_over * T2STAR)
        np.testing.assert_allclose(res.chi_per_k, float(ram.chi_per_k), rtol=1e-8)


class TestSummaryPeaks:
    """chi_T^peak and G_F^peak of Table summary at each depth's t_opt."""

    @staticmethod
    def _check_row(depth, ramsey_peak):
        res = control.optimize_qsp(depth, _summary(depth, 't_opt_over_t2star').value * T2STAR,
                                   restarts=16, rng=_rng())
        row = ('qsp', depth)
        _check(('summary', row, 'chi_peak_per_k'), res.chi_per_k,
               _summary(depth, 'chi_peak_per_k'))
        _check(('summary', row, 'g_chi'), res.chi_per_k / float(ramsey_peak.chi_per_k),
               _summary(depth, 'g_chi'))
        _check(('summary', row, 'g_f'), res.fisher / float(ramsey_peak.fisher),
               _summary(depth, 'g_f'))
        return res

    @pytest.mark.parametrize('depth', [pytest.param(d, id=f'd={d}') for d in (2, 3, 5, 7, 10)])
    def test_chi_and_fisher_gain(self, depth, ramsey_peak):
        res = self._check_row(depth, ramsey_peak)
        # the optimum sits on a zero crossing of the fringe (Sec. Optimized QSP Protocol)
        assert abs(res.z) < reference.ZERO_CROSSING_Z_BOUND.value

    @pytest.mark.slow
    @pytest.mark.parametrize('depth', [pytest.param(d, id=f'd={d}') for d in (15, 20)])
    def test_deep_sequences(self, depth, ramsey_peak):
        self._check_row(depth, ramsey_peak)

    def test_program_reproduces_the_optimum(self):
        res = control.optimize_qsp(3, 2.0 * T2STAR, restarts=4, rng=_rng())
        r = response(res.program(), T_TARGET_K)
        np.testing.assert_allclose(float(r.dz_dt_per_k), res.dz_dt_per_k, rtol=1e-10)
        np.testing.assert_allclose(float(r.z), res.z, atol=1e-12)

    def test_program_is_resonant_for_other_params(self):
        params = DEFAULT_PARAMETERS.replace(b_ref_t=0.30e-3)
        res = control.optimize_qsp(2, 1.5 * T2STAR, params=params, restarts=2, rng=_rng())
        chi = abs(float(response(res.program(), T_TARGET_K, params).dz_dt_per_k))
        np.testing.assert_allclose(chi, res.chi_per_k, rtol=1e-9)


class TestOptimizerReliability:
    """Box and periodic bounds, differential evolution, numeric gradients (appendix)."""

    @pytest.mark.parametrize('bounds', [pytest.param(b, id=b) for b in ('box', 'periodic')])
    def test_bounds_reach_the_optimum_at_d3(self, bounds):
        res = control.optimize_qsp(3, 2.0 * T2STAR, restarts=12, bounds=bounds, rng=_rng(5))
        _check('reliability', res.fisher, reference.RELIABILITY[(3, 2.0)]['best_fisher'])
        pin, rtol = reference.REGRESSION_PINS['best_fisher_d3_t2']
        np.testing.assert_allclose(res.value, pin, rtol=rtol)     # our regression pin

    def test_box_bounds_are_respected(self):
        res = control.optimize_qsp(3, 2.0 * T2STAR, restarts=4, bounds='box', rng=_rng())
        assert np.all(np.abs(res.angles_rad) <= math.pi + 1e-12)

    def test_periodic_angles_are_wrapped(self):
        res = control.optimize_qsp(3, 2.0 * T2STAR, restarts=4, rng=_rng())
        assert np.all(res.angles_rad >= -math.pi) and np.all(res.angles_rad < math.pi)

    def test_differential_evolution_agrees(self):
        ref = control.optimize_qsp(3, 2.0 * T2STAR, restarts=8, rng=_rng())
        de = control.optimize_qsp(3, 2.0 * T2STAR, restarts=0, method='de', rng=_rng())
        # "Differential evolution reproduces the same optima to 1.1e-5"
        de_agreement = reference.DE_AGREEMENT
        assert abs(de.value / ref.value - 1.0) <= de_agreement.value + de_agreement.tolerance

    def test_numeric_gradient_reaches_the_same_optimum(self):
        ana = control.optimize_qsp(3, 2.0 * T2STAR, restarts=4, rng=_rng(2))
        num = control.optimize_qsp(3, 2.0 * T2STAR, restarts=4, rng=_rng(2),
                                   gradient='numeric')
        np.testing.assert_allclose(num.value, ana.value, rtol=1e-6)

    def test_restart_values_sorted_and_counted(self):
        res = control.optimize_qsp(2, 1.5 * T2STAR, restarts=5, rng=_rng())
        assert res.restart_values.shape == (5,)
        assert np.all(np.diff(res.restart_values) <= 0.0)
        assert res.restart_values[0] == res.value

    def test_seeded_runs_are_reproducible(self):
        a = control.optimize_qsp(3, 2.0 * T2STAR, restarts=3, rng=_rng(9))
        b = control.optimize_qsp(3, 2.0 * T2STAR, restarts=3, rng=_rng(9))
        np.testing.assert_array_equal(a.angles_rad, b.angles_rad)

    def test_warm_start_alone_keeps_the_optimum(self):
        ref = control.optimize_qsp(3, 2.0 * T2STAR, restarts=8, rng=_rng())
        warm = control.optimize_qsp(3, 2.0 * T2STAR, restarts=0, initial=[ref.angles_rad],
                                    rng=_rng())
        np.testing.assert_allclose(warm.value, ref.value, rtol=1e-10)


class TestObjectives:
    """The objectives of Eq. objectives and Appendix 'Comparison of optimization objectives'."""

    def test_chi_and_fisher_share_the_maximiser(self):
        f = control.optimize_qsp(3, 2.0 * T2STAR, objective='fisher', restarts=8, rng=_rng())
        c = control.optimize_qsp(3, 2.0 * T2STAR, objective='chi', restarts=8, rng=_rng())
        np.testing.assert_allclose(c.chi_per_k, f.chi_per_k, rtol=1e-6)

    def test_photon_rate_biases_towards_the_dark_state(self):
        res = control.optimize_qsp(3, 2.0 * T2STAR, objective='photon_rate', restarts=8,
                                   rng=_rng())
        low, high = reference.PHOTON_RATE_Z_RANGE     # z between -0.035 and -0.017
        assert low.value - low.tolerance <= res.z <= high.value + high.tolerance


class TestRateOptimum:
    """Continuous optimum over t of F / t_cyc (control.global_rate_optimum)."""

    def test_ramsey_rate_optimum_below_t2star(self):
        opt = control.global_rate_optimum(None)
        assert 0.6 < opt.interrogation_time_s / T2STAR < 0.9

    def test_continuous_gain_not_below_grid_gain(self):
        from nv_core.information import rate_gain
        grid = np.array(control.PAPER_GRID_T_OVER_T2STAR) * T2STAR
        ram = control.optimize_ramsey(grid)
        qsp = control.optimize_grid(3, grid, restarts=4, rng=_rng())
        g_grid = rate_gain([r.fisher for r in qsp], ram.fisher, grid, 3)
        g_cont = (control.global_rate_optimum(3, restarts=4, rng=_rng()).rate_per_k2_s
                  / control.global_rate_optimum(None).rate_per_k2_s)
        _check('summary', g_grid, _summary(3, 'g_rate_2p3us'))
        # a continuous optimum over t can only raise both rates; the gain moves by < 1 %
        np.testing.assert_allclose(g_cont, g_grid, rtol=0.01)


class TestOptionErrors:
    """Unknown or malformed options raise OptionError, each on its own."""

    def test_unknown_objective(self):
        with pytest.raises(OptionError, match='objective'):
            control.optimize_qsp(2, T2STAR, objective='snr', rng=_rng())

    def test_unknown_bounds(self):
        with pytest.raises(OptionError, match='bounds'):
            control.optimize_qsp(2, T2STAR, bounds='torus', rng=_rng())

    def test_unknown_method(self):
        with pytest.raises(OptionError, match='method'):
            control.optimize_qsp(2, T2STAR, method='cma', rng=_rng())

    def test_unknown_gradient(self):
        with pytest.raises(OptionError, match='gradient'):
            control.optimize_qsp(2, T2STAR, gradient='symbolic', rng=_rng())

    def test_unknown_option_key(self):
        with pytest.raises(UnknownOptionError, match='maxfun_typo'):
            control.optimize_qsp(2, T2STAR, options={'maxfun_typo': 10}, rng=_rng())

    def test_negative_restarts(self):
        with pytest.raises(OptionError, match='restarts'):
            control.optimize_qsp(2, T2STAR, restarts=-1, rng=_rng())

    def test_zero_restarts_without_initial(self):
        with pytest.raises(OptionError, match='restarts'):
            control.optimize_qsp(2, T2STAR, restarts=0, rng=_rng())

    def test_initial_of_wrong_shape(self):
        with pytest.raises(OptionError, match='initial'):
            control.optimize_qsp(2, T2STAR, initial=[np.zeros(4)], rng=_rng())

    def test_depth_zero(self):
        with pytest.raises(OptionError, match='depth'):
            control.optimize_qsp(0, T2STAR, rng=_rng())

    def test_non_positive_time(self):
        with pytest.raises(OptionError, match='interrogation_time_s'):
            control.optimize_qsp(2, 0.0, rng=_rng())

    def test_option_error_is_an_nv_core_error(self):
        assert issubclass(OptionError, NVCoreError)


class TestNoHiddenSeeds:
    """Every function that draws random numbers takes its generator explicitly."""

    def test_optimize_qsp_needs_a_generator(self):
        with pytest.raises(TypeError, match='rng'):
            control.optimize_qsp(2, T2STAR, restarts=1)

    def test_optimize_qsp_rejects_a_seed_in_place_of_a_generator(self):
        with pytest.raises(OptionError, match='rng'):
            control.optimize_qsp(2, T2STAR, restarts=1, rng=0)

    def test_optimize_grid_needs_a_generator(self):
        with pytest.raises(TypeError, match='rng'):
            control.optimize_grid(2, [T2STAR], restarts=1)

    def test_qsp_rate_optimum_needs_a_generator(self):
        with pytest.raises(OptionError, match='rng'):
            control.global_rate_optimum(2)

    def test_ramsey_rate_optimum_draws_nothing(self):
        a = control.global_rate_optimum(None)
        b = control.global_rate_optimum(None, rng=_rng(3))
        assert a.interrogation_time_s == b.interrogation_time_s
