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
The random-walk drift of the temperature filter: diffusion of the posterior, its bound.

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

On the grid the diffusion is a convolution of the density with a Gaussian of
sigma = sqrt(2 D dt) on each segment (:func:`diffuse`): for sigma <= 0.7 h (h the spacing)
the 3-point kernel (a, 1 - 2a, a), a = sigma^2 / (2 h^2), of variance exactly sigma^2; else the
sampled Gaussian out to 6 sigma, normalised.

With drift the information of old batches fades, and the bound the posterior is compared with
(``fisher_information_k2``, ``cramer_rao_variance_k2``, ``efficiency`` of the summary) is that of
the random-walk model: the posterior Cramér-Rao recursion J_k = J_{k-1} / (1 + 2 D dt_k J_{k-1})
+ n_k F_k (Tichavský, Muravchik and Nehorai, IEEE Trans. Signal Process. 46, 1386 (1998), for a
random walk observed through batches of n_k shots of photon Fisher information F_k per shot;
:func:`faded_information` is its first term), F_k evaluated at the posterior mean when the
batch enters (again only when the mean has moved by more than :data:`FISHER_REFRESH_SD`
posterior standard deviations since the program's last evaluation). At a fixed program and dt
it converges to J = n F / 2 + sqrt((n F / 2)^2 + n F / (2 D dt)), the steady Kalman
information. With D = 0 the bound is the sum over every batch of n_k F_k at the current mean.
"""

import math

import numpy as np
from nv_core.checks import option_error, real_number
from nv_core.errors import OptionError
from nv_core.inference.grid import Grid, LOG_FLOOR
from scipy.signal import fftconvolve

#: With drift: a program's Fisher information is evaluated again at the posterior mean when the
#: mean has moved by more than this many posterior standard deviations.
FISHER_REFRESH_SD = 0.25
#: With drift: most programs whose Fisher information is kept (least recently used dropped).
FISHER_MEMO_SIZE = 64


def recommended_drift_k2_per_s(ramp_k_per_s: float, info_per_second_k2_s: float) -> float:
    """
    Return the diffusion constant D [K^2/s] that tracks a ramp of r K/s with lag <= sd / 2.

    D = (2 |r|)^(4/3) I^(-1/3) / 2 for a program of Fisher information rate I [1/(K^2 s)]
    (module docstring, *Drift*).
    """
    r = abs(real_number('ramp_k_per_s', ramp_k_per_s, option_error))
    info = real_number('info_per_second_k2_s', info_per_second_k2_s, option_error)
    if not info > 0.0:
        raise OptionError(f'info_per_second_k2_s: expected > 0, got {info!r}')
    return 0.5 * (2.0 * r) ** (4.0 / 3.0) * info ** (-1.0 / 3.0)


def faded_information(information_k2: float, drift_k2_per_s: float, dt_s: float) -> float:
    """Return J / (1 + 2 D dt J): the information J [1/K^2] left after dt of the walk."""
    if dt_s > 0.0:
        information_k2 /= 1.0 + 2.0 * drift_k2_per_s * dt_s * information_k2
    return information_k2


def diffuse(grid: Grid, log_p: np.ndarray, sigma_k: float) -> np.ndarray:
    """
    Return the log density ``log_p`` on ``grid`` convolved with a Gaussian of ``sigma_k``.

    Each segment on its own (module docstring); the result has its maximum at 0 and is
    floored at :data:`~nv_core.inference.grid.LOG_FLOOR` where no probability is left.
    """
    p = np.exp(log_p - log_p.max())
    out = np.empty_like(p)
    for first, end, _, _, h in grid.segments:
        seg = p[first:end]
        r = sigma_k / h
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
    return log_p - log_p.max()
