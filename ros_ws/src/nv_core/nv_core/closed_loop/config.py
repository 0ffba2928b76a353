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
The parameters of the closed loop and the localisation ladder they define.

Localisation ladder
-------------------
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
operating temperature).

Localisation by experiment design
---------------------------------
With ``localisation='design'`` and the filter's posterior passed to the controller, the
next localisation program is the candidate of most expected information per
lab second (:mod:`nv_core.closed_loop.design`): phase-optimised Ramsey stages at the taus of
:meth:`LoopConfig.design_taus` (the ladder's taus and their geometric midpoints, ratio
sqrt(rho): taus that are not powers of rho of each other tell apart the aliases of one
another) and the target, each centred at the posterior's centre, weighed over the block that
runs until the next decision (``design_horizon_s``, default ``min_retune_interval_s``).
``localisation='ladder'`` (the default; also 'design' without a posterior) keeps the ladder
above. The default is the bench's verdict (bench/bench_localisation.py, 1000 seeded truths
over [295, 315] K, the sequencer's ``auto`` target, 1000 shots, 0.2 s rate limit): the
ladder locked 1000 of 1000 (median 1.206 s, p99 1.61 s, max 2.6 s, no alias hand-over, no
lost lock), the design 999 (median 1.005 s, p99 2.01 s, max 6.2 s, no alias hand-over, 17 %
fewer shots at the median) with 1 livelock at 295.2 K and 2 lost locks: at the low end,
where kappa(T) is small and the posterior skewed, its greedy choice can keep a program that
removes the last remote alias too slowly.
"""

from dataclasses import dataclass
import math
import numbers
from typing import Any, Callable, Optional, Tuple

import numpy as np
from nv_core.checks import option_error, real_number
from nv_core.errors import OptionError
from nv_core.parameters import DEFAULT_PARAMETERS, NVParameters
from nv_core.programs import PulseProgram
from nv_core.transduction import qubit_frequency_rad_s

#: Values of :attr:`LoopConfig.localisation`.
LOCALISATIONS = ('design', 'ladder')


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
        Main-mode probability that counts as unimodal for advancing and handing over
        (default 0.999: a hand-over with a second mode above 1e-3 is a hand-over to an
        alias).
    handover_margin
        For an estimate without the outer (99.9 %) interval (``outer_low_k``,
        ``outer_high_k``; a message from an older estimator): the credible interval, widened
        about its centre by this factor, must lie inside the target's window for the
        hand-over (default 1.68: the 95 % interval of a Gaussian becomes its 99.9 % one).
        Without any margin a hand-over near an edge of the window (far from T_c the window
        of the target retuned at the mean is lopsided) put the truth beyond the edge in 2 of
        1000 seeded truths: the 5 % the 95 % interval misses; the outer interval is exact
        where the posterior is skewed and the widening is not.
    first_stage_advance_probability
        Main-mode probability at which the ladder's stage 0 advances although the posterior is
        not unimodal (default 0.99): a second mode at stage 0 was not made by its own data
        (its window spans the search range) but inherited (a lost lock, a restarted
        estimator: aliases of the target), and a longer stage, whose tau is not a multiple of
        the target's, tells them apart far faster than stage 0 does.
    handover_alias_probability
        With the posterior passed in, the most of it that may lie farther than W_target
        from the target window's centre at a hand-over (default 1e-3, the alias bound of
        the main mode: the posterior is calibrated, so this bounds the rate of hand-overs
        to a fringe without the truth; 1e-6 before, which the outer interval made
        redundant, kept the design localising on skewed tails at the cold end: 4
        livelocks in 1000 truths).
    lost_width_fraction, lost_main_mode_probability
        Lost lock: credible width above this fraction of W, or a main mode below this
        probability (with modes > 1).
    localisation
        ``'ladder'`` (default: see the module docstring): the ladder always; ``'design'``:
        the next localisation program by expected information per lab second when the
        controller gets the posterior (the ladder without one).
    design_horizon_s
        Lab time [s] over which a candidate's information is counted (its batches until the
        next decision); ``None``: ``min_retune_interval_s``.
    check_interval_s, check_s, check_stages
        While tracking, every ``check_interval_s`` [s] (0: never) run a **check block**
        for ``check_s`` [s] (``None``: ``min_retune_interval_s``): the ladder stage
        ``check_stages[i]`` (cycled; default (0, 2, 4): windows of ~22, 5 and 1 K at 305
        K) centred at the estimate, then the target again. Far outside its fringe window
        the target's response hardly depends on T, so the filter cannot see a jump there
        from the target's batches alone (see the controller's docstring). The filter's
        scan takes stages whose phase changes by at most 10 pi over the prior (0-4 at the
        defaults).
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
    unimodal_probability: float = 0.999
    first_stage_advance_probability: float = 0.99
    handover_margin: float = 1.68
    lost_width_fraction: float = 1.25
    lost_main_mode_probability: float = 0.9
    handover_alias_probability: float = 1e-3
    localisation: str = 'ladder'
    design_horizon_s: Optional[float] = None
    check_interval_s: float = 2.0
    check_s: Optional[float] = None
    check_stages: Tuple[int, ...] = (0, 2, 4)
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
        if self.localisation not in LOCALISATIONS:
            raise OptionError(f'localisation: expected one of {list(LOCALISATIONS)}, got '
                              f'{self.localisation!r}')
        checks = {
            'retune_fraction': lambda v: 0.0 < v < 0.5,
            'min_retune_interval_s': lambda v: v >= 0.0,
            'first_stage_margin': lambda v: 0.0 < v <= 1.0,
            'tau_ratio': lambda v: v > 1.0,
            'advance_fraction': lambda v: 0.0 < v <= 1.0,
            'handover_fraction': lambda v: 0.0 < v <= 1.0,
            'unimodal_probability': lambda v: 0.5 < v <= 1.0,
            'first_stage_advance_probability': lambda v: 0.5 < v <= 1.0,
            'handover_margin': lambda v: v >= 1.0,
            'handover_alias_probability': lambda v: 0.0 <= v < 0.5,
            'lost_width_fraction': lambda v: v > 0.0,
            'lost_main_mode_probability': lambda v: 0.0 < v <= 1.0,
            'search_low_k': lambda v: v > 0.0,
            'search_high_k': lambda v: v > 0.0,
            'min_tau_s': lambda v: v >= 0.0,
            'check_interval_s': lambda v: v >= 0.0,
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
        if self.design_horizon_s is not None:
            value = _number('design_horizon_s', self.design_horizon_s)
            if not value >= 0.0:
                raise OptionError(f'design_horizon_s: expected >= 0 s, got {value!r}')
            object.__setattr__(self, 'design_horizon_s', value)
        if self.check_s is not None:
            value = _number('check_s', self.check_s)
            if not value > 0.0:
                raise OptionError(f'check_s: expected > 0 s, got {value!r}')
            object.__setattr__(self, 'check_s', value)
        stages = self.check_stages
        if isinstance(stages, (str, bytes)) or not hasattr(stages, '__iter__'):
            raise OptionError(f'check_stages: expected a sequence of ladder stages, got '
                              f'{stages!r}')
        stages = tuple(stages)
        count = len(self.taus())
        if not stages or not all(
                isinstance(k, numbers.Integral) and not isinstance(k, bool) and 0 <= k < count
                for k in stages):
            raise OptionError(f'check_stages: expected ladder stages in [0, {count - 1}], '
                              f'got {self.check_stages!r}')
        object.__setattr__(self, 'check_stages', tuple(int(k) for k in stages))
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

    def design_taus(self) -> Tuple[float, ...]:
        """
        Return the Ramsey taus [s] the design weighs: the ladder's and their midpoints.

        The ladder tau_0 ... tau_max and the geometric mean of each neighbouring pair
        (ratio sqrt(rho) for the geometric steps), sorted.
        """
        ladder = self.taus()
        mids = [math.sqrt(a * b) for a, b in zip(ladder, ladder[1:])]
        return tuple(sorted(ladder + tuple(mids)))

    def check_block_s(self) -> float:
        """Return the length of a check block [s] (``check_s``, or the rate limit)."""
        return self.min_retune_interval_s if self.check_s is None else self.check_s

    def horizon_s(self) -> float:
        """Return the design's horizon [s] (``design_horizon_s``, or the rate limit)."""
        if self.design_horizon_s is None:
            return self.min_retune_interval_s
        return self.design_horizon_s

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
