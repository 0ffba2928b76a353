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
The model's predictions that the end-to-end demo and its comparison run are checked against.

Nothing here is derived anew: the figures of a program come from
:func:`nv_core.inference.diagnostics.fisher_diagnostics` (the photon-counting readout the
backend simulates and the filter inverts), the programs and the paper's rate gains from
:func:`nv_core.library.choose_protocol` and :func:`nv_core.library.build_program`.

* :func:`predict`: for one program at one temperature, the photon Fisher information per shot
  F_ph, the rate F_ph / t_cyc (t_cyc with the dose floor, Eq. tcyc-dose) and the sensitivity
  eta_T = 1 / sqrt(F_ph / t_cyc) [K / sqrt(Hz)] (Eq. eta-photon with the exact readout). A
  filter at the Cramér-Rao bound that has used a lab time t of the program has the posterior
  variance 1 / (t F_ph / t_cyc) = eta_T^2 / t: that is what a run measures.
* :data:`SETTINGS` and :func:`compare`: the comparison run's three settings, each a Ramsey
  program against a QSP program of depth d, both with t_p = 50 ns, at the paper's global rate
  optimum of each (Eq. peak-gains: the t of largest F_C^(z) / t_cyc on the paper's t/T2*
  grid), with the paper's G_rate beside the model's:

  ===================  =====  =========  ===========  ==================================
  setting              d      t_ovh      t_dose       paper's G_rate
  ===================  =====  =========  ===========  ==================================
  ``fast_readout``     3      2.3 us     0            1.051 (Sec. "The duty cycle sets the
                                                      rate gain", t_ovh/T2* = 1.15 row)
  ``slow_readout``     10     100 us     0            1.508 (same table, t_ovh/T2* = 50)
  ``dose_floor``       10     2.3 us     1 ms         1.57 = G_F^peak(d = 10): above
                                                      t_dose ~ 8.3 us the rate gain is the
                                                      per-shot gain to three decimals
  ===================  =====  =========  ===========  ==================================

G_rate is a binary-readout ratio (F_C^(z) = (dz/dT)^2 / (1 - z^2) per shot); the backend
counts photons (F_ph of the spin-projection x Poisson mixture, n0 = 0.03, n1 = 0.02). At these
optima both programs sit at z ~ 1e-4 (the zero crossing of their fringe), where
F_ph ~ n̄0 C^2 (dz/dT)^2 and F_C^(z) ~ (dz/dT)^2 differ by a factor common to the two, so the
photon-counting gain :attr:`Comparison.photon_gain` equals the paper's G_rate to ~1e-4
(tested): the measured gain of a run compares with the paper's number directly. (The live
``gain_over_ramsey`` of the Fisher diagnostics compares with the Ramsey program of best
*photon* rate instead, whose t is off the paper's grid: it is up to 0.6 % lower.)
"""

from dataclasses import dataclass
import math
from typing import Dict, Optional, Tuple

from nv_core.errors import ProgramError
from nv_core.inference.diagnostics import fisher_diagnostics
from nv_core.library import build_program, choose_protocol, split_overhead
from nv_core.parameters import DEFAULT_PARAMETERS, NVParameters, T_TARGET_K
from nv_core.programs import DEFAULT_SHOTS, PulseProgram

__all__ = ['Comparison', 'compare', 'measured_rate', 'PAPER_T_P_S', 'Prediction', 'predict',
           'Setting', 'SETTINGS', 'setting', 'timing_of']

#: Pulse duration of the paper's rate tables [s] (Sec. "The duty cycle sets the rate gain").
PAPER_T_P_S = 50e-9


@dataclass(frozen=True)
class Prediction:
    """The model's figures of one program at one temperature (photon-counting readout)."""

    protocol: str
    depth: int
    tau_s: float
    temperature_k: float
    cycle_time_s: float
    info_photon_per_shot_k2: float
    info_per_second_k2_s: float
    eta_t_k_sqrt_hz: float

    def posterior_variance_k2(self, lab_time_s: float) -> float:
        """Return the Cramér-Rao variance eta_T^2 / t after ``lab_time_s`` of this program."""
        return self.eta_t_k_sqrt_hz ** 2 / lab_time_s


def predict(program: PulseProgram, temperature_k: float, *,
            params: NVParameters = DEFAULT_PARAMETERS) -> Prediction:
    """
    Return the photon-counting figures of ``program`` at ``temperature_k``.

    From :func:`nv_core.inference.diagnostics.fisher_diagnostics` (the live diagnostics of the
    estimator), so a run's measurement and this prediction use one model. Raises what it
    raises (:class:`~nv_core.errors.ProgramError`, :class:`~nv_core.errors.ParameterError`).
    """
    figures = fisher_diagnostics(program, temperature_k, params=params,
                                 ramsey_reference=program)
    return Prediction(protocol=program.protocol, depth=program.depth, tau_s=program.tau_s,
                      temperature_k=figures.temperature_k, cycle_time_s=program.cycle_time_s,
                      info_photon_per_shot_k2=figures.info_photon_per_shot_k2,
                      info_per_second_k2_s=figures.info_per_second_k2_s,
                      eta_t_k_sqrt_hz=figures.eta_t_k_sqrt_hz)


@dataclass(frozen=True)
class Setting:
    """One setting of the comparison run: QSP depth, overhead, dose floor, pulse duration."""

    name: str
    depth: int
    t_ovh_s: float
    t_dose_s: float
    t_p_s: float
    paper_g_rate: float
    paper_digits: int
    description: str


#: The comparison run's settings (module docstring), with the paper's G_rate and its digits.
SETTINGS: Tuple[Setting, ...] = (
    Setting('fast_readout', 3, 2.3e-6, 0.0, PAPER_T_P_S, 1.051, 3,
            'single-shot fluorescence readout, t_ovh = 2.3 us (t_ovh/T2* = 1.15)'),
    Setting('slow_readout', 10, 100e-6, 0.0, PAPER_T_P_S, 1.508, 3,
            'nuclear-spin-assisted repetitive readout, t_ovh = 100 us (t_ovh/T2* = 50)'),
    Setting('dose_floor', 10, 2.3e-6, 1e-3, PAPER_T_P_S, 1.57, 2,
            'dose-limited operation, t_ovh = 2.3 us with a 1 ms dose floor on the cycle'),
)


def setting(name: str) -> Setting:
    """Return the setting called ``name`` (:data:`SETTINGS`); ProgramError otherwise."""
    for item in SETTINGS:
        if item.name == name:
            return item
    raise ProgramError('setting', f'expected one of {[s.name for s in SETTINGS]}, got {name!r}')


def timing_of(item: Setting, *, shots: int = DEFAULT_SHOTS,
              operating_temperature_k: float = T_TARGET_K) -> Dict[str, float]:
    """
    Return the program timing of a setting: t_init, t_read, t_dead, t_dose, t_p, shots, T_op.

    t_ovh is split as the library does (:func:`nv_core.library.split_overhead`); the keys
    are :func:`nv_core.library.build_program`'s (and the sequencer's parameter names).
    """
    t_init, t_read, t_dead = split_overhead(item.t_ovh_s)
    return {'t_init_s': t_init, 't_read_s': t_read, 't_dead_s': t_dead,
            't_dose_s': item.t_dose_s, 't_p_s': item.t_p_s, 'shots': shots,
            'operating_temperature_k': operating_temperature_k}


@dataclass(frozen=True)
class Comparison:
    """
    The model's side of one comparison: the two programs, their figures, the gains.

    ``ramsey_t_over_t2star`` / ``qsp_t_over_t2star``: each protocol's global rate optimum on
    the paper's grid; ``g_rate``: the binary-readout rate gain there (the paper's G_rate, as
    :func:`nv_core.library.choose_protocol` with ``t_search='paper_grid'`` reproduces it);
    ``photon_gain``: the photon-counting rate ratio of the two programs at the temperature,
    what a run measures; ``g_rate_continuous``: the binary gain with t optimised continuously
    (the better answer for a user, not the paper's number).
    """

    setting: Setting
    temperature_k: float
    ramsey_program: PulseProgram
    qsp_program: PulseProgram
    ramsey_t_over_t2star: float
    qsp_t_over_t2star: float
    ramsey: Prediction
    qsp: Prediction
    g_rate: float
    g_rate_continuous: Optional[float]

    @property
    def photon_gain(self) -> float:
        """Return F_ph / t_cyc of the QSP program over that of the Ramsey program."""
        return self.qsp.info_per_second_k2_s / self.ramsey.info_per_second_k2_s


def compare(item: Setting, *, temperature_k: float = T_TARGET_K, shots: int = DEFAULT_SHOTS,
            params: NVParameters = DEFAULT_PARAMETERS, continuous: bool = False) -> Comparison:
    """
    Return the model's side of the comparison of ``item`` at ``temperature_k``.

    Both programs are resonant at ``temperature_k`` (their operating temperature) with
    ``shots`` per batch; ``continuous`` also computes ``g_rate_continuous`` (a few seconds:
    re-optimised angles). The t of each protocol is the paper-grid optimum of the binary rate
    (~50 ms).
    """
    if not isinstance(item, Setting):
        raise ProgramError('setting', f'expected a Setting, got {type(item).__name__}')
    timing = timing_of(item, shots=shots, operating_temperature_k=temperature_k)
    choice = choose_protocol(item.t_ovh_s, item.t_p_s, item.t_dose_s, depths=(item.depth,),
                             params=params, t_search='paper_grid')
    ram_c, qsp_c = choice.candidates[0], choice.candidates[-1]
    ramsey = build_program('ramsey', t_over_t2star=ram_c.t_over_t2star, params=params,
                           **timing)
    qsp = build_program('qsp', depth=item.depth, t_over_t2star=qsp_c.t_over_t2star,
                        params=params, **timing)
    g_cont = None
    if continuous:
        cont = choose_protocol(item.t_ovh_s, item.t_p_s, item.t_dose_s, depths=(item.depth,),
                               params=params, t_search='continuous')
        g_cont = float(cont.candidates[-1].gain_rate_over_ramsey)
    return Comparison(setting=item, temperature_k=float(temperature_k),
                      ramsey_program=ramsey, qsp_program=qsp,
                      ramsey_t_over_t2star=float(ram_c.t_over_t2star),
                      qsp_t_over_t2star=float(qsp_c.t_over_t2star),
                      ramsey=predict(ramsey, temperature_k, params=params),
                      qsp=predict(qsp, temperature_k, params=params),
                      g_rate=float(qsp_c.gain_rate_over_ramsey_paper_grid),
                      g_rate_continuous=g_cont)


def measured_rate(variance_start_k2: float, variance_end_k2: float,
                  lab_time_s: float) -> float:
    """
    Return the information rate a run measured: the growth of the posterior precision.

    (1 / var_end - 1 / var_start) / t [1 / (K^2 s)] over a lab time t of one program at a
    constant temperature (a filter without drift: the precision of the exact posterior adds
    the observed information of each batch). Two programs' rates over equal lab times give
    var_a / var_b; eta_T measured = 1 / sqrt(rate).
    """
    if not (math.isfinite(lab_time_s) and lab_time_s > 0.0):
        raise ProgramError('lab_time_s', f'expected a finite time > 0 s, got {lab_time_s!r}')
    return (1.0 / variance_end_k2 - 1.0 / variance_start_k2) / lab_time_s
