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
Response of the NV qubit to temperature: z(T) = <sigma_z> and the analytic dz/dT.

For a program (see :mod:`nv_core.programs`) the Bloch vector r = (x, y, z) starts at the
bright pole (0, 0, 1) and is propagated exactly: each Euler block rotates it by
R(U_k) in SO(3), each free-evolution block applies the closed-form Bloch map of
:mod:`nv_core.decoherence` (rotation by theta = (omega_q(T) - 2 pi f_mw) tau about z, transverse
decay lambda = exp(-tau/T2(T)), longitudinal relaxation towards z_eq(T) with
mu = exp(-tau/T1(T))). The temperature derivative is propagated alongside in forward mode:
with s = dr/dT, a free block maps s -> M s + (dM/dT) r + d(offset)/dT, where dM/dT collects
d theta/dT = (d omega_q/dT) tau, d lambda/dT and d mu/dT, so dz/dT is exact (no finite
differences). Everything is vectorised over an array of temperatures: the cost is
O(depth x n_temperatures) in a handful of numpy operations per block.

:class:`BlockModel` evaluates z, dz/dT and their gradients with respect to all 3(d+1) Euler
angles at one temperature (reverse mode), which the optimiser in :mod:`nv_core.control` uses.
"""

from dataclasses import dataclass
from typing import Optional

import numpy as np

from nv_core.decoherence import rates
from nv_core.parameters import DEFAULT_PARAMETERS, NVParameters, TWO_PI
from nv_core.programs import PulseProgram
from nv_core.transduction import qubit_frequency_rad_s

_GZ = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
_GX = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def rz_matrix(angle_rad: float) -> np.ndarray:
    """SO(3) image of Rz(angle) = exp(-i angle sigma_z / 2): right-handed rotation about z."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rx_matrix(angle_rad: float) -> np.ndarray:
    """SO(3) image of Rx(angle) = exp(-i angle sigma_x / 2)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def euler_matrix(alpha_rad: float, beta_rad: float, gamma_rad: float) -> np.ndarray:
    """SO(3) image of U = Rz(alpha) Rx(beta) Rz(gamma)."""
    return rz_matrix(alpha_rad) @ rx_matrix(beta_rad) @ rz_matrix(gamma_rad)


@dataclass(frozen=True)
class Response:
    """z = <sigma_z> and dz/dT [1/K] at each temperature (arrays of the input shape)."""

    z: np.ndarray
    dz_dt_per_k: np.ndarray

    @property
    def chi_per_k(self) -> np.ndarray:
        """Thermal spin susceptibility chi_T = |dz/dT| [1/K] (Eq. sensitivity)."""
        return np.abs(self.dz_dt_per_k)


@dataclass(frozen=True)
class _FreeBlock:
    # Closed-form free-evolution coefficients and their T-derivatives, arrays (N,).
    cos: np.ndarray
    sin: np.ndarray
    d_theta: np.ndarray
    lam: np.ndarray
    d_lam: np.ndarray
    mu: np.ndarray
    d_mu: np.ndarray
    z_eq: np.ndarray
    d_z_eq: np.ndarray


def _free_block(tau_s: float, temperature_k: np.ndarray, mw_frequency_hz: float,
                params: NVParameters, frozen_rates_k: Optional[float] = None) -> _FreeBlock:
    r = rates(temperature_k, params)
    theta = (r.omega_rad_s - TWO_PI * mw_frequency_hz) * tau_s
    d_theta = r.d_omega_rad_s_per_k * tau_s
    if frozen_rates_k is None:
        d_transverse, d_longitudinal, d_z_eq = r.d_transverse, r.d_longitudinal, r.d_z_eq
    else:
        r = rates(np.full_like(temperature_k, frozen_rates_k), params)
        d_transverse = d_longitudinal = d_z_eq = np.zeros_like(temperature_k)
    lam = np.exp(-r.transverse * tau_s)
    mu = np.exp(-r.longitudinal * tau_s)
    return _FreeBlock(cos=np.cos(theta), sin=np.sin(theta), d_theta=d_theta,
                      lam=lam, d_lam=-tau_s * d_transverse * lam,
                      mu=mu, d_mu=-tau_s * d_longitudinal * mu,
                      z_eq=np.broadcast_to(r.z_eq, theta.shape),
                      d_z_eq=np.broadcast_to(d_z_eq, theta.shape))


def _free_matrices(fb: _FreeBlock) -> np.ndarray:
    """
    Affine 7x7 matrices E of a free block, one per temperature: shape (N, 7, 7).

    They act on v = (x, y, z, dx/dT, dy/dT, dz/dT, 1) exactly as :func:`_apply_free` acts on
    the state (the same equations written as a matrix).
    """
    n = fb.cos.shape[0]
    c, s, dth = fb.cos, fb.sin, fb.d_theta
    lam, dlam, mu, dmu = fb.lam, fb.d_lam, fb.mu, fb.d_mu
    e = np.zeros((n, 7, 7))
    e[:, 0, 0] = lam * c
    e[:, 0, 1] = -lam * s
    e[:, 1, 0] = lam * s
    e[:, 1, 1] = lam * c
    e[:, 2, 2] = mu
    e[:, 2, 6] = fb.z_eq * (1.0 - mu)
    e[:, 3, 0] = dlam * c - lam * dth * s
    e[:, 3, 1] = -dlam * s - lam * dth * c
    e[:, 4, 0] = dlam * s + lam * dth * c
    e[:, 4, 1] = dlam * c - lam * dth * s
    e[:, 3, 3] = lam * c
    e[:, 3, 4] = -lam * s
    e[:, 4, 3] = lam * s
    e[:, 4, 4] = lam * c
    e[:, 5, 2] = dmu
    e[:, 5, 5] = mu
    e[:, 5, 6] = fb.d_z_eq * (1.0 - mu) - dmu * fb.z_eq
    e[:, 6, 6] = 1.0
    return e


def _pulse_matrices(angles: np.ndarray) -> np.ndarray:
    # blockdiag(R_k, R_k, 1) for every Euler block: shape (d + 1, 7, 7).
    rot, _ = euler_stack(angles)
    pulses = np.zeros((rot.shape[0], 7, 7))
    pulses[:, :3, :3] = rot
    pulses[:, 3:6, 3:6] = rot
    pulses[:, 6, 6] = 1.0
    return pulses


#: Below this number of temperatures :func:`response` propagates 7x7 matrices (fewer numpy
#: calls); above it, the elementwise Bloch equations (less memory traffic).
_MATRIX_PATH_MAX_N = 16


def _apply_free(state: np.ndarray, fb: _FreeBlock) -> np.ndarray:
    # state: (3, 2, N) -- [component, (value, d/dT), temperature].
    x, y, z = state[0, 0], state[1, 0], state[2, 0]
    sx, sy, sz = state[0, 1], state[1, 1], state[2, 1]
    xr = fb.cos * x - fb.sin * y
    yr = fb.sin * x + fb.cos * y
    sxr = fb.cos * sx - fb.sin * sy - fb.d_theta * yr
    syr = fb.sin * sx + fb.cos * sy + fb.d_theta * xr
    out = np.empty_like(state)
    out[0, 0] = fb.lam * xr
    out[1, 0] = fb.lam * yr
    dz = z - fb.z_eq
    out[2, 0] = fb.z_eq + fb.mu * dz
    out[0, 1] = fb.d_lam * xr + fb.lam * sxr
    out[1, 1] = fb.d_lam * yr + fb.lam * syr
    out[2, 1] = fb.d_z_eq * (1.0 - fb.mu) + fb.d_mu * dz + fb.mu * sz
    return out


def _rotate(state: np.ndarray, rot: np.ndarray) -> np.ndarray:
    shape = state.shape
    return (rot @ state.reshape(3, -1)).reshape(shape)


def bloch_trajectory(program: PulseProgram, temperature_k,
                     params: NVParameters = DEFAULT_PARAMETERS, *,
                     frozen_rates_k: Optional[float] = None) -> np.ndarray:
    """
    Bloch vectors and their T-derivatives after U_0 and after every block k = 1..d.

    Returns an array of shape (d + 1, 3, 2) + shape(temperature_k): index [k, i, 0] is
    component i (x, y, z) after block k (free evolution followed by U_k), [k, i, 1] its
    derivative d/dT. The last entry is the measured state.
    """
    temps = np.asarray(temperature_k, dtype=float)
    flat = temps.reshape(-1)
    fb = _free_block(program.tau_s, flat, program.mw_frequency_hz, params, frozen_rates_k)
    state = np.zeros((3, 2, flat.size))
    state[2, 0] = 1.0
    rots = [euler_matrix(*row) for row in program.angles]
    state = _rotate(state, rots[0])
    out = [state]
    for rot in rots[1:]:
        state = _rotate(_apply_free(state, fb), rot)
        out.append(state)
    traj = np.stack(out)
    return traj.reshape(traj.shape[:3] + temps.shape)


def response(program: PulseProgram, temperature_k,
             params: NVParameters = DEFAULT_PARAMETERS, *,
             frozen_rates_k: Optional[float] = None) -> Response:
    """
    Evaluate z(T) and the analytic dz/dT of ``program`` at one or many temperatures.

    Parameters
    ----------
    program
        The pulse program (its ``mw_frequency_hz`` fixes the rotating frame).
    temperature_k
        Scalar or array of temperatures [K]; the outputs have its shape.
    params
        Sensor parameters (true values of the simulated sensor).
    frozen_rates_k
        If given, the decoherence rates are held at their values at this temperature
        (the paper's phase/rate decomposition); only the accumulated phase depends on T.

    """
    temps = np.asarray(temperature_k, dtype=float)
    flat = temps.reshape(-1)
    fb = _free_block(program.tau_s, flat, program.mw_frequency_hz, params, frozen_rates_k)
    if flat.size <= _MATRIX_PATH_MAX_N:
        pulses = _pulse_matrices(program.angles)
        free_t = np.swapaxes(_free_matrices(fb), 1, 2)
        v = np.zeros((flat.size, 1, 7))
        v[:, 0, 2] = 1.0
        v[:, 0, 6] = 1.0
        v = v @ pulses[0].T
        for k in range(1, program.depth + 1):
            v = (v @ free_t) @ pulses[k].T
        z, dz = v[:, 0, 2], v[:, 0, 5]
    else:
        rots, _ = euler_stack(program.angles)
        state = np.zeros((3, 2, flat.size))
        state[2, 0] = 1.0
        state = _rotate(state, rots[0])
        for k in range(1, program.depth + 1):
            state = _rotate(_apply_free(state, fb), rots[k])
        z, dz = state[2, 0], state[2, 1]
    return Response(z=z.reshape(temps.shape), dz_dt_per_k=dz.reshape(temps.shape))


class BlockModel:
    """
    z, dz/dT and their gradients over the Euler angles, at one temperature.

    The state is the 7-vector v = (r, dr/dT, 1). A free block is the fixed 7x7 matrix E of
    (tau, T, f_mw); an Euler block is blockdiag(R, R, 1). One forward pass stores v before
    every rotation; one backward pass propagates the adjoints of z and dz/dT together, so
    the gradient over all 3(d+1) angles costs about two evaluations.

    Parameters
    ----------
    depth, tau_s
        Number of free-evolution blocks and their duration [s].
    temperature_k
        Evaluation temperature [K].
    params
        Sensor parameters.
    mw_frequency_hz
        Drive frequency; default resonant at ``temperature_k``.

    """

    def __init__(self, depth: int, tau_s: float, temperature_k: float,
                 params: NVParameters = DEFAULT_PARAMETERS, *,
                 mw_frequency_hz: Optional[float] = None) -> None:
        if mw_frequency_hz is None:
            mw_frequency_hz = float(qubit_frequency_rad_s(temperature_k, params)) / TWO_PI
        self.depth = int(depth)
        self.tau_s = float(tau_s)
        self.temperature_k = float(temperature_k)
        self.params = params
        fb = _free_block(self.tau_s, np.array([self.temperature_k]), mw_frequency_hz, params)
        e = _free_matrices(fb)[0]
        self.free_matrix = e

    def evaluate(self, angles: np.ndarray, gradient: bool = True):
        """
        Return (z, dz/dT, dz/dphi, d(dz/dT)/dphi) for flat or (d+1, 3) angles.

        The gradients are flat arrays of length 3(d+1) in the order
        (alpha_0, beta_0, gamma_0, ..., alpha_d, beta_d, gamma_d); they are ``None`` when
        ``gradient`` is False.
        """
        ang = np.asarray(angles, dtype=float).reshape(self.depth + 1, 3)
        rot, d_rot = euler_stack(ang, derivatives=gradient)
        n = self.depth + 1
        pulses = np.zeros((n, 7, 7))
        pulses[:, :3, :3] = rot
        pulses[:, 3:6, 3:6] = rot
        pulses[:, 6, 6] = 1.0
        e = self.free_matrix
        before = np.empty((n, 7))
        v = np.zeros(7)
        v[2] = 1.0
        v[6] = 1.0
        for k in range(n):
            if k:
                v = e @ v
            before[k] = v
            v = pulses[k] @ v
        z, dz = v[2], v[5]
        if not gradient:
            return z, dz, None, None
        # adj[k]: adjoints of (z, dz/dT) with respect to the state right after rotation k.
        adj = np.empty((n, 2, 7))
        a = np.zeros((2, 7))
        a[0, 2] = 1.0
        a[1, 5] = 1.0
        for k in range(n - 1, -1, -1):
            adj[k] = a
            if k:
                a = (a @ pulses[k]) @ e
        # u[k, c, i]: (value, d/dT) x component before rotation k; d_rot[k, j] = dR_k/dphi_j.
        u = before[:, :6].reshape(n, 2, 3)
        w = np.einsum('kjil,kcl->kjci', d_rot, u)
        g = np.einsum('kpci,kjci->kjp', adj[:, :, :6].reshape(n, 2, 2, 3), w)
        return z, dz, g[:, :, 0].reshape(-1), g[:, :, 1].reshape(-1)


def euler_stack(angles: np.ndarray, derivatives: bool = False):
    """
    SO(3) matrices of a stack of Euler blocks, optionally with their angle derivatives.

    ``angles`` has shape (n, 3) = (alpha, beta, gamma) per block. Returns ``rot`` of shape
    (n, 3, 3) and, if requested, ``d_rot`` of shape (n, 3, 3, 3) with
    d_rot[k, j] = d rot[k] / d angles[k, j].
    """
    ang = np.asarray(angles, dtype=float)
    n = ang.shape[0]
    c = np.cos(ang)
    s = np.sin(ang)
    rza = np.zeros((n, 3, 3))
    rza[:, 0, 0] = c[:, 0]
    rza[:, 0, 1] = -s[:, 0]
    rza[:, 1, 0] = s[:, 0]
    rza[:, 1, 1] = c[:, 0]
    rza[:, 2, 2] = 1.0
    rxb = np.zeros((n, 3, 3))
    rxb[:, 0, 0] = 1.0
    rxb[:, 1, 1] = c[:, 1]
    rxb[:, 1, 2] = -s[:, 1]
    rxb[:, 2, 1] = s[:, 1]
    rxb[:, 2, 2] = c[:, 1]
    rzg = np.zeros((n, 3, 3))
    rzg[:, 0, 0] = c[:, 2]
    rzg[:, 0, 1] = -s[:, 2]
    rzg[:, 1, 0] = s[:, 2]
    rzg[:, 1, 1] = c[:, 2]
    rzg[:, 2, 2] = 1.0
    xg = rxb @ rzg
    rot = rza @ xg
    if not derivatives:
        return rot, None
    d_rot = np.empty((n, 3, 3, 3))
    d_rot[:, 0] = _GZ @ rot
    d_rot[:, 1] = rza @ (_GX @ xg)
    d_rot[:, 2] = rot @ _GZ
    return rot, d_rot
