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
The closed loop of the sequencer: keep the working point on the estimate, localise the fringe.

A pure state machine, with no ROS and no clock of its own: the node (or a simulation) passes
every estimate of the temperature filter and the time ``now_s`` [s] at which it arrived
(any monotonic clock: the node's wall clock, or lab time in a simulation), and publishes the
program the controller returns. :class:`LoopController` holds the decision logic,
:class:`LoopConfig` its parameters.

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

Retune rule (state ``tracking``)
--------------------------------
With the target program centred at T_0 and the estimate's posterior mean m:

* **threshold**: retune when |m - T_0| > ``retune_fraction`` x W(T_0) (default 0.1 W);
* **hysteresis**: the retune goes to m itself (not to the threshold), so the offset restarts
  from 0 and the next retune needs a new move of more than the threshold from m, in either
  direction (a return half-way back does not re-trigger);
* **rate limit**: at most one new program per ``min_retune_interval_s`` (default 0.2 s) of
  the passed-in time; a retune that is due but too early is made at the first estimate after
  the interval (the reason says so).

Lost lock
---------
Tracking hands over to localisation when the estimate says the posterior is no longer inside
one fringe of the running program: its main mode holds less than ``lost_main_mode_probability``
(0.9) of the probability while ``modes`` > 1; or its ``credible_level`` interval is wider
than ``lost_width_fraction`` (1.25) x W (the filter widened back to its prior after a jump,
or was restarted); or its mean lies outside the program's fringe window (a jump).

Localisation schedule (state ``localising``)
--------------------------------------------
In the spirit of adaptive multi-time interrogation (Bonato et al. 2016), a ladder of
phase-optimised Ramsey stages with geometrically growing free-evolution time,

    tau_k = tau_0 rho^k  (k = 0, 1, ... while tau_k sqrt(rho) < tau_max), then tau_max,

with rho = ``tau_ratio`` (default 2) and tau_max = ``max_tau_s`` (default T2* / 2 = 1 us, where
the Ramsey window is still about twice that of the d = 10 target). The first time tau_0
(``first_tau_s``; by default computed by :func:`first_stage_tau_s`) makes the first stage
monotonic over the whole search range [``search_low_k``, ``search_high_k``] (default [295, 315]
K, the estimator's default prior): max_T |omega_q(T) - omega_q(T_s)| tau_0 = ``first_stage_margin``
(0.8) x pi / 2, with T_s the first stage's centre; 13 ns for the defaults (windows then
shrink as ~ 1 / tau: 1 us gives W = 0.22 K at 305 K). Every stage program has the target's
timing (t_p, t_init, t_read, t_dead, t_dose) and ``stage_shots`` (default the target's) and is
centred at the current estimate, clipped into the search range (at start-up: the target's
operating temperature). On each estimate, with w the width of its credible interval:

1. **hand-over**: if the posterior is unimodal (``modes`` == 1 or main-mode probability >=
   ``unimodal_probability``, 0.99) and w < ``handover_fraction`` (0.75) x W_target (W of the
   target retuned at the estimate), switch to the target program retuned at the estimate
   (state ``tracking``); this may happen from any stage;
2. **advance**: else, if unimodal and w < ``advance_fraction`` (0.5) x W of a longer stage
   (centred at the estimate), go to the longest such stage (stages may be skipped);
3. **recentre**: else, if the estimate has left the stage's centre by more than
   ``retune_fraction`` x W_stage, rebuild the stage centred at the estimate (the retune rule);
4. otherwise keep the stage running.

After a lost lock the ladder is re-entered at its longest stage whose window the estimate
already fits into (step 2's rule, stage 0 if none). Every new program (stage changes and
recentring included, the start-up program and the reaction to a lost lock excepted) respects
the rate limit. The hand-over threshold lies below the lost-lock one (0.75 W < 1.25 W, and
0.99 against 0.9 for the main mode), so the two states do not chatter.

The estimate is any object (or mapping) with the fields of
:class:`nv_core.inference.PosteriorSummary` that are used: ``mean_k``, ``credible_low_k``,
``credible_high_k``, ``modes``, ``main_mode_probability`` (the node passes a
``TemperatureEstimate`` message, or its dict). For a ramp of r K/s the filter needs a drift
D = :func:`nv_core.inference.recommended_drift_k2_per_s` (r, I), I the information rate of the
target; the sequencer, which knows the target, could set it. Under that drift the filter's
steady posterior is (2 D / I)^(1/4) wide (std): 0.017 K for the d = 10 target at 0.05 K/s,
which is why the hand-over fraction is 0.75 and not smaller.
"""

from dataclasses import dataclass
import math
import numbers
from typing import Any, Callable, Dict, Optional, Tuple

import numpy as np
from nv_core.analysis import optimize_readout_phase
from nv_core.checks import option_error, real_number
from nv_core.errors import AnalysisError, OptionError
from nv_core.parameters import DEFAULT_PARAMETERS, NVParameters
from nv_core.programs import PulseProgram, ramsey, resonant_frequency_hz
from nv_core.response import response
from nv_core.transduction import kappa_rad_s_per_k, qubit_frequency_rad_s
import scipy.optimize

#: States of :class:`LoopController`.
STATES = ('idle', 'localising', 'tracking')
#: Protocols whose readout phase is re-optimised on a retune (their last block is pi/2).
PHASE_PROTOCOLS = ('ramsey', 'spin_echo', 'cpmg')
#: Scan points per (nominal) half fringe in :func:`fringe_window_k`.
_SCAN_POINTS_PER_HALF_FRINGE = 32
#: Points evaluated per chunk of the scan.
_SCAN_CHUNK = 64
#: Programs whose fringe windows are cached by a controller.
_WINDOW_CACHE = 64


# --------------------------------------------------------------------------- physics helpers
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
    temp = _number('temperature_k', temperature_k)
    if not temp > 0.0:
        raise OptionError(f'temperature_k: expected > 0 K, got {temp!r}')
    new = program.replace(operating_temperature_k=temp,
                          mw_frequency_hz=resonant_frequency_hz(temp, params))
    if reoptimise_phase is None:
        reoptimise_phase = program.protocol in PHASE_PROTOCOLS
    if reoptimise_phase:
        new = optimize_readout_phase(new, params).program
    return new


def first_stage_tau_s(centre_k: float, low_k: float, high_k: float,
                      params: NVParameters = DEFAULT_PARAMETERS, *,
                      margin: float = 0.8) -> float:
    """
    Return the longest Ramsey tau [s] centred at ``centre_k`` monotonic over [low, high].

    tau = margin x (pi / 2) / max |omega_q(T) - omega_q(centre)| over [low_k, high_k]: the
    phase-optimised Ramsey response sin(theta) is monotonic for |theta| < pi / 2.
    """
    temps = np.linspace(float(low_k), float(high_k), 4001)
    offset = np.max(np.abs(qubit_frequency_rad_s(temps, params)
                           - qubit_frequency_rad_s(float(centre_k), params)))
    if not offset > 0.0:
        raise OptionError('search range: omega_q does not change over it')
    return float(margin) * 0.5 * math.pi / float(offset)


def schedule_taus(first_tau_s: float, ratio: float, max_tau_s: float) -> Tuple[float, ...]:
    """
    Return the geometric ladder tau_0 rho^k, then tau_max [s].

    The geometric steps stop below tau_max / sqrt(rho), so that the last ratio lies in
    [sqrt(rho), rho sqrt(rho)) and no two stages are nearly equal.
    """
    taus = []
    tau = float(first_tau_s)
    while tau * math.sqrt(ratio) < max_tau_s:
        taus.append(tau)
        tau *= ratio
    taus.append(float(max_tau_s))
    return tuple(taus)


# --------------------------------------------------------------------------- configuration
def _number(name: str, value: Any) -> float:
    return real_number(name, value, option_error)


@dataclass(frozen=True)
class LoopConfig:
    """
    Parameters of the closed loop (frozen, validated; see the module docstring).

    Attributes
    ----------
    target
        The sensitive program to track with (e.g. the shipped QSP d = 10 entry's program);
        its operating temperature is the first centre.
    target_builder
        Optional callable T -> the target program with its working point at T (e.g. the
        sequencer's library builder); default :func:`retune_program` of ``target``.
    retune_fraction
        Retune threshold as a fraction of the fringe window W (0 < f < 0.5).
    min_retune_interval_s
        Least time between two new programs [s] of the passed-in clock (>= 0).
    search_low_k, search_high_k
        The range localisation must cover (the estimator's prior), and clips every centre.
    first_tau_s
        tau_0 of the ladder [s]; ``None``: :func:`first_stage_tau_s` of the search range.
    first_stage_margin
        Margin of the automatic tau_0 (0 < margin <= 1).
    tau_ratio
        Growth rho of the ladder (> 1).
    max_tau_s
        Last stage's tau [s]; ``None``: T2* / 2 of ``params``.
    stage_shots
        Shots of a stage program; ``None``: the target's.
    min_tau_s
        The backend's shortest tau [s] (>= 0; 0: none): pulse centres closer than this cannot
        be played (a Pulse Streamer's pulses, I/Q settle and hold). A ladder whose first stage
        is shorter is refused, naming the search range a stage of ``min_tau_s`` covers: a
        longer first stage would not be monotonic over the range and could lock on an alias.
    advance_fraction, handover_fraction
        Credible width, as a fraction of the next stage's / the target's W, below which the
        ladder advances / hands over.
    unimodal_probability
        Main-mode probability that counts as unimodal for advancing and handing over.
    lost_width_fraction, lost_main_mode_probability
        Lost lock: credible width above this fraction of W, or a main mode below this
        probability (with modes > 1).
    params
        Sensor parameters (resonance, readout phase, fringe windows).

    """

    target: PulseProgram
    target_builder: Optional[Callable[[float], PulseProgram]] = None
    retune_fraction: float = 0.1
    min_retune_interval_s: float = 0.2
    search_low_k: float = 295.0
    search_high_k: float = 315.0
    first_tau_s: Optional[float] = None
    first_stage_margin: float = 0.8
    tau_ratio: float = 2.0
    max_tau_s: Optional[float] = None
    stage_shots: Optional[int] = None
    min_tau_s: float = 0.0
    advance_fraction: float = 0.5
    handover_fraction: float = 0.75
    unimodal_probability: float = 0.99
    lost_width_fraction: float = 1.25
    lost_main_mode_probability: float = 0.9
    params: NVParameters = DEFAULT_PARAMETERS

    def __post_init__(self) -> None:
        if not isinstance(self.target, PulseProgram):
            raise OptionError(f'target: expected a PulseProgram, got '
                              f'{type(self.target).__name__}')
        if self.target_builder is not None and not callable(self.target_builder):
            raise OptionError('target_builder: expected a callable T -> PulseProgram')
        if not isinstance(self.params, NVParameters):
            raise OptionError(f'params: expected NVParameters, got '
                              f'{type(self.params).__name__}')
        checks = {
            'retune_fraction': lambda v: 0.0 < v < 0.5,
            'min_retune_interval_s': lambda v: v >= 0.0,
            'first_stage_margin': lambda v: 0.0 < v <= 1.0,
            'tau_ratio': lambda v: v > 1.0,
            'advance_fraction': lambda v: 0.0 < v <= 1.0,
            'handover_fraction': lambda v: 0.0 < v <= 1.0,
            'unimodal_probability': lambda v: 0.5 < v <= 1.0,
            'lost_width_fraction': lambda v: v > 0.0,
            'lost_main_mode_probability': lambda v: 0.0 < v <= 1.0,
            'search_low_k': lambda v: v > 0.0,
            'search_high_k': lambda v: v > 0.0,
            'min_tau_s': lambda v: v >= 0.0,
        }
        for name, ok in checks.items():
            value = _number(name, getattr(self, name))
            if not ok(value):
                raise OptionError(f'{name}: value {value!r} out of range')
            object.__setattr__(self, name, value)
        if not self.search_low_k < self.search_high_k:
            raise OptionError(f'search_low_k, search_high_k: expected low < high, got '
                              f'[{self.search_low_k!r}, {self.search_high_k!r}] K')
        if self.lost_width_fraction <= self.handover_fraction:
            raise OptionError('lost_width_fraction: expected > handover_fraction '
                              '(hysteresis between tracking and localising)')
        if self.lost_main_mode_probability > self.unimodal_probability:
            raise OptionError('lost_main_mode_probability: expected <= '
                              'unimodal_probability')
        for name in ('first_tau_s', 'max_tau_s'):
            value = getattr(self, name)
            if value is not None:
                value = _number(name, value)
                if not value > 0.0:
                    raise OptionError(f'{name}: expected > 0 s, got {value!r}')
                object.__setattr__(self, name, value)
        if self.stage_shots is not None and (
                isinstance(self.stage_shots, bool)
                or not isinstance(self.stage_shots, numbers.Integral) or self.stage_shots < 1):
            raise OptionError(f'stage_shots: expected an integer >= 1, got '
                              f'{self.stage_shots!r}')
        if self.min_tau_s > 0.0:
            first = self.taus()[0]
            if first < self.min_tau_s * (1.0 - 1e-9):
                low, high = self.coverable_range_k(self.min_tau_s)
                raise OptionError(
                    f'min_tau_s: the first localisation stage needs tau {first:.4g} s to be '
                    f'monotonic over the search range [{self.search_low_k:g}, '
                    f'{self.search_high_k:g}] K, shorter than the shortest of the backend, '
                    f'{self.min_tau_s:.4g} s; a stage of {self.min_tau_s:.4g} s covers '
                    f'[{low:.2f}, {high:.2f}] K: narrow search_low_k / search_high_k to it '
                    f'(or play shorter pulses)')

    def taus(self) -> Tuple[float, ...]:
        """Return the localisation ladder tau_0 ... tau_max [s] (see the module docstring)."""
        last = self.params.t2_star_s / 2.0 if self.max_tau_s is None else self.max_tau_s
        first = self.first_tau_s
        if first is None:
            centre = self.clip(self.target.operating_temperature_k)
            first = first_stage_tau_s(centre, self.search_low_k, self.search_high_k,
                                      self.params, margin=self.first_stage_margin)
        return schedule_taus(min(first, last), self.tau_ratio, last)

    def coverable_range_k(self, tau_s: float) -> Tuple[float, float]:
        """
        Return the widest range [low, high] K that a stage of ``tau_s`` covers.

        Around the first centre (the target's operating temperature, clipped), with the
        margin of :func:`first_stage_tau_s`: the stage is monotonic over the range.
        """
        centre = self.clip(self.target.operating_temperature_k)
        limit = self.first_stage_margin * 0.5 * math.pi / float(tau_s)
        omega0 = qubit_frequency_rad_s(centre, self.params)
        ends = []
        for direction in (-1.0, 1.0):
            temps = centre + direction * np.linspace(0.0, 50.0, 20001)
            inside = np.abs(qubit_frequency_rad_s(temps, self.params) - omega0) <= limit
            last = np.argmin(inside) - 1 if not inside.all() else inside.size - 1
            ends.append(float(temps[max(last, 0)]))
        return ends[0], ends[1]

    def clip(self, temperature_k: float) -> float:
        """Return ``temperature_k`` clipped into the search range [K]."""
        return min(max(float(temperature_k), self.search_low_k), self.search_high_k)


# --------------------------------------------------------------------------- the estimate
_ESTIMATE_FIELDS = ('mean_k', 'credible_low_k', 'credible_high_k', 'modes',
                    'main_mode_probability')


def _estimate(obj: Any) -> Dict[str, float]:
    out = {}
    for name in _ESTIMATE_FIELDS:
        if isinstance(obj, dict):
            if name not in obj:
                raise OptionError(f'estimate: missing field {name!r}')
            value = obj[name]
        else:
            if not hasattr(obj, name):
                raise OptionError(f'estimate: missing field {name!r}')
            value = getattr(obj, name)
        out[name] = _number(f'estimate.{name}', value)
    return out


# --------------------------------------------------------------------------- the controller
class LoopController:
    """
    The sequencer's closed-loop decisions (see the module docstring).

    Call :meth:`start` once, then :meth:`on_estimate` for every estimate; publish each
    program they return. ``state`` is ``'idle'``, ``'localising'`` or ``'tracking'``,
    ``stage`` the index of the running ladder stage (``None`` while tracking), ``program``
    the program last returned, ``reason`` why the last decision was taken (for the log) and
    ``retunes`` the number of programs returned after the first.
    """

    def __init__(self, config: LoopConfig) -> None:
        if not isinstance(config, LoopConfig):
            raise OptionError(f'config: expected a LoopConfig, got {type(config).__name__}')
        self.config = config
        self.taus = config.taus()
        self.state = 'idle'
        self.stage: Optional[int] = None
        self.program: Optional[PulseProgram] = None
        self.reason = 'not started'
        self.retunes = 0
        self._last_change_s: Optional[float] = None
        self._windows: Dict[str, Tuple[float, float]] = {}

    # ----------------------------------------------------------------- programs
    def target_at(self, temperature_k: float) -> PulseProgram:
        """Return the target program with its working point at ``temperature_k``."""
        temp = self.config.clip(temperature_k)
        if self.config.target_builder is not None:
            program = self.config.target_builder(temp)
            if not isinstance(program, PulseProgram):
                raise OptionError(f'target_builder: expected a PulseProgram, got '
                                  f'{type(program).__name__}')
            return program
        return retune_program(self.config.target, temp, self.config.params)

    def stage_at(self, stage: int, temperature_k: float) -> PulseProgram:
        """Return ladder stage ``stage`` (phase-optimised Ramsey) centred at ``temperature_k``."""
        cfg = self.config
        t = cfg.target
        shots = t.shots if cfg.stage_shots is None else cfg.stage_shots
        prog = ramsey(self.taus[stage], 0.0, t_p_s=t.t_p_s, t_init_s=t.t_init_s,
                      t_read_s=t.t_read_s, t_dead_s=t.t_dead_s, t_dose_s=t.t_dose_s,
                      shots=shots, operating_temperature_k=cfg.clip(temperature_k),
                      params=cfg.params)
        return optimize_readout_phase(prog, cfg.params).program

    def window(self, program: PulseProgram) -> Tuple[float, float]:
        """Return :func:`fringe_window_k` of ``program`` (cached by content hash)."""
        key = program.content_hash()
        win = self._windows.get(key)
        if win is None:
            win = fringe_window_k(program, self.config.params)
            if len(self._windows) >= _WINDOW_CACHE:
                self._windows.pop(next(iter(self._windows)))
            self._windows[key] = win
        return win

    def width(self, program: PulseProgram) -> float:
        """Return the fringe-window width W [K] of ``program``."""
        low, high = self.window(program)
        return high - low

    # ----------------------------------------------------------------- decisions
    def start(self, now_s: float, estimate: Any = None) -> PulseProgram:
        """
        Start (or restart) with fringe localisation; return the first program.

        Without an ``estimate`` the ladder starts at stage 0 centred at the target's
        operating temperature; with one, at the longest stage the estimate fits into,
        centred at its mean.
        """
        now = _number('now_s', now_s)
        self.retunes = 0
        self._last_change_s = None
        if estimate is None:
            self.state, self.stage = 'localising', 0
            self.program = self.stage_at(0, self.config.target.operating_temperature_k)
            self.reason = (f'start: localising the fringe, stage 0 (Ramsey tau '
                           f'{self.taus[0]:.3g} s) at '
                           f'{self.program.operating_temperature_k:.4f} K')
        else:
            self._localise(_estimate(estimate), 'start')
        self._last_change_s = now
        return self.program

    def start_tracking(self, now_s: float) -> PulseProgram:
        """
        Start on the target at its operating temperature, without localisation.

        For a sensor known to sit within the target's fringe window (e.g. a restart at a
        known temperature); a lost lock still sends the loop to the localisation.
        """
        now = _number('now_s', now_s)
        self.retunes = 0
        self.state, self.stage = 'tracking', None
        self.program = self.target_at(self.config.target.operating_temperature_k)
        self.reason = (f'start: on the target at {self.program.operating_temperature_k:.4f} K '
                       '(no localisation)')
        self._last_change_s = now
        return self.program

    def on_estimate(self, estimate: Any, now_s: float) -> Optional[PulseProgram]:
        """
        Take one estimate arrived at ``now_s`` [s]; return a new program to publish, or None.

        ``estimate``: an object or mapping with the fields ``mean_k``, ``credible_low_k``,
        ``credible_high_k``, ``modes``, ``main_mode_probability``. Raises
        :class:`~nv_core.errors.OptionError` for a missing or non-finite field (the state
        unchanged) and before :meth:`start`.
        """
        if self.state == 'idle':
            raise OptionError('on_estimate: call start() first')
        now = _number('now_s', now_s)
        est = _estimate(estimate)
        if self.state == 'tracking':
            return self._track(est, now)
        return self._climb(est, now)

    def _rate_ok(self, now: float) -> bool:
        last = self._last_change_s
        return last is None or now < last or now - last >= self.config.min_retune_interval_s

    def _publish(self, program: PulseProgram, now: float, reason: str) -> PulseProgram:
        self.program = program
        self.reason = reason
        self.retunes += 1
        self._last_change_s = now
        return program

    def _unimodal(self, est: Dict[str, float]) -> bool:
        return est['modes'] <= 1 or (
            est['main_mode_probability'] >= self.config.unimodal_probability)

    def _track(self, est: Dict[str, float], now: float) -> Optional[PulseProgram]:
        cfg = self.config
        prog = self.program
        low, high = self.window(prog)
        width = high - low
        credible = est['credible_high_k'] - est['credible_low_k']
        mean = est['mean_k']
        lost = None
        if est['modes'] > 1 and est['main_mode_probability'] < cfg.lost_main_mode_probability:
            lost = (f'{int(est["modes"])} modes, main mode '
                    f'{est["main_mode_probability"]:.3f} < {cfg.lost_main_mode_probability}')
        elif credible > cfg.lost_width_fraction * width:
            lost = (f'credible width {credible:.4g} K > {cfg.lost_width_fraction} x fringe '
                    f'window {width:.4g} K')
        elif not low <= mean <= high:
            lost = f'estimate {mean:.4f} K outside the fringe window [{low:.4f}, {high:.4f}] K'
        if lost is not None:
            self._localise(est, f'lost lock ({lost})')
            self.retunes += 1
            self._last_change_s = now
            return self.program
        offset = mean - prog.operating_temperature_k
        threshold = cfg.retune_fraction * width
        if abs(offset) <= threshold:
            self.reason = (f'tracking: offset {offset:+.4g} K within {threshold:.4g} K')
            return None
        if not self._rate_ok(now):
            wait = cfg.min_retune_interval_s - (now - self._last_change_s)
            self.reason = (f'tracking: retune due (offset {offset:+.4g} K) but rate-limited '
                           f'for {wait:.3g} s')
            return None
        new = self.target_at(mean)
        return self._publish(new, now, f'retune: offset {offset:+.4g} K > {threshold:.4g} K '
                             f'({cfg.retune_fraction} x window {width:.4g} K); working point '
                             f'{prog.operating_temperature_k:.4f} -> '
                             f'{new.operating_temperature_k:.4f} K')

    def _fitting_stage(self, est: Dict[str, float],
                       above: int) -> Optional[Tuple[int, PulseProgram]]:
        # The longest stage > above whose window (centred at the estimate) the credible
        # interval fits into (width < advance_fraction x W); windows shrink with the stage.
        credible = est['credible_high_k'] - est['credible_low_k']
        found = None
        for k in range(above + 1, len(self.taus)):
            prog = self.stage_at(k, est['mean_k'])
            if credible < self.config.advance_fraction * self.width(prog):
                found = (k, prog)
            else:
                break
        return found

    def _localise(self, est: Dict[str, float], why: str) -> None:
        found = self._fitting_stage(est, -1) if self._unimodal(est) else None
        stage, prog = found if found is not None else (0, self.stage_at(0, est['mean_k']))
        self.state, self.stage, self.program = 'localising', stage, prog
        self.reason = (f'{why}: localising the fringe, stage {stage} (Ramsey tau '
                       f'{self.taus[stage]:.3g} s) at {prog.operating_temperature_k:.4f} K')

    def _climb(self, est: Dict[str, float], now: float) -> Optional[PulseProgram]:
        cfg = self.config
        credible = est['credible_high_k'] - est['credible_low_k']
        unimodal = self._unimodal(est)
        if not self._rate_ok(now):
            self.reason = f'localising: stage {self.stage}, rate-limited'
            return None
        if unimodal:
            target = self.target_at(est['mean_k'])
            w_target = self.width(target)
            if credible < cfg.handover_fraction * w_target:
                self.state, self.stage = 'tracking', None
                return self._publish(
                    target, now, f'fringe localised: credible width {credible:.4g} K < '
                    f'{cfg.handover_fraction} x target window {w_target:.4g} K; tracking at '
                    f'{target.operating_temperature_k:.4f} K')
            found = self._fitting_stage(est, self.stage)
            if found is not None:
                k, prog = found
                self.stage = k
                return self._publish(
                    prog, now, f'localising: credible width {credible:.4g} K fits stage {k} '
                    f'(Ramsey tau {self.taus[k]:.3g} s, window {self.width(prog):.4g} K) at '
                    f'{prog.operating_temperature_k:.4f} K')
        width = self.width(self.program)
        offset = est['mean_k'] - self.program.operating_temperature_k
        if abs(offset) > cfg.retune_fraction * width:
            prog = self.stage_at(self.stage, est['mean_k'])
            if prog.content_hash() != self.program.content_hash():
                return self._publish(
                    prog, now, f'localising: stage {self.stage} recentred at '
                    f'{prog.operating_temperature_k:.4f} K (offset {offset:+.4g} K)')
        self.reason = (f'localising: stage {self.stage}, credible width {credible:.4g} K, '
                       f'{int(est["modes"])} mode(s)')
        return None
