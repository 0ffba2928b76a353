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
Cross-check of nv_core.response against an independent QuTiP 5 (mesolve) implementation.

The rates come from :func:`nv_core.decoherence.rates` (they are the model's definition); what is
checked is the propagation: master equation, pulse unitaries, frame and sign conventions.
QuTiP's ``basis(2, 0)`` is |0> = m_s 0 (sigma_z = +1). Our lowering operator
sigma_- = |0><1| is ``qutip.sigmap()`` in QuTiP's convention, our sigma_+ is ``qutip.sigmam()``.
"""

import math

import numpy as np
from nv_core.decoherence import rates
from nv_core.parameters import TWO_PI
from nv_core.programs import qsp, ramsey, spin_echo
from nv_core.response import response
from nv_core.transduction import qubit_frequency_rad_s
import pytest

qutip = pytest.importorskip('qutip')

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
