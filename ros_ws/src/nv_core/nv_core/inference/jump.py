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
The jump check of the temperature filter: a CUSUM trigger, then a Bayes factor.

Two stages. A CUSUM of the batches' predictive z-scores (cheap, every batch) says when a
jump is worth considering; a Bayes factor of the jump model against the no-jump model,
computed before anything is thrown away, says whether there was one. Only then does the
filter widen back to its prior.

Trigger
-------
Before each batch enters, its total photon count S is compared with the posterior predictive
distribution (mean and variance of S under the current posterior; per shot the count has
mean n̄(z) and variance n̄(z) + p0 p1 (n0 - n1)^2): Z = (S - E S) / sd S
(:func:`predictive_z`). A two-sided CUSUM of Z (C+ = max(0, C+ + Z - k), C- = max(0, C- - Z
- k), k = ``jump_slack`` = 0.5, h = ``jump_threshold`` = 10) flags a batch when C+ or C-
exceeds h; ``jump_batches`` (2) flagged batches in a row make a suspected jump.

Its false-trigger rate. On Gaussian scores Siegmund's approximation gives a one-sided average
run length ARL = (e^{2 k b} - 2 k b - 1) / (2 k^2), b = h + 1.166: 1.41e5 batches, 7.1e4 for
the two sides. The batch total is not Gaussian: at 1000 shots S has ~25 photons (Poisson-like,
skewness ~ 0.2), so the upper tail is heavier. With theta the root of E exp(theta (Z - k)) = 1
for the real distribution of S (a sum of N per-shot counts, each Poisson(n0) or Poisson(n1)
with the spin populations) the Wald-Siegmund form ARL = (e^{theta b} - 1 - theta b) /
(theta k) gives, at 1000 shots on the fringe's steepest point, theta = 0.938 upwards and
1.073 downwards: ARL 7.6e4 and 3.0e5, 6.0e4 for the two sides (6.9e4 at 10^4 shots).
Widening on that alone, as this filter did before, is one false alarm per ~10^5 batches: at
the suite's 210 batches/s one every 8 minutes (measured: one per 1.2-6 x 10^4 batches).

Bayes factor
------------
At a suspected jump the filter starts a second filter, the *jump hypothesis*: the temperature
jumped at batch tau to a value drawn from the prior, and has stayed there. tau is the likeliest
start of the CUSUM's excursion (the start j maximising sum_{i>=j} Z_i / sqrt(n - j) over the
batches since that side was last zero: the likelihood-ratio estimate of the time of a mean
shift, :meth:`JumpCheck.replay_batches`). The hypothesis filter replays the batches from tau
from the prior; from then on both filters take every batch. Each batch's log evidence
log p(h_i | h_<i) under a filter is its posterior predictive probability (the same
likelihood as the update, integrated over the posterior before it), so the chain rule gives
the log Bayes factor of the two models on the batches since tau:

.. math:: \log B = \sum_{i \ge \tau} \log p_{\mathrm{jump}}(h_i \mid h_{<i})
                 - \sum_{i \ge \tau} \log p_{\mathrm{no\,jump}}(h_i \mid h_{<i}).

The filter adopts the hypothesis (widens, with the replayed evidence) when log B >= b =
``jump_log_bayes_factor``; it drops the hypothesis when the excursion that raised it ends
(that side of the CUSUM back at zero).

Its false-alarm rate. Under no jump, for a fixed tau, exp(log B) as a function of the batches
since tau is a non-negative martingale of mean 1 (a likelihood ratio under the true model),
so by Ville's inequality it ever reaches e^b with probability at most e^{-b}. A false widening
needs that crossing for some tau; a new tau starts with each batch, so the expected number of
false widenings per batch is at most e^{-b}, whatever the score distribution and whichever
tau the trigger picks (it examines a subset of them). The default b = ln 10^8 = 18.42 bounds
the rate by 10^-8 per batch (one per 5.5 days of batches at 210 batches/s). The bound needs
the filter's model to be the sensor's: the z-scores' variance and skewness, and the trigger's
run lengths at lowered thresholds against the formula above, are the check
(``bench/bench_jump.py``).

Its cost for real steps: the Bayes factor pays the prior's breadth once, about log(W /
(2.5 sigma_m)) for a prior W wide and a post-jump estimate of sd sigma_m, so a step that
shifts each batch's Z by s is adopted after about m batches with m s^2 / 2 - log(W / (2.5
sigma_m)) >= b; a CUSUM alone needs (h + 1.17) / (s - k). Measured in the loop (the
sequencer's default d = 3 target): the demo's 0.26 K step at 2 x 10^4 shots is adopted 3-7
batches after it, as with the CUSUM alone; at 1000 shots (where that step, about 1.5
fringe periods, shifts Z by little) 82-95 batches instead of 40-68. A step of 5 posterior
sd after n batches of constant information shifts Z by only s = 5 / sqrt(n) per batch and
needs m ~ n batches to be told apart from chance at such a rate, whatever the detector: the
evidence against the old posterior grows only as fast as the new data accumulate.
"""

from collections import deque
import math
from typing import Any, Deque, List, Tuple

import numpy as np

#: Most batches kept for the replay after a jump.
REPLAY_BATCHES = 256
#: Default log Bayes factor b of the jump model for widening: false widenings <= e^-b per batch.
DEFAULT_LOG_BAYES_FACTOR = math.log(1e8)


def predictive_z(h: np.ndarray, mass: np.ndarray, mean_count: np.ndarray,
                 var_count: np.ndarray) -> float:
    """
    Return Z = (S - E S) / sd S of the histogram ``h`` under the posterior ``mass``.

    S the batch's photon count, N its shots; with n̄_i and v_i the mean and variance of the
    count per shot at grid point i (``mean_count``, ``var_count``) and m_i the posterior mass:
    E S = sum_i m_i N n̄_i and Var S = sum_i m_i N v_i + sum_i m_i (N n̄_i - E S)^2.
    """
    shots = float(h.sum())
    photons = float(np.dot(np.arange(h.size, dtype=float), h))
    m = shots * mean_count
    mean = float(np.dot(mass, m))
    var = float(np.dot(mass, shots * var_count) + np.dot(mass, (m - mean) ** 2))
    return (photons - mean) / math.sqrt(var) if var > 0.0 else 0.0


class JumpCheck:
    """
    The CUSUM trigger of the module docstring, with the batches it may replay.

    Parameters
    ----------
    threshold, slack
        CUSUM threshold h and slack k.
    batches
        Consecutive flagged batches that make a suspected jump.

    """

    def __init__(self, threshold: float, slack: float, batches: int) -> None:
        self.threshold, self.slack, self.batches = threshold, slack, batches
        self._cusum = [0.0, 0.0]
        self._excursion = [0, 0]
        self._seen = 0
        self._flagged_run = 0
        self._replay: Deque[Tuple[int, float, float, Tuple[Any, ...]]] = deque(
            maxlen=REPLAY_BATCHES)

    def step(self, z_score: float, log_evidence: float, batch: Tuple[Any, ...]
             ) -> Tuple[bool, bool]:
        """
        Take the z-score and the log evidence of one batch (kept, with ``batch``, to replay).

        Return (flagged, suspected): whether the CUSUM flags this batch, and whether it is the
        ``batches``-th flagged batch in a row.
        """
        # Two one-sided CUSUMs; each remembers the batch where its current excursion began
        # (the batch after it was last zero), the evidence replayed after a jump.
        k = self.slack
        up = max(0.0, self._cusum[0] + z_score - k)
        down = max(0.0, self._cusum[1] - z_score - k)
        self._cusum = [up, down]
        for side, value in enumerate((up, down)):
            if value == 0.0:
                self._excursion[side] = self._seen + 1
        flagged = max(up, down) > self.threshold
        self._replay.append((self._seen, z_score, log_evidence, batch))
        self._seen += 1
        self._flagged_run = self._flagged_run + 1 if flagged else 0
        return flagged, flagged and self._flagged_run >= self.batches

    def side(self) -> int:
        """Return the side of the larger CUSUM (0: counts above the prediction, 1: below)."""
        return 0 if self._cusum[0] >= self._cusum[1] else 1

    def in_excursion(self, side: int) -> bool:
        """Return whether the CUSUM of ``side`` is above zero (its excursion goes on)."""
        return self._cusum[side] > 0.0

    def replay_batches(self) -> Tuple[List[Tuple[Any, ...]], float]:
        """
        Return the batches of the excursion that raised the suspicion, and their evidence.

        The side whose CUSUM is higher; of its excursion's batches Z_1 ... Z_n, those from the
        start j that maximises sign x sum_{i >= j} Z_i / sqrt(n - j) (the likelihood-ratio
        estimate of the time of a mean shift), so that batches from before the jump are not
        replayed; and the sum of their log evidence under the filter that took them.
        """
        side = self.side()
        sign = 1.0 if side == 0 else -1.0
        replay = [item for item in self._replay if item[0] >= self._excursion[side]]
        if replay:
            tail = np.cumsum([sign * item[1] for item in replay][::-1])[::-1]
            score = tail / np.sqrt(np.arange(len(replay), 0, -1))
            replay = replay[int(np.argmax(score)):]
        return [item[3] for item in replay], float(sum(item[2] for item in replay))
