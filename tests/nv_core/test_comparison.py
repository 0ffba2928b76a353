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

"""The model's predictions of the demo and its comparison run (nv_core.comparison)."""

import math

import numpy as np
from nv_core.comparison import (compare, measured_rate, PAPER_T_P_S, predict, setting,
                                SETTINGS, timing_of)
from nv_core.errors import ParameterError, ProgramError
from nv_core.inference import TemperatureFilter
from nv_core.information import figures_of_merit
from nv_core.library import build_program
from nv_core.parameters import T_TARGET_K
from nv_core.simulation import ConstantTrajectory, SimulatedSensor
import pytest


@pytest.fixture(scope='module')
def comparisons():
    return {item.name: compare(item) for item in SETTINGS}


class TestPaperGains:

    @pytest.mark.parametrize('name, paper, digits', [
        # Sec. "The duty cycle sets the rate gain", table of G_rate against t_ovh/T2*.
        pytest.param('fast_readout', 1.051, 3, id='d3-2.3us'),
        pytest.param('slow_readout', 1.508, 3, id='d10-100us'),
        # Same section: above t_dose ~ 8.3 us the rate gain is G_F^peak(d=10) = 1.57.
        pytest.param('dose_floor', 1.57, 2, id='d10-dose-1ms'),
    ])
    def test_g_rate_is_the_papers(self, comparisons, name, paper, digits):
        item = comparisons[name]
        assert round(item.g_rate, digits) == paper
        assert item.setting.paper_g_rate == paper and item.setting.paper_digits == digits

    @pytest.mark.parametrize('name', [s.name for s in SETTINGS])
    def test_photon_gain_equals_the_binary_g_rate(self, comparisons, name):
        # Both programs sit on their fringe's zero crossing: the photon-counting rate ratio
        # (what the backend + filter measure) is the paper's binary-readout G_rate.
        item = comparisons[name]
        np.testing.assert_allclose(item.photon_gain, item.g_rate, rtol=2e-4)
        assert abs(float(figures_of_merit(item.qsp_program, T_TARGET_K).z)) < 1e-3
        assert abs(float(figures_of_merit(item.ramsey_program, T_TARGET_K).z)) < 1e-3

    def test_rate_optima_on_the_paper_grid(self, comparisons):
        # The Ramsey rate optimum at 2.3 us lies at t/T2* = 0.75 (Sec. Fisher-information rate).
        assert comparisons['fast_readout'].ramsey_t_over_t2star == 0.75
        assert comparisons['fast_readout'].qsp_program.depth == 3
        assert comparisons['slow_readout'].qsp_program.depth == 10

    def test_programs_have_the_settings_timing(self, comparisons):
        slow = comparisons['slow_readout'].qsp_program
        np.testing.assert_allclose(slow.t_init_s + slow.t_read_s + slow.t_dead_s, 100e-6,
                                   rtol=1e-12)
        dose = comparisons['dose_floor']
        assert dose.ramsey_program.cycle_time_s == dose.qsp_program.cycle_time_s == 1e-3
        assert all(p.t_p_s == PAPER_T_P_S for c in comparisons.values()
                   for p in (c.ramsey_program, c.qsp_program))


class TestPredict:

    def test_eta_is_one_over_root_rate(self):
        program = build_program('qsp', depth=3, t_over_t2star=1.0)
        pred = predict(program, T_TARGET_K)
        fom = figures_of_merit(program, T_TARGET_K)
        np.testing.assert_allclose(pred.info_per_second_k2_s,
                                   float(fom.fisher_photon_exact) / program.cycle_time_s,
                                   rtol=1e-12)
        np.testing.assert_allclose(pred.eta_t_k_sqrt_hz, 1.0 / math.sqrt(
            pred.info_per_second_k2_s), rtol=1e-12)
        np.testing.assert_allclose(pred.posterior_variance_k2(4.0),
                                   pred.eta_t_k_sqrt_hz ** 2 / 4.0, rtol=1e-12)

    def test_dose_floor_sets_the_cycle(self):
        timing = timing_of(setting('dose_floor'))
        program = build_program('ramsey', t_over_t2star=1.0, **timing)
        fast = build_program('ramsey', t_over_t2star=1.0,
                             **dict(timing, t_dose_s=0.0))
        ratio = predict(fast, T_TARGET_K).info_per_second_k2_s / predict(
            program, T_TARGET_K).info_per_second_k2_s
        np.testing.assert_allclose(ratio, 1e-3 / fast.cycle_time_s, rtol=1e-9)

    def test_a_filter_reaches_the_predicted_rate(self):
        # The measurement of the comparison run, ROS-free: the posterior precision of a
        # localised filter grows at the predicted F_ph / t_cyc (efficiency ~ 1).
        item = compare(setting('fast_readout'), shots=20000)
        program = item.qsp_program
        sensor = SimulatedSensor(ConstantTrajectory(T_TARGET_K), np.random.default_rng(7))
        sensor.arm(program)
        filt = TemperatureFilter(304.95, 305.05)
        for _ in range(5):
            batch = sensor.run()
            filt.update(program, batch.histogram, lab_time_end_s=batch.lab_end_s)
        start, lab0 = filt.summary().posterior_variance_k2, sensor.lab_time_s
        for _ in range(40):          # 8e5 shots, ~2e4 photons: ~1 % statistical error
            batch = sensor.run()
            filt.update(program, batch.histogram, lab_time_end_s=batch.lab_end_s)
        rate = measured_rate(start, filt.summary().posterior_variance_k2,
                             sensor.lab_time_s - lab0)
        np.testing.assert_allclose(rate, item.qsp.info_per_second_k2_s, rtol=0.05)


class TestErrors:

    def test_unknown_setting(self):
        with pytest.raises(ProgramError, match='setting'):
            setting('bogus')

    def test_compare_needs_a_setting(self):
        with pytest.raises(ProgramError, match='setting'):
            compare('fast_readout')

    def test_predict_bad_temperature(self):
        with pytest.raises(ParameterError, match='temperature_k'):
            predict(build_program('ramsey'), -1.0)

    @pytest.mark.parametrize('lab', [pytest.param(0.0, id='zero'),
                                     pytest.param(float('nan'), id='nan')])
    def test_measured_rate_bad_time(self, lab):
        with pytest.raises(ProgramError, match='lab_time_s'):
            measured_rate(1.0, 0.5, lab)
