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
The adaptive grid of the temperature filter: where the posterior density is held.

Representation
--------------
The posterior density is held as its logarithm on a set of grid points: one or more uniform
segments (cell-centred points, each point the mass of its cell: m_i = p(x_i) w_i / sum_j p(x_j)
w_j, w_i the cell width). The response is periodic in T, so the posterior can have several
separated modes; each cluster of probability (a run of neighbouring points with
log p > max log p - :data:`LOG_TAIL`) gets a segment of its own. After every batch the grid
is checked: where the posterior has become narrow compared with the spacing (a cluster on
fewer than 24 points, or the ideal grid, every cluster [a, b] padded by (b - a) / 2 on each
side, more than 2.5x finer), the batch that made it so is evaluated again, exactly, on the
finer grid (the previous posterior, which the old grid resolved, interpolated onto it by a
cubic spline of log p), as often as needed: a batch of any size is resolved. Where the
posterior touches the end of a segment (it moved or widened), or the grid holds more than
:data:`OVERSIZE_FACTOR` x the ideal grid's points (it was enlarged for a narrow cluster that
has gone since), the grid is rebuilt around the clusters and the log density interpolated onto
it (a cubic spline of the resolved log p on
each old segment). So the resolution never limits the accuracy; a grid change costs one
propagation per program at its next batch.

The ideal grid spreads N = max(``grid_points``, L 2 x :data:`MIN_RESOLVED_POINTS` / w_min)
points (at most :data:`MAX_GRID_FACTOR` ``grid_points``) over the padded clusters of total
length L, w_min the narrowest cluster not cut by the prior's bounds; a segment of length l
gets max(:data:`MIN_SEGMENT_POINTS`, round(N l / L)) points.
"""

import math
from typing import List, Sequence, Tuple

import numpy as np
from scipy.interpolate import CubicSpline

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
#: Regrid when the grid has more points than the ideal grid by more than this factor (a grid
#: enlarged for a narrow cluster that has gone since).
OVERSIZE_FACTOR = 2.5
#: Cells from a segment end within which probability triggers a regrid.
EDGE_CELLS = 2

#: (low edge [K], high edge [K], points) of a cluster of probability.
Cluster = Tuple[float, float, int]


class Grid:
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


def cell_masses(grid: Grid, log_p: np.ndarray) -> np.ndarray:
    """Return the normalised probability m_i = p_i w_i / sum_j p_j w_j of each cell."""
    m = np.exp(log_p - log_p.max()) * grid.w
    return m / m.sum()


def find_clusters(grid: Grid, sig: np.ndarray) -> List[Cluster]:
    """Return the clusters of the significant points ``sig`` (sorted indices) of ``grid``."""
    # Split where consecutive significant points are not neighbours on the grid (points
    # of two segments are never neighbours: a segment end is a cluster end).
    cut = np.flatnonzero(np.diff(sig) > 1)
    ends = [int(e) for e in grid.segments_ends]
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
    return [(float(grid.left[a]), float(grid.right[b]), int(b - a + 1))
            for a, b in zip(first, last)]


def merge_intervals(intervals, low_k: float, high_k: float) -> List[Tuple[float, float]]:
    """Return ``intervals`` clipped into [low_k, high_k], merged where they overlap, sorted."""
    clipped = sorted((max(low_k, a), min(high_k, b)) for a, b in intervals)
    merged: List[List[float]] = []
    for a, b in clipped:
        if merged and a <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], b)
        else:
            merged.append([a, b])
    return [(a, b) for a, b in merged if b > a]


def ideal_layout(clusters: Sequence[Cluster], low_k: float, high_k: float, grid_points: int,
                 extra_k: float = 0.0) -> Tuple[List[Tuple[float, float]], int]:
    """
    Return the intervals and the number of points of the ideal grid (module docstring).

    Every cluster padded by half its width (plus ``extra_k``), merged where they overlap, on
    ``grid_points`` points, or more (up to :data:`MAX_GRID_FACTOR` x) where many narrow
    clusters share one segment and each needs 2 x :data:`MIN_RESOLVED_POINTS` points.
    """
    intervals = merge_intervals([(a - 0.5 * (b - a) - extra_k, b + 0.5 * (b - a) + extra_k)
                                 for a, b, _ in clusters], low_k, high_k)
    total = sum(b - a for a, b in intervals)
    # A cluster cut by the prior's bound is narrow because it is cut, not sharp: it sets
    # the resolution only if every cluster is cut.
    inner = [b - a for a, b, _ in clusters if a > low_k and b < high_k]
    narrowest = min(inner or [b - a for a, b, _ in clusters])
    needed = total * 2 * MIN_RESOLVED_POINTS / max(narrowest, 1e-300)
    points = int(min(max(grid_points, needed), MAX_GRID_FACTOR * grid_points))
    return intervals, points


def too_coarse(grid: Grid, clusters: Sequence[Cluster], sig: np.ndarray,
               intervals: Sequence[Tuple[float, float]], points: int) -> bool:
    """
    Return whether ``grid`` does not resolve the posterior of the ideal layout.

    True for a cluster on fewer than :data:`MIN_RESOLVED_POINTS` points, or a segment holding
    probability (``sig``, a mask) more than :data:`COARSE_FACTOR` x coarser than the ideal
    grid of ``intervals`` on ``points`` points.
    """
    ideal_h = sum(b - a for a, b in intervals) / points
    if any(n < MIN_RESOLVED_POINTS and b - a > 1.5 * MIN_RESOLVED_POINTS * ideal_h
           for a, b, n in clusters):
        return True
    return any(h > COARSE_FACTOR * ideal_h and sig[first:end].any()
               for first, end, _, _, h in grid.segments)


def too_large(grid: Grid, points: int) -> bool:
    """
    Return whether ``grid`` holds more than :data:`OVERSIZE_FACTOR` x the ideal ``points``.

    A grid is enlarged (up to :data:`MAX_GRID_FACTOR` x ``grid_points``) while a narrow
    cluster shares it with wide ones, e.g. a faint alias of the fringe next to a broad main
    mode; the points are spread by length, so the main mode gets most of them. Once that
    cluster has gone, nothing else would shrink the grid (it is not too coarse), and every
    update and summary would go on costing up to 16x (seen: a run kept 16 384 points for its
    whole life after an alias at log p ~ -22 lived 1500 batches, and its estimator took
    2.75 ms per batch instead of 1.3).
    """
    return grid.x.size > OVERSIZE_FACTOR * points


def touches_edge(grid: Grid, sig: np.ndarray, low_k: float, high_k: float,
                 extra_k: float = 0.0) -> bool:
    """
    Return whether probability (``sig``, a mask) lies near a segment end inside the support.

    Near: within max(:data:`EDGE_CELLS`, ceil(``extra_k`` / h)) cells of an end that is not
    a bound of the support [``low_k``, ``high_k``].
    """
    for first, end, low, high, h in grid.segments:
        seg = sig[first:end]
        reach = min(seg.size, max(EDGE_CELLS, int(math.ceil(extra_k / h))))
        if (low > low_k and seg[:reach].any()) or (high < high_k and seg[-reach:].any()):
            return True
    return False


def interpolate(grid: Grid, log_p: np.ndarray, new: Grid) -> np.ndarray:
    """
    Return the log density ``log_p`` on ``grid`` interpolated onto ``new`` (max 0).

    A cubic spline of log p on each old segment (log p is smooth: near-quadratic at a mode,
    so the error is O(h^4)); log p is floored at -:data:`SPLINE_FLOOR` first, so that the
    spline does not ring at the edge of a region without probability. Outside the old
    segments (gaps, beyond the ends) the old grid had no probability.
    """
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
