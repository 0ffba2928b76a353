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
Open-system model of the NV qubit: the paper's section "Decoherence Model".

Qubit basis {|0> = m_s 0, |1> = m_s -1}, sigma_z = diag(+1, -1), so z = <sigma_z> = +1 is the
bright state. The m_s = -1 level lies omega_q(T) above m_s = 0, hence the lowering operator
sigma_- = |0><1| (matrix [[0, 1], [0, 0]]) takes |1> -> |0>. Lindblad operators:

* L_down = sqrt(Gamma_0 (n_th + 1)) sigma_-,  L_up = sqrt(Gamma_0 n_th) sigma_+,
  with n_th = 1 / (exp(hbar omega_q / k_B T) - 1) (Planck, Eq. planck) and Gamma_0 set so that
  T1 = 1 / (Gamma_down + Gamma_up) = T1_base at T_ref;
* T2(T) = T2* / (1 + beta (T - T_ref)^2), floored at T2_min (Eq. t2_model), the *total*
  transverse decay time, 1/T2 = 1/(2 T1) + Gamma_phi;
* L_phi = sqrt(Gamma_phi / 2) sigma_z when Gamma_phi > 0.

Free evolution in the rotating frame of the drive has H = (Delta / 2) sigma_z with
Delta = omega_q(T) - 2 pi f_mw, i.e. W = exp(-i theta sigma_z / 2), theta = Delta tau.
Its exact map is given twice: from the 4x4 Liouvillian (matrix exponential) and in closed
form (Bloch equations): x, y rotate by theta about z and decay by lambda = exp(-tau / T2);
z relaxes as z_eq + (z - z_eq) mu with mu = exp(-tau / T1) and z_eq = 1 / (2 n_th + 1).
"""

from dataclasses import dataclass
import functools

import numpy as np
from nv_core.parameters import DEFAULT_PARAMETERS, HBAR_J_S, K_B_J_PER_K, NVParameters
from nv_core.transduction import (as_input, qubit_frequency_and_slope, qubit_frequency_rad_s,
                                  ufunc)
import scipy.linalg

#: Pauli matrices in the basis (|0>, |1>).
SIGMA_X = np.array([[0, 1], [1, 0]], dtype=complex)
SIGMA_Y = np.array([[0, -1j], [1j, 0]], dtype=complex)
SIGMA_Z = np.array([[1, 0], [0, -1]], dtype=complex)
#: sigma_- = |0><1| takes the upper level m_s = -1 to m_s = 0.
SIGMA_MINUS = np.array([[0, 1], [0, 0]], dtype=complex)
SIGMA_PLUS = SIGMA_MINUS.conj().T
IDENTITY_2 = np.eye(2, dtype=complex)


def thermal_occupation(omega_rad_s, temperature_k):
    """Planck occupation n_th = 1 / (exp(hbar omega / k_B T) - 1)."""
    omega, t = as_input(omega_rad_s), as_input(temperature_k)
    x = HBAR_J_S * omega / (K_B_J_PER_K * t)
    return 1.0 / ufunc(np.expm1, x)


def _select(condition, if_true, if_false):
    # np.where for arrays, a plain conditional for Python floats (see transduction.is_scalar).
    if type(condition) is bool:
        return if_true if condition else if_false
    return np.where(condition, if_true, if_false)


@functools.lru_cache(maxsize=64)
def base_relaxation_rate(params: NVParameters = DEFAULT_PARAMETERS) -> float:
    """Gamma_0 [1/s] such that T1 = t1_base_s at T_ref: Gamma_0 (2 n_th + 1) = 1 / T1_base."""
    n_ref = thermal_occupation(qubit_frequency_rad_s(params.t_ref_k, params), params.t_ref_k)
    return float(1.0 / (params.t1_base_s * (2.0 * n_ref + 1.0)))


@dataclass(frozen=True)
class Rates:
    """
    Decoherence rates at an array of temperatures, with their analytic T-derivatives.

    Attributes are arrays broadcast to the shape of the temperatures.
    ``transverse`` is 1/T2 (the total transverse decay rate), ``longitudinal`` is 1/T1,
    ``z_eq`` the thermal equilibrium of <sigma_z>; ``d_*`` are d/dT [per K]; ``omega_rad_s``
    and ``d_omega_rad_s_per_k`` are the qubit gap omega_q(T) and its slope, for reuse.
    """

    gamma_down: np.ndarray
    gamma_up: np.ndarray
    gamma_phi: np.ndarray
    longitudinal: np.ndarray
    transverse: np.ndarray
    z_eq: np.ndarray
    n_th: np.ndarray
    d_longitudinal: np.ndarray
    d_transverse: np.ndarray
    d_z_eq: np.ndarray
    omega_rad_s: np.ndarray
    d_omega_rad_s_per_k: np.ndarray


def rates(temperature_k, params: NVParameters = DEFAULT_PARAMETERS) -> Rates:
    """
    Evaluate every rate of the Lindblad model, and its temperature derivative.

    A scalar temperature gives Python floats (evaluated with :mod:`math`), an array of
    temperatures arrays of its shape; the formulas are the same lines for both.
    """
    t = as_input(temperature_k)
    omega, d_omega = qubit_frequency_and_slope(t, params)
    n = thermal_occupation(omega, t)
    # x = hbar omega / (k_B T); dn/dx = -n (n + 1).
    dx_dt = HBAR_J_S / K_B_J_PER_K * (d_omega / t - omega / t ** 2)
    dn_dt = -n * (n + 1.0) * dx_dt
    g0 = base_relaxation_rate(params)
    gamma_down = g0 * (n + 1.0)
    gamma_up = g0 * n
    longitudinal = gamma_down + gamma_up
    d_longitudinal = 2.0 * g0 * dn_dt

    dt = t - params.t_ref_k
    model_rate = (1.0 + params.beta_per_k2 * dt ** 2) / params.t2_star_s
    d_model_rate = 2.0 * params.beta_per_k2 * dt / params.t2_star_s
    floor_rate = 1.0 / params.t2_min_s
    floored = model_rate > floor_rate
    t2_rate = _select(floored, floor_rate, model_rate)
    d_t2_rate = _select(floored, 0.0, d_model_rate)
    # Gamma_phi = 1/T2 - 1/(2 T1) when positive; otherwise no dephasing operator and the
    # transverse rate is the T1 limit 1/(2 T1).
    gamma_phi_raw = t2_rate - 0.5 * longitudinal
    has_phi = gamma_phi_raw > 0.0
    gamma_phi = _select(has_phi, gamma_phi_raw, 0.0)
    transverse = _select(has_phi, t2_rate, 0.5 * longitudinal)
    d_transverse = _select(has_phi, d_t2_rate, 0.5 * d_longitudinal)

    z_eq = 1.0 / (2.0 * n + 1.0)
    d_z_eq = -2.0 * dn_dt / (2.0 * n + 1.0) ** 2
    return Rates(gamma_down=gamma_down, gamma_up=gamma_up, gamma_phi=gamma_phi,
                 longitudinal=longitudinal, transverse=transverse, z_eq=z_eq, n_th=n,
                 d_longitudinal=d_longitudinal, d_transverse=d_transverse, d_z_eq=d_z_eq,
                 omega_rad_s=omega, d_omega_rad_s_per_k=d_omega)


def t1_s(temperature_k, params: NVParameters = DEFAULT_PARAMETERS):
    """Longitudinal relaxation time T1(T) = 1 / (Gamma_down + Gamma_up) [s]."""
    return 1.0 / rates(temperature_k, params).longitudinal


def t2_s(temperature_k, params: NVParameters = DEFAULT_PARAMETERS):
    """Total transverse decay time T2(T) [s] (model with floor, never above 2 T1)."""
    return 1.0 / rates(temperature_k, params).transverse


def collapse_operators(temperature_k: float, params: NVParameters = DEFAULT_PARAMETERS):
    """Return the Lindblad operators [L_down, L_up, L_phi] (2x2 complex) at one temperature."""
    r = rates(float(temperature_k), params)
    ops = [np.sqrt(float(r.gamma_down)) * SIGMA_MINUS, np.sqrt(float(r.gamma_up)) * SIGMA_PLUS]
    if float(r.gamma_phi) > 0.0:
        ops.append(np.sqrt(0.5 * float(r.gamma_phi)) * SIGMA_Z)
    return ops


def _spre(a):
    # vec(A rho) = (I kron A) vec(rho) for column-stacking vec.
    return np.kron(IDENTITY_2, a)


def _spost(a):
    # vec(rho A) = (A^T kron I) vec(rho).
    return np.kron(a.T, IDENTITY_2)


def liouvillian(temperature_k: float, detuning_rad_s: float,
                params: NVParameters = DEFAULT_PARAMETERS) -> np.ndarray:
    r"""
    Return the 4x4 Liouvillian L with d vec(rho)/dt = L vec(rho) (column-stacking vec).

    .. math:: \dot\rho = -i[H, \rho] + \sum_k L_k \rho L_k^\dagger
              - \tfrac12\{L_k^\dagger L_k, \rho\},\quad H = \tfrac{\Delta}{2}\sigma_z.
    """
    h = 0.5 * float(detuning_rad_s) * SIGMA_Z
    sup = -1j * (_spre(h) - _spost(h))
    for op in collapse_operators(temperature_k, params):
        ldl = op.conj().T @ op
        sup = sup + np.kron(op.conj(), op) - 0.5 * (_spre(ldl) + _spost(ldl))
    return sup


def free_evolution_superoperator(tau_s: float, temperature_k: float, detuning_rad_s: float,
                                 params: NVParameters = DEFAULT_PARAMETERS) -> np.ndarray:
    """Exact propagator exp(L tau) of a free-evolution block (matrix exponential)."""
    return scipy.linalg.expm(liouvillian(temperature_k, detuning_rad_s, params) * float(tau_s))


#: Pauli basis used to map superoperators to affine Bloch maps.
_PAULIS = (IDENTITY_2, SIGMA_X, SIGMA_Y, SIGMA_Z)


def superoperator_to_bloch(superop: np.ndarray) -> np.ndarray:
    """
    Convert a 4x4 superoperator into the real 4x4 affine map on (1, x, y, z).

    Column j is the image of rho_j = P_j / 2 (P_0 = I, P_1..3 = Pauli), expressed as
    components Tr(P_i rho'), so row 0 is the trace (1 for a trace-preserving map).
    """
    out = np.empty((4, 4))
    for j, pj in enumerate(_PAULIS):
        rho = superop @ (0.5 * pj).reshape(-1, order='F')
        rho = rho.reshape(2, 2, order='F')
        for i, pi in enumerate(_PAULIS):
            out[i, j] = np.real(np.trace(pi @ rho))
    return out


def bloch_free_evolution_map(tau_s: float, temperature_k: float, detuning_rad_s: float,
                             params: NVParameters = DEFAULT_PARAMETERS) -> np.ndarray:
    """Closed-form (Bloch-equation) affine map on (1, x, y, z) of a free-evolution block."""
    r = rates(float(temperature_k), params)
    lam = np.exp(-float(r.transverse) * tau_s)
    mu = np.exp(-float(r.longitudinal) * tau_s)
    theta = float(detuning_rad_s) * tau_s
    c, s = np.cos(theta), np.sin(theta)
    return np.array([
        [1.0, 0.0, 0.0, 0.0],
        [0.0, lam * c, -lam * s, 0.0],
        [0.0, lam * s, lam * c, 0.0],
        [float(r.z_eq) * (1.0 - mu), 0.0, 0.0, mu],
    ])
