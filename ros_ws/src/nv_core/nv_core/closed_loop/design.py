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
Bayesian experiment design of the localisation: the program of most information per lab second.

Criterion
---------
Given the filter's posterior p(T) on its grid (cell masses m_i at points T_i,
:meth:`nv_core.inference.TemperatureFilter.masses`) and candidate programs c (phase-optimised
Ramsey stages at several taus and the target, each retuned at the posterior's centre), the
design picks

.. math:: c^* = \arg\max_c \; I_c / t_c, \qquad
          I_c = I(S_c; T) = H(S_c) - \mathbb{E}_T\, H(S_c \mid T),

the expected information gain (the mutual information between the outcome of the
candidate's block of N_c shots and T; equivalently the expected reduction of the posterior's
entropy) over its lab time t_c = N_c x ``cycle_time_s`` (the cycle includes the optical
initialisation and readout, the dead time and the dose floor: the overhead is in the cost).
The block is what runs until the loop can decide again: the candidate's ``shots`` repeated
over the horizon (by default the loop's ``min_retune_interval_s``; at least one batch).
Information of a longer block saturates where a fixed-tau Ramsey cannot tell its own
aliases apart, which the one-batch (or the per-shot) information would miss: a posterior
with two modes one fringe period of the running stage apart gains nothing from that stage
however many shots it takes, and the design moves to a tau that separates them.

The outcome model
-----------------
The outcome depends on T only through z(T) (:func:`nv_core.response.response`, the
propagation the filter's likelihood table uses), so I(S; T) = I(S; z) with z pushed forward
from the posterior (T -> z -> S is a Markov chain): the posterior masses are binned on z
(bins of width delta <= sigma_min / 2, 64 to 1024 bins over [-1, 1], each bin at its
mass-weighted mean z). The per-shot count distribution P(k | z) is the filter's readout
model, :func:`nv_core.photons.count_probabilities` (spin projection, then Poisson counts),
of mean n̄(z) (:func:`nv_core.photons.mean_photons`) and variance v(z) = sum_k k^2 P(k | z) -
n̄^2. The total count S of N i.i.d. shots is taken **normal**, S | z ~ N(N n̄(z), N v(z))
(central limit: S sums N >= 10^3 counts of mean ~ 0.025 here, so it has >= 25 photons;
the skewness of S is ~ 1 / sqrt(N n̄) and its effect on I is of second order in it). Its
limit: a normal whose variance follows z carries an information ~ (v'/v)^2 / 2 about z that
does not grow with N and that S does not have; against the N a^2 / v of the mean it is
2 % at N = 1000 and 0.03 % at the blocks the loop weighs (~ 8e4 shots), but 26 % at
N = 100 (use blocks of >= 1000 shots at the default readout). In the units of z,
u = (S / N - n̄(0)) / a with a = dn̄/dz = (n0 - n1) / 2,

.. math:: u \mid z \sim \mathcal{N}\!\left(z,\ \sigma^2(z) = \frac{v(z)}{N a^2}\right),

and I is computed for that channel discretised on a u grid of step delta (each component's
Gaussian kernel sampled on the grid, truncated at 5 sigma_max and normalised):
I = H(U) - sum_b w_b H(U | z_b), both discrete entropies on the same grid, so I >= 0 and
no differential-entropy offsets remain. The choice is justified against the alternatives:

* the total count is (to first order in the photon means) sufficient: its Fisher
  information a^2 / v(z) about z equals the exact histogram's
  (:func:`nv_core.photons.fisher_information_z`) to ~ 1e-3 at the default n0, n1;
* the exact per-shot information times N is only an upper bound (sub-additivity of the
  information of i.i.d. shots given T), and far off where the block saturates (aliases),
  which is where the design matters;
* a Monte-Carlo estimate of the exact histogram's information agrees within its error for
  the default readout (tests/nv_core/test_design.py), at ~ 1 ms per candidate instead of
  seconds.

Cost: O(G) per candidate for the binning (G grid points with mass; points with less than
1e-14 of the probability are dropped first) plus O((K + 2M) x (2M + 1)) for the channel,
with K <= 1024 z bins and M the kernel half-width in bins; the propagation of the candidates
over the grid dominates (~ 0.2 ms each for 1024 points). See :func:`choose_program`.
"""

from dataclasses import dataclass
import functools
import math
from typing import Sequence, Tuple

import numpy as np
from nv_core.errors import OptionError
from nv_core.parameters import DEFAULT_PARAMETERS, NVParameters
from nv_core.photons import count_probabilities, mean_photons, photon_cutoff
from nv_core.programs import PulseProgram
from nv_core.response import response
from scipy.special import xlogy

#: Grid steps per sigma of the narrowest outcome kernel (a Gaussian sampled at sigma / 2
#: sums to its integral to ~ e^-79; the z bins' width is the larger error, < 1e-3 here).
STEPS_PER_SIGMA = 2.0
#: Fewest and most z bins over [-1, 1].
MIN_Z_BINS, MAX_Z_BINS = 64, 1024
#: Half-width of an outcome kernel, in units of its largest sigma.
KERNEL_SIGMAS = 5.0
#: Probability below which a grid point is dropped before the design.
NEGLIGIBLE_MASS = 1e-14
#: Most posterior points the design weighs (more are merged in neighbouring groups).
MAX_POINTS = 1024


def _posterior(x, mass) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    xs = np.asarray(x, dtype=float)
    ms = np.asarray(mass, dtype=float)
    if xs.ndim != 1 or xs.shape != ms.shape or xs.size == 0:
        raise OptionError(f'posterior: expected x and mass of one shape (n,), got '
                          f'{xs.shape} and {ms.shape}')
    if not (np.all(np.isfinite(xs)) and np.all(np.isfinite(ms)) and np.all(ms >= 0.0)):
        raise OptionError('posterior: expected finite x and finite masses >= 0')
    total = float(ms.sum())
    if not total > 0.0:
        raise OptionError('posterior: the masses sum to 0')
    keep = ms / total > NEGLIGIBLE_MASS
    ms = ms[keep]
    return xs[keep], ms / ms.sum(), keep


def _shots(name: str, value) -> int:
    if isinstance(value, (bool, np.bool_)) or not float(value).is_integer() or value < 1:
        raise OptionError(f'{name}: expected an integer >= 1, got {value!r}')
    return int(value)


def count_moments(z, params: NVParameters = DEFAULT_PARAMETERS) -> Tuple[np.ndarray,
                                                                         np.ndarray]:
    """
    Return the mean n̄(z) and variance v(z) of one shot's photon count.

    From the readout model of the filter, :func:`nv_core.photons.count_probabilities`
    (summed to :func:`nv_core.photons.photon_cutoff`); for the exact mixture
    v = n̄ + p0 p1 (n0 - n1)^2.
    """
    k = np.arange(photon_cutoff(params) + 1, dtype=float)
    prob = count_probabilities(z, k.size - 1, params)
    mean = prob @ k
    return mean, np.maximum(prob @ (k * k) - mean * mean, 0.0)


@functools.lru_cache(maxsize=32)
def _bin_variance(bins: int, params: NVParameters) -> np.ndarray:
    # v(z) at the centres of ``bins`` equal z bins over [-1, 1] (read-only).
    centres = -1.0 + (np.arange(bins) + 0.5) * (2.0 / bins)
    var = count_moments(centres, params)[1]
    var.setflags(write=False)
    return var


def coarse_posterior(x, mass, most: int = MAX_POINTS) -> Tuple[np.ndarray, np.ndarray]:
    """
    Return the posterior on at most ``most`` points: mass-summed on equal bins of x.

    Points with less than :data:`NEGLIGIBLE_MASS` of the probability are dropped first; if
    more than ``most`` remain, they are merged on ``most`` equal bins of [min x, max x],
    each at its mass-weighted mean x (the filter's grid can hold up to 16 x 1024 points
    around many narrow modes; the design needs z at the resolution of its longest fringe).
    """
    xs, ms, _ = _posterior(x, mass)
    if xs.size <= most:
        return xs, ms
    edges = np.linspace(xs[0], xs[-1], most + 1)
    idx = np.clip(np.searchsorted(edges, xs, side='right') - 1, 0, most - 1)
    total = np.bincount(idx, ms, most)
    xsum = np.bincount(idx, ms * xs, most)
    keep = total > 0.0
    return xsum[keep] / total[keep], total[keep]


def information_nats(z, mass, shots, params: NVParameters = DEFAULT_PARAMETERS, *,
                     labels=None) -> np.ndarray:
    """
    Return the mutual information I(S; T) [nats] of blocks of ``shots`` shots, per program.

    ``z``: shape (C, G), z(T_i) of C programs at the posterior's G points (or (G,)), ``mass``
    the points' probabilities (normalised here), ``shots`` the block of each program
    (scalar or (C,)). The normal approximation of the total count S given z (module
    docstring): u | z ~ N(z, v(z) / (N a^2)), the channel discretised on a common grid of
    step delta <= sigma_min / 2 (vectorised over the programs), the variance v taken at
    the centre of each z bin.

    ``labels`` (optional, integers >= 0 of shape (n,)): return instead the information
    I(S; L) about the label L of T's point (e.g. 0 for the main mode, 1 for the rest),
    H(S) - sum_l P(l) H(S | L = l) with each S | L = l the mixture over its points.
    """
    zz = np.clip(np.asarray(z, dtype=float), -1.0, 1.0)
    zz = zz[None, :] if zz.ndim == 1 else zz
    w = np.asarray(mass, dtype=float)
    if zz.ndim != 2 or w.ndim != 1 or zz.shape[1] != w.size or w.size == 0:
        raise OptionError(f'z, mass: expected shapes (C, n) and (n,), got {zz.shape} and '
                          f'{w.shape}')
    n = np.broadcast_to(np.asarray(shots, dtype=float), (zz.shape[0],))
    if not np.all((n >= 1.0) & (n == np.round(n))):
        raise OptionError(f'shots: expected integers >= 1, got {shots!r}')
    w = w / w.sum()
    if labels is None:
        lab = np.zeros(w.size, dtype=np.int64)
    else:
        lab = np.asarray(labels)
        if lab.shape != w.shape or not np.issubdtype(lab.dtype, np.integer) or np.any(
                lab < 0):
            raise OptionError(f'labels: expected integers >= 0 of shape {w.shape}')
    groups = int(lab.max()) + 1
    slope = 0.5 * float(mean_photons(1.0, params) - mean_photons(-1.0, params))
    if slope == 0.0:
        return np.zeros(zz.shape[0])
    _, var_ends = count_moments(np.array([-1.0, 0.0, 1.0]), params)
    scale = 1.0 / (n * slope * slope)                               # (C,)
    sig_min = math.sqrt(float(var_ends.min()) * float(scale.min()))
    sig_max = math.sqrt(float(var_ends.max()) * float(scale.max()))
    bins = int(np.clip(math.ceil(2.0 * STEPS_PER_SIGMA / sig_min), MIN_Z_BINS, MAX_Z_BINS))
    delta = 2.0 / bins
    cand = zz.shape[0]
    # Components: (program, label, z bin), each at its mass-weighted mean z.
    comps = groups * bins
    idx = np.minimum(((zz + 1.0) / delta).astype(np.int64), bins - 1) + bins * lab[None, :]
    flat = (idx + comps * np.arange(cand)[:, None]).ravel()
    weight = np.bincount(flat, np.broadcast_to(w, zz.shape).ravel(), cand * comps)
    zsum = np.bincount(flat, (zz * w).ravel(), cand * comps)
    centres = np.tile(-1.0 + (np.arange(bins) + 0.5) * delta, groups)
    weight = weight.reshape(cand, comps)
    zb = np.where(weight > 0.0, zsum.reshape(cand, comps) / np.where(weight > 0.0, weight, 1.0),
                  centres)
    var = np.tile(_bin_variance(bins, params), groups)
    sig = np.sqrt(var[None, :] * scale[:, None])                             # (C, L K)
    half = int(math.ceil(KERNEL_SIGMAS * sig_max / delta))
    offsets = np.arange(-half, half + 1)
    cells = np.arange(bins)[:, None] + offsets[None, :]                      # (K, 2M + 1)
    cells = np.tile(cells, (groups, 1))                                      # (L K, 2M + 1)
    u = -1.0 + (cells + 0.5) * delta
    kernel = np.exp(-0.5 * ((u[None] - zb[..., None]) / sig[..., None]) ** 2)
    kernel /= kernel.sum(axis=-1, keepdims=True)
    width = bins + 2 * half
    # The outcome's distribution per (program, label), then over the labels.
    group = np.repeat(np.arange(groups), bins)
    row = group[None, :, None] + groups * np.arange(cand)[:, None, None]
    slots = (cells + half)[None] + width * row
    p_lab = np.bincount(slots.ravel(), (weight[..., None] * kernel).ravel(),
                        cand * groups * width).reshape(cand, groups, width)
    p = p_lab.sum(axis=1)
    h_out = -xlogy(p, p).sum(axis=1)
    if labels is None:
        h_given = (weight * -xlogy(kernel, kernel).sum(axis=-1)).sum(axis=1)
    else:
        mass_lab = p_lab.sum(axis=2, keepdims=True)
        cond = p_lab / np.where(mass_lab > 0.0, mass_lab, 1.0)
        h_given = (mass_lab[..., 0] * -xlogy(cond, cond).sum(axis=2)).sum(axis=1)
    return np.maximum(h_out - h_given, 0.0)


def block_information_nats(z, mass, shots: int,
                           params: NVParameters = DEFAULT_PARAMETERS) -> float:
    """
    Return the mutual information I(S; T) [nats] of a block of ``shots`` shots.

    ``z``: z(T_i) of the program at the posterior's points, ``mass`` their probabilities;
    :func:`information_nats` of one program.
    """
    zz = np.asarray(z, dtype=float)
    if zz.ndim != 1:
        raise OptionError(f'z: expected shape (n,), got {zz.shape}')
    return float(information_nats(zz, mass, _shots('shots', shots), params)[0])


@dataclass(frozen=True)
class Candidate:
    """One program the design weighed: its block, information and rate."""

    program: PulseProgram
    shots: int
    lab_time_s: float
    information_nats: float

    @property
    def rate_nats_per_s(self) -> float:
        """Return the expected information gain per lab second [nats/s]."""
        return self.information_nats / self.lab_time_s


@dataclass(frozen=True)
class DesignChoice:
    """The candidates (in the order given) and the index of the best."""

    candidates: Tuple[Candidate, ...]
    best_index: int

    @property
    def best(self) -> Candidate:
        """Return the candidate of most information per lab second."""
        return self.candidates[self.best_index]


def block_shots(program: PulseProgram, horizon_s: float = 0.0) -> int:
    """
    Return the shots of ``program``'s block: its batches until ``horizon_s`` [s] has passed.

    max(1, ceil(horizon / (shots x cycle time))) batches of ``program.shots``.
    """
    batch_s = program.shots * program.cycle_time_s
    batches = max(1, int(math.ceil(float(horizon_s) / batch_s - 1e-9)))
    return batches * program.shots


def choose_program(x, mass, programs: Sequence[PulseProgram],
                   params: NVParameters = DEFAULT_PARAMETERS, *,
                   horizon_s: float = 0.0, labels=None) -> DesignChoice:
    """
    Return the program of most expected information per lab second (module docstring).

    Parameters
    ----------
    x, mass
        The posterior: grid points [K] and cell probabilities (normalised here).
    programs
        The candidates (already retuned where they should be).
    params
        The model of the sensor (the filter's).
    horizon_s
        Lab time [s] until the next decision: each candidate's block is its batches over it
        (:func:`block_shots`; 0: one batch).
    labels
        Optional callable x -> integer labels (>= 0) of the points: weigh the information
        about the label (:func:`information_nats`) instead of about T, e.g. main mode
        against its aliases.

    Notes
    -----
    The posterior is first reduced by :func:`coarse_posterior` (at most
    :data:`MAX_POINTS` points); z of each candidate from :func:`nv_core.response.response`.

    """
    xs, ms = coarse_posterior(x, mass)
    if not programs:
        raise OptionError('programs: expected at least one candidate')
    tables = []
    for i, prog in enumerate(programs):
        if not isinstance(prog, PulseProgram):
            raise OptionError(f'programs[{i}]: expected a PulseProgram, got '
                              f'{type(prog).__name__}')
        tables.append(response(prog, xs, params).z)
    lab = None if labels is None else np.asarray(labels(xs))
    shots = [block_shots(prog, horizon_s) for prog in programs]
    info = information_nats(np.array(tables), ms, np.array(shots, dtype=float), params,
                            labels=lab)
    out = [Candidate(program=prog, shots=n, lab_time_s=n * prog.cycle_time_s,
                     information_nats=float(i_c))
           for prog, n, i_c in zip(programs, shots, info)]
    rates = [c.rate_nats_per_s for c in out]
    return DesignChoice(candidates=tuple(out), best_index=int(np.argmax(rates)))
