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

Scheduled hypotheses (the scan)
-------------------------------
The CUSUM sees a jump only through the running program's z-scores. Far outside the
tracked target's fringe window its response hardly depends on T, and the no-jump posterior
absorbs what is left of the shift by moving a few mK inside the window: a jump of a few
kelvin moves every z by less than the slack, and went unseen for minutes. The loop's check
blocks (:mod:`nv_core.closed_loop.controller`) run short-tau Ramsey stages whose windows
span kelvin; the scan (:class:`JumpScan`) weighs their batches:

* it takes the batches of programs whose phase d tau omega_q(T) changes by at most
  ``SCAN_MAX_PHASE_RAD`` (10 pi) over the prior (the ladder's first five stages; the
  target's changes by ~100 pi, a comb of ~50 fringes over the prior);
* while the posterior sd is below ``SCAN_MAX_SD_FRACTION`` (10 %) of the prior's width, a
  hypothesis starts at the first batch of every new such program (each check block) and at
  least every ``jump_scan_s`` (2 s) of lab time: "the temperature jumped just before this
  batch to a value drawn from the prior and stayed there". Its log Bayes factor against
  the filter over the scan's batches since its start is computed on a fixed grid over the
  prior (one running sum of log-likelihood vectors, a copy of it per start); the last
  ``SCAN_STARTS`` (16) starts are kept, ~32 s at the loop's defaults.

Its false-alarm rate: a batch the scan does not take enters both models alike (a ratio of
1), and on the grid each hypothesis's predictive is a proper distribution, so exp(log B_s)
is again a non-negative martingale of mean 1 under no jump, and each start crosses e^b with
probability at most e^-b (Ville). The scan starts at most one hypothesis per check block
(one per ~420 batches at the defaults), so with the CUSUM's the false widenings stay
below e^-b (1 + 1/420) per batch. When a start crosses, the jump is established, and its
time is located: every batch the scan kept is weighed as the start
(:meth:`JumpScan.locate`; a start before the jump pays for the old temperature's batches),
and the filter adopts the prior updated by the scan's batches since the likeliest start: a
broad, honest posterior (the target's batches since the jump, which would add the comb, are
left out), from which the loop localises again.

Its power: a check block of n batches whose z the jump moves by s per batch brings about
n s^2 / 2 nats less the prior's breadth (a few nats). At 1000 shots a block of 0.2 s is ~83
batches; far from the cold end s is 0.4-0.9 on one stage of the cycle, so one or two blocks
decide. At the cold end (T < ~300 K, kappa(T) small) every short stage has little
contrast and a jump there takes many blocks, or is absorbed by the no-jump posterior, which
is broad there (sd ~0.2 K) and follows the data; and a jump onto one of the target's own
aliases a few tenths of a kelvin away moves the short stages' z by ~0.05: the scan cannot
tell it either (``bench/bench_jump_steps.py`` measures both).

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
from typing import Any, Callable, Deque, List, Tuple

import numpy as np

#: Most batches kept for the replay after a jump.
REPLAY_BATCHES = 256
#: Default log Bayes factor b of the jump model for widening: false widenings <= e^-b per batch.
DEFAULT_LOG_BAYES_FACTOR = math.log(1e8)
#: Default longest lab time [s] between two starts of the scheduled jump hypotheses.
DEFAULT_JUMP_SCAN_S = 2.0
#: Starts of scheduled jump hypotheses kept (the oldest dropped): with a start per check
#: block every 2 s, the last ~32 s of the scan's batches.
SCAN_STARTS = 16
#: Most change of a program's phase d tau omega_q(T) over the prior [rad] for the scan to
#: take its batches (short-tau Ramsey; the target's phase spans ~100 pi over the prior).
SCAN_MAX_PHASE_RAD = 10.0 * math.pi
#: The scan starts hypotheses only while the posterior sd is below this fraction of the
#: prior's width (during a localisation the posterior is wide and no jump is hidden).
SCAN_MAX_SD_FRACTION = 0.1


def log_sum_exp(values: np.ndarray) -> float:
    """Return log(sum(exp(values))) of a 1-D array, without overflow."""
    top = float(values.max())
    return top + math.log(float(np.exp(values - top).sum()))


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


class JumpScan:
    """
    The scheduled jump hypotheses of the module docstring, on a fixed grid over the prior.

    Takes only the batches it is given (the filter gives those of short-tau programs). A
    hypothesis starts at a batch when :meth:`add` is told to (``start``); the hypothesis of
    start s is "the temperature jumped just before batch s to a value drawn from the prior
    and stayed there", its log Bayes factor against the filter log B_s = log sum_x w_x
    exp(C(x) - C_s(x)) - (E - E_s), with C the running sum of the batches' log-likelihood on
    the grid (cell weights w_x of the uniform prior) and E that of their log evidence under
    the filter. Each start costs one copy of C; every batch one likelihood vector and a
    log-sum-exp per start kept.

    Parameters
    ----------
    points
        Points of the fixed grid over the prior.
    starts
        Starts kept (the oldest dropped).

    """

    def __init__(self, points: int, starts: int = SCAN_STARTS) -> None:
        self._log_w = -math.log(points)
        self._c = np.zeros(points)
        self._e = 0.0
        self._taken = 0
        #: (number of batches taken before the start, its C, its E), oldest first.
        self._starts: Deque[Tuple[int, np.ndarray, float]] = deque(maxlen=starts)
        #: The batches taken since the oldest start kept, with their numbers and log evidence.
        self._batches: Deque[Tuple[int, Tuple[Any, ...], float]] = deque()

    def __len__(self) -> int:
        """Return the number of hypotheses under test."""
        return len(self._starts)

    def add(self, log_likelihood: np.ndarray, log_evidence: float, batch: Tuple[Any, ...],
            start: bool) -> float:
        """
        Take one batch (its log-likelihood on the grid, its log evidence under the filter).

        With ``start`` a hypothesis starts at this batch first. Return the largest log
        Bayes factor of the hypotheses (nan: none under test).
        """
        if start:
            self._starts.append((self._taken, self._c.copy(), self._e))
        self._c = self._c + log_likelihood
        self._e += log_evidence
        self._taken += 1
        if not self._starts:
            self._batches.clear()
            return math.nan
        first = self._starts[0][0]
        self._batches.append((self._taken - 1, batch, log_evidence))
        while self._batches[0][0] < first:
            self._batches.popleft()
        return max(log_sum_exp(self._c - c_start) + self._log_w - (self._e - e_start)
                   for _, c_start, e_start in self._starts)

    def locate(self, log_likelihood: Callable[[Tuple[Any, ...]], np.ndarray]
               ) -> List[Tuple[Any, ...]]:
        """
        Return the batches since the likeliest time of the jump, once one is established.

        Every batch kept is weighed as the start (``log_likelihood`` gives a batch's vector
        on the grid again): the start of the largest log Bayes factor. A start before the
        jump pays for the batches of the old temperature, a later one lacks evidence; the
        starts of :meth:`add` are up to a check interval apart, and the one that crossed
        may lie before the jump.
        """
        batches = list(self._batches)
        lls = np.array([log_likelihood(batch) for _, batch, _ in batches])
        suffix = np.cumsum(lls[::-1], axis=0)[::-1]
        evidence = np.cumsum([e for _, _, e in batches][::-1])[::-1]
        top = suffix.max(axis=1, keepdims=True)
        log_b = (top[:, 0] + np.log(np.exp(suffix - top).sum(axis=1)) + self._log_w
                 - evidence)
        return [batch for _, batch, _ in batches[int(np.argmax(log_b)):]]
