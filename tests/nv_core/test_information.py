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
Tests of nv_core.information against analytic answers and the paper's numbers.

Paper numbers quoted to 2-4 digits are compared within half a unit of their last digit.
"""

import ast
import inspect
import math

import numpy as np
from nv_core import information as info
from nv_core import parameters, photons
from nv_core.control import optimize_qsp, optimize_ramsey
from nv_core.parameters import DEFAULT_PARAMETERS
from nv_core.programs import cpmg, qsp, ramsey, spin_echo
from nv_core.response import response
import pytest

P = DEFAULT_PARAMETERS
NBAR0, C = P.nbar0_photons, P.contrast
T2STAR = P.t2_star_s
T0 = P.t_target_k


@pytest.fixture(scope='module')
def ramsey_peak():
    """Return phase-optimised Ramsey at t = T2* (the paper's per-shot baseline)."""
    return ramsey(T2STAR, float(optimize_ramsey(T2STAR).phase_rad))


@pytest.fixture(scope='module')
def qsp_d2():
    """Optimise d = 2 for Fisher information at t = 1.5 T2* (a second program at z ~ 0)."""
    return optimize_qsp(2, 1.5 * T2STAR, restarts=4, rng=np.random.default_rng(0)).program()


class TestFisherBinary:
    """Eq. FCz: F_C^(z) = z'^2 / (1 - z^2) = sum_m (dp_m)^2 / p_m."""

    @pytest.mark.parametrize('z, dz', [
        pytest.param(0.0, 10.0, id='zero-crossing'),
        pytest.param(0.5, -3.0, id='half'),
        pytest.param(-0.9, 2.0, id='near-dark'),
    ])
    def test_analytic(self, z, dz):
        np.testing.assert_allclose(info.fisher_binary(z, dz), dz ** 2 / (1 - z ** 2),
                                   rtol=1e-15)

    @pytest.mark.parametrize('z', [-0.99, -0.3, 0.0, 0.7])
    def test_binary_outcome_sum(self, z):
        dz = 4.2
        p = np.array([0.5 * (1 + z), 0.5 * (1 - z)])
        dp = np.array([0.5 * dz, -0.5 * dz])
        np.testing.assert_allclose(info.fisher_binary(z, dz), np.sum(dp ** 2 / p), rtol=1e-13)

    def test_saturated_fringe_is_finite(self):
        assert np.isfinite(info.fisher_binary(1.0, 1.0))

    def test_broadcasts(self):
        z = np.array([[0.0], [0.5]])
        dz = np.array([1.0, 2.0, 3.0])
        assert info.fisher_binary(z, dz).shape == (2, 3)


class TestPhotonGains:
    """Eq. gain-identity on two optimised programs."""

    def test_gain_identity(self, ramsey_peak, qsp_d2):
        # Eq. gain-identity: at z ~ 0 (|z| < 1e-3 here) G_F = G_photon = G_chi^2 up to O(z).
        rq = response(qsp_d2, T0)
        rr = response(ramsey_peak, T0)
        assert max(abs(float(rq.z)), abs(float(rr.z))) < 1e-3
        g_f = info.fisher_binary(rq.z, rq.dz_dt_per_k) / info.fisher_binary(rr.z,
                                                                            rr.dz_dt_per_k)
        g_photon = (info.fisher_photon_poisson(rq.z, rq.dz_dt_per_k)
                    / info.fisher_photon_poisson(rr.z, rr.dz_dt_per_k)
                    * photons.mean_photons(rr.z) / photons.mean_photons(rq.z))
        g_chi = float(abs(rq.dz_dt_per_k) / abs(rr.dz_dt_per_k))
        np.testing.assert_allclose(g_photon, g_f, rtol=1e-3)
        np.testing.assert_allclose(g_f, g_chi ** 2, rtol=1e-6)
        # Table summary: d = 2 gives G_F = 1.169.
        np.testing.assert_allclose(g_f, 1.169, atol=5e-4)


class TestCycleTime:
    """Eqs. tcyc-qsp, tcyc-ram, tcyc-dose."""

    def test_ramsey_cycle(self):
        # t_init + t_read + t + 2 t_p = 2 + 0.3 + 2 + 0.1 us.
        np.testing.assert_allclose(info.cycle_time_s(T2STAR, 2), 4.4e-6, rtol=1e-14)

    @pytest.mark.parametrize('depth', [1, 3, 10])
    def test_qsp_cycle(self, depth):
        t = 3 * T2STAR
        np.testing.assert_allclose(info.cycle_time_s(t, depth + 1),
                                   2.3e-6 + t + (depth + 1) * 50e-9, rtol=1e-14)

    def test_dose_floor(self):
        np.testing.assert_allclose(info.cycle_time_s(T2STAR, 2, t_dose_s=1e-3), 1e-3)
        np.testing.assert_allclose(info.cycle_time_s(T2STAR, 2, t_dose_s=1e-6), 4.4e-6)

    def test_broadcasts(self):
        out = info.cycle_time_s(np.array([1e-6, 2e-6]), np.array([[2], [11]]))
        assert out.shape == (2, 2)

    @pytest.mark.parametrize('program', [
        pytest.param(ramsey(2e-6), id='ramsey'),
        pytest.param(qsp(np.zeros((6, 3)), 1e-6), id='qsp-5'),
        pytest.param(spin_echo(2e-6), id='echo'),
        pytest.param(cpmg(4, 2e-6), id='cpmg-4'),
    ])
    def test_matches_program_cycle_time(self, program):
        np.testing.assert_allclose(
            info.cycle_time_s(program.interrogation_time_s, program.n_pulses,
                              t_p_s=program.t_p_s, overhead_s=program.overhead_s),
            program.cycle_time_s, rtol=1e-15)

    def test_paper_pulse_share(self):
        # Sec. overhead: for d = 20 the 21 pulses are 16.5 % of the cycle at t_ovh = 2.3 us
        # (t = 1.5 T2*) and 0.98 % at 100 us (t = 3 T2*).
        pulses = 21 * 50e-9
        np.testing.assert_allclose(pulses / info.cycle_time_s(1.5 * T2STAR, 21), 0.165,
                                   atol=5e-4)
        np.testing.assert_allclose(
            pulses / info.cycle_time_s(3 * T2STAR, 21, overhead_s=100e-6), 0.0098, atol=5e-5)

    def test_paper_dose_duty_cycle(self):
        # Sec. overhead: at a 1 ms dose floor the d = 10, t = 3 T2* sequence spends 0.6 % of
        # the cycle accumulating signal.
        t = 3 * T2STAR
        np.testing.assert_allclose(t / info.cycle_time_s(t, 11, t_dose_s=1e-3), 0.006,
                                   atol=5e-5)


class TestSensitivity:
    """eta_T = 1 / sqrt(F / t_cyc) (Eqs. rate-z, eta-photon, our-eta-Hz)."""

    def test_formula(self):
        np.testing.assert_allclose(info.sensitivity_k_per_sqrt_hz(100.0, 4e-6),
                                   1.0 / math.sqrt(100.0 / 4e-6), rtol=1e-15)

    def test_zero_information_is_infinite(self):
        assert info.sensitivity_k_per_sqrt_hz(0.0, 1e-6) == np.inf

    @pytest.mark.parametrize('rate, f_c, chi, eta_mk', [
        pytest.param(1e4, 0.075, 10.27, 12.98, id='1e4-i-ramsey'),
        pytest.param(1e4, 0.075, 12.87, 10.36, id='1e4-i-qsp'),
        pytest.param(1e4, 0.2, 10.27, 4.87, id='1e4-ii-ramsey'),
        pytest.param(1e4, 0.2, 12.87, 3.89, id='1e4-ii-qsp'),
        pytest.param(1e5, 0.075, 10.27, 4.11, id='1e5-i-ramsey'),
        pytest.param(1e5, 0.075, 12.87, 3.28, id='1e5-i-qsp'),
        pytest.param(1e5, 0.2, 10.27, 1.54, id='1e5-ii-ramsey'),
        pytest.param(1e5, 0.2, 12.87, 1.23, id='1e5-ii-qsp'),
        pytest.param(1e6, 0.075, 10.27, 1.30, id='1e6-i-ramsey'),
        pytest.param(1e6, 0.2, 12.87, 0.39, id='1e6-ii-qsp'),
        pytest.param(8e6, 0.075, 10.27, 0.46, id='8e6-i-ramsey'),
        pytest.param(8e6, 0.2, 12.87, 0.14, id='8e6-ii-qsp'),
    ])
    def test_paper_common_unit_table(self, rate, f_c, chi, eta_mk):
        # Eq. our-eta-Hz, eta = 1 / (f_c sqrt(L) chi): information (f_c chi)^2 per photon at
        # L photons per second.
        eta = info.sensitivity_k_per_sqrt_hz((f_c * chi) ** 2, 1.0 / rate)
        np.testing.assert_allclose(eta * 1e3, eta_mk, atol=5e-3)


class TestPhotonBudget:
    """Photons per cycle, F per photon, L_eff and eta_photon at the Ramsey optimum."""

    def test_init_photons(self):
        # n̄_init = n̄_read t_init / t_read = 0.025 x 2 / 0.3 = 0.167 photons per shot.
        extra = info.photons_per_cycle(0.0, include_init=True) - info.photons_per_cycle(0.0)
        np.testing.assert_allclose(extra, 0.025 * 2e-6 / 300e-9, rtol=1e-14)
        np.testing.assert_allclose(extra, 0.167, atol=5e-4)

    def test_init_common_factor(self):
        # Information per photon is rescaled by n̄_read / (n̄_read + n̄_init) = 0.13.
        factor = info.photons_per_cycle(0.0) / info.photons_per_cycle(0.0, include_init=True)
        np.testing.assert_allclose(factor, 0.13, atol=5e-3)
        np.testing.assert_allclose(factor, 0.3 / 2.3, rtol=1e-14)

    def test_init_photons_cancel_in_gain(self, ramsey_peak, qsp_d2):
        def g_photon(include_init):
            fq = info.figures_of_merit(qsp_d2, T0, include_init_photons=include_init)
            fr = info.figures_of_merit(ramsey_peak, T0, include_init_photons=include_init)
            return float(fq.fisher_per_photon / fr.fisher_per_photon)
        np.testing.assert_allclose(g_photon(True), g_photon(False), rtol=1e-12)

    def test_fisher_per_photon(self, ramsey_peak):
        fom = info.figures_of_merit(ramsey_peak, T0)
        np.testing.assert_allclose(fom.fisher_per_photon,
                                   fom.fisher_photon_exact / photons.mean_photons(fom.z),
                                   rtol=1e-14)

    def test_ramsey_peak_chi(self, ramsey_peak):
        fom = info.figures_of_merit(ramsey_peak, T0)
        np.testing.assert_allclose(fom.chi_per_k, 10.27, atol=5e-3)
        assert abs(float(fom.z)) < 7e-4

    def test_effective_photon_rate(self, ramsey_peak):
        # Appendix fair-comparison: L_eff = n̄ / t_cyc ~ 5.7e3 /s (0.025 / 4.4 us = 5682 /s).
        fom = info.figures_of_merit(ramsey_peak, T0)
        l_eff = float(fom.photons_per_cycle / fom.cycle_time_s)
        np.testing.assert_allclose(l_eff, 5.7e3, atol=50.0)
        np.testing.assert_allclose(fom.cycle_time_s, 4.4e-6, rtol=1e-14)

    def test_eta_photon(self, ramsey_peak):
        # Eq. eta-photon: eta = 1 / (C sqrt(n̄0 / t_cyc) chi), the Poisson form at z = 0; the
        # exact-model eta differs by sqrt(F_Poisson(z=0) / F_exact) = 1 + 4.6e-4.
        fom = info.figures_of_merit(ramsey_peak, T0)
        chi = float(fom.chi_per_k)
        eta_paper = 1.0 / (C * math.sqrt(NBAR0 / fom.cycle_time_s) * chi)
        correction = math.sqrt(NBAR0 * C ** 2 * chi ** 2 / float(fom.fisher_photon_exact))
        assert abs(correction - 1.0) < 1e-3
        np.testing.assert_allclose(fom.eta_photon_k_per_sqrt_hz, eta_paper * correction,
                                   rtol=1e-6)

    def test_figures_consistent(self):
        prog = qsp([[0.1, 1.2, 0.3], [0.4, 0.8, -0.2], [0.0, 1.5, 0.7]], 1e-6)
        temps = np.array([304.9, 305.0, 305.2])
        fom = info.figures_of_merit(prog, temps)
        res = response(prog, temps)
        fb = info.fisher_binary(res.z, res.dz_dt_per_k)
        fe = info.fisher_photon_exact(res.z, res.dz_dt_per_k)
        assert fom.fisher_binary.shape == temps.shape
        np.testing.assert_allclose(fom.fisher_binary, fb, rtol=1e-15)
        np.testing.assert_allclose(fom.rate_binary_per_k2_s, fb / prog.cycle_time_s,
                                   rtol=1e-15)
        np.testing.assert_allclose(fom.rate_photon_per_k2_s, fe / prog.cycle_time_s,
                                   rtol=1e-15)
        np.testing.assert_allclose(fom.eta_binary_k_per_sqrt_hz,
                                   np.sqrt(prog.cycle_time_s / fb), rtol=1e-14)
        np.testing.assert_allclose(fom.duty_cycle, 2e-6 / prog.cycle_time_s, rtol=1e-15)


class TestGains:
    """Eqs. Gchi-GF, GFdot-Gphoton, peak-gains on a hand-made example."""

    TIMES = np.array([1e-6, 2e-6, 3e-6])
    F_QSP = np.array([10.0, 30.0, 40.0])
    F_RAM = np.array([20.0, 25.0, 10.0])

    def cycles(self, depth, t_p=50e-9, ovh=2.3e-6):
        return ovh + self.TIMES + (depth + 1) * t_p, ovh + self.TIMES + 2 * t_p

    def test_equal_time_and_peak(self):
        np.testing.assert_allclose(info.equal_time_gain(self.F_QSP, self.F_RAM),
                                   [0.5, 1.2, 4.0], rtol=1e-15)
        np.testing.assert_allclose(info.peak_gain(self.F_QSP, self.F_RAM), 40.0 / 25.0,
                                   rtol=1e-15)

    def test_global_rate_gain(self):
        tq, tr = self.cycles(3)
        expected = np.max(self.F_QSP / tq) / np.max(self.F_RAM / tr)
        got = info.rate_gain(self.F_QSP, self.F_RAM, self.TIMES, 3)
        np.testing.assert_allclose(got, expected, rtol=1e-14)
        # Hand values: max F_QSP / t_cyc at t = 3 us (40 / 5.5 us), Ramsey at 1 us (20 / 3.4 us).
        np.testing.assert_allclose(got, (40.0 / 5.5) / (20.0 / 3.4), rtol=1e-12)

    def test_equal_time_rate_gain(self):
        tq, tr = self.cycles(3)
        got = info.rate_gain(self.F_QSP, self.F_RAM, self.TIMES, 3, equal_time=True)
        np.testing.assert_allclose(got, self.F_QSP / self.F_RAM * tr / tq, rtol=1e-14)

    def test_global_differs_from_best_equal_time(self):
        glob = info.rate_gain(self.F_QSP, self.F_RAM, self.TIMES, 3)
        eq = info.rate_gain(self.F_QSP, self.F_RAM, self.TIMES, 3, equal_time=True)
        assert glob < eq.max()

    def test_dose_floor_gives_peak_gain(self):
        # Sec. overhead: a dose floor above every busy time makes t_cyc common, so the global
        # rate gain equals the per-shot peak-to-peak gain.
        got = info.rate_gain(self.F_QSP, self.F_RAM, self.TIMES, 10, t_dose_s=1e-3)
        np.testing.assert_allclose(got, info.peak_gain(self.F_QSP, self.F_RAM), rtol=1e-14)

    def test_zero_overhead_zero_pulses(self):
        got = info.rate_gain(self.F_QSP, self.F_RAM, self.TIMES, 3, t_p_s=0.0, overhead_s=0.0)
        np.testing.assert_allclose(
            got, np.max(self.F_QSP / self.TIMES) / np.max(self.F_RAM / self.TIMES), rtol=1e-14)

    def test_depth_one_equals_ramsey(self):
        got = info.rate_gain(self.F_RAM, self.F_RAM, self.TIMES, 1)
        np.testing.assert_allclose(got, 1.0, rtol=1e-15)


class TestOneReadoutModel:
    """The readout model is defined once, in nv_core.photons; information only uses it."""

    @staticmethod
    def top_level_definitions(module):
        tree = ast.parse(inspect.getsource(module))
        return {node.name for node in tree.body
                if isinstance(node, (ast.FunctionDef, ast.ClassDef))}

    def test_every_public_function_comes_from_information_or_photons(self):
        # Public: the names of __all__ (imported helpers such as response are not).
        functions = [(name, getattr(info, name)) for name in info.__all__
                     if inspect.isfunction(getattr(info, name))]
        assert len(functions) >= 10
        for name, obj in functions:
            assert obj.__module__ in ('nv_core.information', 'nv_core.photons'), name

    def test_no_photons_function_is_redefined_in_information(self):
        readout = {name for name, obj in vars(photons).items()
                   if inspect.isfunction(obj) and obj.__module__ == 'nv_core.photons'}
        assert {'mean_photons', 'poisson_pmf', 'count_probabilities', 'photon_cutoff',
                'fisher_photon_exact', 'fisher_photon_poisson'} <= readout
        assert not readout & self.top_level_definitions(info)
        for name in readout & set(vars(info)):
            assert getattr(info, name) is getattr(photons, name), name

    @pytest.mark.parametrize('name', ['mean_photons', 'fisher_photon_exact',
                                      'fisher_photon_poisson'])
    def test_re_exports_are_the_photons_functions(self, name):
        assert name in info.__all__
        assert getattr(info, name) is getattr(photons, name)

    def test_all_lists_every_definition(self):
        for name in info.__all__:
            assert hasattr(info, name), name
        public = {n for n in self.top_level_definitions(info) if not n.startswith('_')}
        assert public <= set(info.__all__)

    def test_photons_does_not_import_information(self):
        tree = ast.parse(inspect.getsource(photons))
        imported = {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
        imported |= {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import)
                     for alias in node.names}
        assert 'nv_core.information' not in imported
        assert 'nv_core.photons' in {
            node.module for node in ast.walk(ast.parse(inspect.getsource(info)))
            if isinstance(node, ast.ImportFrom)}


class TestTimingDefaults:
    """The timing defaults are the constants of nv_core.parameters, not literals."""

    @pytest.mark.parametrize('function, argument, constant', [
        pytest.param(info.cycle_time_s, 't_p_s', 'DEFAULT_T_P_S', id='cycle-t_p'),
        pytest.param(info.cycle_time_s, 'overhead_s', 'DEFAULT_OVERHEAD_S', id='cycle-ovh'),
        pytest.param(info.cycle_time_s, 't_dose_s', 'DEFAULT_T_DOSE_S', id='cycle-dose'),
        pytest.param(info.rate_gain, 't_p_s', 'DEFAULT_T_P_S', id='gain-t_p'),
        pytest.param(info.rate_gain, 'overhead_s', 'DEFAULT_OVERHEAD_S', id='gain-ovh'),
        pytest.param(info.rate_gain, 't_dose_s', 'DEFAULT_T_DOSE_S', id='gain-dose'),
        pytest.param(info.photons_per_cycle, 't_init_s', 'DEFAULT_T_INIT_S', id='init'),
        pytest.param(info.photons_per_cycle, 't_read_s', 'DEFAULT_T_READ_S', id='read'),
    ])
    def test_default_is_the_parameters_constant(self, function, argument, constant):
        default = inspect.signature(function).parameters[argument].default
        assert default == getattr(parameters, constant)

    def test_no_timing_literals_in_the_source(self):
        source = inspect.getsource(info)
        for literal in ('50e-9', '2.3e-6', '2e-6', '300e-9', '305.0'):
            assert literal not in source, literal
