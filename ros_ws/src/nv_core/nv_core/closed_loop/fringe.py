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
The fringe window of a program and its retuning to a new working point.

Working point
-------------
A program's drive frequency is fixed at construction, so its response z(T) has its working
point at the program's ``operating_temperature_k`` T_0: there the drive is resonant
(``mw_frequency_hz`` = omega_q(T_0) / 2 pi), the free-evolution phase theta = (omega_q(T) -
omega_q(T_0)) tau vanishes, and the readout phase (for Ramsey, echo and CPMG; the shipped QSP
angles already hold z ~ 0 at theta = 0, the frame they were optimised in) puts z on the
fringe's steepest, unsaturated point (z ~ 0, where F = chi^2 / (1 - z^2) is not reduced).
The response is periodic in T (the paper's "Temperature Window"): around T_0, z(T) is monotonic
only on the **fringe window** [T_lo, T_hi] between the nearest zeros of dz/dT
(:func:`fringe_window_k`, found numerically from the propagation engine: a scan of dz/dT from
T_0 outwards, then Brent's method); its width W = T_hi - T_lo is the unambiguous range of the
program, about pi / (kappa(T_0) t_eff) (half the fringe period 2 pi / (kappa t_eff); for
Ramsey t_eff = tau; for the d = 10 table entry at t = 3 T2*, W = 0.116 K at 305 K).
:func:`retune_program` rebuilds a program for a new working point T: same protocol, angles
and timing, drive resonant at T, ``operating_temperature_k`` = T, and the readout phase
re-optimised in closed form (:func:`nv_core.analysis.optimize_readout_phase`) for the
protocols whose last block is a pi/2 readout (Ramsey, echo, CPMG). Every retune is a new
program (a new ``content_hash``).
"""

import math
from typing import Optional, Tuple

import numpy as np
from nv_core.analysis import optimize_readout_phase
from nv_core.checks import option_error, real_number
from nv_core.errors import AnalysisError, OptionError
from nv_core.parameters import DEFAULT_PARAMETERS, NVParameters
from nv_core.programs import PulseProgram, resonant_frequency_hz
from nv_core.response import response
from nv_core.transduction import kappa_rad_s_per_k
import scipy.optimize

#: Protocols whose readout phase is re-optimised on a retune (their last block is pi/2).
PHASE_PROTOCOLS = ('ramsey', 'spin_echo', 'cpmg')
#: Scan points per (nominal) half fringe in :func:`fringe_window_k`.
_SCAN_POINTS_PER_HALF_FRINGE = 32
#: Points evaluated per chunk of the scan.
_SCAN_CHUNK = 64


def fringe_window_k(program: PulseProgram, params: NVParameters = DEFAULT_PARAMETERS, *,
                    temperature_k: Optional[float] = None,
                    max_span_k: float = 20.0) -> Tuple[float, float]:
    """
    Return the fringe window [T_lo, T_hi] [K]: where z(T) of ``program`` is monotonic.

    The nearest zeros of dz/dT (the fringe's extrema) on each side of the working point T_0
    (``temperature_k``, default the program's operating temperature). dz/dT (analytic, from
    :func:`nv_core.response.response`) is scanned outwards from T_0 in steps of
    pi / (32 kappa_max t), t the program's interrogation time and kappa_max the largest
    kappa(T) within ``max_span_k`` of T_0 (so that no step crosses more than 1/32 of a
    fringe), and the first sign change is refined by Brent's method. A side without a sign
    change within ``max_span_k`` ends at T_0 +- max_span_k (clipped above 0 K).

    Raises :class:`~nv_core.errors.AnalysisError` if dz/dT vanishes at T_0 (no working point).
    """
    temp = program.operating_temperature_k if temperature_k is None else float(temperature_k)
    span = float(max_span_k)
    if not span > 0.0:
        raise OptionError(f'max_span_k: expected > 0, got {max_span_k!r}')
    low_end = max(temp - span, 1e-3 * temp)
    kappa = float(np.max(kappa_rad_s_per_k(np.linspace(low_end, temp + span, 2001), params)))
    step = math.pi / (_SCAN_POINTS_PER_HALF_FRINGE * kappa * program.interrogation_time_s)

    def slope(t):
        return response(program, t, params).dz_dt_per_k

    d0 = float(slope(temp))
    if d0 == 0.0:
        raise AnalysisError(f'fringe window: dz/dT vanishes at {temp!r} K (not a working '
                            'point)')
    sign = math.copysign(1.0, d0)
    edges = []
    for direction, limit in ((-1.0, low_end), (1.0, temp + span)):
        inner = temp
        edge = limit
        reach = abs(limit - temp)
        done = 0.0
        while done < reach:
            offsets = done + step * np.arange(1, _SCAN_CHUNK + 1)
            offsets = offsets[offsets < reach]
            if offsets.size == 0:
                break
            points = temp + direction * offsets
            changed = np.flatnonzero(sign * slope(points) <= 0.0)
            if changed.size:
                i = int(changed[0])
                outer = float(points[i])
                inner = temp if i == 0 else float(points[i - 1])
                if float(slope(outer)) == 0.0:
                    edge = outer
                else:
                    edge = scipy.optimize.brentq(lambda t: float(slope(t)), inner, outer,
                                                 xtol=1e-6 * step)
                break
            done = float(offsets[-1])
        edges.append(float(edge))
    return edges[0], edges[1]


def fringe_width_k(program: PulseProgram, params: NVParameters = DEFAULT_PARAMETERS, *,
                   temperature_k: Optional[float] = None) -> float:
    """Return the width W = T_hi - T_lo [K] of :func:`fringe_window_k`."""
    low, high = fringe_window_k(program, params, temperature_k=temperature_k)
    return high - low


def retune_program(program: PulseProgram, temperature_k: float,
                   params: NVParameters = DEFAULT_PARAMETERS, *,
                   reoptimise_phase: Optional[bool] = None) -> PulseProgram:
    """
    Rebuild ``program`` with its working point at ``temperature_k`` [K].

    Same protocol, depth, tau, angles, timing and shots; ``operating_temperature_k`` = T and
    ``mw_frequency_hz`` resonant at T for ``params``; the readout phase (gamma of the last
    block) re-optimised at T by :func:`nv_core.analysis.optimize_readout_phase` if
    ``reoptimise_phase`` (default: for the protocols of :data:`PHASE_PROTOCOLS`; the shipped
    QSP angles are kept: at resonance they already hold the optimised working point).
    """
    temp = real_number('temperature_k', temperature_k, option_error)
    if not temp > 0.0:
        raise OptionError(f'temperature_k: expected > 0 K, got {temp!r}')
    new = program.replace(operating_temperature_k=temp,
                          mw_frequency_hz=resonant_frequency_hz(temp, params))
    if reoptimise_phase is None:
        reoptimise_phase = program.protocol in PHASE_PROTOCOLS
    if reoptimise_phase:
        new = optimize_readout_phase(new, params).program
    return new
