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
Live Fisher diagnostics: how good the running program is at the current estimate.

:func:`fisher_diagnostics` evaluates, for one program at one temperature (the posterior
mean), the figures of merit of the paper (Sec. Methods) with the suite's readout model, all
from :func:`nv_core.information.figures_of_merit`:

* ``info_binary_per_shot_k2``: F_C^(z) = (dz/dT)^2 / (1 - z^2) (Eq. FCz, thresholded
  readout);
* ``info_photon_per_shot_k2``: F_ph = F_z(z) (dz/dT)^2 of the exact spin-projection x
  Poisson mixture (:func:`nv_core.photons.fisher_photon_exact`, the readout of the backend
  and of the filter);
* ``info_per_second_k2_s``: F_ph / t_cyc, with the full cycle time of the program
  t_cyc = max(t_init + t_read + t_dead + d tau + n_p t_p, t_dose) (Eq. tcyc-dose, dose floor
  included: :attr:`nv_core.programs.PulseProgram.cycle_time_s`);
* ``info_per_photon_k2``: F_ph / n̄_cyc, n̄_cyc the mean readout photons per cycle
  (Eq. Fperphoton, readout photons only);
* ``eta_t_k_sqrt_hz``: eta_T = 1 / sqrt(F_ph / t_cyc) [K / sqrt(Hz)] (Eq. eta-photon);
* ``duty_cycle``: d tau / t_cyc;
* ``gain_over_ramsey``: (F_ph / t_cyc) of the program over that of the phase-optimised Ramsey
  program under the same overhead (:func:`optimal_ramsey`).

The Ramsey reference has the program's t_init, t_read, t_dead, t_dose, t_p and drive
frequency; its free-evolution time tau and readout phase maximise the photon information per
second at the temperature. That is an optimisation (a scan and a Brent search over tau, each
tau with a bounded search over the phase around the closed-form phase of largest dz/dT of
:func:`nv_core.analysis.optimize_readout_phase`, ~40 ms). Its result, tau and the offset of
the best phase from the closed-form one, is cached per (timing, parameters, temperature
rounded to :data:`RAMSEY_RESOLUTION_K` = 0.5 K), found with the drive resonant at the rounded
temperature: a detuning only shifts the Ramsey fringe, so the optimum holds for every drive
frequency (a retuned program reuses it). The temperature enters the optimum only through the
decoherence rates, so tau is scaled by T2(T) / T2(rounded) (T2* changes by up to ~2 % across
a bin); at the exact temperature and drive the closed-form phase is recomputed (it follows the
detuning, which moves the fringe by ~0.02 rad per mK) and the offset added. The rate is
stationary in both, so the rounding costs a relative error below 1e-5 (tested), and a call
costs ~0.3 ms after the first in its bin (a wide posterior whose mean moves across kelvins
while the loop localises needs one optimisation per 0.5 K, not per 0.05 K). With the paper's
timing the optimum lies at tau = 0.80 T2* with z = -0.020 (the paper's photon-rate working
point, -0.035 < z < -0.017), a little above the binary-rate optimum of the paper's t grid
(0.75 T2*): gains over it are up to 0.6 % below the paper's G_rate, which compare against
that grid point (pass ``ramsey_reference`` to use another reference).

The efficiency of an estimate is the Cramér-Rao variance 1 / (sum over batches of shots x
F_ph; with a drift model the filter's random-walk recursion instead) over the posterior
variance (:func:`cramer_rao_variance`, :func:`posterior_efficiency`, the same definitions as
:class:`nv_core.inference.TemperatureFilter`'s summary).
:func:`fisher_record` joins the figures and a posterior summary into the fields of the
``nv_msgs_py/FisherDiagnostics`` message.
"""

from dataclasses import asdict, dataclass
import functools
import math
from typing import Any, Dict, Optional, Tuple

import numpy as np
from nv_core.analysis import optimize_readout_phase
from nv_core.checks import real_number
from nv_core.decoherence import t2_s
from nv_core.errors import ParameterError, ProgramError
from nv_core.information import figures_of_merit
from nv_core.parameters import DEFAULT_PARAMETERS, NVParameters
from nv_core.photons import fisher_photon_exact
from nv_core.programs import PulseProgram, ramsey, resonant_frequency_hz
from nv_core.response import response
import scipy.optimize

__all__ = [
    'FisherFigures', 'RAMSEY_RESOLUTION_K', 'RamseyReference', 'cramer_rao_variance',
    'fisher_diagnostics', 'fisher_record', 'optimal_ramsey', 'posterior_efficiency',
]

#: Temperatures closer than this share one cached Ramsey tau and phase offset [K].
RAMSEY_RESOLUTION_K = 0.5
#: Most Ramsey optima kept in the cache.
RAMSEY_CACHE_SIZE = 256
#: Scan of the Ramsey free-evolution time, in units of T2* (geometric, 16 points).
_TAU_SCAN_T2STAR = (0.01, 10.0)
_TAU_SCAN_POINTS = 16
#: Half-width of the phase search around the closed-form phase [rad].
_PHASE_HALF_WIDTH_RAD = 0.6


@dataclass(frozen=True)
class FisherFigures:
    """
    Fisher-information figures of merit of one program at one temperature.

    The fields are those of ``nv_msgs_py/FisherDiagnostics`` that describe the program (the
    module docstring gives each formula); the posterior's fields are added by
    :func:`fisher_record`.
    """

    content_hash: str
    temperature_k: float
    info_binary_per_shot_k2: float
    info_photon_per_shot_k2: float
    info_per_second_k2_s: float
    info_per_photon_k2: float
    eta_t_k_sqrt_hz: float
    duty_cycle: float
    gain_over_ramsey: float

    def as_dict(self) -> Dict[str, Any]:
        """Return the fields as a plain dict (JSON-able: str and float values)."""
        return asdict(self)


@dataclass(frozen=True)
class RamseyReference:
    """The phase-optimised Ramsey program of a program's timing, at one temperature."""

    program: PulseProgram
    temperature_k: float
    tau_s: float
    phase_rad: float
    info_per_second_k2_s: float


# ------------------------------------------------------------------------ validation
def _program(name: str, value: Any) -> PulseProgram:
    if not isinstance(value, PulseProgram):
        raise ProgramError(name, f'expected an nv_core.programs.PulseProgram, got '
                                 f'{type(value).__name__}')
    return value


def _params(value: Any) -> NVParameters:
    if not isinstance(value, NVParameters):
        raise ParameterError('params', f'expected NVParameters, got {type(value).__name__}')
    return value


def _number(name: str, value: Any) -> float:
    return real_number(name, value, ParameterError, finite=False)


def _temperature(value: Any) -> float:
    temp = _number('temperature_k', value)
    if not (math.isfinite(temp) and temp > 0.0):
        raise ParameterError('temperature_k', f'expected a finite temperature > 0 K, got '
                                              f'{value!r}')
    return temp


# ------------------------------------------------------------------------ Ramsey
def _ramsey_program(tau_s: float, phase_rad: float, timing: Tuple[float, ...],
                    params: NVParameters) -> PulseProgram:
    t_init, t_read, t_dead, t_dose, t_p, f_mw, operating = timing
    return ramsey(tau_s, phase_rad, t_init_s=t_init, t_read_s=t_read, t_dead_s=t_dead,
                  t_dose_s=t_dose, t_p_s=t_p, mw_frequency_hz=f_mw,
                  operating_temperature_k=operating, params=params)


def _photon_rate(program: PulseProgram, temperature_k: float, params: NVParameters) -> float:
    res = response(program, temperature_k, params)
    info = fisher_photon_exact(np.clip(res.z, -1.0, 1.0), res.dz_dt_per_k, params)
    return float(info) / program.cycle_time_s


def _closed_form_phase(tau_s: float, timing: Tuple[float, ...], temperature_k: float,
                       params: NVParameters) -> float:
    # The readout phase of largest dz/dT (> 0) at this tau and temperature.
    return optimize_readout_phase(_ramsey_program(tau_s, 0.0, timing, params), params,
                                  temperature_k=temperature_k).phase_rad


def _best_phase(tau_s: float, timing: Tuple[float, ...], temperature_k: float,
                params: NVParameters) -> Tuple[float, float]:
    # (offset, photon rate) of the best readout phase at this tau, the offset from the
    # closed-form phase: a bounded search around it (the photon optimum sits a little off the
    # zero crossing, on the dark side, where the count variance is smaller).
    start = _closed_form_phase(tau_s, timing, temperature_k, params)

    def neg_rate(offset: float) -> float:
        return -_photon_rate(_ramsey_program(tau_s, start + offset, timing, params),
                             temperature_k, params)

    res = scipy.optimize.minimize_scalar(
        neg_rate, bounds=(-_PHASE_HALF_WIDTH_RAD, _PHASE_HALF_WIDTH_RAD), method='bounded',
        options={'xatol': 1e-8})
    if res.fun <= neg_rate(0.0):
        return float(res.x), -float(res.fun)
    return 0.0, -neg_rate(0.0)


@functools.lru_cache(maxsize=RAMSEY_CACHE_SIZE)
def _ramsey_optimum(timing: Tuple[float, ...], temperature_k: float,
                    params: NVParameters) -> Tuple[float, float]:
    # (tau, phase offset) maximising the photon information per second: a geometric scan of
    # tau brackets the optimum, a bounded Brent search refines it.
    def neg_rate(tau: float) -> float:
        return -_best_phase(tau, timing, temperature_k, params)[1]

    scan = np.geomspace(_TAU_SCAN_T2STAR[0] * params.t2_star_s,
                        _TAU_SCAN_T2STAR[1] * params.t2_star_s, _TAU_SCAN_POINTS)
    values = [neg_rate(float(t)) for t in scan]
    i = int(np.argmin(values))
    low, high = scan[max(i - 1, 0)], scan[min(i + 1, scan.size - 1)]
    res = scipy.optimize.minimize_scalar(neg_rate, bounds=(low, high), method='bounded',
                                         options={'xatol': 1e-4 * scan[i]})
    tau = float(res.x) if res.fun <= values[i] else float(scan[i])
    return tau, _best_phase(tau, timing, temperature_k, params)[0]


def optimal_ramsey(program: PulseProgram, temperature_k: float, *,
                   params: NVParameters = DEFAULT_PARAMETERS) -> RamseyReference:
    """
    Return the phase-optimised Ramsey program under ``program``'s overhead at a temperature.

    The Ramsey program has ``program``'s t_init, t_read, t_dead, t_dose, t_p, drive frequency
    and operating temperature; its tau and readout phase maximise the photon Fisher
    information per second F_ph / t_cyc at ``temperature_k`` (module docstring).

    Raises
    ------
    nv_core.errors.ProgramError
        If ``program`` is not a :class:`~nv_core.programs.PulseProgram`.
    nv_core.errors.ParameterError
        If ``temperature_k`` is not a finite temperature > 0 K or ``params`` not
        :class:`~nv_core.parameters.NVParameters`.

    """
    program = _program('program', program)
    temp = _temperature(temperature_k)
    params = _params(params)
    timing = (program.t_init_s, program.t_read_s, program.t_dead_s, program.t_dose_s,
              program.t_p_s, program.mw_frequency_hz, program.operating_temperature_k)
    rounded = round(temp / RAMSEY_RESOLUTION_K) * RAMSEY_RESOLUTION_K
    # A detuning only shifts the Ramsey fringe (the closed-form phase follows it), so the
    # optimum is found once with the drive resonant at the rounded temperature and holds for
    # every drive frequency: a retuned program reuses it.
    resonant = timing[:5] + (resonant_frequency_hz(rounded, params), rounded)
    tau, offset = _ramsey_optimum(resonant, rounded, params)
    # The optimum scales with the coherence time: T2* changes by up to ~2 % across a bin.
    tau *= t2_s(temp, params) / t2_s(rounded, params)
    phase = _closed_form_phase(tau, timing, temp, params) + offset
    reference = _ramsey_program(tau, phase, timing, params)
    return RamseyReference(program=reference, temperature_k=temp, tau_s=tau, phase_rad=phase,
                           info_per_second_k2_s=_photon_rate(reference, temp, params))


# ------------------------------------------------------------------------ figures
def fisher_diagnostics(program: PulseProgram, temperature_k: float, *,
                       params: NVParameters = DEFAULT_PARAMETERS,
                       ramsey_reference: Optional[PulseProgram] = None) -> FisherFigures:
    """
    Return the Fisher-information figures of merit of ``program`` at ``temperature_k``.

    Parameters
    ----------
    program
        The running program.
    temperature_k
        Where to evaluate them [K] (the current estimate, e.g. the posterior mean).
    params
        Sensor parameters (the model of the sample and of the readout).
    ramsey_reference
        The Ramsey program the gain compares with (any program, evaluated at
        ``temperature_k``); default: :func:`optimal_ramsey` of ``program``'s timing.

    Returns
    -------
    FisherFigures
        The figures of the module docstring; ``eta_t_k_sqrt_hz`` is ``inf`` and the gain 0
        where the program carries no information (dz/dT = 0).

    Raises
    ------
    nv_core.errors.ProgramError
        If ``program`` or ``ramsey_reference`` is not a
        :class:`~nv_core.programs.PulseProgram` (``field`` names which).
    nv_core.errors.ParameterError
        If ``temperature_k`` is not a finite temperature > 0 K or ``params`` not
        :class:`~nv_core.parameters.NVParameters`.

    """
    program = _program('program', program)
    temp = _temperature(temperature_k)
    params = _params(params)
    if ramsey_reference is None:
        reference_rate = optimal_ramsey(program, temp, params=params).info_per_second_k2_s
    else:
        reference_rate = _photon_rate(_program('ramsey_reference', ramsey_reference), temp,
                                      params)
    fom = figures_of_merit(program, temp, params)
    rate = float(fom.rate_photon_per_k2_s)
    return FisherFigures(
        content_hash=program.content_hash(), temperature_k=temp,
        info_binary_per_shot_k2=float(fom.fisher_binary),
        info_photon_per_shot_k2=float(fom.fisher_photon_exact),
        info_per_second_k2_s=rate, info_per_photon_k2=float(fom.fisher_per_photon),
        eta_t_k_sqrt_hz=float(fom.eta_photon_k_per_sqrt_hz),
        duty_cycle=float(fom.duty_cycle),
        gain_over_ramsey=rate / reference_rate if reference_rate > 0.0 else math.inf)


# ------------------------------------------------------------------------ efficiency
def cramer_rao_variance(fisher_information_k2: float) -> float:
    """
    Return the Cramér-Rao variance 1 / F [K^2] of an accumulated Fisher information F.

    F [1/K^2] is the sum over the batches used of shots x photon information per shot;
    F = 0 (no data) gives ``inf``. Raises :class:`~nv_core.errors.ParameterError` for a
    negative, infinite or non-real F.
    """
    info = _number('fisher_information_k2', fisher_information_k2)
    if not (math.isfinite(info) and info >= 0.0):
        raise ParameterError('fisher_information_k2', f'expected a finite number >= 0 1/K^2, '
                                                      f'got {fisher_information_k2!r}')
    return 1.0 / info if info > 0.0 else math.inf


def posterior_efficiency(cramer_rao_variance_k2: float, posterior_variance_k2: float) -> float:
    """
    Return the efficiency, Cramér-Rao variance over posterior variance (1 at the bound).

    An infinite Cramér-Rao variance (no data) gives 0, as the filter's summary. Raises
    :class:`~nv_core.errors.ParameterError` for a Cramér-Rao variance that is not > 0, or a
    posterior variance that is not finite and > 0.
    """
    bound = _number('cramer_rao_variance_k2', cramer_rao_variance_k2)
    if not bound > 0.0:
        raise ParameterError('cramer_rao_variance_k2', f'expected > 0 K^2 (inf: no data), '
                                                       f'got {cramer_rao_variance_k2!r}')
    var = _number('posterior_variance_k2', posterior_variance_k2)
    if not (math.isfinite(var) and var > 0.0):
        raise ParameterError('posterior_variance_k2', f'expected a finite variance > 0 K^2, '
                                                      f'got {posterior_variance_k2!r}')
    return bound / var if math.isfinite(bound) else 0.0


def fisher_record(figures: FisherFigures, summary: Any) -> Dict[str, Any]:
    """
    Return the fields of a ``FisherDiagnostics`` message (all but its header).

    ``figures`` from :func:`fisher_diagnostics`; ``summary`` a
    :class:`nv_core.inference.PosteriorSummary` (or any object with its
    ``cramer_rao_variance_k2``, ``posterior_variance_k2``, ``efficiency`` and ``shots_used``).
    """
    if not isinstance(figures, FisherFigures):
        raise ParameterError('figures', f'expected FisherFigures, got '
                                        f'{type(figures).__name__}')
    record = figures.as_dict()
    try:
        record.update(cramer_rao_variance_k2=float(summary.cramer_rao_variance_k2),
                      posterior_variance_k2=float(summary.posterior_variance_k2),
                      efficiency=float(summary.efficiency),
                      shots_used=int(summary.shots_used))
    except AttributeError as error:
        raise ParameterError('summary', f'expected a PosteriorSummary ({error})') from None
    return record
