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

"""Tests of nv_core.decoherence: the paper's "Decoherence Model" and its exact free evolution."""

import numpy as np
from nv_core.decoherence import (
    base_relaxation_rate,
    bloch_free_evolution_map,
    collapse_operators,
    free_evolution_superoperator,
    liouvillian,
    rates,
    SIGMA_MINUS,
    SIGMA_PLUS,
    SIGMA_X,
    SIGMA_Y,
    SIGMA_Z,
    superoperator_to_bloch,
    t1_s,
    t2_s,
)
from nv_core.parameters import DEFAULT_PARAMETERS, HBAR_J_S, K_B_J_PER_K, TWO_PI
from nv_core.transduction import qubit_frequency_rad_s
import pytest
import scipy.linalg

P = DEFAULT_PARAMETERS
T_REF = P.t_ref_k
T_TARGET = P.t_target_k
TEMPS = [
    pytest.param(295.0, id='295K'),
    pytest.param(303.0, id='303K'),
    pytest.param(305.0, id='305K'),
    pytest.param(305.15, id='T_ref'),
    pytest.param(306.5, id='306.5K'),
    pytest.param(312.0, id='312K'),
]
#: (tau, T, detuning) cases of a free-evolution block; phases are not multiples of 2 pi.
FREE_CASES = [
    pytest.param(0.5e-6, 305.0, 0.0, id='resonant'),
    pytest.param(2e-6, 303.0, TWO_PI * 3.1e6, id='T2star-detuned'),
    pytest.param(10e-6, 306.5, -TWO_PI * 0.73e6, id='long-negative-detuning'),
    pytest.param(50e-6, 320.0, TWO_PI * 0.211e6, id='T2-floor'),
    pytest.param(200e-6, 310.0, TWO_PI * 41.3e3, id='two-T1'),
    pytest.param(1e-9, 300.0, TWO_PI * 97e6, id='short-far-detuned'),
]


def _vec(rho):
    return rho.reshape(-1, order='F')


def _unvec(v):
    return v.reshape(2, 2, order='F')


def _choi(superop):
    # Choi matrix sum_ij |i><j| (x) S(|i><j|); positive semidefinite iff S is CP.
    choi = np.zeros((4, 4), dtype=complex)
    for i in range(2):
        for j in range(2):
            e = np.zeros((2, 2), dtype=complex)
            e[i, j] = 1.0
            choi += np.kron(e, _unvec(superop @ _vec(e)))
    return choi


class TestRelaxation:
    """T1 by detailed balance with Planck occupation, calibrated at T_ref."""

    def test_t1_at_t_ref(self):
        np.testing.assert_allclose(t1_s(T_REF), 100e-6, rtol=1e-12)

    def test_base_rate_calibration(self):
        n_ref = 1.0 / np.expm1(HBAR_J_S * qubit_frequency_rad_s(T_REF) / (K_B_J_PER_K * T_REF))
        np.testing.assert_allclose(base_relaxation_rate() * (2.0 * n_ref + 1.0), 1e4,
                                   rtol=1e-12)

    @pytest.mark.parametrize('temperature_k', TEMPS)
    def test_planck_occupation(self, temperature_k):
        x = HBAR_J_S * qubit_frequency_rad_s(temperature_k) / (K_B_J_PER_K * temperature_k)
        r = rates(temperature_k)
        np.testing.assert_allclose(r.n_th, 1.0 / (np.exp(x) - 1.0), rtol=1e-9)
        # High-temperature expansion n = 1/x - 1/2 + x/12 (x ~ 4.5e-4; next term x^3).
        np.testing.assert_allclose(r.n_th, 1.0 / x - 0.5 + x / 12.0, rtol=1e-14)

    def test_occupation_magnitude(self):
        # k_B T / (hbar omega_q) at 305 K and 2.856 GHz: n ~ 2224.
        assert 2200.0 < float(rates(T_TARGET).n_th) < 2250.0

    @pytest.mark.parametrize('temperature_k', TEMPS)
    def test_detailed_balance(self, temperature_k):
        r = rates(temperature_k)
        np.testing.assert_allclose(r.gamma_down / r.gamma_up, (r.n_th + 1.0) / r.n_th,
                                   rtol=1e-12)

    @pytest.mark.parametrize('temperature_k', TEMPS)
    def test_longitudinal_is_sum(self, temperature_k):
        r = rates(temperature_k)
        np.testing.assert_allclose(r.longitudinal, r.gamma_down + r.gamma_up, rtol=1e-15)
        np.testing.assert_allclose(t1_s(temperature_k), 1.0 / r.longitudinal, rtol=1e-15)

    @pytest.mark.parametrize('temperature_k', TEMPS)
    def test_z_eq(self, temperature_k):
        r = rates(temperature_k)
        np.testing.assert_allclose(r.z_eq, 1.0 / (2.0 * r.n_th + 1.0), rtol=1e-14)
        # Identity 1 / (2n + 1) = tanh(x / 2) with x = hbar omega / k_B T.
        x = HBAR_J_S * qubit_frequency_rad_s(temperature_k) / (K_B_J_PER_K * temperature_k)
        np.testing.assert_allclose(r.z_eq, np.tanh(0.5 * x), rtol=1e-10)
        # Decay is physical: equilibrium leans to the bright m_s = 0 state.
        assert r.z_eq > 0.0
        np.testing.assert_allclose(
            r.z_eq, (r.gamma_down - r.gamma_up) / (r.gamma_down + r.gamma_up), rtol=1e-10)


class TestTransverse:
    """T2(T) = T2* / (1 + beta (T - T_ref)^2), floored, with 1/T2 = 1/(2 T1) + Gamma_phi."""

    def test_t2_at_target(self):
        # 1 + 0.02 x 0.15^2 = 1.00045.
        np.testing.assert_allclose(t2_s(T_TARGET), 2e-6 / 1.00045, rtol=1e-12)

    def test_t2_at_t_ref(self):
        np.testing.assert_allclose(t2_s(T_REF), 2e-6, rtol=1e-12)

    @pytest.mark.parametrize('temperature_k', [
        pytest.param(300.0, id='300K'),
        pytest.param(310.0, id='310K'),
        pytest.param(316.0, id='316K'),
    ])
    def test_t2_model_above_floor(self, temperature_k):
        expected = 2e-6 / (1.0 + 0.02 * (temperature_k - T_REF) ** 2)
        np.testing.assert_allclose(t2_s(temperature_k), expected, rtol=1e-12)

    @pytest.mark.parametrize('temperature_k', [
        pytest.param(290.0, id='290K'),
        pytest.param(320.0, id='320K'),
        pytest.param(340.0, id='340K'),
    ])
    def test_t2_floor(self, temperature_k):
        # The model would give T2 < 0.5 us (at 320 K: 2 us / 5.41).
        assert 2e-6 / (1.0 + 0.02 * (temperature_k - T_REF) ** 2) < 0.5e-6
        np.testing.assert_allclose(t2_s(temperature_k), 0.5e-6, rtol=1e-12)

    @pytest.mark.parametrize('temperature_k', TEMPS)
    def test_total_transverse_rate(self, temperature_k):
        r = rates(temperature_k)
        np.testing.assert_allclose(r.transverse, 0.5 * r.longitudinal + r.gamma_phi, rtol=1e-14)
        assert r.gamma_phi > 0.0

    def test_t1_limited_sensor_has_no_dephasing_operator(self):
        # T2* = 2 T1: just off T_ref the model rate drops below 1/(2 T1), so Gamma_phi = 0
        # and the transverse rate is the T1 limit.
        params = P.replace(t2_star_s=2.0 * P.t1_base_s)
        r = rates(305.3, params)
        assert float(r.gamma_phi) == 0.0
        np.testing.assert_allclose(r.transverse, 0.5 * r.longitudinal, rtol=1e-15)
        assert len(collapse_operators(305.3, params)) == 2

    def test_arrays(self):
        temps = np.array([[300.0, 305.0], [310.0, 320.0]])
        r = rates(temps)
        for name in ('gamma_down', 'gamma_up', 'gamma_phi', 'longitudinal', 'transverse',
                     'z_eq', 'n_th', 'd_longitudinal', 'd_transverse', 'd_z_eq'):
            assert getattr(r, name).shape == (2, 2), name
        np.testing.assert_allclose(t2_s(temps), [[t2_s(300.0), t2_s(305.0)],
                                                 [t2_s(310.0), t2_s(320.0)]], rtol=1e-15)


class TestRateDerivatives:
    """d_longitudinal, d_transverse, d_z_eq against central finite differences."""

    # Step 1e-3 K: the rates vary on the scale 1/k = 2 K (omega_q) and T (Planck), so the
    # truncation error is ~ (k h)^2 / 6 ~ 4e-8 relative; rounding ~ 1e-16 x rate / h is
    # ~ 1e-9 relative for the smallest derivatives tested. Away from the floor kinks.
    STEP_K = 1e-3

    @pytest.mark.parametrize('name', [
        pytest.param('longitudinal', id='longitudinal'),
        pytest.param('transverse', id='transverse'),
        pytest.param('z_eq', id='z_eq'),
    ])
    @pytest.mark.parametrize('temperature_k', [
        pytest.param(297.0, id='297K'),
        pytest.param(303.0, id='303K'),
        pytest.param(305.0, id='305K'),
        pytest.param(306.9, id='306.9K'),
        pytest.param(314.0, id='314K'),
        pytest.param(325.0, id='325K-floor'),
    ])
    def test_derivative(self, name, temperature_k):
        h = self.STEP_K
        fd = (getattr(rates(temperature_k + h), name)
              - getattr(rates(temperature_k - h), name)) / (2.0 * h)
        analytic = getattr(rates(temperature_k), 'd_' + name)
        np.testing.assert_allclose(analytic, fd, rtol=1e-7, atol=1e-6 if name == 'transverse'
                                   else 0.0)

    def test_transverse_derivative_analytic(self):
        # d(1/T2)/dT = 2 beta (T - T_ref) / T2* above the floor; 0 on the floor.
        np.testing.assert_allclose(rates(305.0).d_transverse, 2 * 0.02 * (-0.15) / 2e-6,
                                   rtol=1e-12)
        assert float(rates(320.0).d_transverse) == 0.0


class TestOperators:
    """Collapse operators and the Liouvillian's vectorisation convention."""

    def test_sigma_minus_lowers_to_bright_state(self):
        # sigma_- = |0><1| takes m_s = -1 (|1>) to m_s = 0 (|0>, z = +1).
        np.testing.assert_array_equal(SIGMA_MINUS @ np.array([0, 1]), [1, 0])
        np.testing.assert_array_equal(SIGMA_PLUS @ np.array([1, 0]), [0, 1])
        np.testing.assert_array_equal(SIGMA_Z @ np.array([1, 0]), [1, 0])

    def test_collapse_operators(self):
        r = rates(T_TARGET)
        ops = collapse_operators(T_TARGET)
        assert len(ops) == 3
        np.testing.assert_allclose(ops[0], np.sqrt(r.gamma_down) * SIGMA_MINUS, rtol=1e-15)
        np.testing.assert_allclose(ops[1], np.sqrt(r.gamma_up) * SIGMA_PLUS, rtol=1e-15)
        np.testing.assert_allclose(ops[2], np.sqrt(0.5 * r.gamma_phi) * SIGMA_Z, rtol=1e-15)

    @pytest.mark.parametrize('temperature_k, detuning_rad_s', [
        pytest.param(305.0, 0.0, id='resonant'),
        pytest.param(303.0, TWO_PI * 2.3e6, id='detuned'),
    ])
    def test_liouvillian_matches_direct_master_equation(self, temperature_k, detuning_rad_s):
        # Apply L to every matrix unit and compare with the master equation written out.
        lv = liouvillian(temperature_k, detuning_rad_s)
        h = 0.5 * detuning_rad_s * SIGMA_Z
        ops = collapse_operators(temperature_k)
        for i in range(2):
            for j in range(2):
                rho = np.zeros((2, 2), dtype=complex)
                rho[i, j] = 1.0
                drho = -1j * (h @ rho - rho @ h)
                for op in ops:
                    ldl = op.conj().T @ op
                    drho += op @ rho @ op.conj().T - 0.5 * (ldl @ rho + rho @ ldl)
                np.testing.assert_allclose(_unvec(lv @ _vec(rho)), drho, atol=1e-9, rtol=1e-14)

    @pytest.mark.parametrize('temperature_k', TEMPS)
    def test_liouvillian_is_trace_preserving(self, temperature_k):
        lv = liouvillian(temperature_k, TWO_PI * 1.7e6)
        np.testing.assert_allclose(_vec(np.eye(2)).conj() @ lv, 0.0, atol=1e-9)

    def test_identity_superoperator_to_bloch(self):
        np.testing.assert_allclose(superoperator_to_bloch(np.eye(4)), np.eye(4), atol=1e-15)


class TestFreeEvolution:
    """Matrix-exponential propagator against the closed-form Bloch map, TP and CP."""

    @pytest.mark.parametrize('tau_s, temperature_k, detuning_rad_s', FREE_CASES)
    def test_expm_matches_closed_form(self, tau_s, temperature_k, detuning_rad_s):
        superop = free_evolution_superoperator(tau_s, temperature_k, detuning_rad_s)
        np.testing.assert_allclose(
            superoperator_to_bloch(superop),
            bloch_free_evolution_map(tau_s, temperature_k, detuning_rad_s), atol=1e-12, rtol=0)

    @pytest.mark.parametrize('tau_s, temperature_k, detuning_rad_s', FREE_CASES)
    def test_closed_form_entries(self, tau_s, temperature_k, detuning_rad_s):
        m = bloch_free_evolution_map(tau_s, temperature_k, detuning_rad_s)
        lam = np.exp(-tau_s / t2_s(temperature_k))
        mu = np.exp(-tau_s / t1_s(temperature_k))
        theta = detuning_rad_s * tau_s
        np.testing.assert_allclose(m[1:3, 1:3], lam * np.array(
            [[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]]), atol=1e-15)
        np.testing.assert_allclose(m[3, 3], mu, rtol=1e-14)
        np.testing.assert_allclose(m[3, 0], rates(temperature_k).z_eq * (1.0 - mu), rtol=1e-12)

    @pytest.mark.parametrize('tau_s, temperature_k, detuning_rad_s', FREE_CASES)
    def test_trace_preserving(self, tau_s, temperature_k, detuning_rad_s):
        superop = free_evolution_superoperator(tau_s, temperature_k, detuning_rad_s)
        np.testing.assert_allclose(_vec(np.eye(2)).conj() @ superop, _vec(np.eye(2)),
                                   atol=1e-12)
        np.testing.assert_allclose(superoperator_to_bloch(superop)[0], [1, 0, 0, 0],
                                   atol=1e-12)

    @pytest.mark.parametrize('tau_s, temperature_k, detuning_rad_s', FREE_CASES)
    def test_completely_positive(self, tau_s, temperature_k, detuning_rad_s):
        choi = _choi(free_evolution_superoperator(tau_s, temperature_k, detuning_rad_s))
        np.testing.assert_allclose(choi, choi.conj().T, atol=1e-12)
        assert np.linalg.eigvalsh(choi).min() >= -1e-12

    def test_rotation_sense(self):
        # W = exp(-i theta sigma_z / 2) turns x towards +y for theta > 0 (right-handed).
        theta = 0.3
        tau_s = 1e-9
        w = scipy.linalg.expm(-0.5j * theta * SIGMA_Z)
        rho = w @ (0.5 * (np.eye(2) + SIGMA_X)) @ w.conj().T
        y_unitary = np.real(np.trace(SIGMA_Y @ rho))
        m = bloch_free_evolution_map(tau_s, T_TARGET, theta / tau_s)
        lam = np.exp(-tau_s / t2_s(T_TARGET))
        np.testing.assert_allclose(m[2, 1], lam * y_unitary, rtol=1e-12)
        assert y_unitary > 0.0

    @pytest.mark.parametrize('temperature_k', [
        pytest.param(303.0, id='303K'),
        pytest.param(305.15, id='T_ref'),
        pytest.param(320.0, id='320K'),
    ])
    def test_t1_relaxation_from_dark_state(self, temperature_k):
        # No pulses, start in |1> (z = -1): z(t) = z_eq + (-1 - z_eq) exp(-t / T1).
        lv = liouvillian(temperature_k, TWO_PI * 0.5e6)
        rho0 = np.diag([0.0, 1.0]).astype(complex)
        r = rates(temperature_k)
        times = np.array([1e-6, 10e-6, 100e-6, 300e-6, 1e-3])
        z = [np.real(np.trace(SIGMA_Z @ _unvec(scipy.linalg.expm(lv * t) @ _vec(rho0))))
             for t in times]
        expected = r.z_eq + (-1.0 - r.z_eq) * np.exp(-times * r.longitudinal)
        np.testing.assert_allclose(z, expected, atol=1e-12, rtol=0)
        # After one T1 at T_ref: z = z_eq - (1 + z_eq) / e.
        if temperature_k == T_REF:
            np.testing.assert_allclose(z[2], r.z_eq - (1.0 + r.z_eq) / np.e, atol=1e-12)

    def test_relaxation_reaches_equilibrium(self):
        superop = free_evolution_superoperator(5e-3, T_TARGET, 0.0)
        rho = _unvec(superop @ _vec(np.diag([0.0, 1.0]).astype(complex)))
        np.testing.assert_allclose(np.real(np.trace(SIGMA_Z @ rho)), rates(T_TARGET).z_eq,
                                   rtol=1e-9)


class TestScalarPath:
    """A scalar temperature runs the same formulas on Python floats, equal to the array path."""

    @pytest.mark.parametrize('temperature_k', [
        pytest.param(T_TARGET, id='target'),
        pytest.param(T_REF, id='ref'),
        pytest.param(290.0, id='floored-T2'),
        pytest.param(np.float64(306.9), id='numpy-scalar'),
    ])
    def test_scalar_equals_array(self, temperature_k):
        scalar = rates(temperature_k)
        array = rates(np.array([float(temperature_k)]))
        for name in scalar.__dataclass_fields__:
            value = getattr(scalar, name)
            assert type(value) is float, name
            np.testing.assert_allclose(value, getattr(array, name)[0], rtol=1e-15, atol=0,
                                       err_msg=name)

    def test_zero_d_array_stays_an_array(self):
        assert isinstance(rates(np.array(T_TARGET)).transverse, np.ndarray)
