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
The jump check of the temperature filter: a CUSUM of the batches' predictive z-scores.

Jumps
-----
Before each batch enters, its total photon count S is compared with the posterior predictive
distribution (mean and variance of S under the current posterior; per shot the count has
mean n̄(z) and variance n̄(z) + p0 p1 (n0 - n1)^2): Z = (S - E S) / sd S
(:func:`predictive_z`). A two-sided CUSUM of Z (C+ = max(0, C+ + Z - k), C- = max(0, C- - Z
- k), k = ``jump_slack`` = 0.5) flags the batch when C+ or C- exceeds ``jump_threshold``
(h = 10: one false alarm per ~10^5 batches of unchanged temperature) and accumulates small
persistent deviations, so a step too small to see in one batch is still detected. After
``jump_batches`` (2) consecutive flagged batches the filter widens back to its prior and
replays the batches of the CUSUM excursion that crossed the threshold (since that side was
last zero; at most :data:`REPLAY_BATCHES`) from the most likely time of the jump on (the start
j maximising sum_{i>=j} Z_i / sqrt(n - j), :meth:`JumpCheck.replay_batches`), so the
new temperature is picked up from the evidence that revealed it. A step whose mean shift per
batch is s (in units of the batch's predictive sd) is flagged after about (h + 1.2) / (s - k)
batches (the CUSUM's delay), plus ``jump_batches`` - 1.
"""

from collections import deque
import math
from typing import Any, Deque, List, Tuple

import numpy as np

#: Most batches kept for the replay after a jump.
REPLAY_BATCHES = 256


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
    The two-sided CUSUM of the module docstring, with the batches it may replay.

    Parameters
    ----------
    threshold, slack
        CUSUM threshold h and slack k.
    batches
        Consecutive flagged batches that make a jump.

    """

    def __init__(self, threshold: float, slack: float, batches: int) -> None:
        self.threshold, self.slack, self.batches = threshold, slack, batches
        self._cusum = [0.0, 0.0]
        self._excursion = [0, 0]
        self._seen = 0
        self._flagged_run = 0
        self._replay: Deque[Tuple[int, float, Tuple[Any, ...]]] = deque(maxlen=REPLAY_BATCHES)

    def step(self, z_score: float, batch: Tuple[Any, ...]) -> Tuple[bool, bool]:
        """
        Take the z-score of one batch (kept, with ``batch``, for a replay).

        Return (flagged, jump): whether the CUSUM flags this batch, and whether it is the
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
        self._replay.append((self._seen, z_score, batch))
        self._seen += 1
        self._flagged_run = self._flagged_run + 1 if flagged else 0
        return flagged, flagged and self._flagged_run >= self.batches

    def replay_batches(self) -> List[Tuple[Any, ...]]:
        """
        Return the batches of the excursion that revealed the jump, from its likeliest start.

        The side whose CUSUM is higher; of its excursion's batches Z_1 ... Z_n, those from the
        start j that maximises sign x sum_{i >= j} Z_i / sqrt(n - j) (the likelihood-ratio
        estimate of the time of a mean shift), so that batches from before the jump are not
        replayed.
        """
        side = 0 if self._cusum[0] >= self._cusum[1] else 1
        sign = 1.0 if side == 0 else -1.0
        replay = [item for item in self._replay if item[0] >= self._excursion[side]]
        if replay:
            tail = np.cumsum([sign * item[1] for item in replay][::-1])[::-1]
            score = tail / np.sqrt(np.arange(len(replay), 0, -1))
            replay = replay[int(np.argmax(score)):]
        return [item[2] for item in replay]
