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
Fisher information, cycle times, information rates, sensitivities and gains.

Per-shot quantities (paper Sec. Methods):

* binary readout, Eq. FCz:      F_C^(z) = (dz/dT)^2 / (1 - z^2);
* photon counting: the readout model lives in :mod:`nv_core.photons` (photon means, count
  distributions, and the photon Fisher information :func:`~nv_core.photons.fisher_photon_exact`
  of the exact spin-projection mixture, the suite's default, and
  :func:`~nv_core.photons.fisher_photon_poisson`, the Poisson approximation of Eqs. nbar,
  FCph); this module uses them and re-exports ``mean_photons``, ``fisher_photon_exact`` and
  ``fisher_photon_poisson`` under their names, which are defined only there;
* cycle time, Eq. tcyc-dose: t_cyc = max(t_ovh + t + n_p t_p, t_dose), with the paper's
  timing defaults of :mod:`nv_core.parameters`;
* rates F / t_cyc and sensitivities eta_T = 1 / sqrt(F / t_cyc) [K / sqrt(Hz)], Eq. rate-z;
* photon-normalised information F_C^(ph) / n̄_cyc, Eq. Fperphoton, with n̄_cyc the readout
  photons (optionally plus n̄_init = n̄_read t_init / t_read).

Gains over phase-optimised Ramsey (Eqs. Gchi-GF, GFdot-Gphoton, peak-gains) are ratios of
these; equal-time gains compare at the same nominal interrogation time, peak-to-peak gains
compare each protocol's maximum over its own interrogation time, global rate gains compare
the maxima of F / t_cyc.
"""

from dataclasses import dataclass

import numpy as np
from nv_core.parameters import (DEFAULT_OVERHEAD_S, DEFAULT_PARAMETERS, DEFAULT_T_DOSE_S,
                                DEFAULT_T_INIT_S, DEFAULT_T_P_S, DEFAULT_T_READ_S,
                                NVParameters)
# Re-exported: the readout model's photon mean and Fisher information, defined in photons.
from nv_core.photons import fisher_photon_exact, fisher_photon_poisson, mean_photons
from nv_core.programs import PulseProgram
from nv_core.response import response

__all__ = [
    'FiguresOfMerit', 'cycle_time_s', 'equal_time_gain', 'figures_of_merit', 'fisher_binary',
    'fisher_photon_exact', 'fisher_photon_poisson', 'mean_photons', 'peak_gain',
    'photons_per_cycle', 'rate_gain', 'sensitivity_k_per_sqrt_hz',
]

#: Guard on 1 - z^2 so that a saturated fringe gives a finite (huge) information.
_SATURATION_FLOOR = 1e-300


def fisher_binary(z, dz_dt_per_k):
    """Binary-readout Fisher information per shot F_C^(z) = z'^2 / (1 - z^2) [1/K^2]."""
    z = np.asarray(z, dtype=float)
    dz = np.asarray(dz_dt_per_k, dtype=float)
    return dz ** 2 / np.maximum(1.0 - z ** 2, _SATURATION_FLOOR)


def cycle_time_s(interrogation_time_s, n_pulses, *, t_p_s: float = DEFAULT_T_P_S,
                 overhead_s: float = DEFAULT_OVERHEAD_S, t_dose_s: float = DEFAULT_T_DOSE_S):
    """Cycle time t_cyc = max(t_ovh + t + n_p t_p, t_dose) [s] (Eq. tcyc-dose), broadcasting."""
    busy = overhead_s + np.asarray(interrogation_time_s, dtype=float) + np.asarray(
        n_pulses, dtype=float) * t_p_s
    return np.maximum(busy, t_dose_s)


def sensitivity_k_per_sqrt_hz(fisher_per_shot, cycle_time):
    """eta_T = 1 / sqrt(F / t_cyc) [K / sqrt(Hz)] (Eqs. rate-z, eta-photon)."""
    rate = np.asarray(fisher_per_shot, dtype=float) / np.asarray(cycle_time, dtype=float)
    with np.errstate(divide='ignore'):
        return 1.0 / np.sqrt(rate)


def photons_per_cycle(z, params: NVParameters = DEFAULT_PARAMETERS, *,
                      include_init: bool = False, t_init_s: float = DEFAULT_T_INIT_S,
                      t_read_s: float = DEFAULT_T_READ_S):
    """Return the detected photons per cycle n̄_cyc (readout; plus n̄_read t_init/t_read)."""
    nread = mean_photons(z, params)
    if include_init:
        return nread * (1.0 + t_init_s / t_read_s)
    return nread


@dataclass(frozen=True)
class FiguresOfMerit:
    """Per-shot and per-time figures of merit of one program at one or many temperatures."""

    z: np.ndarray
    dz_dt_per_k: np.ndarray
    chi_per_k: np.ndarray
    fisher_binary: np.ndarray
    fisher_photon_poisson: np.ndarray
    fisher_photon_exact: np.ndarray
    cycle_time_s: float
    duty_cycle: float
    rate_binary_per_k2_s: np.ndarray
    rate_photon_per_k2_s: np.ndarray
    eta_binary_k_per_sqrt_hz: np.ndarray
    eta_photon_k_per_sqrt_hz: np.ndarray
    photons_per_cycle: np.ndarray
    fisher_per_photon: np.ndarray


def figures_of_merit(program: PulseProgram, temperature_k,
                     params: NVParameters = DEFAULT_PARAMETERS, *,
                     include_init_photons: bool = False) -> FiguresOfMerit:
    """
    Evaluate every figure of merit of ``program`` at ``temperature_k`` (exact photon model).

    The photon rate and photon sensitivity use the exact spin-projection mixture; the
    Poisson approximation is reported beside it.
    """
    res = response(program, temperature_k, params)
    fb = fisher_binary(res.z, res.dz_dt_per_k)
    fpp = fisher_photon_poisson(res.z, res.dz_dt_per_k, params)
    fpe = fisher_photon_exact(res.z, res.dz_dt_per_k, params)
    tcyc = program.cycle_time_s
    nph = photons_per_cycle(res.z, params, include_init=include_init_photons,
                            t_init_s=program.t_init_s, t_read_s=program.t_read_s)
    return FiguresOfMerit(
        z=res.z, dz_dt_per_k=res.dz_dt_per_k, chi_per_k=np.abs(res.dz_dt_per_k),
        fisher_binary=fb, fisher_photon_poisson=fpp, fisher_photon_exact=fpe,
        cycle_time_s=tcyc, duty_cycle=program.duty_cycle,
        rate_binary_per_k2_s=fb / tcyc, rate_photon_per_k2_s=fpe / tcyc,
        eta_binary_k_per_sqrt_hz=sensitivity_k_per_sqrt_hz(fb, tcyc),
        eta_photon_k_per_sqrt_hz=sensitivity_k_per_sqrt_hz(fpe, tcyc),
        photons_per_cycle=nph, fisher_per_photon=fpe / nph)


def equal_time_gain(value_qsp, value_ramsey):
    """Equal-time gain G = value_QSP(d, t) / value_Ramsey(t), elementwise (G_chi, G_F ...)."""
    return np.asarray(value_qsp, dtype=float) / np.asarray(value_ramsey, dtype=float)


def peak_gain(curve_qsp, curve_ramsey):
    """Peak-to-peak gain max_t curve_QSP / max_t curve_Ramsey (Eq. peak-gains)."""
    return float(np.max(curve_qsp) / np.max(curve_ramsey))


def rate_gain(fisher_qsp, fisher_ramsey, times_s, depth: int, *,
              t_p_s: float = DEFAULT_T_P_S, overhead_s: float = DEFAULT_OVERHEAD_S,
              t_dose_s: float = DEFAULT_T_DOSE_S, equal_time: bool = False):
    """
    Fisher-rate gain of a depth-d sequence over Ramsey on a grid of interrogation times.

    ``fisher_qsp`` and ``fisher_ramsey`` are per-shot F_C^(z) on ``times_s``. Returns the
    global gain max_t F_QSP/t_cyc^(d) / max_t F_Ram/t_cyc^Ram (Eq. peak-gains), or the
    equal-time array G_F t_cyc^Ram / t_cyc^(d) if ``equal_time``.
    """
    times = np.asarray(times_s, dtype=float)
    tq = cycle_time_s(times, depth + 1, t_p_s=t_p_s, overhead_s=overhead_s, t_dose_s=t_dose_s)
    tr = cycle_time_s(times, 2, t_p_s=t_p_s, overhead_s=overhead_s, t_dose_s=t_dose_s)
    rq = np.asarray(fisher_qsp, dtype=float) / tq
    rr = np.asarray(fisher_ramsey, dtype=float) / tr
    if equal_time:
        return rq / rr
    return float(np.max(rq) / np.max(rr))
