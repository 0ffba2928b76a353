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

One propagation engine, :func:`propagate`, evaluates every program of the suite: the Bloch
vector r = (x, y, z) starts at the bright pole (0, 0, 1) and is propagated exactly through
U_0, then d times through a free-evolution block followed by U_k (docs/physics.md,
"Conventions"). The temperature derivative s = dr/dT is propagated alongside in forward mode,
so dz/dT is exact (no finite differences). The engine broadcasts over temperatures,
detunings of the drive and (optionally) sets of Euler angles. Everything else calls it:
:func:`response` (one program, many temperatures), :func:`bloch_trajectory`, the forward pass
and the free-evolution matrix of :class:`BlockModel` (which adds the reverse-mode gradient
over all 3(d+1) angles for :mod:`nv_core.control`), the batched population evaluation of
:mod:`nv_core.control` and the detuning scans of :mod:`nv_core.analysis`.
"""

from collections import OrderedDict
from dataclasses import dataclass
import functools
import math
from typing import Optional, Tuple

import numpy as np

from nv_core.decoherence import rates
from nv_core.errors import OptionError
from nv_core.parameters import DEFAULT_PARAMETERS, NVParameters, TWO_PI
from nv_core.programs import PulseProgram
from nv_core.transduction import qubit_frequency_and_slope, qubit_frequency_rad_s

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
    """z = <sigma_z> and dz/dT [1/K] at each point (arrays of the broadcast input shape)."""

    z: np.ndarray
    dz_dt_per_k: np.ndarray

    @property
    def chi_per_k(self) -> np.ndarray:
        """Thermal spin susceptibility chi_T = |dz/dT| [1/K] (Eq. sensitivity)."""
        return np.abs(self.dz_dt_per_k)


# ----------------------------------------------------------------- free evolution
#: Flat indices (row * 7 + column) of the non-zero entries of the 7x7 free-evolution map, in
#: the order of :meth:`FreeEvolution._entries`, then the homogeneous 1 at (6, 6).
_DENSE_INDEX = np.array([0, 1, 7, 8, 16, 20, 21, 22, 24, 25, 28, 29, 31, 32, 37, 40, 41, 48])


@dataclass(frozen=True)
class FreeEvolution:
    r"""
    Exact affine map of one free-evolution block on v = (x, y, z, dx/dT, dy/dT, dz/dT, 1).

    With theta = (omega_q(T) - 2 pi (f_mw + delta)) tau, lambda = exp(-tau / T2(T)),
    mu = exp(-tau / T1(T)) and z_eq(T) = 1 / (2 n_th + 1) (:mod:`nv_core.decoherence`), the
    Bloch equations give

    .. math::
        x' = a x - b y, \quad y' = b x + a y, \quad z' = \mu z + z_{eq} (1 - \mu),

    a = lambda cos(theta), b = lambda sin(theta); their T-derivative (forward mode, with
    theta' = (d omega_q/dT) tau, lambda' = -tau (d Gamma_2/dT) lambda,
    mu' = -tau (d Gamma_1/dT) mu) is

    .. math::
        s_x' = p x + q y + a s_x - b s_y, \quad s_y' = -q x + p y + b s_x + a s_y,
        \quad s_z' = \mu' z + \mu s_z + z_{eq}' (1 - \mu) - \mu' z_{eq},

    p = lambda' cos(theta) - lambda theta' sin(theta),
    q = -lambda' sin(theta) - lambda theta' cos(theta). The attributes are these entries
    (floats or arrays of the broadcast shape of temperatures and detunings); ``shape`` is that
    shape. :meth:`matrix` writes them as 7x7 matrices. This is the only place where the
    free-evolution equations are written.
    """

    a: np.ndarray
    b: np.ndarray
    p: np.ndarray
    q: np.ndarray
    mu: np.ndarray
    d_mu: np.ndarray
    offset_z: np.ndarray
    offset_dz: np.ndarray
    shape: Tuple[int, ...]

    def _entries(self):
        a, b, p, q = self.a, self.b, self.p, self.q
        return (a, -b, b, a, self.mu, self.offset_z, p, q, a, -b, -q, p, b, a,
                self.d_mu, self.mu, self.offset_dz)

    def matrix(self) -> np.ndarray:
        """Return the affine maps as matrices E, shape ``self.shape + (7, 7)``: v' = E v."""
        if not self.shape:
            flat = np.zeros(49)
            flat[_DENSE_INDEX[:-1]] = self._entries()
            flat[48] = 1.0
            return flat.reshape(7, 7)
        flat = np.zeros(self.shape + (49,))
        flat[..., _DENSE_INDEX[:-1]] = np.stack(
            np.broadcast_arrays(*self._entries()), axis=-1)
        flat[..., 48] = 1.0
        return flat.reshape(self.shape + (7, 7))

    def apply(self, state: np.ndarray) -> np.ndarray:
        """Apply the maps elementwise to ``state`` of shape (3, 2) + shape (value, d/dT)."""
        x, y, z = state[0, 0], state[1, 0], state[2, 0]
        sx, sy, sz = state[0, 1], state[1, 1], state[2, 1]
        a, b, p, q = self.a, self.b, self.p, self.q
        out = np.empty(state.shape)
        out[0, 0] = a * x - b * y
        out[1, 0] = b * x + a * y
        out[2, 0] = self.mu * z + self.offset_z
        out[0, 1] = p * x + q * y + a * sx - b * sy
        out[1, 1] = p * y - q * x + b * sx + a * sy
        out[2, 1] = self.d_mu * z + self.mu * sz + self.offset_dz
        return out


@functools.lru_cache(maxsize=64)
def _scalar_rates(temperature_k: float, params: NVParameters,
                  frozen_rates_k: Optional[float]) -> Tuple[float, ...]:
    # The rates of one temperature as Python floats (for the math path), cached per
    # (T, params, frozen): the repeated evaluations of one sensor state cost a lookup.
    return tuple(map(float, _rates(temperature_k, params, frozen_rates_k)))


def _rates(temps, params: NVParameters, frozen_rates_k: Optional[float]):
    # (omega, d_omega, Gamma_2, Gamma_1, z_eq, dGamma_2/dT, dGamma_1/dT, dz_eq/dT).
    if frozen_rates_k is None:
        r = rates(temps, params)
        return (r.omega_rad_s, r.d_omega_rad_s_per_k, r.transverse, r.longitudinal, r.z_eq,
                r.d_transverse, r.d_longitudinal, r.d_z_eq)
    omega, d_omega = qubit_frequency_and_slope(temps, params)
    r = rates(float(frozen_rates_k), params)
    return (omega, d_omega, r.transverse, r.longitudinal, r.z_eq, 0.0, 0.0, 0.0)


def free_evolution(tau_s: float, temperature_k, *, mw_frequency_hz: float,
                   detuning_hz=0.0, params: NVParameters = DEFAULT_PARAMETERS,
                   frozen_rates_k: Optional[float] = None) -> FreeEvolution:
    """
    Free-evolution maps of duration ``tau_s`` at temperatures x drive detunings (broadcast).

    The drive is at ``mw_frequency_hz + detuning_hz``; ``frozen_rates_k`` holds the
    decoherence rates (and so lambda, mu, z_eq) at that temperature with zero T-derivative,
    leaving only the phase temperature dependent (the paper's phase/rate decomposition).
    See :class:`FreeEvolution` for the equations. For a scalar temperature and detuning the
    same formulas run on Python floats (``math``), with the rates of
    :func:`nv_core.decoherence.rates` converted to floats and cached per (T, params).
    """
    temps = np.asarray(temperature_k, dtype=float)
    delta = np.asarray(detuning_hz, dtype=float)
    if temps.ndim == 0 and delta.ndim == 0:
        xp = math
        frozen = None if frozen_rates_k is None else float(frozen_rates_k)
        omega, d_omega, gamma2, gamma1, z_eq, d_gamma2, d_gamma1, d_z_eq = _scalar_rates(
            float(temps), params, frozen)
        delta = float(delta)
    else:
        xp = np
        omega, d_omega, gamma2, gamma1, z_eq, d_gamma2, d_gamma1, d_z_eq = _rates(
            temps, params, frozen_rates_k)
    theta = (omega - TWO_PI * (mw_frequency_hz + delta)) * tau_s
    d_theta = d_omega * tau_s
    lam = xp.exp(-gamma2 * tau_s)
    d_lam = -tau_s * d_gamma2 * lam
    mu = xp.exp(-gamma1 * tau_s)
    d_mu = -tau_s * d_gamma1 * mu
    c, s = xp.cos(theta), xp.sin(theta)
    lam_dth = lam * d_theta
    return FreeEvolution(a=lam * c, b=lam * s, p=d_lam * c - lam_dth * s,
                         q=-d_lam * s - lam_dth * c, mu=mu, d_mu=d_mu,
                         offset_z=z_eq * (1.0 - mu), offset_dz=d_z_eq * (1.0 - mu) - d_mu * z_eq,
                         shape=np.broadcast_shapes(temps.shape, np.shape(delta))
                         if xp is np else ())


# -------------------------------------------------------------------------- pulses
def _pulse_matrices(rot: np.ndarray) -> np.ndarray:
    # blockdiag(R_k, R_k, 1) for a stack rot of shape (..., 3, 3): shape (..., 7, 7).
    pulses = np.zeros(rot.shape[:-2] + (7, 7))
    pulses[..., :3, :3] = rot
    pulses[..., 3:6, 3:6] = rot
    pulses[..., 6, 6] = 1.0
    return pulses


#: Rotation and pulse matrices of recently used angle arrays (pulses do not depend on T).
_PULSE_CACHE: 'OrderedDict[bytes, Tuple[np.ndarray, np.ndarray]]' = OrderedDict()
_PULSE_CACHE_SIZE = 256


def _pulses(angles: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    # (rot (..., d+1, 3, 3), pulses (..., d+1, 7, 7)); cached for a single angle set.
    if angles.ndim != 2:
        rot, _ = euler_stack(angles.reshape(-1, 3))
        rot = rot.reshape(angles.shape[:-1] + (3, 3))
        return rot, _pulse_matrices(rot)
    key = angles.tobytes()
    hit = _PULSE_CACHE.get(key)
    if hit is not None and hit[0].shape[0] == angles.shape[0]:
        _PULSE_CACHE.move_to_end(key)
        return hit
    rot, _ = euler_stack(angles)
    pulses = _pulse_matrices(rot)
    rot.setflags(write=False)
    pulses.setflags(write=False)
    _PULSE_CACHE[key] = (rot, pulses)
    if len(_PULSE_CACHE) > _PULSE_CACHE_SIZE:
        _PULSE_CACHE.popitem(last=False)
    return rot, pulses


# -------------------------------------------------------------------------- engine
#: Up to this many points :func:`propagate` multiplies 7x7 affine matrices (fewer numpy calls);
#: above it, it applies the maps elementwise (less memory traffic).
_MATRIX_PATH_MAX_N = 16
METHODS = ('auto', 'matrix', 'elementwise')


def _matrix_chain(pulses: np.ndarray, free: np.ndarray, keep: bool = False):
    # v_d = P_d E ... P_1 E P_0 v_0, v_0 = (0, 0, 1, 0, 0, 0, 1); pulses (..., d+1, 7, 7), free
    # (..., 7, 7). With keep (one sequence, one E) also the states before every rotation and
    # the block products G_k = P_k E (k = 1..d), which the adjoint pass reuses.
    v = pulses[..., 0, :, 2] + pulses[..., 0, :, 6]
    if keep:
        n = pulses.shape[0]
        g = pulses[1:] @ free
        after = np.empty((n, 7))
        after[0] = v
        for k in range(1, n):
            v = g[k - 1].dot(v)
            after[k] = v
        before = np.empty((n, 7))
        before[0] = (0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
        before[1:] = after[:-1] @ free.T
        return v, before, g
    if pulses.ndim == 3 and free.ndim == 2:
        # One sequence, one map: the fewest numpy calls (the single-temperature path).
        for g in pulses[1:] @ free:
            v = g.dot(v)
        return v
    g = pulses[..., 1:, :, :] @ free[..., None, :, :]
    v = v[..., None]
    for k in range(g.shape[-3]):
        v = g[..., k, :, :] @ v
    return v[..., 0]


def _elementwise(rot: np.ndarray, free: FreeEvolution, shape: Tuple[int, ...],
                 keep: bool = False):
    # State (3, 2) + shape: [component, (value, d/dT), point]. rot: (d+1, 3, 3) shared, or
    # (d+1, 3, 3) + shape-broadcastable per point. Returns the final state, or all d+1.
    shared = rot.ndim == 3
    state = np.zeros((3, 2) + shape)
    if shared:
        state[:, 0] = rot[0, :, 2].reshape((3,) + (1,) * len(shape))
    else:
        state[:, 0] = rot[0, :, 2]
    states = [state] if keep else None
    for k in range(1, rot.shape[0]):
        state = free.apply(state)
        if shared:
            state = (rot[k] @ state.reshape(3, -1)).reshape(state.shape)
        else:
            rk = rot[k][:, :, None]
            state = rk[:, 0] * state[0] + rk[:, 1] * state[1] + rk[:, 2] * state[2]
        if keep:
            states.append(state)
    return np.stack(states) if keep else state


def _full_rank(arr: np.ndarray, rank: int) -> np.ndarray:
    return arr.reshape((1,) * (rank - arr.ndim) + arr.shape)


def propagate_free(angles_rad, free: FreeEvolution, *, method: str = 'auto') -> Response:
    """
    Propagate angle set(s) through precomputed free-evolution maps (see :func:`propagate`).

    ``angles_rad`` has shape (..., d+1, 3); the outputs have the broadcast shape of
    ``angles_rad.shape[:-2]`` and ``free.shape``.
    """
    if method not in METHODS:
        raise OptionError(f'method must be one of {list(METHODS)}, got {method!r}')
    angles = np.asarray(angles_rad, dtype=float)
    if angles.ndim < 2 or angles.shape[-1] != 3 or angles.shape[-2] < 2:
        raise OptionError(f'angles_rad must have shape (..., d+1, 3) with d >= 1, '
                          f'got {angles.shape}')
    batch = angles.shape[:-2]
    shape = np.broadcast_shapes(batch, free.shape) if batch else free.shape
    size = math.prod(shape)
    rot, pulses = _pulses(angles)
    if method == 'matrix' or (method == 'auto' and size <= _MATRIX_PATH_MAX_N):
        e = free.matrix()
        if batch:
            rank = len(shape)
            pulses = _full_rank(pulses, rank + 3)
            e = _full_rank(e, rank + 2)
        v = _matrix_chain(pulses, e)
        z, dz = v[..., 2], v[..., 5]
        if z.shape != shape:
            z, dz = np.broadcast_to(z, shape).copy(), np.broadcast_to(dz, shape).copy()
        return Response(z=z, dz_dt_per_k=dz)
    if batch:
        # (d+1, 3, 3) + batch, aligned to the full shape.
        rot = np.moveaxis(_full_rank(rot, len(shape) + 3), (-3, -2, -1), (0, 1, 2))
    state = _elementwise(rot, free, shape)
    return Response(z=state[2, 0], dz_dt_per_k=state[2, 1])


def propagate(angles_rad, tau_s: float, temperature_k, detuning_hz=0.0, *,
              mw_frequency_hz: float, params: NVParameters = DEFAULT_PARAMETERS,
              frozen_rates_k: Optional[float] = None, method: str = 'auto') -> Response:
    r"""
    Evaluate z = <sigma_z> and dz/dT of Euler-angle sequences: the suite's one engine.

    The sequence of depth d applies U_0 first, then d times a free-evolution block of
    duration tau followed by U_k:

    .. math:: \rho = U_d\,\mathcal{E}\,U_{d-1} \cdots U_1\,\mathcal{E}\,U_0\,|0\rangle\langle 0|,
              \qquad U_k = R_z(\alpha_k) R_x(\beta_k) R_z(\gamma_k),
              \quad R_a(\theta) = e^{-i\theta\sigma_a/2},

    on the qubit {|0> = m_s 0, |1> = m_s -1}, z = +1 the bright state. A pulse rotates the
    Bloch vector by the SO(3) image of U_k (instantaneous). A free block is the exact
    Lindblad map of :mod:`nv_core.decoherence` in the rotating frame of the drive at
    f_mw + delta: W = exp(-i theta sigma_z / 2), theta = (omega_q(T) - 2 pi (f_mw + delta))
    tau, transverse decay lambda = exp(-tau / T2(T)), relaxation towards z_eq(T) with
    mu = exp(-tau / T1(T)) (equations: :class:`FreeEvolution`). dz/dT is propagated exactly in
    forward mode on v = (r, dr/dT, 1).

    Parameters
    ----------
    angles_rad
        Euler angles, shape (d+1, 3) (one sequence) or (..., d+1, 3) (a batch of sequences
        of the same depth); rows (alpha_k, beta_k, gamma_k) [rad].
    tau_s
        Duration of each free-evolution block [s].
    temperature_k
        Temperature(s) [K], scalar or array.
    detuning_hz
        Detuning(s) delta [Hz] added to the drive frequency, scalar or array.
    mw_frequency_hz
        Drive frequency f_mw [Hz] (the rotating frame).
    params
        Sensor parameters.
    frozen_rates_k
        If given, the decoherence rates are held at their values at this temperature.
    method
        ``'auto'`` (7x7 matrix products up to 16 points, elementwise Bloch maps above),
        ``'matrix'`` or ``'elementwise'`` (the same equations; they agree to rounding).

    Returns
    -------
    Response
        z and dz/dT with the broadcast shape of ``temperature_k``, ``detuning_hz`` and
        ``angles_rad.shape[:-2]`` (numpy broadcasting: for an outer product pass e.g.
        ``T[:, None, None]``, ``delta[None, :, None]`` and angle sets of shape
        (S, d+1, 3)).

    """
    free = free_evolution(tau_s, temperature_k, mw_frequency_hz=mw_frequency_hz,
                          detuning_hz=detuning_hz, params=params, frozen_rates_k=frozen_rates_k)
    return propagate_free(angles_rad, free, method=method)


def bloch_trajectory(program: PulseProgram, temperature_k,
                     params: NVParameters = DEFAULT_PARAMETERS, *,
                     frozen_rates_k: Optional[float] = None) -> np.ndarray:
    """
    Bloch vectors and their T-derivatives after U_0 and after every block k = 1..d.

    Returns an array of shape (d + 1, 3, 2) + shape(temperature_k): index [k, i, 0] is
    component i (x, y, z) after block k (free evolution followed by U_k), [k, i, 1] its
    derivative d/dT. The last entry is the measured state. Same engine as :func:`propagate`
    (elementwise maps).
    """
    free = free_evolution(program.tau_s, temperature_k, mw_frequency_hz=program.mw_frequency_hz,
                          params=params, frozen_rates_k=frozen_rates_k)
    rot, _ = _pulses(program.angles)
    return _elementwise(rot, free, free.shape, keep=True)


def response(program: PulseProgram, temperature_k,
             params: NVParameters = DEFAULT_PARAMETERS, *,
             frozen_rates_k: Optional[float] = None) -> Response:
    """
    Evaluate z(T) and the analytic dz/dT of ``program`` at one or many temperatures.

    :func:`propagate` with the program's angles, tau and drive frequency.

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
    return propagate(program.angles, program.tau_s, temperature_k,
                     mw_frequency_hz=program.mw_frequency_hz, params=params,
                     frozen_rates_k=frozen_rates_k)


class BlockModel:
    """
    z, dz/dT and their gradients over the Euler angles, at one temperature.

    The state is the 7-vector v = (r, dr/dT, 1). A free block is the fixed 7x7 matrix E of
    (tau, T, f_mw) from :func:`free_evolution`; an Euler block is blockdiag(R, R, 1). The
    forward pass (the engine's matrix chain) stores v before every rotation; one backward
    pass propagates the adjoints of z and dz/dT together, so the gradient over all 3(d+1)
    angles costs about two evaluations.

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
        self.mw_frequency_hz = float(mw_frequency_hz)
        self.params = params
        self.free = free_evolution(self.tau_s, self.temperature_k,
                                   mw_frequency_hz=self.mw_frequency_hz, params=params)
        self.free_matrix = self.free.matrix()

    def evaluate(self, angles: np.ndarray, gradient: bool = True):
        """
        Return (z, dz/dT, dz/dphi, d(dz/dT)/dphi) for flat or (d+1, 3) angles.

        The gradients are flat arrays of length 3(d+1) in the order
        (alpha_0, beta_0, gamma_0, ..., alpha_d, beta_d, gamma_d); they are ``None`` when
        ``gradient`` is False.
        """
        ang = np.asarray(angles, dtype=float).reshape(self.depth + 1, 3)
        e = self.free_matrix
        if not gradient:
            _, pulses = _pulses(ang)
            v = _matrix_chain(pulses, e)
            return v[2], v[5], None, None
        rot, d_rot = euler_stack(ang, derivatives=True)
        pulses = _pulse_matrices(rot)
        n = self.depth + 1
        v, before, pe = _matrix_chain(pulses, e, keep=True)
        z, dz = v[2], v[5]
        # adj[k]: adjoints of (z, dz/dT) with respect to the state right after rotation k,
        # a_{k-1} = a_k P_k E (pe[k - 1] = P_k E from the forward pass).
        adj = np.empty((n, 2, 7))
        a = np.zeros((2, 7))
        a[0, 2] = 1.0
        a[1, 5] = 1.0
        adj[n - 1] = a
        for k in range(n - 1, 0, -1):
            a = a @ pe[k - 1]
            adj[k - 1] = a
        # u[k, l, c]: component l of (value, d/dT) = c before rotation k; d_rot[k, j] =
        # dR_k/dphi_j. w[k, j, c, i] = sum_l d_rot[k, j, i, l] u[k, l, c], and the gradient
        # g[k, p, j] = sum_{c, i} adj[k, p, (c, i)] w[k, j, c, i], as two batched products.
        u = before[:, :6].reshape(n, 2, 3).transpose(0, 2, 1)[:, None]
        w = (d_rot @ u).transpose(0, 1, 3, 2).reshape(n, 3, 6)
        g = adj[:, :, :6] @ w.transpose(0, 2, 1)
        return z, dz, g[:, 0].reshape(-1), g[:, 1].reshape(-1)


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
