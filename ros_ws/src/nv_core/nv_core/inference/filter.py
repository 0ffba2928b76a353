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

Representation
--------------
The posterior density is held as its logarithm on a set of grid points: one or more uniform
segments (cell-centred points, each point the mass of its cell). The response is periodic in
T, so the posterior can have several separated modes; each cluster of probability gets a
segment of its own. After every batch the grid is checked: where the posterior has become
narrow compared with the spacing (a cluster on fewer than 24 points, or the ideal grid, every
cluster padded by half its width on each side, more than 2.5x finer), the batch that made it
so is evaluated again, exactly, on the finer grid (the previous posterior, which the old grid
resolved, interpolated onto it by a cubic spline of log p), as often as needed: a batch of any
size is resolved. Where the posterior touches the end of a segment (it moved or widened), the
grid is rebuilt around the clusters and the log density interpolated onto it (a cubic spline
of the resolved log p on each old segment). So the resolution never limits the accuracy; a
grid change costs one propagation per program at its next batch.

Drift
-----
Between batches the posterior diffuses as a random walk of diffusion constant D
(``drift_k2_per_s``, the backend's convention): Var grows by 2 D dt over dt seconds of lab
time (from the end of the previous batch to the end of this one). For a truth that ramps at
r K/s and a program of Fisher information rate I (1/(K^2 s), ``info_per_second`` of the
diagnostics), a Kalman analysis of the random-walk model gives the steady posterior variance
P = sqrt(2D / I) and the lag r / sqrt(2 D I); the lag is at most half a posterior standard
deviation (the truth then stays inside the 95 % interval in ~93 % of the updates) for
D >= (2 r)^(4/3) I^(-1/3) / 2 (:func:`recommended_drift_k2_per_s`). D = 0 (the default) is
the constant-temperature model, whose posterior is the exact Bayes posterior of all the data.

With drift the information of old batches fades, and the bound the posterior is compared with
(``fisher_information_k2``, ``cramer_rao_variance_k2``, ``efficiency`` of the summary) is that of
the random-walk model: the posterior Cramér-Rao recursion J_k = J_{k-1} / (1 + 2 D dt_k J_{k-1})
+ n_k F_k (Tichavský, Muravchik and Nehorai, IEEE Trans. Signal Process. 46, 1386 (1998), for a
random walk observed through batches of n_k shots of photon Fisher information F_k per shot),
F_k evaluated at the posterior mean when the batch enters (again only when the mean has moved
by more than :data:`FISHER_REFRESH_SD` posterior standard deviations since the program's last
evaluation). At a fixed program and dt it converges to J = n F / 2 + sqrt((n F / 2)^2
+ n F / (2 D dt)), the steady Kalman information. With D = 0 the bound is the sum over every
batch of n_k F_k at the current mean.

Jumps
-----
Before each batch enters, its total photon count S is compared with the posterior predictive
distribution (mean and variance of S under the current posterior; per shot the count has
mean n̄(z) and variance n̄(z) + p0 p1 (n0 - n1)^2): Z = (S - E S) / sd S. A two-sided CUSUM
of Z (C+ = max(0, C+ + Z - k), C- = max(0, C- - Z - k), k = ``jump_slack`` = 0.5) flags the
batch when C+ or C- exceeds ``jump_threshold`` (h = 10: one false alarm per ~10^5 batches of
unchanged temperature) and accumulates small persistent deviations, so a step too small to
see in one batch is still detected. After ``jump_batches`` (2) consecutive flagged batches
the filter widens back to its prior and replays the batches of the CUSUM excursion that
crossed the threshold (since that side was last zero; at most :data:`REPLAY_BATCHES`) from the
most likely time of the jump on (the start j maximising sum_{i>=j} Z_i / sqrt(n - j)), so the
new temperature is picked up from the evidence that revealed it. A step whose mean shift per
batch is s (in units of the batch's predictive sd) is flagged after about (h + 1.2) / (s - k)
batches (the CUSUM's delay), plus ``jump_batches`` - 1.
"""

from collections import deque, OrderedDict
from dataclasses import asdict, dataclass
import math
import numbers
from typing import Deque, Dict, List, Optional, Tuple

import numpy as np
from nv_core.checks import option_error, real_number
from nv_core.errors import FieldError, HistogramError, OptionError, ProgramError
from nv_core.parameters import DEFAULT_PARAMETERS, NVParameters
from nv_core.photons import (fisher_photon_exact, log_count_probabilities, mean_photons,
                             photon_cutoff, validate_histogram)
from nv_core.programs import PulseProgram
from nv_core.response import response
from scipy.interpolate import CubicSpline
from scipy.signal import fftconvolve

#: Log-density range below the maximum that counts as probability (e^-25 ~ 1e-11).
LOG_TAIL = 25.0
#: Floor of the log density under a regrid's spline (far below LOG_TAIL: no probability).
SPLINE_FLOOR = 60.0
#: Log density of points that carry no probability (exp underflows to exactly 0).
LOG_FLOOR = -1.0e4
#: Fewest points of a segment.
MIN_SEGMENT_POINTS = 64
#: A cluster of probability narrower than this many points is not resolved.
MIN_RESOLVED_POINTS = 24
#: Most points of a grid, in units of ``grid_points`` (many narrow modes in one segment).
MAX_GRID_FACTOR = 16
#: Regrid when the grid is coarser than the ideal grid by more than this factor.
COARSE_FACTOR = 2.5
#: Cells from a segment end within which probability triggers a regrid.
EDGE_CELLS = 2
#: Most batches kept for the replay after a jump.
REPLAY_BATCHES = 256
#: With drift: a program's Fisher information is evaluated again at the posterior mean when the
#: mean has moved by more than this many posterior standard deviations.
FISHER_REFRESH_SD = 0.25
#: With drift: most programs whose Fisher information is kept (least recently used dropped).
FISHER_MEMO_SIZE = 64
#: Most programs whose likelihood tables are cached per grid.
CACHE_PROGRAMS = 32
#: Default number of grid points.
DEFAULT_GRID_POINTS = 1024
#: HPD level whose connected components are the modes of the posterior.
MODE_LEVEL = 0.999


def recommended_drift_k2_per_s(ramp_k_per_s: float, info_per_second_k2_s: float) -> float:
    """
    Return the diffusion constant D [K^2/s] that tracks a ramp of r K/s with lag <= sd / 2.

    D = (2 |r|)^(4/3) I^(-1/3) / 2 for a program of Fisher information rate I [1/(K^2 s)]
    (module docstring, *Drift*).
    """
    r = abs(_real('ramp_k_per_s', ramp_k_per_s))
    info = _real('info_per_second_k2_s', info_per_second_k2_s)
    if not info > 0.0:
        raise OptionError(f'info_per_second_k2_s: expected > 0, got {info!r}')
    return 0.5 * (2.0 * r) ** (4.0 / 3.0) * info ** (-1.0 / 3.0)


def _real(name: str, value) -> float:
    return real_number(name, value, option_error)


@dataclass(frozen=True)
class PosteriorSummary:
    """What the posterior says about the temperature (every figure of the full posterior)."""

    mean_k: float
    std_k: float
    mode_k: float
    credible_low_k: float
    credible_high_k: float
    credible_level: float
    modes: int
    main_mode_probability: float
    shots_used: int
    batches_used: int
    lab_time_used_s: float
    fisher_information_k2: float
    cramer_rao_variance_k2: float
    posterior_variance_k2: float
    efficiency: float
    content_hash: str

    def as_dict(self) -> Dict[str, object]:
        """Return the fields as a plain dict (JSON-able)."""
        return asdict(self)


@dataclass(frozen=True)
class UpdateReport:
    """What one batch did to the filter."""

    shots: int
    predictive_z: float
    flagged: bool
    widened: bool
    regridded: bool
    cache_hit: bool


class _Grid:
    """Uniform segments of cell-centred points; ``x`` sorted, ``w`` the cell widths."""

    def __init__(self, intervals: List[Tuple[float, float]], points: int) -> None:
        total = sum(b - a for a, b in intervals)
        xs, ws, bounds = [], [], []
        start = 0
        for a, b in intervals:
            n = max(MIN_SEGMENT_POINTS, int(round(points * (b - a) / total)))
            h = (b - a) / n
            xs.append(a + h * (np.arange(n) + 0.5))
            ws.append(np.full(n, h))
            bounds.append((start, start + n, a, b, h))
            start += n
        self.x = np.concatenate(xs)
        self.w = np.concatenate(ws)
        self.segments = tuple(bounds)     # (first index, end index, low, high, spacing)
        self.segments_ends = tuple(end for _, end, _, _, _ in bounds)
        self.left = self.x - 0.5 * self.w
        self.right = self.x + 0.5 * self.w


@dataclass
class _Table:
    log_p: np.ndarray           # log P(k | z(T_i)), shape (k_max + 1, N)
    mean_count: np.ndarray      # n̄(z(T_i)) per shot
    var_count: np.ndarray       # variance of the count per shot at T_i


class TemperatureFilter:
    """
    Bayesian filter over the temperature of the sensor (see the module docstring).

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
        CUSUM threshold h, slack k, and flagged batches before widening (module docstring).

    """

    def __init__(self, prior_low_k: float = 295.0, prior_high_k: float = 315.0, *,
                 grid_points: int = DEFAULT_GRID_POINTS, drift_k2_per_s: float = 0.0,
                 credible_level: float = 0.95, params: NVParameters = DEFAULT_PARAMETERS,
                 jump_threshold: float = 10.0, jump_slack: float = 0.5,
                 jump_batches: int = 2) -> None:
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
        self.prior_low_k, self.prior_high_k = low, high
        self.grid_points = int(grid_points)
        self.drift_k2_per_s = drift
        self.credible_level = level
        self.params = params
        self.jump_threshold, self.jump_slack = threshold, slack
        self.jump_batches = int(jump_batches)
        self._k_cut = photon_cutoff(params)
        #: Per program (content hash): (temperature [K], photon Fisher information per shot).
        self._fisher_memo: 'OrderedDict[str, Tuple[float, float]]' = OrderedDict()
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Go back to the prior: no data, the grid over the prior range."""
        self._set_grid(_Grid([(self.prior_low_k, self.prior_high_k)], self.grid_points),
                       np.zeros(self.grid_points))
        self._shots = 0
        self._batches = 0
        self._lab_used = 0.0
        self._last_end: Optional[float] = None
        self._programs: Dict[str, Tuple[PulseProgram, int]] = {}
        self._drift_information = 0.0
        self._last_hash = ''
        self._cusum = [0.0, 0.0]
        self._excursion = [0, 0]
        self._seen = 0
        self._flagged_run = 0
        self._replay: Deque[Tuple[int, float, PulseProgram, np.ndarray, float, float]] = deque(
            maxlen=REPLAY_BATCHES)
        self._summary: Optional[PosteriorSummary] = None

    def _set_grid(self, grid: _Grid, log_p: np.ndarray) -> None:
        self._grid = grid
        self._log_p = log_p
        self._tables: Dict[str, _Table] = {}
        self._clusters_of: Optional[np.ndarray] = None
        self._clusters_memo: List[Tuple[float, float, int]] = []
        self._sig_memo = np.zeros(0, dtype=bool)
        self._coarse_memo: Optional[bool] = None

    @property
    def grid(self) -> np.ndarray:
        """Return the grid points [K] (a copy)."""
        return self._grid.x.copy()

    @property
    def fisher_information_k2(self) -> float:
        """
        Return the information of the bound [1/K^2] (the efficiency's Cramér-Rao variance).

        Without drift: the sum over the batches used of shots x photon Fisher information at
        the posterior mean; with drift: the random-walk recursion of the module docstring.
        """
        return self.summary().fisher_information_k2

    def masses(self) -> Tuple[np.ndarray, np.ndarray]:
        """Return the grid points [K] and the normalised probability of each cell."""
        return self._grid.x.copy(), self._mass()

    def _mass(self) -> np.ndarray:
        m = np.exp(self._log_p - self._log_p.max()) * self._grid.w
        return m / m.sum()

    # ----------------------------------------------------------------- tables
    def _table(self, program: PulseProgram, k_max: int, grid: Optional[_Grid] = None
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
        self._summary = None
        self._diffuse(dt)
        table, hit = self._table(program, h.size - 1)
        z_score = self._predictive_z(h, table)
        flagged = self._cusum_step(z_score)
        self._replay.append((self._seen, z_score, program, h, float(span), end))
        self._seen += 1
        regridded = self._absorb(program, h, table)
        self._account(program, shots, float(span), dt)
        self._last_end = end
        widened = False
        if flagged:
            self._flagged_run += 1
            if self._flagged_run >= self.jump_batches:
                self._widen()
                widened = regridded = True
        else:
            self._flagged_run = 0
        regridded = self._maybe_regrid() or regridded
        return UpdateReport(shots=shots, predictive_z=z_score, flagged=flagged,
                            widened=widened, regridded=regridded, cache_hit=hit)

    def _account(self, program: PulseProgram, shots: int, span: float, dt: float) -> None:
        key = program.content_hash()
        old = self._programs.get(key, (program, 0))[1]
        self._programs[key] = (program, old + shots)
        if self.drift_k2_per_s > 0.0:
            info = self._drift_information
            if dt > 0.0:
                info /= 1.0 + 2.0 * self.drift_k2_per_s * dt * info
            self._drift_information = info + shots * self._fisher_per_shot(program, key)
        self._shots += shots
        self._batches += 1
        self._lab_used += span
        self._last_hash = key

    def _predictive_z(self, h: np.ndarray, table: _Table) -> float:
        shots = float(h.sum())
        photons = float(np.dot(np.arange(h.size, dtype=float), h))
        q = self._mass()
        m = shots * table.mean_count
        mean = float(np.dot(q, m))
        var = float(np.dot(q, shots * table.var_count) + np.dot(q, (m - mean) ** 2))
        return (photons - mean) / math.sqrt(var) if var > 0.0 else 0.0

    def _cusum_step(self, z_score: float) -> bool:
        # Two one-sided CUSUMs; each remembers the batch where its current excursion began
        # (the batch after it was last zero), the evidence replayed after a jump.
        k = self.jump_slack
        up = max(0.0, self._cusum[0] + z_score - k)
        down = max(0.0, self._cusum[1] - z_score - k)
        self._cusum = [up, down]
        for side, value in enumerate((up, down)):
            if value == 0.0:
                self._excursion[side] = self._seen + 1
        return max(up, down) > self.jump_threshold

    def _log_likelihood(self, h: np.ndarray, table: _Table) -> np.ndarray:
        used = np.flatnonzero(h)
        return h[used].astype(float) @ table.log_p[used]

    def _absorb(self, program: PulseProgram, h: np.ndarray, table: _Table) -> bool:
        # Add the batch's log-likelihood. If the posterior is then too narrow for the grid,
        # evaluate the batch again, exactly, on a finer grid around it (the previous
        # posterior, which that grid resolved, interpolated onto it), until resolved.
        prior_grid, prior_log_p = self._grid, self._log_p
        log_p = prior_log_p + self._log_likelihood(h, table)
        self._log_p = log_p - log_p.max()
        refined = False
        for _ in range(20):
            if not self._too_coarse():
                break
            grid = self._ideal_grid()
            log_p = self._interpolate(prior_grid, prior_log_p, grid)
            fine, _ = self._table(program, h.size - 1, grid)
            log_p = log_p + self._log_likelihood(h, fine)
            self._set_grid(grid, log_p - log_p.max())
            refined = True
        return refined

    # ------------------------------------------------------------------- grid
    def _clusters(self) -> List[Tuple[float, float, int]]:
        """Return (low edge, high edge, points) of each cluster of probability."""
        # The log density is replaced, never changed in place: memoise on its identity.
        self._memo()
        return self._clusters_memo

    def _memo(self) -> None:
        # The log density is replaced, never changed in place: what is derived from it is
        # memoised on its identity (the significance mask, the clusters, the coarse check).
        if self._clusters_of is not self._log_p:
            self._sig_memo = self._log_p > -LOG_TAIL
            self._coarse_memo = None
            self._clusters_memo = self._find_clusters(np.flatnonzero(self._sig_memo))
            self._clusters_of = self._log_p

    def _significant(self) -> np.ndarray:
        self._memo()
        return self._sig_memo

    def _find_clusters(self, sig: np.ndarray) -> List[Tuple[float, float, int]]:
        g = self._grid
        # Split where consecutive significant points are not neighbours on the grid (points
        # of two segments are never neighbours: a segment end is a cluster end).
        cut = np.flatnonzero(np.diff(sig) > 1)
        ends = [int(e) for e in g.segments_ends]
        first = np.concatenate(([sig[0]], sig[cut + 1]))
        last = np.concatenate((sig[cut], [sig[-1]]))
        if len(ends) > 1:
            # A run across a segment boundary is two clusters.
            extra_first, extra_last = [], []
            for e in ends[:-1]:
                inside = (first < e) & (last >= e)
                if inside.any():
                    extra_last.append(e - 1)
                    extra_first.append(e)
            if extra_first:
                first = np.sort(np.concatenate((first, extra_first))).astype(int)
                last = np.sort(np.concatenate((last, extra_last))).astype(int)
        return [(float(g.left[a]), float(g.right[b]), int(b - a + 1))
                for a, b in zip(first, last)]

    def _merge(self, intervals) -> List[Tuple[float, float]]:
        lo, hi = self.prior_low_k, self.prior_high_k
        clipped = sorted((max(lo, a), min(hi, b)) for a, b in intervals)
        merged: List[List[float]] = []
        for a, b in clipped:
            if merged and a <= merged[-1][1]:
                merged[-1][1] = max(merged[-1][1], b)
            else:
                merged.append([a, b])
        return [(a, b) for a, b in merged if b > a]

    def _ideal(self, extra_k: float = 0.0) -> Tuple[List[Tuple[float, float]], int]:
        # Every cluster padded by half its width (plus extra_k), merged where they overlap,
        # on grid_points points, or more (up to MAX_GRID_FACTOR x) where many narrow
        # clusters share one segment and each needs 2 x MIN_RESOLVED_POINTS points.
        clusters = self._clusters()
        intervals = self._merge([(a - 0.5 * (b - a) - extra_k, b + 0.5 * (b - a) + extra_k)
                                 for a, b, _ in clusters])
        total = sum(b - a for a, b in intervals)
        # A cluster cut by the prior's bound is narrow because it is cut, not sharp: it sets
        # the resolution only if every cluster is cut.
        inner = [b - a for a, b, _ in clusters
                 if a > self.prior_low_k and b < self.prior_high_k]
        narrowest = min(inner or [b - a for a, b, _ in clusters])
        needed = total * 2 * MIN_RESOLVED_POINTS / max(narrowest, 1e-300)
        points = int(min(max(self.grid_points, needed), MAX_GRID_FACTOR * self.grid_points))
        return intervals, points

    def _ideal_grid(self, extra_k: float = 0.0) -> _Grid:
        return _Grid(*self._ideal(extra_k))

    def _too_coarse(self) -> bool:
        self._memo()
        if self._coarse_memo is None:
            self._coarse_memo = self._check_coarse()
        return self._coarse_memo

    def _check_coarse(self) -> bool:
        # A cluster on fewer than MIN_RESOLVED_POINTS points, or a segment holding probability
        # more than COARSE_FACTOR x coarser than the ideal grid.
        intervals, points = self._ideal()
        ideal_h = sum(b - a for a, b in intervals) / points
        if any(n < MIN_RESOLVED_POINTS and b - a > 1.5 * MIN_RESOLVED_POINTS * ideal_h
               for a, b, n in self._clusters()):
            return True
        sig = self._significant()
        return any(h > COARSE_FACTOR * ideal_h and sig[first:end].any()
                   for first, end, _, _, h in self._grid.segments)

    def _needs_regrid(self, extra_k: float = 0.0) -> bool:
        if self._too_coarse():
            return True
        sig = self._significant()
        for first, end, low, high, h in self._grid.segments:
            seg = sig[first:end]
            reach = min(seg.size, max(EDGE_CELLS, int(math.ceil(extra_k / h))))
            if (low > self.prior_low_k and seg[:reach].any()) or (
                    high < self.prior_high_k and seg[-reach:].any()):
                return True
        return False

    def _interpolate(self, grid: _Grid, log_p: np.ndarray, new: _Grid) -> np.ndarray:
        # A cubic spline of log p on each old segment (log p is smooth: near-quadratic at a
        # mode, so the error is O(h^4)); log p is floored at -SPLINE_FLOOR first, so that the
        # spline does not ring at the edge of a region without probability. Outside the old
        # segments (gaps, beyond the ends) the old grid had no probability.
        floored = np.maximum(log_p - log_p.max(), -SPLINE_FLOOR)
        out = np.full(new.x.size, -SPLINE_FLOOR)
        for first, end, low, high, _ in grid.segments:
            x, y = grid.x[first:end], floored[first:end]
            inside = (new.x >= x[0]) & (new.x <= x[-1])
            if inside.any():
                out[inside] = CubicSpline(x, y)(new.x[inside])
            edge = ((new.x >= low) & (new.x < x[0])) | ((new.x > x[-1]) & (new.x <= high))
            out[edge] = np.interp(new.x[edge], x, y)
        return np.clip(out, -SPLINE_FLOOR, 0.0)

    def _maybe_regrid(self, extra_k: float = 0.0) -> bool:
        if not self._needs_regrid(extra_k):
            return False
        grid = self._ideal_grid(extra_k)
        log_p = self._interpolate(self._grid, self._log_p, grid)
        self._set_grid(grid, log_p - log_p.max())
        return True

    # ------------------------------------------------------------------ drift
    def _diffuse(self, dt: float) -> None:
        if self.drift_k2_per_s == 0.0 or dt <= 0.0:
            return
        sigma = math.sqrt(2.0 * self.drift_k2_per_s * dt)
        if sigma > self.prior_high_k - self.prior_low_k:
            # The walk has forgotten everything: back to the flat prior.
            self._set_grid(_Grid([(self.prior_low_k, self.prior_high_k)], self.grid_points),
                           np.zeros(self.grid_points))
            return
        self._maybe_regrid(extra_k=7.0 * sigma)
        g = self._grid
        p = np.exp(self._log_p - self._log_p.max())
        out = np.empty_like(p)
        for first, end, _, _, h in g.segments:
            seg = p[first:end]
            r = sigma / h
            if r <= 0.7:
                a = 0.5 * r * r          # 3-point kernel of variance exactly sigma^2
                conv = (1.0 - 2.0 * a) * seg
                conv[1:] += a * seg[:-1]
                conv[:-1] += a * seg[1:]
            else:
                half = int(math.ceil(6.0 * r))
                kern = np.exp(-0.5 * (np.arange(-half, half + 1) / r) ** 2)
                kern /= kern.sum()
                if kern.size > 64:
                    conv = fftconvolve(seg, kern, mode='full')[half:half + seg.size]
                else:
                    conv = np.convolve(seg, kern, mode='full')[half:half + seg.size]
            out[first:end] = conv
        with np.errstate(divide='ignore'):
            log_p = np.log(np.maximum(out, 0.0))
        log_p = np.maximum(log_p, LOG_FLOOR)
        self._log_p = log_p - log_p.max()

    def _fisher_per_shot(self, program: PulseProgram, key: str) -> float:
        # The photon Fisher information per shot of ``program`` at the posterior mean, kept
        # until the mean moves by more than FISHER_REFRESH_SD posterior sd.
        m = self._mass()
        mean = float(np.dot(m, self._grid.x))
        sd = math.sqrt(max(float(np.dot(m, (self._grid.x - mean) ** 2)), 0.0))
        memo = self._fisher_memo.get(key)
        if memo is not None and abs(memo[0] - mean) <= FISHER_REFRESH_SD * sd:
            self._fisher_memo.move_to_end(key)
            return memo[1]
        res = response(program, mean, self.params)
        fisher = float(fisher_photon_exact(np.clip(res.z, -1.0, 1.0), res.dz_dt_per_k,
                                           self.params))
        self._fisher_memo[key] = (mean, fisher)
        self._fisher_memo.move_to_end(key)
        while len(self._fisher_memo) > FISHER_MEMO_SIZE:
            self._fisher_memo.popitem(last=False)
        return fisher

    # ------------------------------------------------------------------- jump
    def _widen(self) -> None:
        # Back to the prior, then the batches of the excursion that revealed the jump.
        # The jump is placed where the excursion's evidence is strongest: the start j that
        # maximises sign x sum_{i >= j} Z_i / sqrt(n - j) (the likelihood-ratio estimate of the
        # time of a mean shift), so that batches from before the jump are not replayed.
        side = 0 if self._cusum[0] >= self._cusum[1] else 1
        sign = 1.0 if side == 0 else -1.0
        replay = [item for item in self._replay if item[0] >= self._excursion[side]]
        if replay:
            tail = np.cumsum([sign * item[1] for item in replay][::-1])[::-1]
            score = tail / np.sqrt(np.arange(len(replay), 0, -1))
            replay = replay[int(np.argmax(score)):]
        self.reset()
        for _, _, program, h, span, end in replay:
            self._summary = None
            dt = 0.0 if self._last_end is None else max(0.0, end - self._last_end)
            self._diffuse(dt)
            table, _ = self._table(program, h.size - 1)
            self._absorb(program, h, table)
            self._account(program, int(h.sum()), span, dt)
            self._last_end = end
            self._maybe_regrid()

    # ---------------------------------------------------------------- summary
    def summary(self) -> PosteriorSummary:
        """Return the summary of the current posterior (cached until the next update)."""
        if self._summary is None:
            self._summary = self._summarise()
        return self._summary

    def _summarise(self) -> PosteriorSummary:
        g = self._grid
        m = self._mass()
        mean = float(np.dot(m, g.x))
        var = float(np.dot(m, (g.x - mean) ** 2))
        tail = 0.5 * (1.0 - self.credible_level)
        low, high = self._quantile(m, tail), self._quantile(m, 1.0 - tail)
        modes, main = self._modes(m)
        if self.drift_k2_per_s > 0.0:
            fisher = self._drift_information
        else:
            fisher = 0.0
            for program, shots in self._programs.values():
                res = response(program, mean, self.params)
                fisher += shots * float(fisher_photon_exact(np.clip(res.z, -1.0, 1.0),
                                                            res.dz_dt_per_k, self.params))
        crv = 1.0 / fisher if fisher > 0.0 else math.inf
        eff = crv / var if var > 0.0 and math.isfinite(crv) else 0.0
        return PosteriorSummary(
            mean_k=mean, std_k=math.sqrt(var), mode_k=self._mode(), credible_low_k=low,
            credible_high_k=high, credible_level=self.credible_level, modes=modes,
            main_mode_probability=main, shots_used=self._shots, batches_used=self._batches,
            lab_time_used_s=self._lab_used, fisher_information_k2=fisher,
            cramer_rao_variance_k2=crv, posterior_variance_k2=var, efficiency=eff,
            content_hash=self._last_hash)

    def _quantile(self, m: np.ndarray, q: float) -> float:
        g = self._grid
        cdf = np.cumsum(m)
        i = int(np.searchsorted(cdf, q * cdf[-1]))
        i = min(i, m.size - 1)
        before = cdf[i] - m[i]
        frac = (q * cdf[-1] - before) / m[i] if m[i] > 0.0 else 0.5
        return float(g.left[i] + min(max(frac, 0.0), 1.0) * g.w[i])

    def _mode(self) -> float:
        g, lp = self._grid, self._log_p
        i = int(np.argmax(lp))
        for first, end, _, _, h in g.segments:
            if first < i < end - 1:
                a, b, c = lp[i - 1], lp[i], lp[i + 1]
                curv = a - 2.0 * b + c
                if curv < 0.0:
                    return float(g.x[i] + 0.5 * h * (a - c) / curv)
        return float(g.x[i])

    def _modes(self, m: np.ndarray) -> Tuple[int, float]:
        # Modes: connected components of the highest-density region of mass MODE_LEVEL;
        # each mode owns the cells up to the least dense cell between it and the next.
        g = self._grid
        density = m / g.w
        order = np.argsort(density)[::-1]
        cum = np.cumsum(m[order])
        inside = np.zeros(m.size, dtype=bool)
        inside[order[:int(np.searchsorted(cum, MODE_LEVEL * cum[-1])) + 1]] = True
        idx = np.flatnonzero(inside)
        breaks = np.flatnonzero(np.diff(idx) > 1) + 1
        runs = np.split(idx, breaks)
        cuts = [0]
        for left, right in zip(runs, runs[1:]):
            between = np.arange(left[-1], right[0] + 1)
            cuts.append(int(between[np.argmin(density[between])]))
        cuts.append(m.size)
        probs = [float(m[a:b].sum()) for a, b in zip(cuts, cuts[1:])]
        return len(runs), max(probs)
