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
Tests of nv_core.analysis against analytic answers and the paper's numbers.

Paper numbers are quoted to 3-4 significant digits, so they are compared with an absolute
tolerance of half a unit in their last digit unless a tighter analytic statement exists.
"""

import math

import numpy as np
from nv_core import analysis
from nv_core.analysis import AnalysisError
from nv_core.angle_table import load_default_angle_table
from nv_core.control import optimize_qsp, optimize_ramsey, PAPER_GRID_T_OVER_T2STAR
from nv_core.decoherence import t2_s
from nv_core.errors import NVCoreError
from nv_core.paper import reference
from nv_core.parameters import DEFAULT_PARAMETERS
from nv_core.programs import qsp, ramsey
from nv_core.response import euler_matrix, response
from nv_core.transduction import kappa_rad_s_per_k
import pytest
import scipy.optimize

T2STAR = DEFAULT_PARAMETERS.t2_star_s
T0 = DEFAULT_PARAMETERS.t_target_k
#: 1 + beta (T_target - T_ref)^2: T2(305 K) = T2* / 1.00045 (paper Sec. bounds).
T2_CURVATURE = 1.0 + DEFAULT_PARAMETERS.beta_per_k2 * (T0 - DEFAULT_PARAMETERS.t_ref_k) ** 2


def _check(key, value, printed):
    # The paper's printed precision (half a unit of the last digit, nv_core.paper.reference)
    # or the tolerance of a known deviation (reference.KNOWN_DEVIATIONS).
    tol = reference.tolerance(key, printed)
    assert abs(value - printed.value) <= tol * (1.0 + 1e-12), (key, value, printed, tol)


def ramsey_optimum(t_s):
    """Ramsey at its optimal readout phase from :func:`optimize_ramsey`."""
    return ramsey(t_s, float(optimize_ramsey(t_s).phase_rad))


@pytest.fixture(scope='module')
def qsp_optima():
    """Optimal programs of the Table summary: d = 3, 5, 10 at t/T2* = 2.0, 2.5, 3.0."""
    out = {}
    for depth, x in ((3, 2.0), (5, 2.5)):
        res = optimize_qsp(depth, x * T2STAR, restarts=16, rng=np.random.default_rng(0))
        out[depth] = res.program()
    # d = 10: 4 restarts reach only 165.567 (1e-5 below the optimum 165.568) and a T2*-10 %
    # retention 1e-3 off; 16 restarts cost seconds, so the shipped optimum is used (the
    # angle-set dependent entries below are tested only as ranges).
    out[10] = load_default_angle_table().lookup(10, 3.0).program()
    return out


@pytest.fixture(scope='module')
def d2_numeric():
    """Numerical d = 2 optimum of chi_T at t = 1.5 T2*."""
    return optimize_qsp(2, 1.5 * T2STAR, objective='chi', restarts=4,
                        rng=np.random.default_rng(0))


@pytest.fixture(scope='module')
def qsp_rows(qsp_optima):
    """Robustness rows of the Table-summary optima."""
    return {d: analysis.robustness_row(p) for d, p in qsp_optima.items()}


class TestDepthTwoClosedForm:
    """Eq. d2-closed and its comparison with the numerical d = 2 optimum."""

    @pytest.mark.parametrize('lam, mu', [
        pytest.param(0.3, 0.99, id='longitudinal-branch'),
        pytest.param(0.6, 0.95, id='near-branch-point'),
        pytest.param(0.8, 0.98, id='transverse-branch'),
        pytest.param(0.5, 0.7, id='low-mu'),
    ])
    def test_slope_is_maximum_of_bloch_derivative(self, lam, mu):
        # Direct maximisation of |Lambda J R Lambda r0 + Lambda R Lambda J r0| over the
        # preparation angle a and the intermediate Euler rotation R (appendix d2-derivation).
        big_l = np.diag([lam, lam, mu])
        gen = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])

        def neg_norm(p):
            rot = euler_matrix(*p[1:])
            r0 = np.array([math.sin(p[0]), 0.0, math.cos(p[0])])
            v = big_l @ gen @ rot @ big_l @ r0 + big_l @ rot @ big_l @ gen @ r0
            return -np.linalg.norm(v)

        rng = np.random.default_rng(0)
        best = max(-scipy.optimize.minimize(
            neg_norm, rng.uniform(-3, 3, 4), method='Nelder-Mead',
            options={'xatol': 1e-12, 'fatol': 1e-15, 'maxiter': 20000}).fun for _ in range(10))
        np.testing.assert_allclose(analysis.d2_closed_form_slope(lam, mu), best, rtol=1e-10)

    def test_branches_meet_continuously(self):
        mu = 0.97
        lam = mu / math.sqrt(2.0)
        eps = 1e-9
        np.testing.assert_allclose(analysis.d2_closed_form_slope(lam - eps, mu), mu ** 2,
                                   rtol=1e-7)
        np.testing.assert_allclose(analysis.d2_closed_form_slope(lam + eps, mu), mu ** 2,
                                   rtol=1e-7)

    def test_paper_closed_form_value(self):
        # Paper: at t = 1.5 T2* the closed form gives chi_T = 11.106 K^-1.
        quantity = 'd=2 t=1.5T2*: closed form chi (T2*)'
        _check(('mechanism', quantity), analysis.d2_closed_form_chi(1.5 * T2STAR),
               reference.MECHANISM[quantity])

    def test_paper_numerical_optimum(self, d2_numeric):
        # Paper: numerical d = 2 optimum 11.101 K^-1 (found: 11.10156, i.e. the paper's
        # value truncated rather than rounded: a known deviation).
        quantity = 'd=2 t=1.5T2*: numerical optimum chi'
        _check(('mechanism', quantity), d2_numeric.chi_per_k, reference.MECHANISM[quantity])

    def test_paper_gap_is_five_hundredths_percent(self, d2_numeric):
        gap = analysis.d2_closed_form_chi(1.5 * T2STAR) / d2_numeric.chi_per_k - 1.0
        _check(('d2', 'closed form gap'), gap, reference.D2_CLOSED_FORM_GAP)

    def test_gap_closes_with_t2_of_305k(self, d2_numeric):
        # docs/physics.md: with T2(305 K) in the closed form they agree to ~4e-5 (here: 3e-6).
        closed = analysis.d2_closed_form_chi(1.5 * T2STAR, temperature_k=T0)
        np.testing.assert_allclose(closed, d2_numeric.chi_per_k, rtol=4e-5)

    @pytest.mark.parametrize('x', [
        pytest.param(0.5, id='transverse-branch'),
        pytest.param(3.0, id='longitudinal-branch'),
    ])
    def test_matches_numerical_optimum_on_both_branches(self, x):
        num = optimize_qsp(2, x * T2STAR, objective='chi', restarts=4,
                           rng=np.random.default_rng(0)).chi_per_k
        np.testing.assert_allclose(analysis.d2_closed_form_chi(x * T2STAR, temperature_k=T0),
                                   num, rtol=4e-5)

    def test_vectorised_over_time(self):
        times = np.array([0.5, 1.5]) * T2STAR
        out = analysis.d2_closed_form_chi(times)
        np.testing.assert_allclose(out, [analysis.d2_closed_form_chi(t) for t in times],
                                   rtol=1e-15)


class TestRefocusing:
    """Spin echo and CPMG against phase-optimised Ramsey (Sec. mechanism)."""

    def test_readout_phase_matches_optimize_ramsey(self):
        opt = optimize_ramsey(T2STAR)
        got = analysis.optimize_readout_phase(ramsey(T2STAR, 0.0))
        np.testing.assert_allclose(got.chi_per_k, opt.chi_per_k, rtol=1e-12)
        np.testing.assert_allclose(got.phase_rad, opt.phase_rad, atol=1e-12)
        np.testing.assert_allclose(got.z, opt.z, atol=1e-12)

    def test_readout_phase_general_final_block(self):
        # With a final beta != pi/2, dz/dT(phi) = a sin(phi) + b cos(phi) + c; the closed
        # form beats a dense scan of phi.
        prog = qsp([[0.3, 1.1, -0.4], [0.2, 0.9, 0.5], [0.0, 1.2, 0.0]], 1.5e-6)
        got = analysis.optimize_readout_phase(prog)
        scan = [abs(float(response(qsp([[0.3, 1.1, -0.4], [0.2, 0.9, 0.5], [0.0, 1.2, p]],
                                       1.5e-6), T0).dz_dt_per_k))
                for p in np.linspace(-math.pi, math.pi, 401)]
        assert got.chi_per_k >= max(scan) - 1e-12
        np.testing.assert_allclose(got.chi_per_k, analysis.chi_of(got.program), rtol=1e-12)

    def test_ramsey_peak(self):
        # Paper: chi_T^Ramsey = 10.27 K^-1 at t = T2*.
        _check('ramsey', analysis.ramsey_chi(T2STAR), reference.RAMSEY_CHI[1.0])

    def test_spin_echo_value(self):
        # Paper: a spin echo at the same total free-evolution time gives 2.2e-3 K^-1.
        quantity = 'spin echo t=T2*: chi'
        _check(quantity, analysis.spin_echo_chi(T2STAR), reference.MECHANISM[quantity])

    def test_echo_is_factor_4700_below_ramsey(self):
        ratio = analysis.ramsey_chi(T2STAR) / analysis.spin_echo_chi(T2STAR)
        _check('ratio', ratio, reference.MECHANISM['Ramsey / spin echo'])

    @pytest.mark.parametrize('n_pi', [2, 4, 8])
    def test_cpmg_does_not_improve_on_echo(self, n_pi):
        assert analysis.cpmg_chi(n_pi, T2STAR) <= analysis.spin_echo_chi(T2STAR) * (1 + 1e-9)

    @pytest.mark.parametrize('n_pi', [1, 2, 4, 8])
    def test_frozen_rates_give_zero_echo(self, n_pi):
        # The refocused static phase carries no information: with T-independent rates the
        # response vanishes up to rounding (1e-16 of the Ramsey 10 K^-1).
        chi = analysis.cpmg_chi(n_pi, T2STAR, frozen_rates_k=T0)
        np.testing.assert_allclose(chi, 0.0, atol=1e-15)

    def test_frozen_rates_leave_ramsey_unchanged(self):
        # Paper: with the rates held temperature-independent, chi_T is unchanged.
        np.testing.assert_allclose(analysis.ramsey_chi(T2STAR, frozen_rates_k=T0),
                                   analysis.ramsey_chi(T2STAR), rtol=1e-6)


class TestEffectiveSensingTime:
    """t_eff = sqrt(|z'''| / |z'|) / kappa and the blocks held near the pole."""

    @pytest.mark.parametrize('x', [0.5, 1.0, 2.0])
    def test_ramsey_t_eff_is_t(self, x):
        # For Ramsey z' ~ sin(kappa t (T - T0)); the curvature of omega_q(T) (k_VPT^2 = 0.25
        # K^-2 against (kappa t)^2 ~ 760 K^-2 at t = T2*) shifts t_eff by ~1e-4 t.
        t = x * T2STAR
        np.testing.assert_allclose(analysis.effective_sensing_time_s(ramsey_optimum(t)), t,
                                   rtol=1e-3 / x ** 2)

    def test_step_is_on_the_plateau(self):
        prog = ramsey_optimum(T2STAR)
        k = float(kappa_rad_s_per_k(T0)) * T2STAR
        ref = analysis.effective_sensing_time_s(prog)
        for kh in (3e-4, 3e-3):
            np.testing.assert_allclose(analysis.effective_sensing_time_s(prog, step_k=kh / k),
                                       ref, rtol=1e-5)

    def test_paper_t_eff_d10_at_3_t2star(self, qsp_optima):
        # Paper: t_eff = 2.32 us at t = 3 T2*. The t_eff of equally optimal angle sets agree to
        # ~1e-5 (12 seeds checked: 2.31795 us), so the 3-digit value is met within half a
        # unit of its last digit.
        quantity = 'd=10 t=3T2*: t_eff'
        _check(quantity, analysis.effective_sensing_time_s(qsp_optima[10]) * 1e6,
               reference.MECHANISM[quantity])

    def test_paper_pole_blocks_d10_at_3_t2star(self, qsp_optima):
        # Paper: 6/11 blocks near the pole, counting the states of Fig. bloch (prepared
        # state and end of each free-evolution block); the same for all 12 seeds checked.
        assert analysis.pole_blocks(qsp_optima[10], at='free_evolution') == (6, 11)

    def test_pole_blocks_after_rotations(self, qsp_optima):
        n, total = analysis.pole_blocks(qsp_optima[10])
        assert total == 11
        assert 0 <= n <= total

    def test_ramsey_never_at_pole(self):
        assert analysis.pole_blocks(ramsey_optimum(T2STAR)) == (0, 2)
        assert analysis.pole_blocks(ramsey_optimum(T2STAR), at='free_evolution') == (1, 2)


class TestRobustnessRamsey:
    """Ramsey row of Table robustness, analytically and against the paper."""

    @pytest.fixture
    def row(self):
        return analysis.robustness_row(ramsey_optimum(T2STAR))

    @pytest.mark.parametrize('key', reference.ROBUSTNESS_COLUMNS)
    def test_paper_row(self, row, key):
        _check(('robustness', ('ramsey', 1), key), row[key],
               reference.ROBUSTNESS[('ramsey', 1)][key])

    @pytest.mark.parametrize('fraction', [-0.1, 0.1, 0.3])
    def test_t2star_retention_analytic(self, fraction):
        # chi ~ exp(-t / T2), T2 = T2* (1 + f) / 1.00045 at 305 K.
        t = T2STAR
        expected = math.exp(-t * T2_CURVATURE / (T2STAR * (1 + fraction))
                            + t * T2_CURVATURE / T2STAR)
        np.testing.assert_allclose(
            analysis.retention_t2star(ramsey_optimum(t), fraction), expected, rtol=1e-6)

    @pytest.mark.parametrize('fraction', [-0.05, -0.01, 0.01, 0.05])
    def test_amplitude_retention_analytic(self, fraction):
        # chi ~ sin(beta_0) sin(beta_1) = cos^2(pi f / 2).
        np.testing.assert_allclose(
            analysis.retention_amplitude(ramsey_optimum(T2STAR), fraction),
            math.cos(0.5 * math.pi * fraction) ** 2, rtol=1e-5)

    def test_detuning_retention_is_cosine(self):
        # A detuning delta adds the phase 2 pi delta t to the same fringe: |cos(2 pi delta t)|.
        t = T2STAR
        delta = np.linspace(-0.4e6, 0.4e6, 801)
        np.testing.assert_allclose(analysis.detuning_retention(ramsey_optimum(t), delta),
                                   np.abs(np.cos(2 * math.pi * delta * t)), atol=1e-9)

    @pytest.mark.parametrize('x', [0.5, 1.0, 2.0])
    def test_bandwidth_is_one_third_over_t(self, x):
        # |cos(2 pi delta t)| > 1/2 for |delta| < 1/(6 t): full width 1/(3 t).
        t = x * T2STAR
        np.testing.assert_allclose(analysis.acceptance_bandwidth_hz(ramsey_optimum(t)),
                                   1.0 / (3.0 * t), rtol=1e-9)

    def test_bandwidth_threshold(self):
        # Retention > cos(pi/4): full width 1/(4 t).
        t = T2STAR
        np.testing.assert_allclose(
            analysis.acceptance_bandwidth_hz(ramsey_optimum(t), threshold=math.sqrt(0.5)),
            1.0 / (4.0 * t), rtol=1e-9)


class TestDetunedResponse:
    """The vectorised detuning scan equals response() with a shifted drive."""

    def test_matches_response_loop(self, qsp_optima):
        prog = qsp_optima[5]
        delta = np.array([-2e5, -3e4, 0.0, 1e3, 7e4, 3e5])
        z, dz = analysis.detuned_response(prog, delta)
        for i, d in enumerate(delta):
            ref = response(prog.replace(mw_frequency_hz=prog.mw_frequency_hz + d), T0)
            np.testing.assert_allclose(z[i], ref.z, rtol=1e-12, atol=1e-15)
            np.testing.assert_allclose(dz[i], ref.dz_dt_per_k, rtol=1e-12, atol=1e-13)

    def test_shape(self, qsp_optima):
        out = analysis.detuning_retention(qsp_optima[3], np.zeros((2, 3)))
        assert out.shape == (2, 3)
        np.testing.assert_allclose(out, 1.0, rtol=1e-15)


class TestRobustnessQSP:
    """QSP rows of Table robustness at the Table-summary optima."""

    @pytest.fixture
    def rows(self, qsp_rows):
        return qsp_rows

    @pytest.mark.parametrize('depth', [3, 5, 10])
    def test_t2star_retention_matches_paper(self, rows, depth):
        # Robust across equally optimal angle sets (spread < 1e-3 over 12 seeds).
        for key in ('t2star_minus_10', 't2star_plus_10'):
            _check(('robustness', ('qsp', depth), key), rows[depth][key],
                   reference.ROBUSTNESS[('qsp', depth)][key])

    @pytest.mark.parametrize('depth', [3, 5, 10])
    def test_amplitude_retention_plausible(self, rows, depth):
        # Paper: amplitude errors of +-5 % cost at most 3 %; the value depends on the angle
        # set (0.98-0.99 found for d = 10), so only the bound is tested.
        assert rows[depth]['amplitude_1pct'] > 0.998
        assert 0.96 < rows[depth]['amplitude_5pct'] <= 1.0 + 1e-12

    @pytest.mark.parametrize('depth', [3, 5, 10])
    def test_bandwidth_plausible(self, rows, depth):
        # Paper: 0.151-0.154 MHz, about 91 % of Ramsey's 1/(3 T2*); equally optimal angle
        # sets spread over 0.146-0.155 MHz (d = 10).
        assert 0.14 < rows[depth]['bandwidth_mhz'] < 1.0 / (3.0 * T2STAR) / 1e6


class TestPrecisionBounds:
    """Eq. free-evolution-F and the dephasing-limited rate kappa^2 / (2 gamma)."""

    def test_bound_formula(self):
        t = np.array([0.5, 1.0, 2.0]) * T2STAR
        kappa = float(kappa_rad_s_per_k(T0))
        np.testing.assert_allclose(analysis.free_evolution_bound(t),
                                   kappa ** 2 * t ** 2 * np.exp(-2 * t / T2STAR), rtol=1e-14)
        gamma = 1.0 / float(t2_s(T0))
        np.testing.assert_allclose(analysis.free_evolution_bound(t, temperature_k=T0),
                                   kappa ** 2 * t ** 2 * np.exp(-2 * gamma * t), rtol=1e-14)
        np.testing.assert_allclose(analysis.dephasing_rate_scale(temperature_k=T0),
                                   kappa ** 2 / (2 * gamma), rtol=1e-14)

    def test_ramsey_saturates_paper_bound_at_peak(self):
        # Paper: 0.09 % short at the peak, from T2(305 K) = T2* / 1.00045.
        ratio = float(optimize_ramsey(T2STAR).fisher / analysis.free_evolution_bound(T2STAR))
        _check('bound', ratio, reference.MECHANISM['Ramsey t=T2*: F / free-evolution bound'])
        np.testing.assert_allclose(ratio, math.exp(-2.0 * (T2_CURVATURE - 1.0)), rtol=1e-6)

    def test_ramsey_within_one_percent_across_grid(self):
        times = np.array(PAPER_GRID_T_OVER_T2STAR) * T2STAR
        ratio = optimize_ramsey(times).fisher / analysis.free_evolution_bound(times)
        assert np.all(np.abs(ratio - 1.0) < 1e-2)

    def test_ramsey_equals_bound_with_t2_of_305k(self):
        times = np.array(PAPER_GRID_T_OVER_T2STAR) * T2STAR
        ratio = optimize_ramsey(times).fisher / analysis.free_evolution_bound(
            times, temperature_k=T0)
        np.testing.assert_allclose(ratio, 1.0, rtol=1e-6)

    def test_best_ramsey_rate_is_one_over_e(self):
        # F / t = kappa^2 t exp(-2 gamma t) peaks at t = T2 / 2 at 1/e of kappa^2 / (2 gamma).
        def neg(t):
            return -float(optimize_ramsey(t).fisher) / t
        res = scipy.optimize.minimize_scalar(neg, bounds=(0.2 * T2STAR, 2 * T2STAR),
                                             method='bounded', options={'xatol': 1e-13})
        scale = analysis.dephasing_rate_scale(temperature_k=T0)
        np.testing.assert_allclose(-res.fun / scale, 1.0 / math.e, rtol=1e-6)
        np.testing.assert_allclose(res.x, 0.5 * float(t2_s(T0)), rtol=1e-4)

    @pytest.mark.parametrize('depth', [3, 5])
    def test_no_depth_exceeds_dephasing_scale(self, depth):
        scale = analysis.dephasing_rate_scale(temperature_k=T0)
        for x in (0.25, 0.5, 0.75, 1.0):
            t = x * T2STAR
            f = optimize_qsp(depth, t, restarts=4, rng=np.random.default_rng(1)).value
            assert f / t / scale <= 1.0 / math.e * (1 + 1e-6)


class TestAnalysisErrors:
    """Out-of-range arguments raise AnalysisError."""

    def test_is_nvcore_and_value_error(self):
        assert issubclass(AnalysisError, NVCoreError)
        assert issubclass(AnalysisError, ValueError)

    def test_d2_nonpositive_time(self):
        with pytest.raises(AnalysisError, match='interrogation_time_s'):
            analysis.d2_closed_form_chi(0.0)

    def test_d2_lambda_above_mu(self):
        with pytest.raises(AnalysisError, match='lambda < mu'):
            analysis.d2_closed_form_slope(0.9, 0.8)

    def test_threshold_out_of_range(self):
        with pytest.raises(AnalysisError, match='threshold'):
            analysis.acceptance_bandwidth_hz(ramsey_optimum(T2STAR), threshold=1.5)

    def test_t2star_fraction_below_minus_one(self):
        with pytest.raises(AnalysisError, match='fraction'):
            analysis.retention_t2star(ramsey_optimum(T2STAR), -1.0)

    def test_nonpositive_step(self):
        with pytest.raises(AnalysisError, match='step_k'):
            analysis.effective_sensing_time_s(ramsey_optimum(T2STAR), step_k=0.0)

    def test_unknown_pole_convention(self):
        with pytest.raises(AnalysisError, match='at'):
            analysis.pole_blocks(ramsey_optimum(T2STAR), at='pulse')

    def test_zero_nominal_response(self):
        # No physical program has chi_T exactly 0 (T1(T) always moves z), so the guard shared
        # by every retention is tested directly.
        with pytest.raises(AnalysisError, match='chi_T = 0'):
            analysis._retention(1.0, 0.0)


class TestParamsAwarePrograms:
    """Regressions: programs built by control are resonant for the parameters optimised with."""

    P2 = DEFAULT_PARAMETERS.replace(b_ref_t=0.30e-3)    # a sensor with another bias field

    def test_control_result_program_is_resonant_for_its_params(self):
        res = optimize_qsp(2, 1.5 * T2STAR, params=self.P2, restarts=2,
                           rng=np.random.default_rng(0))
        chi = abs(float(response(res.program(), T0, self.P2).dz_dt_per_k))
        np.testing.assert_allclose(chi, res.chi_per_k, rtol=1e-9)

    def test_optimize_ramsey_phase_is_optimal_for_its_params(self):
        opt = optimize_ramsey(T2STAR, params=self.P2)
        prog = ramsey(T2STAR, float(opt.phase_rad), params=self.P2)
        chi = abs(float(response(prog, T0, self.P2).dz_dt_per_k))
        np.testing.assert_allclose(chi, opt.chi_per_k, rtol=1e-9)
