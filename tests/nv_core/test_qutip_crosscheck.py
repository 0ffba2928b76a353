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
Cross-check of the propagation engine against independent QuTiP 5 implementations.

The rates come from :func:`nv_core.decoherence.rates` (they are the model's definition); what is
checked is the propagation: master equation, pulse unitaries, frame and sign conventions.
QuTiP's ``basis(2, 0)`` is |0> = m_s 0 (sigma_z = +1). Our lowering operator
sigma_- = |0><1| is ``qutip.sigmap()`` in QuTiP's convention, our sigma_+ is ``qutip.sigmam()``.

Two references: ``mesolve`` block by block (the master equation integrated), and the exact
superoperator propagator ``expm(liouvillian(H, c_ops) tau)`` with the pulses as
``to_super(U)``; the latter also gives dz/dT exactly (the Frechet derivative of expm, from the
block matrix [[L tau, L' tau], [0, L tau]], L' = dL/dT, L being linear in the detuning and the
rates). QuTiP is a required test dependency: a missing QuTiP fails the run.
"""

import math

import numpy as np
from nv_core import analysis, control
from nv_core.decoherence import rates
from nv_core.information import figures_of_merit
from nv_core.parameters import DEFAULT_PARAMETERS, TWO_PI
from nv_core.programs import qsp, ramsey, spin_echo
from nv_core.response import bloch_trajectory, BlockModel, propagate, response
from nv_core.transduction import qubit_frequency_and_slope, qubit_frequency_rad_s
import pytest
import qutip
import scipy.linalg

#: vern9 at 1e-13 reproduces the closed-form maps to ~1e-13 in z (adams only to ~5e-11).
SOLVER_OPTIONS = {'method': 'vern9', 'atol': 1e-13, 'rtol': 1e-13, 'nsteps': 100000,
                  'store_states': False, 'store_final_state': True}
US = 1e-6
TEMPS = [
    pytest.param(303.0, id='303K'),
    pytest.param(305.0, id='305K'),
    pytest.param(306.5, id='306.5K'),
]


def _rotation(axis, angle):
    return (-0.5j * angle * axis).expm()


def _euler_unitary(alpha, beta, gamma):
    # U = Rz(alpha) Rx(beta) Rz(gamma), R_a(theta) = exp(-i theta sigma_a / 2).
    return (_rotation(qutip.sigmaz(), alpha) * _rotation(qutip.sigmax(), beta)
            * _rotation(qutip.sigmaz(), gamma))


def _master_equation(temperature_k, mw_frequency_hz):
    r = rates(temperature_k)
    delta = float(qubit_frequency_rad_s(temperature_k)) - TWO_PI * mw_frequency_hz
    hamiltonian = 0.5 * delta * qutip.sigmaz()
    c_ops = [math.sqrt(float(r.gamma_down)) * qutip.sigmap(),    # our sigma_- = |0><1|
             math.sqrt(float(r.gamma_up)) * qutip.sigmam()]      # our sigma_+ = |1><0|
    if float(r.gamma_phi) > 0.0:
        c_ops.append(math.sqrt(0.5 * float(r.gamma_phi)) * qutip.sigmaz())
    return hamiltonian, c_ops


def _evolve(rho, hamiltonian, c_ops, duration_s):
    result = qutip.mesolve(hamiltonian, rho, [0.0, duration_s], c_ops, options=SOLVER_OPTIONS)
    return result.final_state


def z_mesolve(program, temperature_k):
    """<sigma_z> of ``program`` at one temperature, pulses as unitaries between mesolve runs."""
    hamiltonian, c_ops = _master_equation(temperature_k, program.mw_frequency_hz)
    unitaries = [_euler_unitary(*row) for row in program.angles]
    rho = qutip.ket2dm(qutip.basis(2, 0))
    rho = unitaries[0] * rho * unitaries[0].dag()
    for u in unitaries[1:]:
        rho = _evolve(rho, hamiltonian, c_ops, program.tau_s)
        rho = u * rho * u.dag()
    return float(np.real(qutip.expect(qutip.sigmaz(), rho)))


def _random_qsp(depth, seed, tau_s, **timing):
    rng = np.random.default_rng(seed)
    return qsp(rng.uniform(-np.pi, np.pi, (depth + 1, 3)), tau_s, **timing)


PROGRAMS = [
    pytest.param(lambda: ramsey(1.0 * US, 0.7), id='ramsey'),
    pytest.param(lambda: ramsey(0.6 * US, 0.5 * math.pi, mw_frequency_hz=2.8562e9),
                 id='ramsey-detuned'),
    pytest.param(lambda: spin_echo(1.0 * US, 0.4), id='spin_echo'),
    pytest.param(lambda: _random_qsp(3, seed=101, tau_s=0.5 * US), id='random-d3'),
    pytest.param(lambda: _random_qsp(10, seed=102, tau_s=0.3 * US), id='random-d10'),
    pytest.param(lambda: _random_qsp(10, seed=103, tau_s=0.33 * US), id='random-d10-b'),
]


class TestConventions:
    """The QuTiP operator mapping used here is the model's (checked on matrices)."""

    def test_basis_and_operators(self):
        np.testing.assert_array_equal(qutip.basis(2, 0).full().ravel(), [1, 0])
        np.testing.assert_array_equal(qutip.sigmaz().full(), np.diag([1, -1]))
        # QuTiP's sigmap() is |0><1|, the operator taking m_s = -1 to m_s = 0.
        np.testing.assert_array_equal(qutip.sigmap().full(), [[0, 1], [0, 0]])

    def test_t1_relaxation_towards_bright_state(self):
        # No pulses, start in |1>: z(t) = z_eq + (-1 - z_eq) exp(-t / T1), z_eq > 0.
        hamiltonian, c_ops = _master_equation(305.0, 2.8562e9)
        r = rates(305.0)
        rho = qutip.ket2dm(qutip.basis(2, 1))
        for t in (10 * US, 100 * US):
            z = float(np.real(qutip.expect(qutip.sigmaz(),
                                           _evolve(rho, hamiltonian, c_ops, t))))
            expected = float(r.z_eq + (-1.0 - r.z_eq) * np.exp(-t * r.longitudinal))
            np.testing.assert_allclose(z, expected, atol=1e-10)


class TestAgainstMesolve:
    """z(T) of nv_core.response equals QuTiP's master-equation propagation."""

    @pytest.mark.parametrize('temperature_k', TEMPS)
    @pytest.mark.parametrize('make', PROGRAMS)
    def test_z(self, make, temperature_k):
        prog = make()
        z_ref = z_mesolve(prog, temperature_k)
        z = float(response(prog, temperature_k).z)
        assert abs(z - z_ref) < 1e-9

    @pytest.mark.parametrize('make', [
        pytest.param(lambda: ramsey(1.0 * US, 0.7), id='ramsey'),
        pytest.param(lambda: _random_qsp(3, seed=101, tau_s=0.5 * US), id='random-d3'),
        pytest.param(lambda: _random_qsp(10, seed=102, tau_s=0.3 * US), id='random-d10'),
    ])
    def test_dz_dt(self, make):
        # Central difference of the QuTiP z with h = 1e-5 K: solver error ~1e-13 in z gives
        # ~1e-8 / K of noise; truncation (kappa t h)^2 / 6 <~ (2 pi x 2.8 MHz/K x 3.3 us x
        # 1e-5 K)^2 / 6 ~ 6e-8 relative. Hence rtol 1e-6, atol 1e-7 / K.
        prog = make()
        h = 1e-5
        temperature_k = 305.0
        fd = (z_mesolve(prog, temperature_k + h) - z_mesolve(prog, temperature_k - h)) / (2 * h)
        analytic = float(response(prog, temperature_k).dz_dt_per_k)
        np.testing.assert_allclose(analytic, fd, rtol=1e-6, atol=1e-7)


# ---------------------------------------------------------- exact superoperator reference
def _superoperators(temperature_k, mw_frequency_hz, detuning_hz=0.0,
                    params=DEFAULT_PARAMETERS):
    # L and dL/dT as numpy arrays of QuTiP superoperators. L is linear in the detuning Delta
    # and in the rates: L = Delta L_H + G_down D[s-] + G_up D[s+] + (G_phi / 2) D[s_z].
    r = rates(temperature_k, params)
    omega, d_omega = qubit_frequency_and_slope(temperature_k, params)
    delta = float(omega) - TWO_PI * (mw_frequency_hz + detuning_hz)
    l_h = qutip.liouvillian(0.5 * qutip.sigmaz())
    d_down = qutip.lindblad_dissipator(qutip.sigmap())     # our sigma_-
    d_up = qutip.lindblad_dissipator(qutip.sigmam())       # our sigma_+
    d_phi = qutip.lindblad_dissipator(qutip.sigmaz())
    has_phi = float(r.gamma_phi) > 0.0
    d_g = 0.5 * float(r.d_longitudinal)                    # d G_down/dT = d G_up/dT
    d_gphi = float(r.d_transverse) - d_g if has_phi else 0.0
    lv = (delta * l_h + float(r.gamma_down) * d_down + float(r.gamma_up) * d_up
          + 0.5 * float(r.gamma_phi) * d_phi)
    dl = float(d_omega) * l_h + d_g * (d_down + d_up) + 0.5 * d_gphi * d_phi
    # Cross-check of the linearity: L equals QuTiP's own liouvillian(H, c_ops).
    h, c_ops = _master_equation_at(temperature_k, mw_frequency_hz + detuning_hz, params)
    np.testing.assert_allclose(lv.full(), qutip.liouvillian(h, c_ops).full(), atol=1e-6)
    return lv.full(), dl.full()


def _master_equation_at(temperature_k, mw_frequency_hz, params):
    r = rates(temperature_k, params)
    delta = float(qubit_frequency_rad_s(temperature_k, params)) - TWO_PI * mw_frequency_hz
    c_ops = [math.sqrt(float(r.gamma_down)) * qutip.sigmap(),
             math.sqrt(float(r.gamma_up)) * qutip.sigmam()]
    if float(r.gamma_phi) > 0.0:
        c_ops.append(math.sqrt(0.5 * float(r.gamma_phi)) * qutip.sigmaz())
    return 0.5 * delta * qutip.sigmaz(), c_ops


def superop_reference(angles, tau_s, temperature_k, mw_frequency_hz, detuning_hz=0.0,
                      params=DEFAULT_PARAMETERS, states=False):
    """Return exact (z, dz/dT) (or all states after each rotation) with QuTiP superoperators."""
    lv, dl = _superoperators(float(temperature_k), mw_frequency_hz, float(detuning_hz), params)
    block = np.zeros((8, 8), dtype=complex)
    block[:4, :4] = block[4:, 4:] = lv * tau_s
    block[:4, 4:] = dl * tau_s
    big = scipy.linalg.expm(block)
    e, de = big[:4, :4], big[:4, 4:]
    supers = [qutip.to_super(_euler_unitary(*row)).full() for row in np.asarray(angles)]
    v = supers[0] @ qutip.operator_to_vector(qutip.ket2dm(qutip.basis(2, 0))).full()[:, 0]
    s = np.zeros(4, dtype=complex)
    paulis = [qutip.operator_to_vector(op).full()[:, 0].conj()
              for op in (qutip.sigmax(), qutip.sigmay(), qutip.sigmaz())]

    def bloch(vec):
        return [float(np.real(p @ vec)) for p in paulis]
    out = [(bloch(v), bloch(s))]
    for sk in supers[1:]:
        v, s = sk @ (e @ v), sk @ (de @ v + e @ s)
        out.append((bloch(v), bloch(s)))
    if states:
        return np.array(out)                    # (d+1, 2, 3): [block, (value, d/dT), xyz]
    return out[-1][0][2], out[-1][1][2]


def _rand_angles(depth, seed):
    return np.random.default_rng(seed).uniform(-np.pi, np.pi, (depth + 1, 3))


#: z agrees to rounding (both exact); dz/dT too (relative to kappa t ~ 60 / K at d tau = 3 us).
Z_ATOL = 1e-13
DZ_ATOL = 1e-12

ENTRY_PROGRAMS = [
    pytest.param(lambda: ramsey(1.0 * US, 0.7), id='ramsey'),
    pytest.param(lambda: spin_echo(2.0 * US, 0.4), id='spin_echo'),
    pytest.param(lambda: qsp(_rand_angles(3, 201), 0.7 * US, mw_frequency_hz=2.8561e9),
                 id='random-d3-detuned'),
    pytest.param(lambda: qsp(_rand_angles(10, 202), 0.3 * US), id='random-d10'),
]


class TestSuperoperatorReference:
    """The superoperator reference itself equals mesolve (z) and its own finite differences."""

    def test_z_matches_mesolve(self):
        prog = qsp(_rand_angles(3, 211), 0.5 * US)
        z, _ = superop_reference(prog.angles, prog.tau_s, 305.0, prog.mw_frequency_hz)
        assert abs(z - z_mesolve(prog, 305.0)) < Z_ATOL

    def test_dz_matches_finite_differences(self):
        prog = qsp(_rand_angles(3, 212), 0.5 * US)
        h = 1e-5

        def z_at(t):
            return superop_reference(prog.angles, prog.tau_s, t, prog.mw_frequency_hz)[0]
        _, dz = superop_reference(prog.angles, prog.tau_s, 305.0, prog.mw_frequency_hz)
        np.testing.assert_allclose(dz, (z_at(305.0 + h) - z_at(305.0 - h)) / (2 * h),
                                   rtol=1e-6, atol=1e-7)


class TestEveryEntryPoint:
    """Every public z, dz/dT entry point agrees with the exact QuTiP superoperator reference."""

    @pytest.mark.parametrize('make', ENTRY_PROGRAMS)
    def test_response_scalar_and_arrays(self, make):
        prog = make()
        # 3 temperatures: matrix path; 20: elementwise path; a scalar: the math path.
        for temps in (np.array([303.0, 305.0, 306.5]), np.linspace(302.0, 308.0, 20)):
            res = response(prog, temps)
            ref = np.array([superop_reference(prog.angles, prog.tau_s, t, prog.mw_frequency_hz)
                            for t in temps])
            np.testing.assert_allclose(res.z, ref[:, 0], rtol=0, atol=Z_ATOL)
            np.testing.assert_allclose(res.dz_dt_per_k, ref[:, 1], rtol=0, atol=DZ_ATOL)
        res = response(prog, 304.2)
        z, dz = superop_reference(prog.angles, prog.tau_s, 304.2, prog.mw_frequency_hz)
        np.testing.assert_allclose([float(res.z), float(res.dz_dt_per_k)], [z, dz], rtol=0,
                                   atol=DZ_ATOL)

    def test_propagate_broadcast(self):
        angles = np.stack([_rand_angles(4, 221), _rand_angles(4, 222)])
        temps = np.array([304.0, 305.5])[:, None, None]
        detunings = np.array([-1.0e6, 0.0, 2.5e5])[None, :, None]
        f_mw = 2.8562e9
        res = propagate(angles, 0.4 * US, temps, detunings, mw_frequency_hz=f_mw)
        assert res.z.shape == (2, 3, 2)
        for i, j, k in np.ndindex(res.z.shape):
            z, dz = superop_reference(angles[k], 0.4 * US, temps[i, 0, 0], f_mw,
                                      detunings[0, j, 0])
            assert abs(res.z[i, j, k] - z) < Z_ATOL
            assert abs(res.dz_dt_per_k[i, j, k] - dz) < DZ_ATOL

    @pytest.mark.parametrize('make', ENTRY_PROGRAMS)
    def test_bloch_trajectory(self, make):
        prog = make()
        traj = bloch_trajectory(prog, 305.3)
        ref = superop_reference(prog.angles, prog.tau_s, 305.3, prog.mw_frequency_hz,
                                states=True)
        np.testing.assert_allclose(traj[:, :, 0], ref[:, 0], rtol=0, atol=Z_ATOL)
        np.testing.assert_allclose(traj[:, :, 1], ref[:, 1], rtol=0, atol=DZ_ATOL)

    @pytest.mark.parametrize('depth, seed, tau_s', [
        pytest.param(1, 231, 2.0 * US, id='d1'),
        pytest.param(3, 232, 0.7 * US, id='d3'),
        pytest.param(10, 233, 0.3 * US, id='d10'),
    ])
    def test_block_model(self, depth, seed, tau_s):
        angles = _rand_angles(depth, seed)
        model = BlockModel(depth, tau_s, 305.2, mw_frequency_hz=2.8562e9)
        z, dz, grad_z, grad_dz = model.evaluate(angles)
        z_ref, dz_ref = superop_reference(angles, tau_s, 305.2, 2.8562e9)
        assert abs(z - z_ref) < Z_ATOL
        assert abs(dz - dz_ref) < DZ_ATOL
        # Gradients over the angles against central differences of the QuTiP reference:
        # trigonometric polynomials, h = 1e-6 rad -> truncation ~1e-13, rounding ~1e-10.
        h = 1e-6
        flat = angles.ravel()
        fd = np.empty((2, flat.size))
        for j in range(flat.size):
            up, down = flat.copy(), flat.copy()
            up[j] += h
            down[j] -= h
            fd[:, j] = (np.array(superop_reference(up.reshape(angles.shape), tau_s, 305.2,
                                                   2.8562e9))
                        - np.array(superop_reference(down.reshape(angles.shape), tau_s, 305.2,
                                                     2.8562e9))) / (2 * h)
        np.testing.assert_allclose(grad_z, fd[0], rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(grad_dz, fd[1], rtol=1e-6, atol=1e-7)

    def test_batch_response(self):
        model = BlockModel(3, 0.6 * US, 305.0)
        sets = np.random.default_rng(241).uniform(-np.pi, np.pi, (20, 12))
        z, dz = control._batch_response(model, sets)
        for k in range(sets.shape[0]):
            z_ref, dz_ref = superop_reference(sets[k].reshape(4, 3), 0.6 * US, 305.0,
                                              model.mw_frequency_hz)
            assert abs(z[k] - z_ref) < Z_ATOL
            assert abs(dz[k] - dz_ref) < DZ_ATOL

    def test_detuned_response(self):
        prog = qsp(_rand_angles(5, 251), 0.5 * US)
        detunings = np.linspace(-2e6, 2e6, 21)
        z, dz = analysis.detuned_response(prog, detunings, temperature_k=305.4)
        for k, d in enumerate(detunings):
            z_ref, dz_ref = superop_reference(prog.angles, prog.tau_s, 305.4,
                                              prog.mw_frequency_hz, d)
            assert abs(z[k] - z_ref) < Z_ATOL
            assert abs(dz[k] - dz_ref) < DZ_ATOL

    def test_figures_of_merit(self):
        prog = qsp(_rand_angles(4, 261), 0.6 * US)
        fom = figures_of_merit(prog, 305.0)
        z_ref, dz_ref = superop_reference(prog.angles, prog.tau_s, 305.0, prog.mw_frequency_hz)
        assert abs(float(fom.z) - z_ref) < Z_ATOL
        assert abs(float(fom.dz_dt_per_k) - dz_ref) < DZ_ATOL
