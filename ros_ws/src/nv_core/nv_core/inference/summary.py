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
The summary of the filter's posterior: mean, spread, mode, credible interval, modes.

Every figure is of the full posterior on the grid (:mod:`nv_core.inference.grid`: cell
masses m_i on cells [x_i - w_i / 2, x_i + w_i / 2], the density uniform within a cell):

- mean and variance: sum_i m_i x_i and sum_i m_i (x_i - mean)^2;
- the equal-tailed credible interval of level 1 - alpha: [Q(alpha / 2), Q(1 - alpha / 2)],
  the quantile Q(q) in the cell i where the cumulative mass reaches q, at
  x_i - w_i / 2 + w_i (q - sum_{j<i} m_j) / m_i (:func:`quantile`); the same at level
  :data:`OUTER_LEVEL` (0.999) is the outer interval;
- the mode: the grid maximum i of log p refined by the parabola through its neighbours,
  x_i + (h / 2) (a - c) / (a - 2 b + c), (a, b, c) = log p at (i - 1, i, i + 1) of one
  segment of spacing h, where that curvature is negative (:func:`mode`);
- the modes: the connected components of the highest-density region of mass
  :data:`MODE_LEVEL` (cells taken by decreasing density m_i / w_i), each owning the cells up
  to the least dense cell between it and the next; their count and the largest probability
  (:func:`count_modes`).
"""

from dataclasses import asdict, dataclass
from typing import Dict, Tuple

import numpy as np
from nv_core.inference.grid import Grid

#: HPD level whose connected components are the modes of the posterior.
MODE_LEVEL = 0.999
#: Level of the outer equal-tailed credible interval (:attr:`PosteriorSummary.outer_low_k`).
OUTER_LEVEL = 0.999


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
    #: The equal-tailed interval of level :data:`OUTER_LEVEL` (0.999) [K]: the reach of the
    #: posterior for decisions that may be wrong only at 1e-3 (the closed loop's hand-over
    #: to its target), exact where a Gaussian widening of the credible interval is not (a
    #: skewed posterior far from T_c). NaN where not computed.
    outer_low_k: float = float('nan')
    outer_high_k: float = float('nan')

    def as_dict(self) -> Dict[str, object]:
        """Return the fields as a plain dict (JSON-able)."""
        return asdict(self)


def quantile(grid: Grid, m: np.ndarray, q: float) -> float:
    """Return the quantile Q(q) [K] of the cell masses ``m`` on ``grid`` (module docstring)."""
    cdf = np.cumsum(m)
    i = int(np.searchsorted(cdf, q * cdf[-1]))
    i = min(i, m.size - 1)
    before = cdf[i] - m[i]
    frac = (q * cdf[-1] - before) / m[i] if m[i] > 0.0 else 0.5
    return float(grid.left[i] + min(max(frac, 0.0), 1.0) * grid.w[i])


def mode(grid: Grid, log_p: np.ndarray) -> float:
    """Return the mode [K] of the log density ``log_p`` on ``grid`` (module docstring)."""
    i = int(np.argmax(log_p))
    for first, end, _, _, h in grid.segments:
        if first < i < end - 1:
            a, b, c = log_p[i - 1], log_p[i], log_p[i + 1]
            curv = a - 2.0 * b + c
            if curv < 0.0:
                return float(grid.x[i] + 0.5 * h * (a - c) / curv)
    return float(grid.x[i])


def count_modes(grid: Grid, m: np.ndarray) -> Tuple[int, float]:
    """Return the number of modes of the cell masses ``m`` and the main mode's probability."""
    density = m / grid.w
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
