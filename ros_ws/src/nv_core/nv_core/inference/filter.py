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
The Bayesian temperature filter: a posterior on an adaptive grid, updated batch by batch.

Model
-----
The prior is uniform on [``prior_low_k``, ``prior_high_k``] (the support: the filter never
puts probability outside it). A batch of N shots of a program with the count histogram
h_k (h_k shots with k photons) has the exact likelihood of the backend's readout model
(:mod:`nv_core.photons`, spin projection then Poisson counts):

.. math:: \log L(T) = \sum_k h_k \log P(k \mid z(T)),
          \quad P(k \mid z) = \tfrac{1+z}{2}\,\mathrm{Pois}(k; n_0)
                              + \tfrac{1-z}{2}\,\mathrm{Pois}(k; n_1),

with z(T) from the core's propagation engine (:func:`nv_core.response.propagate`) on the
grid. The table log P(k | z(T_i)) of a program is computed once per grid and cached by the
program's ``content_hash``, so the update of an already seen program is one small
matrix-vector product (no propagation).

Parts
-----
The posterior lives on an adaptive grid (:mod:`nv_core.inference.grid`: segments around each
cluster of probability, refined until every batch is resolved), diffuses between batches
under the random-walk drift (:mod:`nv_core.inference.drift`, with the Cramér-Rao bound of the
random walk), and each batch is first checked for a jump of the temperature
(:mod:`nv_core.inference.jump`: a CUSUM of its predictive z-score raises a suspicion, a
Bayes factor of the jump model against the no-jump model decides; after a jump the filter
widens back to its prior with the evidence of the jump). :mod:`nv_core.inference.summary` gives
the summary's mathematics (credible interval, mode, modes). The efficiency of the summary is
the Cramér-Rao variance 1 / J over the posterior variance, J the sum over the batches used of
shots x photon Fisher information at the posterior mean (D = 0) or the random-walk recursion
of :mod:`nv_core.inference.drift` (D > 0).
"""

from collections import OrderedDict
from dataclasses import dataclass
import math
import numbers
from typing import Dict, List, Optional, Tuple

import numpy as np
from nv_core.checks import option_error, real_number
from nv_core.errors import FieldError, HistogramError, OptionError, ProgramError
from nv_core.inference.drift import (diffuse, faded_information, FISHER_MEMO_SIZE,
                                     FISHER_REFRESH_SD, recommended_drift_k2_per_s)
from nv_core.inference.grid import (cell_masses, Cluster, find_clusters, Grid, ideal_layout,
                                    interpolate, LOG_TAIL, too_coarse, too_large,
                                    touches_edge)
from nv_core.inference.jump import (DEFAULT_JUMP_SCAN_S, DEFAULT_LOG_BAYES_FACTOR, JumpCheck,
                                    JumpScan, log_sum_exp, predictive_z, SCAN_MAX_PHASE_RAD,
                                    SCAN_MAX_SD_FRACTION)
from nv_core.inference.summary import (count_modes, mode, OUTER_LEVEL, PosteriorSummary,
                                       quantile)
from nv_core.parameters import DEFAULT_PARAMETERS, NVParameters
from nv_core.photons import (fisher_photon_exact, log_count_probabilities, mean_photons,
                             photon_cutoff, validate_histogram)
from nv_core.programs import PulseProgram
from nv_core.response import response
from nv_core.transduction import qubit_frequency_rad_s

__all__ = ['DEFAULT_GRID_POINTS', 'PosteriorSummary',
           'recommended_drift_k2_per_s', 'TemperatureFilter', 'UpdateReport']

#: Most programs whose likelihood tables are cached per grid (least recently made dropped):
#: the loop alternates a few (the target, a check block's stage, a comparison's pair), and
#: every retune and check block makes a new one that is not used again; 32 held ~30 dead
#: tables (up to ~1 MB each) that filled over the first lab hour of the soak.
CACHE_PROGRAMS = 8
#: Default number of grid points.
DEFAULT_GRID_POINTS = 1024
#: Most programs whose shots the Cramér-Rao information keeps apart (the least recently used
#: beyond it are folded in: :meth:`TemperatureFilter._account`).
MAX_PROGRAMS = 64


def _real(name: str, value) -> float:
    return real_number(name, value, option_error)


@dataclass(frozen=True)
class UpdateReport:
    """What one batch did to the filter."""

    shots: int
    predictive_z: float
    flagged: bool
    widened: bool
    regridded: bool
    cache_hit: bool
    #: The batch's log evidence log p(h | earlier batches) under the filter before it.
    log_evidence: float = math.nan
    #: log Bayes factor of the CUSUM's jump hypothesis after this batch (nan: none under
    #: test).
    jump_log_bayes_factor: float = math.nan
    #: The largest log Bayes factor of the scan's scheduled jump hypotheses (nan: none).
    scan_log_bayes_factor: float = math.nan


@dataclass
class _Table:
    log_p: np.ndarray           # log P(k | z(T_i)), shape (k_max + 1, N)
    mean_count: np.ndarray      # n̄(z(T_i)) per shot
    var_count: np.ndarray       # variance of the count per shot at T_i


class TemperatureFilter:
    """
    Bayesian filter over the temperature of the sensor (see the module docstrings).

    Parameters
    ----------
    prior_low_k, prior_high_k
        Uniform prior (and support) [K].
    grid_points
        Points of the grid (>= 64); the grid follows the posterior, so this sets the
        relative, not the absolute, resolution.
    drift_k2_per_s
        Diffusion constant D of the random-walk model [K^2/s] (0: constant temperature).
    credible_level
        Probability of the equal-tailed credible interval.
    params
        Sensor parameters (the model of the sample and of the readout).
    jump_threshold, jump_slack, jump_batches
        CUSUM threshold h, slack k, and flagged batches in a row that make a suspected jump
        (:mod:`nv_core.inference.jump`).
    jump_log_bayes_factor
        log Bayes factor b of the jump model over the no-jump model at which the filter
        widens: at most e^-b false widenings per batch (default ln 10^8).
    jump_scan_s
        Lab time [s] between the starts of the scheduled jump hypotheses, which find the
        jumps the CUSUM cannot see (far outside the running program's fringe window;
        :mod:`nv_core.inference.jump`); 0: none.

    """

    def __init__(self, prior_low_k: float = 295.0, prior_high_k: float = 315.0, *,
                 grid_points: int = DEFAULT_GRID_POINTS, drift_k2_per_s: float = 0.0,
                 credible_level: float = 0.95, params: NVParameters = DEFAULT_PARAMETERS,
                 jump_threshold: float = 10.0, jump_slack: float = 0.5,
                 jump_batches: int = 2,
                 jump_log_bayes_factor: float = DEFAULT_LOG_BAYES_FACTOR,
                 jump_scan_s: float = DEFAULT_JUMP_SCAN_S) -> None:
        low = _real('prior_low_k', prior_low_k)
        high = _real('prior_high_k', prior_high_k)
        if not 0.0 < low < high:
            raise OptionError(f'prior_low_k, prior_high_k: expected 0 < low < high, got '
                              f'[{low!r}, {high!r}] K')
        if isinstance(grid_points, bool) or not isinstance(grid_points, numbers.Integral) \
                or not 64 <= grid_points <= 1_000_000:
            raise OptionError(f'grid_points: expected an integer in [64, 1e6], got '
                              f'{grid_points!r}')
        drift = _real('drift_k2_per_s', drift_k2_per_s)
        if drift < 0.0:
            raise OptionError(f'drift_k2_per_s: expected >= 0, got {drift!r}')
        level = _real('credible_level', credible_level)
        if not 0.0 < level < 1.0:
            raise OptionError(f'credible_level: expected in (0, 1), got {level!r}')
        if not isinstance(params, NVParameters):
            raise OptionError(f'params: expected NVParameters, got {type(params).__name__}')
        threshold = _real('jump_threshold', jump_threshold)
        slack = _real('jump_slack', jump_slack)
        if not threshold > 0.0 or slack < 0.0:
            raise OptionError(f'jump_threshold, jump_slack: expected h > 0 and k >= 0, got '
                              f'{threshold!r}, {slack!r}')
        if isinstance(jump_batches, bool) or not isinstance(jump_batches, numbers.Integral) \
                or jump_batches < 1:
            raise OptionError(f'jump_batches: expected an integer >= 1, got {jump_batches!r}')
        bayes = _real('jump_log_bayes_factor', jump_log_bayes_factor)
        if bayes < 0.0:
            raise OptionError(f'jump_log_bayes_factor: expected >= 0, got {bayes!r}')
        scan = _real('jump_scan_s', jump_scan_s)
        if scan < 0.0:
            raise OptionError(f'jump_scan_s: expected >= 0 (0: no scheduled jump hypotheses), '
                              f'got {scan!r}')
        self.prior_low_k, self.prior_high_k = low, high
        self.grid_points = int(grid_points)
        self.drift_k2_per_s = drift
        self.credible_level = level
        self.params = params
        self.jump_threshold, self.jump_slack = threshold, slack
        self.jump_batches = int(jump_batches)
        self.jump_log_bayes_factor = bayes
        self.jump_scan_s = scan
        self._k_cut = photon_cutoff(params)
        omega = qubit_frequency_rad_s(np.linspace(low, high, 1001), params)
        #: The range of omega_q over the prior [rad/s], and per program whether the
        #: scheduled jump hypotheses take its batches.
        self._omega_span = float(omega.max() - omega.min())
        self._scan_memo: Dict[str, bool] = {}
        #: The scan's fixed grid over the prior and its likelihood tables (per program).
        self._scan_grid = Grid([(low, high)], self.grid_points)
        self._scan_tables: Dict[str, _Table] = {}
        #: Per program (content hash): (temperature [K], photon Fisher information per shot).
        self._fisher_memo: 'OrderedDict[str, Tuple[float, float]]' = OrderedDict()
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Go back to the prior: no data, the grid over the prior range."""
        self._set_grid(Grid([(self.prior_low_k, self.prior_high_k)], self.grid_points),
                       np.zeros(self.grid_points))
        self._shots = 0
        self._batches = 0
        self._lab_used = 0.0
        self._last_end: Optional[float] = None
        self._programs: Dict[str, Tuple[PulseProgram, int]] = {}
        self._drift_information = 0.0
        #: Without drift: [mean [K], {program hash: Fisher per shot at that mean}, the sum J]
        #: of the last exact evaluation, and the shots per program added since.
        self._fisher_cache: Optional[List] = None
        self._fisher_new: Dict[str, int] = {}
        #: The information of programs folded out of ``_programs`` (:meth:`_account`).
        self._fisher_folded = 0.0
        self._last_hash = ''
        self._jumps = JumpCheck(self.jump_threshold, self.jump_slack, self.jump_batches)
        #: The jump hypothesis under test: (its filter, the CUSUM side, log Bayes factor).
        self._hypothesis: Optional[Tuple['TemperatureFilter', int, float]] = None
        #: The scheduled jump hypotheses, their largest log Bayes factor, and the program
        #: (hash) and lab time of the scan's last batch and last start.
        self._scan_state = JumpScan(self._scan_grid.x.size)
        self._scan_bayes = math.nan
        self._scan_last: Optional[Tuple[str, float]] = None
        self._summary: Optional[PosteriorSummary] = None

    def _set_grid(self, grid: Grid, log_p: np.ndarray) -> None:
        self._grid = grid
        self._log_p = log_p
        self._tables: Dict[str, _Table] = {}
        self._clusters_of: Optional[np.ndarray] = None
        self._clusters_memo: List[Tuple[float, float, int]] = []
        self._sig_memo = np.zeros(0, dtype=bool)
        self._coarse_memo: Optional[bool] = None
        self._large_memo: Optional[bool] = None

    @property
    def grid(self) -> np.ndarray:
        """Return the grid points [K] (a copy)."""
        return self._grid.x.copy()

    @property
    def fisher_information_k2(self) -> float:
        """
        Return the information of the bound [1/K^2] (the efficiency's Cramér-Rao variance).

        Without drift: the sum over the batches used of shots x photon Fisher information at
        the posterior mean; with drift: the random-walk recursion of
        :mod:`nv_core.inference.drift`.
        """
        return self.summary().fisher_information_k2

    def masses(self) -> Tuple[np.ndarray, np.ndarray]:
        """Return the grid points [K] and the normalised probability of each cell."""
        return self._grid.x.copy(), self._mass()

    def _moments(self) -> Tuple[float, float]:
        # The posterior mean [K] and variance [K^2] on the grid.
        m = self._mass()
        x = self._grid.x
        mean = float(np.dot(m, x))
        return mean, float(np.dot(m, (x - mean) ** 2))

    def _mass(self) -> np.ndarray:
        return cell_masses(self._grid, self._log_p)

    # ----------------------------------------------------------------- tables
    def _table(self, program: PulseProgram, k_max: int, grid: Optional[Grid] = None
               ) -> Tuple[_Table, bool]:
        own = grid is None
        grid = self._grid if own else grid
        key = program.content_hash()
        table = self._tables.get(key) if own else None
        if table is not None and table.log_p.shape[0] > k_max:
            return table, True
        z = np.clip(response(program, grid.x, self.params).z, -1.0, 1.0)
        kk = max(k_max, self._k_cut)
        log_p = np.ascontiguousarray(
            log_count_probabilities(z, kk, self.params).T)
        p0 = 0.5 * (1.0 + z)
        n0, n1 = self.params.n0_photons, self.params.n1_photons
        mean = mean_photons(z, self.params)
        table = _Table(log_p=log_p, mean_count=mean,
                       var_count=mean + p0 * (1.0 - p0) * (n0 - n1) ** 2)
        if own:
            if len(self._tables) >= CACHE_PROGRAMS:
                self._tables.pop(next(iter(self._tables)))
            self._tables[key] = table
        return table, False

    # ----------------------------------------------------------------- update
    def update(self, program: PulseProgram, histogram, *, lab_time_end_s: Optional[float] = None,
               lab_span_s: Optional[float] = None) -> UpdateReport:
        """
        Add one batch: ``histogram`` of ``program``'s shots, ending at ``lab_time_end_s``.

        ``lab_span_s`` (default shots x the program's cycle time) is the lab time the batch
        covered; ``lab_time_end_s`` defaults to the previous end plus the span. Raises
        :class:`~nv_core.errors.ProgramError` or :class:`~nv_core.errors.HistogramError`
        (the filter unchanged) for a bad input.
        """
        if not isinstance(program, PulseProgram):
            raise ProgramError('program', f'expected a PulseProgram, got '
                               f'{type(program).__name__}')
        h = validate_histogram(histogram)
        shots = int(h.sum())
        if shots == 0:
            raise HistogramError('a batch without shots carries no information')
        span = shots * program.cycle_time_s if lab_span_s is None else lab_span_s
        if isinstance(span, bool) or not isinstance(span, numbers.Real) or not (
                math.isfinite(span) and span >= 0.0):
            raise FieldError('lab_span_s', f'expected a finite number >= 0, got {span!r}')
        if lab_time_end_s is None:
            end = (self._last_end or 0.0) + float(span)
        else:
            end = lab_time_end_s
            if isinstance(end, bool) or not isinstance(end, numbers.Real) or not math.isfinite(
                    end):
                raise FieldError('lab_time_end_s', f'expected a finite number, got {end!r}')
            end = float(end)
        dt = 0.0 if self._last_end is None else end - self._last_end
        if dt < 0.0:                     # the clock went back (a restarted backend)
            dt = float(span)
        batch = (program, h, float(span), end)
        self._summary = None
        self._diffuse(dt)
        table, hit = self._table(program, h.size - 1)
        z_score = predictive_z(h, self._mass(), table.mean_count, table.var_count)
        regridded, log_evidence = self._absorb(program, h, table)
        self._account(program, shots, float(span), dt)
        self._last_end = end
        flagged, suspected = self._jumps.step(z_score, log_evidence, batch)
        regridded = self._maybe_regrid() or regridded
        bayes = self._test_jump(suspected, batch, log_evidence)
        scanned, scan = self._scan(batch, log_evidence)
        widened = False
        if bayes >= self.jump_log_bayes_factor:                         # False for nan
            self._adopt(self._hypothesis[0])
            widened = regridded = True
        elif scanned is not None:
            self._adopt(scanned)
            widened = regridded = True
        return UpdateReport(shots=shots, predictive_z=z_score, flagged=flagged,
                            widened=widened, regridded=regridded, cache_hit=hit,
                            log_evidence=log_evidence, jump_log_bayes_factor=bayes,
                            scan_log_bayes_factor=scan)

    def _ingest(self, batch: Tuple[PulseProgram, np.ndarray, float, float]) -> float:
        # One batch into the posterior, without the jump check; return its log evidence.
        program, h, span, end = batch
        self._summary = None
        dt = 0.0 if self._last_end is None else max(0.0, end - self._last_end)
        self._diffuse(dt)
        table, _ = self._table(program, h.size - 1)
        _, log_evidence = self._absorb(program, h, table)
        self._account(program, int(h.sum()), span, dt)
        self._last_end = end
        self._maybe_regrid()
        return log_evidence

    def _account(self, program: PulseProgram, shots: int, span: float, dt: float) -> None:
        key = program.content_hash()
        old = self._programs.get(key, (program, 0))[1]
        self._programs.pop(key, None)                 # most recently used last
        self._programs[key] = (program, old + shots)
        self._fisher_new[key] = self._fisher_new.get(key, 0) + shots
        if len(self._programs) > MAX_PROGRAMS:
            self._fold_oldest_program()
        if self.drift_k2_per_s > 0.0:
            info = faded_information(self._drift_information, self.drift_k2_per_s, dt)
            self._drift_information = info + shots * self._fisher_per_shot(program, key)
        self._shots += shots
        self._batches += 1
        self._lab_used += span
        self._last_hash = key

    def _log_likelihood(self, h: np.ndarray, table: _Table) -> np.ndarray:
        used = np.flatnonzero(h)
        return h[used].astype(float) @ table.log_p[used]

    def _absorb(self, program: PulseProgram, h: np.ndarray, table: _Table
                ) -> Tuple[bool, float]:
        # Add the batch's log-likelihood. If the posterior is then too narrow for the grid,
        # evaluate the batch again, exactly, on a finer grid around it (the previous
        # posterior, which that grid resolved, interpolated onto it), until resolved.
        # Return (refined, the batch's log evidence on the grid that resolved it).
        prior_grid, prior_log_p = self._grid, self._log_p
        before, log_p = prior_log_p, prior_log_p + self._log_likelihood(h, table)
        self._log_p = log_p - log_p.max()
        refined = False
        for _ in range(20):
            if not self._too_coarse():
                break
            grid = self._ideal_grid()
            before = interpolate(prior_grid, prior_log_p, grid)
            fine, _ = self._table(program, h.size - 1, grid)
            log_p = before + self._log_likelihood(h, fine)
            self._set_grid(grid, log_p - log_p.max())
            refined = True
        return refined, _log_evidence(self._grid.w, before, log_p)

    # ------------------------------------------------------------------- grid
    def _clusters(self) -> List[Cluster]:
        """Return (low edge, high edge, points) of each cluster of probability."""
        self._memo()
        return self._clusters_memo

    def _memo(self) -> None:
        # The log density is replaced, never changed in place: what is derived from it is
        # memoised on its identity (the significance mask, the clusters, the coarse check).
        if self._clusters_of is not self._log_p:
            self._sig_memo = self._log_p > -LOG_TAIL
            self._coarse_memo = self._large_memo = None
            self._clusters_memo = find_clusters(self._grid, np.flatnonzero(self._sig_memo))
            self._clusters_of = self._log_p

    def _significant(self) -> np.ndarray:
        self._memo()
        return self._sig_memo

    def _ideal(self, extra_k: float = 0.0) -> Tuple[List[Tuple[float, float]], int]:
        return ideal_layout(self._clusters(), self.prior_low_k, self.prior_high_k,
                            self.grid_points, extra_k)

    def _ideal_grid(self, extra_k: float = 0.0) -> Grid:
        return Grid(*self._ideal(extra_k))

    def _too_coarse(self) -> bool:
        self._memo()
        if self._coarse_memo is None:
            self._coarse_memo = too_coarse(self._grid, self._clusters(), self._significant(),
                                           *self._ideal())
        return self._coarse_memo

    def _too_large(self) -> bool:
        self._memo()
        if self._large_memo is None:
            self._large_memo = too_large(self._grid, self._ideal()[1])
        return self._large_memo

    def _needs_regrid(self, extra_k: float = 0.0) -> bool:
        return self._too_coarse() or self._too_large() or touches_edge(
            self._grid, self._significant(), self.prior_low_k, self.prior_high_k, extra_k)

    def _maybe_regrid(self, extra_k: float = 0.0) -> bool:
        if not self._needs_regrid(extra_k):
            return False
        grid = self._ideal_grid(extra_k)
        log_p = interpolate(self._grid, self._log_p, grid)
        self._set_grid(grid, log_p - log_p.max())
        return True

    # ------------------------------------------------------------------ drift
    def _diffuse(self, dt: float) -> None:
        if self.drift_k2_per_s == 0.0 or dt <= 0.0:
            return
        sigma = math.sqrt(2.0 * self.drift_k2_per_s * dt)
        if sigma > self.prior_high_k - self.prior_low_k:
            # The walk has forgotten everything: back to the flat prior.
            self._set_grid(Grid([(self.prior_low_k, self.prior_high_k)], self.grid_points),
                           np.zeros(self.grid_points))
            return
        self._maybe_regrid(extra_k=7.0 * sigma)
        self._log_p = diffuse(self._grid, self._log_p, sigma)

    def _fisher_per_shot(self, program: PulseProgram, key: str) -> float:
        # The photon Fisher information per shot of ``program`` at the posterior mean, kept
        # until the mean moves by more than FISHER_REFRESH_SD posterior sd.
        mean, var = self._moments()
        sd = math.sqrt(max(var, 0.0))
        memo = self._fisher_memo.get(key)
        if memo is not None and abs(memo[0] - mean) <= FISHER_REFRESH_SD * sd:
            self._fisher_memo.move_to_end(key)
            return memo[1]
        fisher = self._fisher_at(program, mean)
        self._fisher_memo[key] = (mean, fisher)
        self._fisher_memo.move_to_end(key)
        while len(self._fisher_memo) > FISHER_MEMO_SIZE:
            self._fisher_memo.popitem(last=False)
        return fisher

    # ------------------------------------------------------------------- jump
    def _test_jump(self, suspected: bool, batch: Tuple[PulseProgram, np.ndarray, float, float],
                   log_evidence: float) -> float:
        # The jump hypothesis (:mod:`nv_core.inference.jump`): started at a suspected jump
        # (a filter from the prior replays the excursion's batches), fed every batch while
        # the excursion lasts; return its log Bayes factor (nan: no hypothesis under test).
        if self._hypothesis is None:
            if not suspected:
                return math.nan
            replay, no_jump = self._jumps.replay_batches()
            hypothesis = self._fresh()
            jump = sum(hypothesis._ingest(item) for item in replay)
            self._hypothesis = (hypothesis, self._jumps.side(), jump - no_jump)
        else:
            hypothesis, side, bayes = self._hypothesis
            if not self._jumps.in_excursion(side):
                self._hypothesis = None
                return math.nan
            self._hypothesis = (hypothesis, side,
                                bayes + hypothesis._ingest(batch) - log_evidence)
        return self._hypothesis[2]

    def _scan(self, batch: Tuple[PulseProgram, np.ndarray, float, float],
              log_evidence: float) -> Tuple[Optional['TemperatureFilter'], float]:
        # The scheduled jump hypotheses (:class:`~nv_core.inference.jump.JumpScan`): they
        # take the batches of short-tau programs (:meth:`_scan_takes`); while the posterior
        # is narrow a hypothesis starts at such a batch when its program differs from the
        # one before (a check block begins) or jump_scan_s of lab time have passed since the
        # last start. Return the hypothesis to adopt (a filter from the prior that replayed
        # the scan's batches since the start of the largest log Bayes factor, once that
        # reaches the widening factor) and that factor (None, nan: none under test).
        program, h, _, end = batch
        if self.jump_scan_s <= 0.0 or not self._scan_takes(program):
            return None, self._scan_bayes
        key = program.content_hash()
        last = self._scan_last
        start = (last is None or key != last[0] or end - last[1] >= self.jump_scan_s
                 or end < last[1]) and self._narrow()
        if start or last is None or key != last[0]:
            self._scan_last = (key, end if start or last is None else last[1])
        bayes = self._scan_state.add(self._scan_likelihood(program, h), log_evidence,
                                     batch, start)
        self._scan_bayes = bayes
        if not bayes >= self.jump_log_bayes_factor:
            return None, bayes
        hypothesis = self._fresh()
        for item in self._scan_state.locate(lambda item: self._scan_likelihood(*item[:2])):
            hypothesis._ingest(item)
        return hypothesis, bayes

    def _scan_likelihood(self, program: PulseProgram, h: np.ndarray) -> np.ndarray:
        # The batch's log-likelihood on the scan's grid (tables cached per program).
        key = program.content_hash()
        table = self._scan_tables.get(key)
        if table is None or table.log_p.shape[0] < h.size:
            table, _ = self._table(program, h.size - 1, self._scan_grid)
            if len(self._scan_tables) >= CACHE_PROGRAMS:
                self._scan_tables.pop(next(iter(self._scan_tables)))
            self._scan_tables[key] = table
        return self._log_likelihood(h, table)

    def _scan_takes(self, program: PulseProgram) -> bool:
        # Whether the scheduled hypotheses take the batches of ``program``: those whose
        # phase d tau (omega_q(T) - omega_q(T')) changes by at most SCAN_MAX_PHASE_RAD over
        # the prior (short-tau Ramsey: the check blocks, the first localisation stages).
        key = program.content_hash()
        takes = self._scan_memo.get(key)
        if takes is None:
            takes = program.interrogation_time_s * self._omega_span <= SCAN_MAX_PHASE_RAD
            if len(self._scan_memo) >= CACHE_PROGRAMS:
                self._scan_memo.pop(next(iter(self._scan_memo)))
            self._scan_memo[key] = takes
        return takes

    def _narrow(self) -> bool:
        # Whether the posterior sd is below SCAN_MAX_SD_FRACTION of the prior's width.
        var = self._moments()[1]
        return var < (SCAN_MAX_SD_FRACTION * (self.prior_high_k - self.prior_low_k)) ** 2

    def _fresh(self) -> 'TemperatureFilter':
        # A filter at the prior with this one's settings (and its memo of Fisher values).
        fresh = TemperatureFilter(
            self.prior_low_k, self.prior_high_k, grid_points=self.grid_points,
            drift_k2_per_s=self.drift_k2_per_s, credible_level=self.credible_level,
            params=self.params, jump_threshold=self.jump_threshold,
            jump_slack=self.jump_slack, jump_batches=self.jump_batches,
            jump_log_bayes_factor=self.jump_log_bayes_factor, jump_scan_s=self.jump_scan_s)
        fresh._fisher_memo = self._fisher_memo
        fresh._scan_memo = self._scan_memo
        fresh._scan_grid, fresh._scan_tables = self._scan_grid, self._scan_tables
        return fresh

    def _adopt(self, hypothesis: 'TemperatureFilter') -> None:
        # Widen: the jump hypothesis's posterior (the prior and the batches since the jump)
        # becomes the filter's, with a new jump check and no scheduled hypotheses.
        self.__dict__.update(hypothesis.__dict__)
        self._summary = None

    # ---------------------------------------------------------------- summary
    def summary(self) -> PosteriorSummary:
        """Return the summary of the current posterior (cached until the next update)."""
        if self._summary is None:
            self._summary = self._summarise()
        return self._summary

    def _summarise(self) -> PosteriorSummary:
        g = self._grid
        m = self._mass()
        mean, var = self._moments()
        tail = 0.5 * (1.0 - self.credible_level)
        low, high = quantile(g, m, tail), quantile(g, m, 1.0 - tail)
        outer = 0.5 * (1.0 - OUTER_LEVEL)
        modes, main = count_modes(g, m)
        if self.drift_k2_per_s > 0.0:
            fisher = self._drift_information
        else:
            fisher = self._static_fisher(mean, math.sqrt(var))
        crv = 1.0 / fisher if fisher > 0.0 else math.inf
        eff = crv / var if var > 0.0 and math.isfinite(crv) else 0.0
        return PosteriorSummary(
            mean_k=mean, std_k=math.sqrt(var), mode_k=mode(g, self._log_p), credible_low_k=low,
            credible_high_k=high, credible_level=self.credible_level, modes=modes,
            main_mode_probability=main, shots_used=self._shots, batches_used=self._batches,
            lab_time_used_s=self._lab_used, fisher_information_k2=fisher,
            cramer_rao_variance_k2=crv, posterior_variance_k2=var, efficiency=eff,
            content_hash=self._last_hash, outer_low_k=quantile(g, m, outer),
            outer_high_k=quantile(g, m, 1.0 - outer))

    def _fold_oldest_program(self) -> None:
        # Bounded memory over hours of retunes and check blocks (a new program each): the
        # least recently used program's shots are counted once more at the posterior mean
        # of now, and the program dropped.
        key, (program, shots) = next(iter(self._programs.items()))
        del self._programs[key]
        self._fisher_new.pop(key, None)
        self._fisher_folded += shots * self._fisher_at(program, self._moments()[0])
        self._fisher_cache = None

    def _static_fisher(self, mean: float, sd: float) -> float:
        # Without drift: J = sum over the programs used of shots x photon Fisher information
        # per shot at the posterior mean, evaluated again for every program when the mean
        # has moved by more than FISHER_REFRESH_SD posterior sd since the last evaluation;
        # in between the shots added since are counted at that evaluation's mean (the cost of
        # a summary would otherwise grow with the number of programs used: one propagation
        # each, and a long run uses hundreds: retunes, check blocks); beyond MAX_PROGRAMS the
        # least recently used are folded in at the mean of their folding.
        cache = self._fisher_cache
        if cache is None or not abs(mean - cache[0]) <= FISHER_REFRESH_SD * sd:
            per = {key: self._fisher_at(program, mean)
                   for key, (program, _) in self._programs.items()}
            total = sum(shots * per[key] for key, (_, shots) in self._programs.items())
            self._fisher_cache = [mean, per, total]
        else:
            per = cache[1]
            for key, shots in self._fisher_new.items():
                if key not in per:
                    per[key] = self._fisher_at(self._programs[key][0], cache[0])
                cache[2] += shots * per[key]
        self._fisher_new = {}
        return self._fisher_folded + self._fisher_cache[2]

    def _fisher_at(self, program: PulseProgram, temperature_k: float) -> float:
        res = response(program, temperature_k, self.params)
        return float(fisher_photon_exact(np.clip(res.z, -1.0, 1.0), res.dz_dt_per_k,
                                         self.params))


def _log_evidence(w: np.ndarray, before: np.ndarray, after: np.ndarray) -> float:
    """Return log(sum_i w_i e^after_i / sum_i w_i e^before_i): a batch's log evidence."""
    log_w = np.log(w)
    return log_sum_exp(after + log_w) - log_sum_exp(before + log_w)
