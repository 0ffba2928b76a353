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

"""Tests of nv_core.transduction: r(T), B0, omega_q(T) and kappa(T) against the paper."""

import numpy as np
from nv_core.parameters import DEFAULT_PARAMETERS, TWO_PI
from nv_core.transduction import (
    bias_field_t,
    dipole_field_t,
    hydrogel_radius_m,
    hydrogel_radius_slope_m_per_k,
    kappa_rad_s_per_k,
    qubit_frequency_rad_s,
    qubit_frequency_slope_rad_s_per_k,
)
import pytest
import scipy.optimize

T_C = DEFAULT_PARAMETERS.t_c_k
T_TARGET = DEFAULT_PARAMETERS.t_target_k
MHZ = 1e6


def _central_difference(func, temperature_k, step_k):
    return (func(temperature_k + step_k) - func(temperature_k - step_k)) / (2.0 * step_k)


class TestPaperScales:
    """The spectral scales of Table tab:units, to the precision the paper prints."""

    def test_radius_at_t_c(self):
        # The sigmoid is 1/2 at T_c: r = (r_low + r_high) / 2 = 450 nm.
        np.testing.assert_allclose(hydrogel_radius_m(T_C), 450e-9, rtol=1e-14)

    def test_b0_at_t_c_exact(self):
        # B0 = B_ref (550 / 450)^3.
        np.testing.assert_allclose(bias_field_t(T_C), 0.27e-3 * (11.0 / 9.0) ** 3, rtol=1e-14)

    def test_b0_at_t_c_paper(self):
        # Paper: 0.493 mT (3 decimals).
        assert abs(bias_field_t(T_C) * 1e3 - 0.493) < 5e-4

    def test_zeeman_shift_at_t_c_paper(self):
        # Paper: gamma_e B0(T_c) = 2 pi x 13.80 MHz.
        shift_mhz = DEFAULT_PARAMETERS.gamma_e_rad_s_per_t * bias_field_t(T_C) / TWO_PI / MHZ
        assert abs(shift_mhz - 13.80) < 5e-3

    def test_qubit_frequency_at_t_c_paper(self):
        # Paper: omega_q(T_c) = 2 pi x 2.8562 GHz.
        assert abs(qubit_frequency_rad_s(T_C) / TWO_PI / 1e9 - 2.8562) < 5e-5

    def test_qubit_frequency_is_d_minus_zeeman(self):
        p = DEFAULT_PARAMETERS
        expected = p.zfs_rad_s - p.gamma_e_rad_s_per_t * bias_field_t(T_TARGET)
        np.testing.assert_allclose(qubit_frequency_rad_s(T_TARGET), expected, rtol=1e-15)

    def test_kappa_at_target_paper(self):
        # Paper: kappa(305.0 K) ~ 2 pi x 2.2 MHz/K.
        assert abs(kappa_rad_s_per_k(T_TARGET) / TWO_PI / MHZ - 2.2) < 0.05

    def test_kappa_at_t_c_analytic(self):
        # At T_c: dr/dT = -(r_high - r_low) k / 4 and kappa = 3 gamma_e B0 |dr/dT| / r.
        p = DEFAULT_PARAMETERS
        dr_dt = -(p.r_high_m - p.r_low_m) * p.k_per_k / 4.0
        b0 = p.b_ref_t * (11.0 / 9.0) ** 3
        expected = 3.0 * p.gamma_e_rad_s_per_t * b0 * abs(dr_dt) / 450e-9
        np.testing.assert_allclose(kappa_rad_s_per_k(T_C), expected, rtol=1e-13)

    def test_kappa_peak_paper(self):
        # Paper: peak ~ 2 pi x 2.8 MHz/K at T ~ 306.9 K; located numerically.
        res = scipy.optimize.minimize_scalar(
            lambda t: -kappa_rad_s_per_k(t), bounds=(303.0, 311.0), method='bounded',
            options={'xatol': 1e-8})
        assert res.success
        assert abs(res.x - 306.9) < 0.05
        assert abs(-res.fun / TWO_PI / MHZ - 2.8) < 0.05

    def test_kappa_peak_is_stationary(self):
        # Independent of the optimiser: the slope of kappa changes sign around 306.9 K.
        grid = np.linspace(306.0, 308.0, 2001)
        peak = grid[np.argmax(kappa_rad_s_per_k(grid))]
        assert abs(peak - 306.9) < 0.05


class TestLimitsAndSigns:
    """Asymptotes of the sigmoid and the sign of the slope."""

    @pytest.mark.parametrize('temperature_k, expected_m', [
        pytest.param(200.0, 550e-9, id='cold-swollen'),
        pytest.param(400.0, 350e-9, id='hot-collapsed'),
    ])
    def test_radius_limits(self, temperature_k, expected_m):
        np.testing.assert_allclose(hydrogel_radius_m(temperature_k), expected_m, rtol=1e-12)

    def test_radius_decreases_on_heating(self):
        grid = np.linspace(295.0, 315.0, 201)
        assert np.all(np.diff(hydrogel_radius_m(grid)) < 0.0)
        assert np.all(hydrogel_radius_slope_m_per_k(grid) < 0.0)

    def test_frequency_slope_negative(self):
        grid = np.linspace(295.0, 315.0, 201)
        assert np.all(qubit_frequency_slope_rad_s_per_k(grid) < 0.0)

    def test_kappa_is_abs_slope(self):
        grid = np.linspace(295.0, 315.0, 201)
        np.testing.assert_array_equal(kappa_rad_s_per_k(grid),
                                      -qubit_frequency_slope_rad_s_per_k(grid))

    def test_dipole_reference(self):
        np.testing.assert_allclose(dipole_field_t(550e-9), 0.27e-3, rtol=1e-15)

    def test_dipole_inverse_cube(self):
        np.testing.assert_allclose(dipole_field_t(275e-9), 8.0 * 0.27e-3, rtol=1e-14)


class TestAnalyticSlopes:
    """Analytic derivatives against central finite differences."""

    # Step 1e-4 K: truncation ~ (k h)^2 / 6 ~ 4e-10 relative for the sigmoid (k = 0.5 / K);
    # rounding ~ ulp(omega_q) / (2 h) ~ 2e-2 rad/s/K, i.e. ~1e-9 of kappa near T_c.
    STEP_K = 1e-4
    GRID = np.linspace(299.0, 311.0, 49)

    def test_frequency_slope(self):
        fd = _central_difference(qubit_frequency_rad_s, self.GRID, self.STEP_K)
        np.testing.assert_allclose(qubit_frequency_slope_rad_s_per_k(self.GRID), fd,
                                   rtol=1e-7)

    def test_radius_slope(self):
        fd = _central_difference(hydrogel_radius_m, self.GRID, self.STEP_K)
        np.testing.assert_allclose(hydrogel_radius_slope_m_per_k(self.GRID), fd, rtol=1e-7)

    def test_slope_with_other_parameters(self):
        params = DEFAULT_PARAMETERS.replace(k_per_k=1.3, t_c_k=307.0, b_ref_t=0.4e-3)

        def omega(t):
            return qubit_frequency_rad_s(t, params)

        # Steeper gel (k = 1.3 / K): stay within ~3/k of T_c, where the slope is far above the
        # rounding floor ulp(omega_q) / (2 h) ~ 2e-2 rad/s/K.
        grid = np.linspace(305.0, 309.0, 33)
        fd = _central_difference(omega, grid, self.STEP_K)
        np.testing.assert_allclose(qubit_frequency_slope_rad_s_per_k(grid, params), fd,
                                   rtol=1e-7)


class TestBroadcasting:
    """Every function accepts scalars and arrays and keeps the input shape."""

    FUNCS = [
        pytest.param(hydrogel_radius_m, id='radius'),
        pytest.param(hydrogel_radius_slope_m_per_k, id='radius-slope'),
        pytest.param(bias_field_t, id='B0'),
        pytest.param(qubit_frequency_rad_s, id='omega_q'),
        pytest.param(qubit_frequency_slope_rad_s_per_k, id='omega_q-slope'),
        pytest.param(kappa_rad_s_per_k, id='kappa'),
    ]

    @pytest.mark.parametrize('func', FUNCS)
    def test_array_shape_and_values(self, func):
        temps = np.linspace(300.0, 310.0, 12).reshape(3, 4)
        out = func(temps)
        assert out.shape == (3, 4)
        per_point = np.array([float(func(float(t))) for t in temps.ravel()]).reshape(3, 4)
        np.testing.assert_allclose(out, per_point, rtol=1e-15)

    @pytest.mark.parametrize('func', FUNCS)
    def test_scalar_gives_zero_dim(self, func):
        assert np.shape(func(305.0)) == ()

    def test_list_input(self):
        out = qubit_frequency_rad_s([304.0, 305.0])
        np.testing.assert_allclose(out, [qubit_frequency_rad_s(304.0),
                                         qubit_frequency_rad_s(305.0)], rtol=1e-15)
