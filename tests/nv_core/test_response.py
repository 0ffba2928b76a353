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

"""Tests of nv_core.response: z(T), the analytic dz/dT, BlockModel and the paper's mechanism."""

import math

import numpy as np
from nv_core.decoherence import rates, t2_s
from nv_core.parameters import DEFAULT_PARAMETERS, TWO_PI
from nv_core.programs import cpmg, qsp, ramsey, resonant_frequency_hz, spin_echo
from nv_core.response import bloch_trajectory, BlockModel, euler_matrix, response
from nv_core.transduction import (
    kappa_rad_s_per_k,
    qubit_frequency_rad_s,
    qubit_frequency_slope_rad_s_per_k,
)
import pytest
import scipy.optimize

T_TARGET = DEFAULT_PARAMETERS.t_target_k
T2_STAR = DEFAULT_PARAMETERS.t2_star_s
HALF_PI = 0.5 * math.pi
US = 1e-6
TEMPS = np.array([303.0, 305.0, 306.5])


def _random_qsp(depth, seed, tau_s, **timing):
    rng = np.random.default_rng(seed)
    return qsp(rng.uniform(-np.pi, np.pi, (depth + 1, 3)), tau_s, **timing)


def _ramsey_closed_form(prog, temperature_k):
    # z = -lambda cos(theta + phi), lambda = exp(-t / T2(T)), theta = (omega_q(T) - 2 pi f) t.
    t = prog.tau_s
    phi = prog.angles[1, 2]
    r = rates(temperature_k)
    lam = np.exp(-t * r.transverse)
    arg = (qubit_frequency_rad_s(temperature_k) - TWO_PI * prog.mw_frequency_hz) * t + phi
    d_theta = qubit_frequency_slope_rad_s_per_k(temperature_k) * t
    z = -lam * np.cos(arg)
    dz = lam * np.sin(arg) * d_theta + t * r.d_transverse * lam * np.cos(arg)
    return z, dz


def _echo_closed_form(total_time_s, phase_rad, temperature_k):
    # Every static phase is refocused and the longitudinal part never reaches the readout:
    # z = -cos(phi) exp(-t / T2(T)) for a spin echo and for CPMG-n alike.
    r = rates(temperature_k)
    decay = np.exp(-total_time_s * r.transverse)
    return (-math.cos(phase_rad) * decay,
            math.cos(phase_rad) * total_time_s * r.d_transverse * decay)


def _five_point(func, temperature_k, step_k):
    return (8.0 * (func(temperature_k + step_k) - func(temperature_k - step_k))
            - (func(temperature_k + 2 * step_k) - func(temperature_k - 2 * step_k))) / (
                12.0 * step_k)


class TestRamseyClosedForm:
    """Ramsey at resonance: dz/dT = -kappa t exp(-t / T2(T)); the paper's 10.27 / K peak."""

    @pytest.mark.parametrize('t_over_t2star', [
        pytest.param(0.25, id='0.25T2*'),
        pytest.param(1.0, id='T2*'),
        pytest.param(2.5, id='2.5T2*'),
        pytest.param(5.0, id='5T2*'),
    ])
    @pytest.mark.parametrize('temperature_k', [
        pytest.param(303.0, id='303K'),
        pytest.param(305.0, id='305K'),
        pytest.param(306.9, id='306.9K'),
    ])
    def test_resonant_quadrature_slope(self, t_over_t2star, temperature_k):
        # At resonance with phi = pi/2 the final Rx(pi/2) maps the longitudinal component onto
        # -y, so T1 and z_eq never reach z, and the dT2/dT term multiplies
        # cos(theta + phi) = cos(pi/2) ~ 6e-17: the closed form holds to rounding, far
        # tighter than the 1e-9 one might allow for those terms.
        t = t_over_t2star * T2_STAR
        prog = ramsey(t, HALF_PI, operating_temperature_k=temperature_k)
        res = response(prog, temperature_k)
        expected = kappa_rad_s_per_k(temperature_k) * t * np.exp(-t / t2_s(temperature_k))
        np.testing.assert_allclose(res.chi_per_k, expected, rtol=1e-12)
        np.testing.assert_allclose(res.dz_dt_per_k, -expected, rtol=1e-12)
        np.testing.assert_allclose(res.z, 0.0, atol=1e-15)

    @pytest.mark.parametrize('phase_rad', [
        pytest.param(0.0, id='phi0'),
        pytest.param(0.9, id='phi0.9'),
        pytest.param(-2.3, id='phi-2.3'),
    ])
    def test_full_fringe(self, phase_rad):
        # Off resonance and at any phase, including the dT2/dT term.
        prog = ramsey(1.3 * US, phase_rad)
        temps = np.linspace(301.0, 309.0, 41)
        res = response(prog, temps)
        z, dz = _ramsey_closed_form(prog, temps)
        np.testing.assert_allclose(res.z, z, atol=1e-12)
        np.testing.assert_allclose(res.dz_dt_per_k, dz, rtol=1e-9, atol=1e-10)

    def test_peak_is_paper_value(self):
        # chi(t) = kappa t exp(-t / T2) peaks at t = T2(305 K) = T2* / 1.00045 with
        # chi = kappa T2 / e = 10.27 / K (paper, Ramsey Benchmark).
        def neg_chi(t_us):
            prog = ramsey(t_us * US, HALF_PI)
            return -float(response(prog, T_TARGET).chi_per_k)

        res = scipy.optimize.minimize_scalar(neg_chi, bounds=(0.5, 5.0), method='bounded',
                                             options={'xatol': 1e-9})
        assert res.success
        np.testing.assert_allclose(res.x * US, t2_s(T_TARGET), rtol=1e-6)
        np.testing.assert_allclose(res.x * US, T2_STAR / 1.00045, rtol=1e-6)
        assert abs(-res.fun - 10.27) < 0.005
        np.testing.assert_allclose(-res.fun, kappa_rad_s_per_k(T_TARGET) * t2_s(T_TARGET)
                                   / math.e, rtol=1e-12)

    def test_chi_at_t2star(self):
        prog = ramsey(T2_STAR, HALF_PI)
        assert abs(float(response(prog, T_TARGET).chi_per_k) - 10.27) < 0.005

    def test_chi_is_abs(self):
        res = response(ramsey(2 * US, 0.4), TEMPS)
        np.testing.assert_array_equal(res.chi_per_k, np.abs(res.dz_dt_per_k))

    def test_d1_qsp_is_ramsey(self):
        # d = 1 QSP with the Ramsey angles is the Ramsey sequence, operation for operation.
        ram = ramsey(1.7 * US, 0.8)
        seq = qsp([[0.0, HALF_PI, 0.0], [0.0, HALF_PI, 0.8]], 1.7 * US)
        temps = np.linspace(300.0, 310.0, 101)
        a = response(ram, temps)
        b = response(seq, temps)
        np.testing.assert_array_equal(b.z, a.z)
        np.testing.assert_array_equal(b.dz_dt_per_k, a.dz_dt_per_k)


#: Programs for the finite-difference check, with the absolute part of the tolerance.
#: Phase-sensitive programs: theta = (omega_q - 2 pi f) tau is rounded to ~ulp(omega_q) tau
#: ~ 2e-12 rad per block, i.e. <~ 2e-11 in z at d = 10, which the 5-point stencil amplifies
#: by 18 / (12 h) ~ 8e3 -> atol 2e-7 / K (a bound; typically < 1e-9). Echo and CPMG refocus
#: that phase exactly (same float in every block) -> atol 1e-11 / K.
FD_PROGRAMS = [
    pytest.param(lambda: ramsey(2 * US, 1.0), 2e-7, id='ramsey'),
    pytest.param(lambda: ramsey(3 * US, HALF_PI, operating_temperature_k=306.0), 2e-7,
                 id='ramsey-306K'),
    pytest.param(lambda: spin_echo(2 * US, 0.3), 1e-11, id='spin_echo'),
    pytest.param(lambda: cpmg(4, 4 * US, 0.2), 1e-11, id='cpmg-4'),
    pytest.param(lambda: _random_qsp(3, seed=11, tau_s=0.7 * US), 2e-7, id='random-d3'),
    pytest.param(lambda: _random_qsp(10, seed=12, tau_s=0.6 * US), 2e-7, id='random-d10'),
    pytest.param(lambda: _random_qsp(10, seed=13, tau_s=0.3 * US,
                                     mw_frequency_hz=2.8561e9), 2e-7, id='random-d10-detuned'),
]


class TestDerivativeAgainstFiniteDifferences:
    """Forward-mode dz/dT against a symmetric 5-point finite difference of z(T)."""

    # Step h = 2e-4 K. z depends on T through theta (scale 1 / (kappa t) >= 1 / (2 pi x 2.8
    # MHz/K x 6 us) ~ 1e-2 K) and smooth rates: the O(h^4) truncation is
    # ~ (kappa t h)^4 / 30 <~ 1e-8 relative. Rounding: see FD_PROGRAMS. rtol 1e-7.
    STEP_K = 2e-4

    @pytest.mark.parametrize('make, atol', FD_PROGRAMS)
    def test_dz_dt(self, make, atol):
        prog = make()
        analytic = response(prog, TEMPS).dz_dt_per_k
        fd = _five_point(lambda t: response(prog, t).z, TEMPS, self.STEP_K)
        np.testing.assert_allclose(analytic, fd, rtol=1e-7, atol=atol)

    def test_dz_dt_on_t2_floor(self):
        # On the T2 floor (320 K) only the phase and T1 depend on T.
        prog = _random_qsp(3, seed=14, tau_s=0.2 * US, operating_temperature_k=320.0)
        temps = np.array([319.0, 320.0, 321.0])
        analytic = response(prog, temps).dz_dt_per_k
        fd = _five_point(lambda t: response(prog, t).z, temps, self.STEP_K)
        np.testing.assert_allclose(analytic, fd, rtol=1e-7, atol=2e-7)


class TestEchoClosedForm:
    """Spin echo and CPMG refocus the static phase: z = -cos(phi) exp(-t / T2(T))."""

    @pytest.mark.parametrize('make, total_s, phase', [
        pytest.param(lambda: spin_echo(2 * US, 0.0), 2 * US, 0.0, id='echo'),
        pytest.param(lambda: spin_echo(5 * US, 0.7), 5 * US, 0.7, id='echo-phase'),
        pytest.param(lambda: cpmg(2, 2 * US), 2 * US, 0.0, id='cpmg-2'),
        pytest.param(lambda: cpmg(4, 2 * US), 2 * US, 0.0, id='cpmg-4'),
        pytest.param(lambda: cpmg(8, 6 * US, 2.0), 6 * US, 2.0, id='cpmg-8'),
    ])
    def test_closed_form(self, make, total_s, phase):
        temps = np.linspace(300.0, 310.0, 21)
        res = response(make(), temps)
        z, dz = _echo_closed_form(total_s, phase, temps)
        np.testing.assert_allclose(res.z, z, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(res.dz_dt_per_k, dz, rtol=1e-9, atol=1e-14)


class TestFrozenRates:
    """The paper's phase/rate decomposition (Sec. Mechanism of the long-time response)."""

    @pytest.mark.parametrize('t_over_t2star', [
        pytest.param(0.5, id='0.5T2*'),
        pytest.param(1.0, id='T2*'),
        pytest.param(3.0, id='3T2*'),
    ])
    def test_ramsey_chi_unchanged(self, t_over_t2star):
        prog = ramsey(t_over_t2star * T2_STAR, HALF_PI)
        full = response(prog, T_TARGET)
        frozen = response(prog, T_TARGET, frozen_rates_k=T_TARGET)
        np.testing.assert_allclose(frozen.chi_per_k, full.chi_per_k, rtol=1e-4)
        np.testing.assert_allclose(frozen.z, full.z, atol=1e-15)

    def test_ramsey_off_quadrature_rate_term_is_small(self):
        # Away from z = 0 the rate term t dGamma2/dT cos(theta + phi) ~ 2e-4 of the phase term.
        prog = ramsey(T2_STAR, 1.0)
        full = response(prog, T_TARGET)
        frozen = response(prog, T_TARGET, frozen_rates_k=T_TARGET)
        np.testing.assert_allclose(frozen.chi_per_k, full.chi_per_k, rtol=1e-3)

    @pytest.mark.parametrize('make', [
        pytest.param(lambda: spin_echo(T2_STAR), id='echo'),
        pytest.param(lambda: spin_echo(3 * T2_STAR, 0.4), id='echo-3T2*'),
        pytest.param(lambda: cpmg(2, T2_STAR), id='cpmg-2'),
        pytest.param(lambda: cpmg(4, T2_STAR), id='cpmg-4'),
        pytest.param(lambda: cpmg(8, T2_STAR), id='cpmg-8'),
    ])
    def test_echo_chi_zero_with_frozen_rates(self, make):
        res = response(make(), TEMPS, frozen_rates_k=T_TARGET)
        np.testing.assert_allclose(res.chi_per_k, 0.0, atol=1e-12)

    def test_echo_residue_is_rate_dependence(self):
        # Paper: echo chi = 2.2e-3 / K at t = T2*, 4.7e3 times below Ramsey's 10.27 / K.
        echo = float(response(spin_echo(T2_STAR), T_TARGET).chi_per_k)
        np.testing.assert_allclose(
            echo, T2_STAR * abs(float(rates(T_TARGET).d_transverse))
            * np.exp(-T2_STAR / t2_s(T_TARGET)), rtol=1e-9)
        assert abs(echo - 2.2e-3) < 0.05e-3
        ramsey_chi = float(response(ramsey(T2_STAR, HALF_PI), T_TARGET).chi_per_k)
        assert abs(ramsey_chi / echo - 4.7e3) < 0.05e3

    @pytest.mark.parametrize('n_pi', [2, 4, 8])
    def test_cpmg_does_not_beat_echo(self, n_pi):
        echo = float(response(spin_echo(T2_STAR), T_TARGET).chi_per_k)
        chi = float(response(cpmg(n_pi, T2_STAR), T_TARGET).chi_per_k)
        np.testing.assert_allclose(chi, echo, rtol=1e-9)

    def test_frozen_at_other_temperature_uses_those_rates(self):
        prog = ramsey(T2_STAR, 0.3)
        res = response(prog, T_TARGET, frozen_rates_k=310.0)
        lam = np.exp(-T2_STAR / t2_s(310.0))
        arg = (qubit_frequency_rad_s(T_TARGET) - TWO_PI * prog.mw_frequency_hz) * T2_STAR + 0.3
        np.testing.assert_allclose(res.z, -lam * np.cos(arg), atol=1e-13)


class TestFrames:
    """Rotating frame: detuning enters only through the phase (theta - 2 pi m is the same)."""

    @pytest.mark.parametrize('cycles', [1, 3, -7])
    def test_ramsey_detuned_by_whole_turns(self, cycles):
        t = 2 * US
        base = ramsey(t, 0.6)
        shifted = ramsey(t, 0.6, mw_frequency_hz=base.mw_frequency_hz + cycles / t)
        temps = np.linspace(303.0, 307.0, 9)
        a = response(base, temps)
        b = response(shifted, temps)
        # Rounding of f_mw + m / t (ulp ~ 5e-7 Hz) moves the phase by < 1e-11 rad.
        np.testing.assert_allclose(b.z, a.z, atol=1e-9)
        np.testing.assert_allclose(b.dz_dt_per_k, a.dz_dt_per_k, rtol=1e-9, atol=1e-9)

    @pytest.mark.parametrize('mw_frequency_hz', [
        pytest.param(2.8561e9, id='detuned'),
        pytest.param(0.0, id='lab-frame'),
    ])
    def test_readout_phase_recalibration(self, mw_frequency_hz):
        # Any fixed detuning is absorbed by the readout phase phi -> phi - delta t.
        t = T2_STAR
        resonant = ramsey(t, HALF_PI)
        delta = float(qubit_frequency_rad_s(T_TARGET)) - TWO_PI * mw_frequency_hz
        phase = math.remainder(HALF_PI - delta * t, 2 * math.pi)
        other = ramsey(t, phase, mw_frequency_hz=mw_frequency_hz)
        temps = np.array([304.9, 305.0, 305.1])
        a = response(resonant, temps)
        b = response(other, temps)
        # Lab frame: theta ~ 3.6e4 rad carries an absolute rounding error ~ 1e-11 rad.
        np.testing.assert_allclose(b.z, a.z, atol=1e-9)
        np.testing.assert_allclose(b.dz_dt_per_k, a.dz_dt_per_k, rtol=1e-9, atol=1e-8)

    def test_uncalibrated_detuning_changes_response(self):
        a = response(ramsey(T2_STAR, HALF_PI), T_TARGET)
        b = response(ramsey(T2_STAR, HALF_PI, mw_frequency_hz=resonant_frequency_hz(305.0)
                            + 1e5), T_TARGET)
        assert abs(float(b.z) - float(a.z)) > 0.1


class TestVectorisation:
    """Array calls equal per-temperature calls; shapes follow the input."""

    def test_grid_of_4096(self):
        prog = _random_qsp(3, seed=21, tau_s=0.8 * US)
        temps = np.linspace(298.0, 312.0, 4096)
        res = response(prog, temps)
        single = [response(prog, float(t)) for t in temps]
        np.testing.assert_allclose(res.z, [float(s.z) for s in single], rtol=1e-12,
                                   atol=1e-14)
        np.testing.assert_allclose(res.dz_dt_per_k, [float(s.dz_dt_per_k) for s in single],
                                   rtol=1e-12, atol=1e-12)

    def test_shapes(self):
        prog = _random_qsp(2, seed=22, tau_s=0.5 * US)
        assert response(prog, 305.0).z.shape == ()
        res = response(prog, np.full((2, 3, 4), 305.0))
        assert res.z.shape == (2, 3, 4) and res.dz_dt_per_k.shape == (2, 3, 4)
        np.testing.assert_allclose(res.z, float(response(prog, 305.0).z), rtol=1e-15)


class TestTrajectory:
    """bloch_trajectory: after U_0 and after every block; its last entry is the response."""

    @pytest.mark.parametrize('make', [
        pytest.param(lambda: ramsey(2 * US, 0.3), id='ramsey'),
        pytest.param(lambda: cpmg(2, 4 * US), id='cpmg-2'),
        pytest.param(lambda: _random_qsp(10, seed=31, tau_s=0.6 * US), id='random-d10'),
    ])
    def test_last_entry_is_response(self, make):
        prog = make()
        traj = bloch_trajectory(prog, TEMPS)
        assert traj.shape == (prog.depth + 1, 3, 2, TEMPS.size)
        res = response(prog, TEMPS)
        # For a few temperatures response() multiplies 7x7 affine matrices, bloch_trajectory
        # applies the Bloch equations elementwise: the same arithmetic in another order, so
        # they agree to rounding, ~depth x eps relative (20 x 1.1e-16 ~ 2e-15).
        np.testing.assert_allclose(traj[-1, 2, 0], res.z, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(traj[-1, 2, 1], res.dz_dt_per_k, rtol=1e-13, atol=1e-15)

    def test_first_entry_is_prepared_state(self):
        prog = _random_qsp(3, seed=32, tau_s=0.5 * US)
        traj = bloch_trajectory(prog, 305.0)
        np.testing.assert_allclose(traj[0, :, 0], euler_matrix(*prog.angles[0]) @ [0, 0, 1],
                                   atol=1e-15)
        np.testing.assert_array_equal(traj[0, :, 1], 0.0)

    def test_bloch_vector_stays_in_ball(self):
        prog = _random_qsp(10, seed=33, tau_s=1.0 * US)
        traj = bloch_trajectory(prog, np.linspace(300.0, 310.0, 11))
        assert np.all(np.linalg.norm(traj[:, :, 0], axis=1) <= 1.0 + 1e-12)

    def test_ramsey_trajectory(self):
        # Rx(pi/2)|0> points along -y; after tau the vector has turned by theta and decayed.
        prog = ramsey(1 * US, 0.0)
        traj = bloch_trajectory(prog, 305.0)
        np.testing.assert_allclose(traj[0, :, 0], [0.0, -1.0, 0.0], atol=1e-15)


def _model_inputs(seed, depth, tau_s):
    rng = np.random.default_rng(seed)
    return rng.uniform(-np.pi, np.pi, (depth + 1, 3)), tau_s


class TestBlockModel:
    """BlockModel (reverse mode) against response and finite differences over the angles."""

    @pytest.mark.parametrize('seed, depth, tau_s', [
        pytest.param(41, 1, 2 * US, id='d1'),
        pytest.param(42, 3, 0.7 * US, id='d3'),
        pytest.param(43, 10, 0.6 * US, id='d10'),
    ])
    def test_matches_response(self, seed, depth, tau_s):
        angles, tau = _model_inputs(seed, depth, tau_s)
        prog = qsp(angles, tau)
        z, dz, _, _ = BlockModel(depth, tau, T_TARGET).evaluate(angles)
        res = response(prog, T_TARGET)
        np.testing.assert_allclose(z, res.z, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(dz, res.dz_dt_per_k, rtol=1e-12, atol=1e-12)

    def test_matches_response_off_operating_point(self):
        angles, tau = _model_inputs(44, 4, 0.5 * US)
        prog = qsp(angles, tau)
        model = BlockModel(4, tau, 306.2, mw_frequency_hz=prog.mw_frequency_hz)
        z, dz, _, _ = model.evaluate(angles.ravel(), gradient=False)
        res = response(prog, 306.2)
        np.testing.assert_allclose(z, res.z, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(dz, res.dz_dt_per_k, rtol=1e-12, atol=1e-12)

    def test_default_frame_matches_program_for_other_sensor(self):
        # Both defaults mean "resonant at the operating temperature" of the sensor given:
        # BlockModel through its params, the builder through params=.
        params = DEFAULT_PARAMETERS.replace(b_ref_t=0.28e-3)
        angles, tau = _model_inputs(46, 3, 0.6 * US)
        z, dz, _, _ = BlockModel(3, tau, T_TARGET, params).evaluate(angles, gradient=False)
        res = response(qsp(angles, tau, params=params), T_TARGET, params)
        np.testing.assert_allclose([z, dz], [res.z, res.dz_dt_per_k], rtol=1e-12, atol=1e-12)

    def test_no_gradient(self):
        angles, tau = _model_inputs(45, 2, 0.5 * US)
        _, _, gz, gdz = BlockModel(2, tau, T_TARGET).evaluate(angles, gradient=False)
        assert gz is None and gdz is None

    @pytest.mark.parametrize('seed, depth, tau_s', [
        pytest.param(51, 1, 2 * US, id='d1'),
        pytest.param(52, 3, 0.7 * US, id='d3'),
        pytest.param(53, 10, 0.6 * US, id='d10'),
    ])
    def test_angle_gradients(self, seed, depth, tau_s):
        # Central differences, h = 1e-6 rad: z and dz/dT are trigonometric polynomials in each
        # angle, so truncation ~ h^2 / 6 ~ 2e-13 relative; rounding ~ 1e-16 |f| / h ~ 1e-10
        # |f|. rtol 1e-6, atol 1e-8 (z, |z| <= 1) and 1e-8 x kappa t (dz/dT, |dz/dT| <~ kappa t).
        angles, tau = _model_inputs(seed, depth, tau_s)
        model = BlockModel(depth, tau, T_TARGET)
        _, _, grad_z, grad_dz = model.evaluate(angles)
        flat = angles.ravel()
        h = 1e-6
        fd_z = np.empty(flat.size)
        fd_dz = np.empty(flat.size)
        for j in range(flat.size):
            up = flat.copy()
            down = flat.copy()
            up[j] += h
            down[j] -= h
            z_up, dz_up, _, _ = model.evaluate(up, gradient=False)
            z_down, dz_down, _, _ = model.evaluate(down, gradient=False)
            fd_z[j] = (z_up - z_down) / (2 * h)
            fd_dz[j] = (dz_up - dz_down) / (2 * h)
        scale = float(kappa_rad_s_per_k(T_TARGET)) * depth * tau
        np.testing.assert_allclose(grad_z, fd_z, rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(grad_dz, fd_dz, rtol=1e-6, atol=1e-8 * scale)

    def test_ramsey_phase_gradient(self):
        # d z / d phi of Ramsey at resonance: z = -lambda cos(phi), dz/dphi = lambda sin(phi).
        t = T2_STAR
        angles = np.array([[0.0, HALF_PI, 0.0], [0.0, HALF_PI, 0.4]])
        _, _, grad_z, _ = BlockModel(1, t, T_TARGET).evaluate(angles)
        lam = np.exp(-t / t2_s(T_TARGET))
        np.testing.assert_allclose(grad_z[5], lam * np.sin(0.4), rtol=1e-12)
