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
The photon-count readout model, once: means, count distributions, Fisher information, sampling.

Every shot ends with an optical readout. Two models of one readout are provided:

* ``model='exact'`` (the default, the suite's readout model): the readout first projects the
  spin, m_s = 0 with probability p0 = (1 + z) / 2 and m_s = -1 with p1 = (1 - z) / 2, and then
  yields a Poisson count of mean n0 (bright) or n1 (dark), so

  .. math:: P(k \mid z) = p_0\,\mathrm{Pois}(k; n_0) + p_1\,\mathrm{Pois}(k; n_1);

* ``model='poisson'`` (the paper's approximation, Eqs. nbar, FCph): a single Poisson count of
  mean :math:`\bar n(z) = \bar n_0 (1 + C z)`, with :math:`\bar n_0 = (n_0 + n_1)/2`
  (:attr:`NVParameters.nbar0_photons <nv_core.parameters.NVParameters.nbar0_photons>`) and
  :math:`C = (n_0 - n_1)/(n_0 + n_1)` (``NVParameters.contrast``), Eq. nbar0-C.

Both have the same mean :func:`mean_photons` :math:`\bar n(z)`; the exact model has the larger
variance :math:`\bar n + p_0 p_1 (n_0 - n_1)^2`.

Fisher information per shot. About z: :func:`fisher_information_z`,
:math:`F_z = \sum_k (\partial_z P(k|z))^2 / P(k|z)`; about temperature
:math:`F = F_z (\partial_T z)^2`: :func:`fisher_photon_exact` (the exact mixture, the suite's
default) and :func:`fisher_photon_poisson` (Eq. FCph,
:math:`F_C^{(ph)} = (\bar n_0 C\,\partial_T z)^2 / \bar n`, which is
:math:`\bar n_0 C^2 (\partial_T z)^2` at z = 0, Eq. eta-photon). The two agree to first order in
the photon means (relative difference -9.2e-4 at the paper's n0 = 0.03, n1 = 0.02, z = 0).
:mod:`nv_core.information` builds rates, sensitivities and gains on these functions.

The counts of a batch of shots of one program are fully described by their histogram
``h[k]`` = number of shots that gave k photons (a 1-D int64 array). :func:`sample_histogram`
draws one exactly, for any number of shots, in O(k_max) random numbers:
the number of bright shots is Binomial(N, p0), and the histogram of N i.i.d. Poisson counts
is drawn by sequential conditional binomials (the stick-breaking form of a multinomial over
the infinite support), h_k ~ Binomial(N - sum_{j<k} h_j, P(k) / P(X >= k)), which lumps no
tail and stops when every shot is placed. The source of randomness is always passed in.

The log-likelihood of a histogram, :math:`\ell(z) = \sum_k h_k \log P(k \mid z)`, is
vectorised over an array of z (for instance z(T) on a temperature grid) and computed in
log space (log-sum-exp of the bright and dark branches), so it is finite and exact at
z = +1 and z = -1.

Values of z are checked to lie in [-1, 1]; values outside by at most :data:`Z_ROUNDING` (the
rounding of a propagation) are clipped to the interval, anything further raises
:class:`~nv_core.errors.ReadoutError`.
"""

import math
import numbers
from typing import Optional, Tuple

import numpy as np
from nv_core.errors import HistogramError, ReadoutError
from nv_core.parameters import DEFAULT_PARAMETERS, NVParameters
import scipy.optimize
from scipy.special import gammaln, pdtrc, xlogy

#: Readout models understood by this module.
MODELS = ('exact', 'poisson')
#: How far outside [-1, 1] a z may lie by rounding; such values are clipped.
Z_ROUNDING = 1e-12
#: Default tail bound of :func:`photon_cutoff`.
DEFAULT_TAIL = 1e-18
_LOG_HALF = math.log(0.5)


def _check_model(model: str) -> str:
    if model not in MODELS:
        raise ReadoutError('model', f'expected one of {list(MODELS)}, got {model!r}')
    return model


def _check_z(z) -> np.ndarray:
    try:
        arr = np.asarray(z, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ReadoutError('z', f'expected real numbers in [-1, 1], got {z!r}') from exc
    if not np.all(np.isfinite(arr)):
        raise ReadoutError('z', f'expected finite values in [-1, 1], got {z!r}')
    outside = np.abs(arr) > 1.0
    if np.any(outside):
        if np.any(np.abs(arr) > 1.0 + Z_ROUNDING):
            raise ReadoutError('z', f'expected values in [-1, 1], got {z!r}')
        arr = np.clip(arr, -1.0, 1.0)
    return arr


def _check_k_max(k_max, params: NVParameters) -> int:
    if k_max is None:
        return photon_cutoff(params)
    if isinstance(k_max, bool) or not isinstance(k_max, numbers.Integral) or k_max < 0:
        raise ReadoutError('k_max', f'expected an integer >= 0, got {k_max!r}')
    return int(k_max)


def poisson_pmf(k, mean) -> np.ndarray:
    """
    Return Pois(k; mean) = mean^k e^-mean / k!, broadcasting; exact at mean = 0.

    Underflows to 0 for very large k; :func:`log_poisson_pmf` does not.
    """
    k = np.asarray(k, dtype=float)
    mean = np.asarray(mean, dtype=float)
    return np.exp(xlogy(k, mean) - mean - gammaln(k + 1.0))


def log_poisson_pmf(k, mean) -> np.ndarray:
    """
    Return log Pois(k; mean) = k log(mean) - mean - log(k!), broadcasting.

    Exact at mean = 0 (0 for k = 0, -inf otherwise); the log of :func:`poisson_pmf` without
    its underflow at large k.
    """
    k = np.asarray(k, dtype=float)
    mean = np.asarray(mean, dtype=float)
    positive = mean > 0.0
    log_mean = np.log(np.where(positive, mean, 1.0))
    with np.errstate(invalid='ignore'):
        general = k * log_mean - mean - gammaln(k + 1.0)
    return np.where(positive, general, np.where(k == 0, 0.0, -np.inf))


def photon_cutoff(params: NVParameters = DEFAULT_PARAMETERS, tail: float = DEFAULT_TAIL) -> int:
    """
    Return the count k_max beyond which the bright and dark Poisson pmfs are below ``tail``.

    The default k_max of the count distributions and Fisher sums. For means below one the
    pmf decreases with k and bounds the remaining tail (k_max = 10 for the paper's means).
    """
    n = max(params.n0_photons, params.n1_photons)
    k = max(int(math.ceil(n)), 1)
    while float(poisson_pmf(k, n)) > tail:
        k += 1
    return k + 1


def mean_photons(z, params: NVParameters = DEFAULT_PARAMETERS) -> np.ndarray:
    """
    Return the mean detected photons per readout, n̄(z) = n0 p0 + n1 p1 = n̄0 (1 + C z).

    Eq. nbar of the paper, the same for both readout models; n̄0 = (n0 + n1)/2 is
    ``params.nbar0_photons`` (Eq. nbar0-C). Broadcasts over an array of z.
    """
    zz = _check_z(z)
    return params.nbar0_photons + 0.5 * (params.n0_photons - params.n1_photons) * zz


def log_count_probabilities(z, k_max: Optional[int] = None,
                            params: NVParameters = DEFAULT_PARAMETERS, *,
                            model: str = 'exact') -> np.ndarray:
    """
    Return log P(k | z) for k = 0..k_max, of shape shape(z) + (k_max + 1,).

    Exact model: log-sum-exp of log p0 + log Pois(k; n0) and log p1 + log Pois(k; n1), with
    log p0 = log1p(z) + log(1/2) and log p1 = log1p(-z) + log(1/2) (so z = +-1 is exact).
    Poisson model: log Pois(k; n̄(z)). ``k_max`` defaults to :func:`photon_cutoff`.
    """
    _check_model(model)
    zz = _check_z(z)[..., None]
    k = np.arange(_check_k_max(k_max, params) + 1)
    if model == 'poisson':
        return log_poisson_pmf(k, mean_photons(zz, params))
    with np.errstate(divide='ignore'):
        log_p0 = np.log1p(zz) + _LOG_HALF
        log_p1 = np.log1p(-zz) + _LOG_HALF
    return np.logaddexp(log_p0 + log_poisson_pmf(k, params.n0_photons),
                        log_p1 + log_poisson_pmf(k, params.n1_photons))


def count_probabilities(z, k_max: Optional[int] = None,
                        params: NVParameters = DEFAULT_PARAMETERS, *,
                        model: str = 'exact') -> np.ndarray:
    """
    Return the count distribution P(k | z) for k = 0..k_max, of shape shape(z) + (k_max + 1,).

    Exact model: the spin-projection mixture P(k | z) = p0 Pois(k; n0) + p1 Pois(k; n1),
    p0 = (1 + z)/2, p1 = (1 - z)/2. Poisson model: Pois(k; n̄0 (1 + C z)). ``k_max``
    defaults to :func:`photon_cutoff`, beyond which less than ~1e-18 of the probability lies.
    """
    _check_model(model)
    zz = _check_z(z)[..., None]
    k = np.arange(_check_k_max(k_max, params) + 1)
    if model == 'poisson':
        return poisson_pmf(k, mean_photons(zz, params))
    p0 = 0.5 * (1.0 + zz)
    p1 = 0.5 * (1.0 - zz)
    return p0 * poisson_pmf(k, params.n0_photons) + p1 * poisson_pmf(k, params.n1_photons)


def fisher_information_z(z, params: NVParameters = DEFAULT_PARAMETERS, *,
                         model: str = 'exact', k_max: Optional[int] = None) -> np.ndarray:
    """
    Return the Fisher information per shot about z, F_z = sum_k (dP(k|z)/dz)^2 / P(k|z).

    Exact model: dP(k)/dz = (Pois(k; n0) - Pois(k; n1)) / 2, summed to ``k_max`` (default
    :func:`photon_cutoff`). Poisson model: F_z = (n̄0 C)^2 / n̄(z). The Cramér-Rao bound of
    an unbiased estimate of z from N shots is 1 / (N F_z); multiply by (dz/dT)^2 for the
    information about temperature (:func:`fisher_photon_exact`, :func:`fisher_photon_poisson`).
    """
    _check_model(model)
    zz = _check_z(z)
    if model == 'poisson':
        slope = 0.5 * (params.n0_photons - params.n1_photons)      # n̄0 C
        with np.errstate(divide='ignore'):
            return slope ** 2 / mean_photons(zz, params)
    kmax = _check_k_max(k_max, params)
    k = np.arange(kmax + 1)
    diff = poisson_pmf(k, params.n0_photons) - poisson_pmf(k, params.n1_photons)
    prob = count_probabilities(zz, kmax, params)
    with np.errstate(divide='ignore', invalid='ignore'):
        terms = np.where(prob > 0.0, diff ** 2 / np.where(prob > 0.0, prob, 1.0), 0.0)
    return 0.25 * terms.sum(axis=-1)


def fisher_photon_exact(z, dz_dt_per_k, params: NVParameters = DEFAULT_PARAMETERS,
                        k_max: Optional[int] = None) -> np.ndarray:
    """
    Return the photon-counting Fisher information per shot about T, exact mixture [1/K^2].

    F = sum_k (dP(k)/dT)^2 / P(k) = F_z (dz/dT)^2 with dP(k)/dT = (z'/2) (Pois(k; n0) -
    Pois(k; n1)) (:func:`fisher_information_z`, ``model='exact'``); broadcasts z with z'.
    """
    dz = np.asarray(dz_dt_per_k, dtype=float)
    return fisher_information_z(z, params, model='exact', k_max=k_max) * dz ** 2


def fisher_photon_poisson(z, dz_dt_per_k,
                          params: NVParameters = DEFAULT_PARAMETERS) -> np.ndarray:
    """
    Return the photon-counting Fisher information per shot about T, Poisson approximation.

    Eq. FCph: F_C^(ph) = (dn̄/dT)^2 / n̄ = (n̄0 C z')^2 / (n̄0 (1 + C z)) [1/K^2], which is
    n̄0 C^2 z'^2 at z = 0 (Eq. eta-photon); broadcasts z with z'.
    """
    dz = np.asarray(dz_dt_per_k, dtype=float)
    return fisher_information_z(z, params, model='poisson') * dz ** 2


def _scalar_poisson_pmf(k: int, mean: float) -> float:
    # Pois(k; mean) for one count and one mean, the formula of poisson_pmf on Python floats
    # (math.lgamma instead of scipy's gammaln on 0-d arrays: the sampler's per-bin cost).
    if mean == 0.0:
        return 1.0 if k == 0 else 0.0
    return math.exp(k * math.log(mean) - mean - math.lgamma(k + 1.0))


def _poisson_histogram(shots: int, mean: float, rng: np.random.Generator) -> np.ndarray:
    # Sequential conditional binomials: h_k ~ Bin(remaining, P(k) / P(X >= k)).
    counts = []
    remaining = int(shots)
    mean = float(mean)
    k = 0
    while remaining > 0:
        p_k = _scalar_poisson_pmf(k, mean)
        tail = 1.0 if k == 0 else float(pdtrc(k - 1, mean))     # P(X >= k)
        q = 1.0 if tail <= p_k or tail <= 0.0 else p_k / tail
        h_k = remaining if q >= 1.0 else int(rng.binomial(remaining, q))
        counts.append(h_k)
        remaining -= h_k
        k += 1
    return np.array(counts if counts else [0], dtype=np.int64)


def _add(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros(max(a.size, b.size), dtype=np.int64)
    out[:a.size] += a
    out[:b.size] += b
    return out


def _trim(h: np.ndarray) -> np.ndarray:
    nonzero = np.flatnonzero(h)
    return h[:nonzero[-1] + 1] if nonzero.size else np.zeros(1, dtype=np.int64)


def sample_histogram(z: float, shots: int, rng: np.random.Generator,
                     params: NVParameters = DEFAULT_PARAMETERS, *,
                     model: str = 'exact') -> np.ndarray:
    """
    Draw the photon-count histogram of ``shots`` readouts of a spin with <sigma_z> = z.

    Exact model: N_bright ~ Binomial(N, p0), p0 = (1 + z)/2; the bright shots give
    Pois(n0) counts and the dark ones Pois(n1). Poisson model: every shot gives
    Pois(n̄0 (1 + C z)). Each Poisson histogram is drawn exactly by sequential conditional
    binomials (see the module docstring), so the cost does not grow with ``shots``
    (1e9 shots take microseconds).

    Parameters
    ----------
    z
        Spin expectation value in [-1, 1].
    shots
        Number of shots N >= 0.
    rng
        The source of randomness.
    params
        Sensor parameters (n0, n1).
    model
        ``'exact'`` or ``'poisson'``.

    Returns
    -------
    numpy.ndarray
        int64 histogram h with h[k] the number of shots that gave k photons, trimmed to the
        last non-zero bin (length >= 1); h.sum() == shots.

    """
    _check_model(model)
    zz = _check_z(z)
    if zz.ndim != 0:
        raise ReadoutError('z', f'expected a scalar, got shape {zz.shape}')
    if isinstance(shots, bool) or not isinstance(shots, numbers.Integral) or shots < 0:
        raise ReadoutError('shots', f'expected an integer >= 0, got {shots!r}')
    if not isinstance(rng, np.random.Generator):
        raise ReadoutError('rng', f'expected a numpy.random.Generator, got {type(rng).__name__}')
    shots = int(shots)
    zval = float(zz)
    if model == 'poisson':
        mean = float(mean_photons(zval, params))
        return _trim(_poisson_histogram(shots, mean, rng))
    p0 = min(max(0.5 * (1.0 + zval), 0.0), 1.0)
    bright = int(rng.binomial(shots, p0))
    hist = _add(_poisson_histogram(bright, params.n0_photons, rng),
                _poisson_histogram(shots - bright, params.n1_photons, rng))
    return _trim(hist)


def validate_histogram(histogram) -> np.ndarray:
    """
    Check a photon-count histogram and return it as a 1-D int64 array.

    Integer-valued floats are accepted (JSON round trips); booleans, NaN, infinities,
    fractional or negative entries, an empty array and any shape other than 1-D raise
    :class:`HistogramError` with the reason.
    """
    try:
        arr = np.asarray(histogram)
    except (TypeError, ValueError) as exc:
        raise HistogramError(f'expected a 1-D array of counts, got {histogram!r}'
                             ) from exc
    if arr.ndim != 1:
        raise HistogramError(f'expected a 1-D array, got shape {arr.shape}')
    if arr.size == 0:
        raise HistogramError('expected at least one bin, got an empty array')
    kind = arr.dtype.kind            # 'i', 'u' integers, 'f' floats ('b' booleans: refused)
    if kind not in 'iuf':
        raise HistogramError(f'expected integer counts, got dtype {arr.dtype}')
    if kind == 'u':                  # unsigned: only a count beyond int64 can be wrong
        if arr.itemsize >= 8 and int(arr.max()) >= 2 ** 63:
            raise HistogramError('count too large for int64')
        return arr.astype(np.int64)
    if kind == 'f':
        if np.any(np.isnan(arr)):
            raise HistogramError(f'NaN at bin {int(np.flatnonzero(np.isnan(arr))[0])}')
        if not np.all(np.isfinite(arr)):
            bad = int(np.flatnonzero(~np.isfinite(arr))[0])
            raise HistogramError(f'infinite count at bin {bad}')
        frac = arr != np.round(arr)
        if np.any(frac):
            bad = int(np.flatnonzero(frac)[0])
            raise HistogramError(f'non-integer count {arr[bad]!r} at bin {bad}')
        if np.any(np.abs(arr) >= 2.0 ** 63):
            raise HistogramError('count too large for int64')
    if np.any(arr < 0):
        bad = int(np.flatnonzero(arr < 0)[0])
        raise HistogramError(f'negative count {arr[bad]!r} at bin {bad}')
    return arr.astype(np.int64)


def total_shots(histogram) -> int:
    """Return the number of shots N = sum_k h_k."""
    return int(validate_histogram(histogram).sum())


def total_photons(histogram) -> int:
    """Return the number of detected photons sum_k k h_k."""
    h = validate_histogram(histogram)
    return int(np.dot(np.arange(h.size, dtype=np.int64), h))


def histogram_mean(histogram) -> float:
    """
    Return the mean count per shot sum_k k h_k / sum_k h_k.

    Raises :class:`HistogramError` for a histogram without shots.
    """
    h = validate_histogram(histogram)
    n = int(h.sum())
    if n == 0:
        raise HistogramError('the mean of a histogram without shots is undefined')
    return total_photons(h) / n


def histogram_variance(histogram) -> float:
    """Return the (population) variance of the count per shot."""
    h = validate_histogram(histogram)
    n = int(h.sum())
    if n == 0:
        raise HistogramError('the variance of a histogram without shots is undefined')
    k = np.arange(h.size, dtype=float)
    mean = float(np.dot(k, h)) / n
    return float(np.dot((k - mean) ** 2, h)) / n


def log_likelihood(histogram, z, params: NVParameters = DEFAULT_PARAMETERS, *,
                   model: str = 'exact') -> np.ndarray:
    """
    Log-likelihood of a count histogram, l(z) = sum_k h_k log P(k | z), vectorised over z.

    Parameters
    ----------
    histogram
        Photon-count histogram (validated by :func:`validate_histogram`).
    z
        Scalar or array of spin expectation values in [-1, 1], e.g. z(T) on a grid of
        temperatures from :func:`nv_core.response.response`.
    params, model
        Readout model (see the module docstring).

    Returns
    -------
    numpy.ndarray
        Array of the shape of ``z``. Bins with h_k = 0 contribute nothing (so an impossible
        count only makes l = -inf where it occurred, e.g. k > 0 at z = -1 when n1 = 0).

    """
    h = validate_histogram(histogram)
    logp = log_count_probabilities(z, h.size - 1, params, model=model)
    used = h > 0
    terms = np.where(used, h * np.where(used, logp, 0.0), 0.0)
    return terms.sum(axis=-1)


def score_z(histogram, z, params: NVParameters = DEFAULT_PARAMETERS, *,
            model: str = 'exact') -> np.ndarray:
    """
    Return dl/dz = sum_k h_k (dP(k|z)/dz) / P(k|z), vectorised over z.

    For both models P(k|z) is affine in z (exact) or Poisson in an affine mean, so l(z) is
    concave and the score decreases monotonically.
    """
    _check_model(model)
    h = validate_histogram(histogram)
    zz = _check_z(z)
    k = np.arange(h.size)
    if model == 'poisson':
        nbar = mean_photons(zz, params)
        slope = 0.5 * (params.n0_photons - params.n1_photons)      # n̄0 C
        photons = float(np.dot(k, h))
        with np.errstate(divide='ignore', invalid='ignore'):
            rate = np.where(photons > 0.0, photons / nbar, 0.0)
        return slope * (rate - float(h.sum()))
    prob = count_probabilities(zz, h.size - 1, params)
    dprob = 0.5 * (poisson_pmf(k, params.n0_photons) - poisson_pmf(k, params.n1_photons))
    used = h > 0
    with np.errstate(divide='ignore', invalid='ignore'):
        ratio = np.where(used, dprob / np.where(prob > 0.0, prob, 1.0), 0.0)
        ratio = np.where(used & (prob <= 0.0), np.inf * np.sign(dprob), ratio)
    return (h * ratio).sum(axis=-1)


def estimate_z(histogram, params: NVParameters = DEFAULT_PARAMETERS, *,
               model: str = 'exact') -> Tuple[float, float]:
    """
    Maximum-likelihood z from a histogram, and its Cramér-Rao standard error.

    The log-likelihood is concave in z, so the maximiser on [-1, 1] is the root of the
    score (:func:`score_z`, Brent's method) or a boundary. The error is
    1 / sqrt(N F_z(z_hat)) with :func:`fisher_information_z`.
    """
    h = validate_histogram(histogram)
    n = int(h.sum())
    if n == 0:
        raise HistogramError('cannot estimate z from a histogram without shots')
    lo, hi = -1.0, 1.0
    s_lo = float(score_z(h, lo, params, model=model))
    s_hi = float(score_z(h, hi, params, model=model))
    if s_lo <= 0.0:
        z_hat = lo
    elif s_hi >= 0.0:
        z_hat = hi
    else:
        z_hat = scipy.optimize.brentq(lambda x: float(score_z(h, x, params, model=model)),
                                      lo, hi, xtol=1e-14, rtol=4 * np.finfo(float).eps)
    info = float(fisher_information_z(z_hat, params, model=model))
    return float(z_hat), float(1.0 / math.sqrt(n * info))
