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

r"""
Temperature -> qubit-frequency transduction chain of the hydrogel sensor.

The hydrogel radius follows the sigmoidal volume phase transition (paper Eq. hydrogel)

.. math:: r(T) = r_\mathrm{low} + \frac{r_\mathrm{high} - r_\mathrm{low}}{1 + e^{k(T - T_c)}},

the nanomagnet's dipolar field at the NV is :math:`B_0(r) = B_\mathrm{ref}(r_\mathrm{ref}/r)^3`
(Eq. dipole) and the qubit gap of {m_s = 0, m_s = -1} is
:math:`\omega_q(T) = D - \gamma_e B_0(r(T))` [rad/s]. The transduction slope is
:math:`\kappa(T) = |d\omega_q/dT|` (Eq. kappa). All functions accept scalars or arrays
of temperatures [K] and broadcast.
"""

import numbers

import numpy as np

from nv_core.parameters import DEFAULT_PARAMETERS, NVParameters


def is_scalar(value) -> bool:
    """
    Tell whether ``value`` is a plain real scalar (Python or numpy float/int, not an array).

    The physics functions of :mod:`transduction` and :mod:`nv_core.decoherence` evaluate
    one formula for both kinds of input: on a scalar with Python float arithmetic, on an
    array with numpy, so that a single-temperature evaluation (the backend draws a new true
    temperature for every batch) is not dominated by numpy's per-call overhead on 0-d
    arrays. Transcendental functions are numpy's ufuncs for both kinds, via :func:`ufunc`:
    numpy's SIMD tanh differs from libm's in the last bit, and a phase omega_q tau of 1e4 rad
    turns one ulp of omega_q into 1e-12 of z, so the two kinds agree to rounding of the
    arithmetic only.
    """
    if type(value) is float:        # the common case, without the ABC check's cost
        return True
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.ndarray))


def as_input(value):
    """Return ``value`` as a Python float if it is a scalar, else as a float array."""
    if type(value) is float:
        return value
    return float(value) if is_scalar(value) else np.asarray(value, dtype=float)


def ufunc(function, value):
    """Apply a numpy ufunc; a Python float in gives a Python float out (not a 0-d array)."""
    out = function(value)
    return float(out) if type(value) is float else out


def _sigmoid_terms(temperature_k, params: NVParameters):
    # e = exp(k (T - Tc)), computed stably; s = 1 / (1 + e).
    t = as_input(temperature_k)
    x = params.k_per_k * (t - params.t_c_k)
    s = 0.5 * (1.0 - ufunc(np.tanh, 0.5 * x))          # 1 / (1 + e^x)
    ds_dx = -s * (1.0 - s)                       # d/dx [1 / (1 + e^x)]
    return s, ds_dx


def hydrogel_radius_m(temperature_k, params: NVParameters = DEFAULT_PARAMETERS):
    """Hydrogel radius r(T) [m] from the volume-phase-transition sigmoid."""
    s, _ = _sigmoid_terms(temperature_k, params)
    return params.r_low_m + (params.r_high_m - params.r_low_m) * s


def hydrogel_radius_slope_m_per_k(temperature_k, params: NVParameters = DEFAULT_PARAMETERS):
    """dr/dT [m/K] (negative: the gel collapses on heating)."""
    _, ds_dx = _sigmoid_terms(temperature_k, params)
    return (params.r_high_m - params.r_low_m) * params.k_per_k * ds_dx


def dipole_field_t(radius_m, params: NVParameters = DEFAULT_PARAMETERS):
    """Axial dipolar field B0(r) = B_ref (r_ref / r)^3 [T]."""
    return params.b_ref_t * (params.r_ref_m / as_input(radius_m)) ** 3


def bias_field_t(temperature_k, params: NVParameters = DEFAULT_PARAMETERS):
    """B0(T) = B0(r(T)) [T]."""
    return dipole_field_t(hydrogel_radius_m(temperature_k, params), params)


def qubit_frequency_rad_s(temperature_k, params: NVParameters = DEFAULT_PARAMETERS):
    """Qubit gap omega_q(T) = D - gamma_e B0(T) [rad/s]."""
    return params.zfs_rad_s - params.gamma_e_rad_s_per_t * bias_field_t(temperature_k, params)


def qubit_frequency_slope_rad_s_per_k(temperature_k,
                                      params: NVParameters = DEFAULT_PARAMETERS):
    """
    Signed slope d omega_q / dT [rad/(s K)], analytic.

    dB0/dT = -3 B0 / r * dr/dT, so d omega_q/dT = 3 gamma_e B0 / r * dr/dT (< 0).
    """
    r = hydrogel_radius_m(temperature_k, params)
    b0 = dipole_field_t(r, params)
    return 3.0 * params.gamma_e_rad_s_per_t * b0 / r * hydrogel_radius_slope_m_per_k(
        temperature_k, params)


def kappa_rad_s_per_k(temperature_k, params: NVParameters = DEFAULT_PARAMETERS):
    """Transduction slope kappa(T) = |d omega_q / dT| [rad/(s K)]."""
    return abs(qubit_frequency_slope_rad_s_per_k(temperature_k, params))


def qubit_frequency_and_slope(temperature_k, params: NVParameters = DEFAULT_PARAMETERS):
    """Return (omega_q(T) [rad/s], d omega_q/dT [rad/(s K)]) in one pass over the sigmoid."""
    s, ds_dx = _sigmoid_terms(temperature_k, params)
    span = params.r_high_m - params.r_low_m
    r = params.r_low_m + span * s
    gamma_b0 = params.gamma_e_rad_s_per_t * params.b_ref_t * (params.r_ref_m / r) ** 3
    return params.zfs_rad_s - gamma_b0, 3.0 * gamma_b0 / r * span * params.k_per_k * ds_dx
