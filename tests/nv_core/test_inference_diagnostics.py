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
Tests of nv_core.inference.diagnostics against the paper's analytic results and numbers.

Paper numbers are compared within half a unit of their last printed digit
(:mod:`nv_core.paper.reference`).
"""

import math

import numpy as np
from nv_core.analysis import optimize_readout_phase
from nv_core.angle_table import load_default_angle_table
from nv_core.decoherence import t2_s
from nv_core.errors import FieldError, ParameterError, ProgramError
from nv_core.inference import TemperatureFilter
from nv_core.inference.diagnostics import (cramer_rao_variance, fisher_diagnostics,
                                           fisher_record, FisherFigures, optimal_ramsey,
                                           posterior_efficiency, RAMSEY_RESOLUTION_K)
from nv_core.paper import reference
from nv_core.parameters import DEFAULT_PARAMETERS, NVParameters
from nv_core.photons import sample_histogram
from nv_core.programs import ramsey
from nv_core.response import response
import pytest

P = DEFAULT_PARAMETERS
T2STAR = P.t2_star_s
T0 = P.t_target_k
#: Table common-unit (``tab:common-unit``), column (ii) f_c = C = 0.20, L = 1e5 /s: Ramsey.
RAMSEY_ETA_MK_AT_1E5 = reference.Printed('1.54', 'tab:common-unit')
#: The fields a FisherDiagnostics message carries besides its header.
MESSAGE_FIELDS = ('content_hash', 'temperature_k', 'info_binary_per_shot_k2',
                  'info_photon_per_shot_k2', 'info_per_second_k2_s', 'info_per_photon_k2',
                  'eta_t_k_sqrt_hz', 'duty_cycle', 'gain_over_ramsey', 'cramer_rao_variance_k2',
                  'posterior_variance_k2', 'efficiency', 'shots_used')


def phase_optimised_ramsey(t_over_t2star, **timing):
    """Return Ramsey at t = x T2* with the closed-form phase of largest |dz/dT|."""
    return optimize_readout_phase(ramsey(t_over_t2star * T2STAR, 0.0, **timing)).program


@pytest.fixture(scope='module')
def ramsey_peak():
    """Ramsey at the paper's per-shot working point t = T2* (chi_T = 10.27 / K)."""
    return phase_optimised_ramsey(1.0)


@pytest.fixture(scope='module')
def table():
    """Return the shipped table of optimal angles."""
    return load_default_angle_table()


class TestWorkingPoint:
    """The figures of phase-optimised Ramsey at t = T2*, T = 305 K (Sec. Methods)."""

    def test_binary_information_is_chi_squared(self, ramsey_peak):
        # At the zero crossing F_C^(z) = chi^2 (Eq. FCz), chi = 10.27 / K (Table summary).
        figures = fisher_diagnostics(ramsey_peak, T0)
        printed = reference.SUMMARY[('ramsey', 1)]['chi_peak_per_k']
        assert printed.matches(math.sqrt(figures.info_binary_per_shot_k2))

    def test_eta_is_the_photon_formula(self, ramsey_peak):
        # Eq. eta-photon: eta = 1 / (C chi sqrt(n0 / t_cyc)), to first order in the photon
        # means (the exact mixture differs by ~1e-3 from the Poisson approximation).
        figures = fisher_diagnostics(ramsey_peak, T0)
        res = response(ramsey_peak, T0)
        chi = abs(float(res.dz_dt_per_k))
        expected = 1.0 / (P.contrast * chi * math.sqrt(P.nbar0_photons / 4.4e-6))
        np.testing.assert_allclose(figures.eta_t_k_sqrt_hz, expected, rtol=1e-3)

    def test_eta_matches_the_common_unit_table(self, ramsey_peak):
        # Table common-unit: eta = 1 / (C sqrt(L) chi); ours is at L_eff = n0 / t_cyc.
        figures = fisher_diagnostics(ramsey_peak, T0)
        l_eff = P.nbar0_photons / ramsey_peak.cycle_time_s
        assert RAMSEY_ETA_MK_AT_1E5.matches(1e3 * figures.eta_t_k_sqrt_hz * math.sqrt(
            l_eff / 1e5))

    def test_rates_use_the_full_cycle(self, ramsey_peak):
        # t_cyc = t_init + t_read + t + 2 t_p = 2 + 0.3 + 2 + 0.1 us (Eq. tcyc-ram).
        figures = fisher_diagnostics(ramsey_peak, T0)
        np.testing.assert_allclose(figures.info_per_second_k2_s,
                                   figures.info_photon_per_shot_k2 / 4.4e-6, rtol=1e-12)
        np.testing.assert_allclose(figures.eta_t_k_sqrt_hz,
                                   1.0 / math.sqrt(figures.info_per_second_k2_s), rtol=1e-12)
        np.testing.assert_allclose(figures.duty_cycle, 2.0 / 4.4, rtol=1e-12)

    def test_photon_information_is_the_poisson_limit(self, ramsey_peak):
        # Eq. eta-photon at z = 0: F_ph = n0 C^2 chi^2, so F_ph / n0 = C^2 chi^2 (Eq.
        # Fperphoton with readout photons only).
        figures = fisher_diagnostics(ramsey_peak, T0)
        chi2 = figures.info_binary_per_shot_k2
        np.testing.assert_allclose(figures.info_photon_per_shot_k2,
                                   P.nbar0_photons * P.contrast ** 2 * chi2, rtol=1.5e-3)
        np.testing.assert_allclose(figures.info_per_photon_k2, P.contrast ** 2 * chi2,
                                   rtol=1.5e-3)

    def test_dose_floor_sets_the_cycle(self, ramsey_peak):
        # Eq. tcyc-dose: a 1 ms floor makes t_cyc = 1 ms; the per-shot figures stay.
        floored = ramsey_peak.replace(t_dose_s=1e-3)
        free, dosed = fisher_diagnostics(ramsey_peak, T0), fisher_diagnostics(floored, T0)
        np.testing.assert_allclose(dosed.info_photon_per_shot_k2,
                                   free.info_photon_per_shot_k2, rtol=1e-12)
        np.testing.assert_allclose(dosed.info_per_second_k2_s,
                                   dosed.info_photon_per_shot_k2 / 1e-3, rtol=1e-12)
        np.testing.assert_allclose(dosed.duty_cycle, T2STAR / 1e-3, rtol=1e-12)

    def test_as_dict_has_the_message_fields(self, ramsey_peak):
        figures = fisher_diagnostics(ramsey_peak, T0)
        assert isinstance(figures, FisherFigures)
        data = figures.as_dict()
        assert tuple(data) == MESSAGE_FIELDS[:9]
        assert data['content_hash'] == ramsey_peak.content_hash()
        assert data['temperature_k'] == T0


class TestRamseyReference:
    """The phase-optimised Ramsey program under the same overhead."""

    def test_gain_of_the_reference_over_itself_is_one(self, ramsey_peak):
        ref = optimal_ramsey(ramsey_peak, T0)
        assert fisher_diagnostics(ref.program, T0).gain_over_ramsey == pytest.approx(
            1.0, abs=1e-12)

    @pytest.mark.parametrize('t_over_t2star, phase_shift', [
        pytest.param(0.5, 0.0, id='short'),
        pytest.param(0.75, 0.0, id='paper-rate-optimum'),
        pytest.param(0.8, 0.05, id='near-optimum-phase-off'),
        pytest.param(1.0, 0.0, id='per-shot-optimum'),
        pytest.param(2.0, 0.0, id='long'),
    ])
    def test_no_ramsey_beats_the_reference(self, t_over_t2star, phase_shift):
        other = phase_optimised_ramsey(t_over_t2star)
        other = other.replace(euler_rad=[other.euler_rad[0], (
            0.0, 0.5 * math.pi, other.euler_rad[1][2] + phase_shift)])
        assert fisher_diagnostics(other, T0).gain_over_ramsey <= 1.0 + 1e-9

    def test_working_point_is_the_papers_photon_rate_optimum(self, ramsey_peak):
        # The photon-rate objective puts z slightly on the dark side (appendix
        # objective-comparison: -0.035 < z < -0.017), tau near the rate optimum 0.75 T2*.
        ref = optimal_ramsey(ramsey_peak, T0)
        low, high = reference.PHOTON_RATE_Z_RANGE
        z = float(response(ref.program, T0).z)
        assert low.value <= z <= high.value
        assert 0.7 <= ref.tau_s / T2STAR <= 0.85

    def test_reference_has_the_programs_timing(self, table):
        program = table.lookup(5, 1.0).program(t_dead_s=1e-6, t_dose_s=6e-6, t_p_s=20e-9)
        ref = optimal_ramsey(program, T0).program
        for name in ('t_init_s', 't_read_s', 't_dead_s', 't_dose_s', 't_p_s',
                     'mw_frequency_hz', 'operating_temperature_k'):
            assert getattr(ref, name) == getattr(program, name), name
        assert ref.protocol == 'ramsey'

    def test_optimum_follows_the_overhead(self, ramsey_peak):
        # A large overhead moves the rate optimum towards the per-shot optimum t ~ T2*.
        fast = optimal_ramsey(ramsey_peak, T0)
        slow = optimal_ramsey(ramsey_peak.replace(t_dead_s=1e-3), T0)
        assert slow.tau_s > 1.1 * fast.tau_s
        assert 0.9 <= slow.tau_s / T2STAR <= 1.1

    def test_tau_is_cached_per_rounded_temperature(self, ramsey_peak):
        a = optimal_ramsey(ramsey_peak, T0)
        b = optimal_ramsey(ramsey_peak, T0 + 0.3 * RAMSEY_RESOLUTION_K)
        # The same optimum, scaled with the coherence time.
        assert b.tau_s == pytest.approx(a.tau_s * t2_s(b.temperature_k) / t2_s(T0), rel=1e-12)
        assert b.temperature_k == T0 + 0.3 * RAMSEY_RESOLUTION_K
        # The readout phase follows the detuning at the exact temperature.
        assert b.phase_rad != a.phase_rad

    @pytest.mark.parametrize('offset_k', [
        pytest.param(0.0, id='on-the-rounding-grid'),
        pytest.param(0.4 * RAMSEY_RESOLUTION_K, id='between-grid-points'),
        pytest.param(0.25, id='quarter-kelvin-off-resonance'),
        pytest.param(4.2, id='where-t2-changes-fast'),
        pytest.param(-3.8, id='below-where-t2-changes-fast'),
    ])
    def test_reference_is_a_maximum_at_the_exact_temperature(self, ramsey_peak, offset_k):
        # No nearby tau or phase does better than the cached optimum (to 1e-5).
        temp = T0 + offset_k
        ref = optimal_ramsey(ramsey_peak, temp)
        for tau_factor in (0.99, 1.0, 1.01):
            for dphi in (-0.01, 0.0, 0.01):
                other = ramsey(ref.tau_s * tau_factor, ref.phase_rad + dphi)
                rate = fisher_diagnostics(other, temp, ramsey_reference=ref.program)
                assert rate.gain_over_ramsey <= 1.0 + 1e-5, (tau_factor, dphi)

    @pytest.mark.parametrize('temp', [305.23, 307.71, 301.38])
    def test_the_binned_optimum_is_the_exact_one_to_1e_5(self, ramsey_peak, temp):
        # The optimum found at the bin's temperature, tau scaled by T2, against the optimum
        # searched at the exact temperature (drive resonant there).
        from nv_core.inference import diagnostics
        from nv_core.programs import resonant_frequency_hz

        p = ramsey_peak
        timing = (p.t_init_s, p.t_read_s, p.t_dead_s, p.t_dose_s, p.t_p_s, p.mw_frequency_hz,
                  p.operating_temperature_k)
        exact_timing = timing[:5] + (resonant_frequency_hz(temp), temp)
        tau, offset = diagnostics._ramsey_optimum(exact_timing, temp, DEFAULT_PARAMETERS)
        phase = diagnostics._closed_form_phase(tau, timing, temp, DEFAULT_PARAMETERS) + offset
        exact = diagnostics._photon_rate(
            diagnostics._ramsey_program(tau, phase, timing, DEFAULT_PARAMETERS), temp,
            DEFAULT_PARAMETERS)
        binned = optimal_ramsey(p, temp).info_per_second_k2_s
        assert binned == pytest.approx(exact, rel=1e-5)

    def test_explicit_reference_is_used(self, ramsey_peak):
        figures = fisher_diagnostics(ramsey_peak, T0, ramsey_reference=ramsey_peak)
        assert figures.gain_over_ramsey == pytest.approx(1.0, abs=1e-12)


class TestGainAgainstThePaper:
    """Gains of shipped QSP programs against the paper's G_rate (Eq. peak-gains)."""

    @staticmethod
    def best_rate_entry(table, depth, **timing):
        return max((e.program(**timing) for e in table.entries if e.depth == depth),
                   key=lambda p: fisher_diagnostics(
                       p, T0, ramsey_reference=p).info_per_second_k2_s)

    @pytest.mark.parametrize('depth', [pytest.param(3, id='d3'), pytest.param(5, id='d5')])
    def test_rate_gain_at_the_nominal_overhead(self, table, depth):
        # Table summary, G_rate at t_ovh = 2.3 us, t_p = 50 ns: each protocol at its best t
        # of the paper's grid; the Ramsey grid optimum is t = 0.75 T2*.
        program = self.best_rate_entry(table, depth)
        grid_ramsey = phase_optimised_ramsey(
            reference.RAMSEY_RATE_OPTIMUM_T_OVER_T2STAR.value)
        gain = fisher_diagnostics(program, T0, ramsey_reference=grid_ramsey).gain_over_ramsey
        key = ('summary', ('qsp', depth), 'g_rate_2p3us')
        printed = reference.SUMMARY[key[1]][key[2]]
        assert abs(gain - printed.value) <= reference.tolerance(key, printed)
        # Against the continuous photon-rate optimum the gain is a little smaller.
        default = fisher_diagnostics(program, T0).gain_over_ramsey
        assert 0.99 * gain < default < gain

    def test_rate_gain_under_a_dose_floor_is_the_per_shot_gain(self, table):
        # Sec. overhead: with t_dose >~ 8.3 us the rate gain equals the per-shot gain
        # G_F^peak (d = 10: 1.570) to three decimals.
        program = table.lookup(10, 3.0).program(t_dose_s=1e-3)
        per_shot_ramsey = phase_optimised_ramsey(1.0, t_dose_s=1e-3)
        gain = fisher_diagnostics(program, T0,
                                  ramsey_reference=per_shot_ramsey).gain_over_ramsey
        printed = reference.SUMMARY[('qsp', 10)]['g_f']
        assert printed.matches(gain)


class TestEfficiency:
    """Cramér-Rao variance and efficiency from their inputs, and the message record."""

    @pytest.mark.parametrize('info, expected', [
        pytest.param(4.0, 0.25, id='finite'),
        pytest.param(0.0, math.inf, id='no-data'),
    ])
    def test_cramer_rao_variance(self, info, expected):
        assert cramer_rao_variance(info) == expected

    @pytest.mark.parametrize('bound, var, expected', [
        pytest.param(0.25, 0.25, 1.0, id='at-the-bound'),
        pytest.param(0.1, 0.2, 0.5, id='half'),
        pytest.param(math.inf, 0.2, 0.0, id='no-data'),
    ])
    def test_posterior_efficiency(self, bound, var, expected):
        assert posterior_efficiency(bound, var) == expected

    def test_record_joins_figures_and_a_filter_summary(self, ramsey_peak):
        rng = np.random.default_rng(7)
        filt = TemperatureFilter(303.5, 306.5)
        z = float(response(ramsey_peak, T0).z)
        for _ in range(5):
            filt.update(ramsey_peak, sample_histogram(z, 20000, rng))
        summary = filt.summary()
        figures = fisher_diagnostics(ramsey_peak, summary.mean_k)
        record = fisher_record(figures, summary)
        assert tuple(record) == MESSAGE_FIELDS
        assert record['shots_used'] == 100000
        assert record['efficiency'] == summary.efficiency
        np.testing.assert_allclose(
            record['efficiency'], posterior_efficiency(
                cramer_rao_variance(summary.fisher_information_k2),
                summary.posterior_variance_k2), rtol=1e-12)
        # The filter's information is shots x the per-shot information at the mean.
        np.testing.assert_allclose(summary.fisher_information_k2,
                                   100000 * figures.info_photon_per_shot_k2, rtol=1e-9)


class TestErrors:
    """Bad inputs raise FieldError subclasses naming the input."""

    @pytest.mark.parametrize('program', [
        pytest.param({'protocol': 'ramsey'}, id='dict'),
        pytest.param(None, id='none'),
    ])
    def test_program(self, program):
        with pytest.raises(ProgramError) as info:
            fisher_diagnostics(program, T0)
        assert info.value.field == 'program'

    @pytest.mark.parametrize('temperature', [
        pytest.param(math.nan, id='nan'),
        pytest.param(math.inf, id='inf'),
        pytest.param(-1.0, id='negative'),
        pytest.param(0.0, id='zero'),
        pytest.param(True, id='bool'),
        pytest.param('305', id='string'),
    ])
    def test_temperature(self, ramsey_peak, temperature):
        with pytest.raises(ParameterError) as info:
            fisher_diagnostics(ramsey_peak, temperature)
        assert info.value.field == 'temperature_k'

    def test_params(self, ramsey_peak):
        with pytest.raises(ParameterError) as info:
            fisher_diagnostics(ramsey_peak, T0, params=NVParameters().to_dict())
        assert info.value.field == 'params'

    def test_reference(self, ramsey_peak):
        with pytest.raises(ProgramError) as info:
            fisher_diagnostics(ramsey_peak, T0, ramsey_reference='ramsey')
        assert info.value.field == 'ramsey_reference'

    def test_optimal_ramsey_program(self):
        with pytest.raises(ProgramError) as info:
            optimal_ramsey(3.0, T0)
        assert info.value.field == 'program'

    @pytest.mark.parametrize('info', [
        pytest.param(-1.0, id='negative'),
        pytest.param(math.nan, id='nan'),
        pytest.param(math.inf, id='inf'),
        pytest.param(None, id='none'),
    ])
    def test_cramer_rao_input(self, info):
        with pytest.raises(ParameterError) as error:
            cramer_rao_variance(info)
        assert error.value.field == 'fisher_information_k2'

    @pytest.mark.parametrize('bound, var, field', [
        pytest.param(0.0, 1.0, 'cramer_rao_variance_k2', id='zero-bound'),
        pytest.param(-1.0, 1.0, 'cramer_rao_variance_k2', id='negative-bound'),
        pytest.param(1.0, 0.0, 'posterior_variance_k2', id='zero-variance'),
        pytest.param(1.0, math.inf, 'posterior_variance_k2', id='inf-variance'),
        pytest.param(1.0, math.nan, 'posterior_variance_k2', id='nan-variance'),
    ])
    def test_efficiency_inputs(self, bound, var, field):
        with pytest.raises(ParameterError) as error:
            posterior_efficiency(bound, var)
        assert error.value.field == field

    def test_record_summary(self, ramsey_peak):
        figures = fisher_diagnostics(ramsey_peak, T0)
        with pytest.raises(ParameterError) as error:
            fisher_record(figures, object())
        assert error.value.field == 'summary'

    def test_record_figures(self):
        with pytest.raises(ParameterError) as error:
            fisher_record({'content_hash': ''}, object())
        assert error.value.field == 'figures'

    def test_errors_are_field_errors(self):
        assert issubclass(ParameterError, FieldError)
        assert issubclass(ProgramError, FieldError)


def test_a_retuned_program_reuses_the_ramsey_optimum():
    # A detuning only shifts the Ramsey fringe: the reference of a program whose drive was
    # retuned (as the sequencer does every few mK) is the same rate, from the cached optimum.
    import nv_core.inference.diagnostics as diagnostics
    from nv_core.closed_loop import retune_program

    base = load_default_angle_table().lookup(10, 3.0).program()
    retuned = [retune_program(base, 305.0 + 0.004 * k) for k in range(1, 6)]
    first = diagnostics.optimal_ramsey(base, 305.013)
    misses = diagnostics._ramsey_optimum.cache_info().misses
    for program in retuned:
        ref = diagnostics.optimal_ramsey(program, 305.013)
        assert math.isclose(ref.info_per_second_k2_s, first.info_per_second_k2_s,
                            rel_tol=1e-6)
    assert diagnostics._ramsey_optimum.cache_info().misses == misses
