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

"""
Optimal control: decoherence-aware Euler angles, the Ramsey phase, global rate optima.

At fixed depth d and interrogation time t = d tau the 3(d+1) Euler angles
phi = (alpha_0, beta_0, gamma_0, ..., alpha_d, beta_d, gamma_d) are chosen to maximise one
of the paper's objectives (Eq. objectives) at the operating temperature:

* ``'fisher'``: F_C^(z) = (dz/dT)^2 / (1 - z^2) (default; at fixed (d, t) the same maximiser
  as F_C^(z) / t_cyc);
* ``'chi'``: chi_T^2 = (dz/dT)^2;
* ``'photon_rate'``: F_C^(ph) / t_cyc with the Poisson photon model.

L-BFGS-B runs from many seeded, uniformly random starts in [-pi, pi]^{3(d+1)} with the
analytic gradient of :class:`nv_core.response.BlockModel` (or scipy's finite differences, for
comparison). ``bounds='box'`` uses the paper's bounds [-pi, pi]; ``bounds='periodic'``
(default) treats the angles as periodic (unbounded search, angles wrapped into [-pi, pi)
afterwards), which avoids restarts stuck on the box. ``method='de'`` runs differential
evolution followed by L-BFGS-B polishing, as in the paper's reliability appendix.

The Ramsey baseline is optimised over its readout phase in closed form: with
dz/dT(phi) = a sin(phi) + b cos(phi), the optimum is |dz/dT| = hypot(a, b).
"""

from dataclasses import dataclass, field
import math
import numbers
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
from nv_core.errors import OptionError, UnknownOptionError
from nv_core.information import cycle_time_s, fisher_binary
from nv_core.parameters import (DEFAULT_OVERHEAD_S, DEFAULT_PARAMETERS, DEFAULT_T_P_S,
                                NVParameters)
from nv_core.programs import PulseProgram, qsp, ramsey
from nv_core.response import BlockModel, propagate_free, response
import scipy.optimize

OBJECTIVES = ('fisher', 'chi', 'photon_rate')
_SAT = 1e-12


def wrap_angles(angles: np.ndarray) -> np.ndarray:
    """Wrap angles into [-pi, pi)."""
    return (np.asarray(angles, dtype=float) + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class ControlResult:
    """
    Outcome of one optimisation at fixed (d, t).

    ``angles_rad`` is the best (d+1, 3) angle array; ``value`` its objective; ``restart_values``
    the objective reached by every restart (sorted, best first).
    """

    depth: int
    interrogation_time_s: float
    temperature_k: float
    objective: str
    angles_rad: np.ndarray
    value: float
    z: float
    dz_dt_per_k: float
    restart_values: np.ndarray
    n_evaluations: int
    #: Sensor parameters the angles were optimised for.
    params: NVParameters = field(default=DEFAULT_PARAMETERS, repr=False)

    @property
    def chi_per_k(self) -> float:
        """chi_T = |dz/dT| of the optimum [1/K]."""
        return abs(self.dz_dt_per_k)

    @property
    def fisher(self) -> float:
        """F_C^(z) of the optimum [1/K^2]."""
        return float(fisher_binary(self.z, self.dz_dt_per_k))

    @property
    def tau_s(self) -> float:
        """Block duration t / d [s]."""
        return self.interrogation_time_s / self.depth

    def program(self, **timing: Any) -> PulseProgram:
        """
        Return the optimum as a QSP pulse program.

        By default the drive is resonant at ``temperature_k`` for the sensor ``params`` the
        angles were optimised for (the frame of the optimisation); ``timing`` overrides.
        """
        timing.setdefault('operating_temperature_k', self.temperature_k)
        timing.setdefault('params', self.params)
        return qsp(self.angles_rad.tolist(), self.tau_s, **timing)


class _Objective:
    """Negative objective and its gradient over the flat angle vector, for minimisation."""

    def __init__(self, model: BlockModel, objective: str, params: NVParameters,
                 cycle_time: float) -> None:
        self.model = model
        self.objective = objective
        self.params = params
        self.cycle_time = cycle_time
        self.n_evaluations = 0

    def value_of(self, z: float, dz: float) -> float:
        if self.objective == 'fisher':
            return dz * dz / max(1.0 - z * z, _SAT)
        if self.objective == 'chi':
            return dz * dz
        nbar0 = self.params.nbar0_photons
        c = self.params.contrast
        return (nbar0 * c * dz) ** 2 / (nbar0 * (1.0 + c * z)) / self.cycle_time

    def __call__(self, x: np.ndarray) -> Tuple[float, np.ndarray]:
        self.n_evaluations += 1
        z, dz, gz, gdz = self.model.evaluate(x)
        if self.objective == 'fisher':
            den = max(1.0 - z * z, _SAT)
            val = dz * dz / den
            grad = 2.0 * dz / den * gdz + 2.0 * z * dz * dz / den ** 2 * gz
        elif self.objective == 'chi':
            val = dz * dz
            grad = 2.0 * dz * gdz
        else:
            nbar0 = self.params.nbar0_photons
            c = self.params.contrast
            nbar = nbar0 * (1.0 + c * z)
            k = (nbar0 * c) ** 2 / self.cycle_time
            val = k * dz * dz / nbar
            grad = k * (2.0 * dz / nbar * gdz - dz * dz * nbar0 * c / nbar ** 2 * gz)
        return -val, -grad

    def value_only(self, x: np.ndarray) -> float:
        self.n_evaluations += 1
        z, dz, _, _ = self.model.evaluate(x, gradient=False)
        return -self.value_of(z, dz)

    def values_batch(self, x: np.ndarray) -> np.ndarray:
        """Negative objective of a population, ``x`` of shape (3(d+1), S) (scipy's layout)."""
        x = np.asarray(x, dtype=float)
        n_sets = x.shape[1]
        self.n_evaluations += n_sets
        z, dz = _batch_response(self.model, x.T)
        if self.objective == 'fisher':
            return -dz * dz / np.maximum(1.0 - z * z, _SAT)
        if self.objective == 'chi':
            return -dz * dz
        nbar0 = self.params.nbar0_photons
        c = self.params.contrast
        return -(nbar0 * c * dz) ** 2 / (nbar0 * (1.0 + c * z)) / self.cycle_time


def _batch_response(model: BlockModel, angle_sets: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """
    Evaluate z and dz/dT of many angle sets at once (batched forward pass of BlockModel).

    ``angle_sets`` has shape (S, 3(d+1)); returns two arrays of shape (S,). The propagation
    engine :func:`nv_core.response.propagate_free` with the model's free-evolution map and
    the S angle sets as its batch axis.
    """
    n_sets = angle_sets.shape[0]
    res = propagate_free(np.asarray(angle_sets, dtype=float).reshape(n_sets, model.depth + 1, 3),
                         model.free)
    return res.z, res.dz_dt_per_k


_LBFGS_OPTIONS = {'maxiter': 5000, 'ftol': 1e-15, 'gtol': 1e-10, 'maxcor': 20}


def optimize_qsp(depth: int, interrogation_time_s: float, *,
                 temperature_k: Optional[float] = None,
                 params: NVParameters = DEFAULT_PARAMETERS,
                 objective: str = 'fisher', restarts: int = 16,
                 rng: np.random.Generator,
                 bounds: str = 'periodic', method: str = 'lbfgsb',
                 gradient: str = 'analytic',
                 initial: Optional[Sequence[np.ndarray]] = None,
                 t_p_s: float = DEFAULT_T_P_S, overhead_s: float = DEFAULT_OVERHEAD_S,
                 options: Optional[Dict[str, Any]] = None) -> ControlResult:
    """
    Maximise an objective over the Euler angles of a depth-d sequence at fixed t = d tau.

    Parameters
    ----------
    depth, interrogation_time_s
        Depth d >= 1 and nominal interrogation time t [s]; tau = t / d.
    temperature_k
        Operating temperature (default ``params.t_target_k``); the drive is resonant there,
        for the sensor ``params``.
    params
        Sensor parameters (default: the paper's).
    objective
        One of ``'fisher'``, ``'chi'``, ``'photon_rate'``.
    restarts
        Number of uniformly random starts. Ignored by ``method='de'``, whose population
        replaces them.
    rng
        Generator of the random starts and of the DE seed (required: no hidden default
        seed; pass ``numpy.random.default_rng(seed)``).
    bounds
        ``'periodic'`` (unbounded, wrapped) or ``'box'`` ([-pi, pi] as in the paper).
    method
        ``'lbfgsb'`` or ``'de'`` (differential evolution over the box [-pi, pi], population
        evaluated in vectorised batches, then L-BFGS-B polishing with ``bounds``).
    gradient
        ``'analytic'`` (adjoint) or ``'numeric'`` (scipy finite differences; for benchmarks).
    initial
        Extra starting points (e.g. a neighbouring optimum), tried before the random ones.
    t_p_s, overhead_s
        Cycle timing used by the ``'photon_rate'`` objective.
    options
        Overrides of the L-BFGS-B options (unknown keys are rejected).

    """
    if objective not in OBJECTIVES:
        raise OptionError(f'objective must be one of {list(OBJECTIVES)}, got {objective!r}')
    if bounds not in ('periodic', 'box'):
        raise OptionError(f"bounds must be 'periodic' or 'box', got {bounds!r}")
    if method not in ('lbfgsb', 'de'):
        raise OptionError(f"method must be 'lbfgsb' or 'de', got {method!r}")
    if gradient not in ('analytic', 'numeric'):
        raise OptionError(f"gradient must be 'analytic' or 'numeric', got {gradient!r}")
    opts = dict(_LBFGS_OPTIONS)
    if options:
        unknown = sorted(set(options) - set(_LBFGS_OPTIONS))
        if unknown:
            raise UnknownOptionError(f'unknown L-BFGS-B option(s) {unknown}; '
                                     f'allowed {sorted(_LBFGS_OPTIONS)}')
        opts.update(options)
    depth = int(depth)
    if depth < 1:
        raise OptionError(f'depth must be >= 1, got {depth}')
    if not interrogation_time_s > 0.0:
        raise OptionError(f'interrogation_time_s must be > 0, got {interrogation_time_s!r}')
    if (isinstance(restarts, bool) or not isinstance(restarts, numbers.Integral)
            or restarts < 0):
        raise OptionError(f'restarts must be an integer >= 0, got {restarts!r}')
    if not isinstance(rng, np.random.Generator):
        raise OptionError(f'rng must be a numpy.random.Generator, got {type(rng).__name__}')
    temp = params.t_target_k if temperature_k is None else float(temperature_k)
    tau = interrogation_time_s / depth
    model = BlockModel(depth, tau, temp, params)
    tcyc = float(cycle_time_s(interrogation_time_s, depth + 1, t_p_s=t_p_s,
                              overhead_s=overhead_s))
    fun = _Objective(model, objective, params, tcyc)
    n = 3 * (depth + 1)
    box = [(-math.pi, math.pi)] * n
    lb_bounds = box if bounds == 'box' else None

    def local(x0):
        if gradient == 'analytic':
            return scipy.optimize.minimize(fun, x0, jac=True, method='L-BFGS-B',
                                           bounds=lb_bounds, options=opts)
        return scipy.optimize.minimize(fun.value_only, x0, jac=None, method='L-BFGS-B',
                                       bounds=lb_bounds, options=opts)

    extra = [np.asarray(s, dtype=float).reshape(-1) for s in (initial or [])]
    for i, x0 in enumerate(extra):
        if x0.shape != (n,) or not np.all(np.isfinite(x0)):
            raise OptionError(f'initial[{i}] must hold {n} finite angles for depth {depth}, '
                              f'got shape {x0.shape}')
    values = []
    best_x, best_f = None, math.inf
    if method == 'de':
        # The population replaces the random restarts; evaluated in batches (vectorized).
        seed = int(rng.integers(2 ** 31))
        de = scipy.optimize.differential_evolution(
            fun.values_batch, box, seed=seed, polish=False, tol=1e-10, maxiter=3000,
            vectorized=True, updating='deferred')
        starts = [de.x] + extra
    else:
        starts = extra + [rng.uniform(-math.pi, math.pi, n) for _ in range(int(restarts))]
        if not starts:
            raise OptionError('restarts must be >= 1 when no initial point is given')
    for x0 in starts:
        res = local(x0)
        values.append(-float(res.fun))
        if res.fun < best_f:
            best_f, best_x = float(res.fun), res.x
    angles = wrap_angles(best_x).reshape(depth + 1, 3)
    z, dz, _, _ = model.evaluate(angles, gradient=False)
    return ControlResult(depth=depth, interrogation_time_s=float(interrogation_time_s),
                         temperature_k=temp, objective=objective, angles_rad=angles,
                         value=-best_f, z=float(z), dz_dt_per_k=float(dz),
                         restart_values=np.sort(np.array(values))[::-1],
                         n_evaluations=fun.n_evaluations, params=params)


# --------------------------------------------------------------------------- Ramsey
@dataclass(frozen=True)
class RamseyOptimum:
    """Phase-optimised Ramsey at interrogation time(s) t: readout phase, z, dz/dT, chi, F."""

    interrogation_time_s: np.ndarray
    phase_rad: np.ndarray
    z: np.ndarray
    dz_dt_per_k: np.ndarray

    @property
    def chi_per_k(self) -> np.ndarray:
        """chi_T [1/K]."""
        return np.abs(self.dz_dt_per_k)

    @property
    def fisher(self) -> np.ndarray:
        """F_C^(z) [1/K^2]."""
        return fisher_binary(self.z, self.dz_dt_per_k)


def optimize_ramsey(interrogation_time_s, *, temperature_k: Optional[float] = None,
                    params: NVParameters = DEFAULT_PARAMETERS,
                    mw_frequency_hz: Optional[float] = None) -> RamseyOptimum:
    """
    Ramsey with the readout phase maximising chi_T, in closed form, at each time t.

    With U_1 = Rx(pi/2) Rz(phi) the measured z is the y component after Rz(phi), so
    z(phi) = x sin(phi) + y cos(phi) and dz/dT(phi) = x' sin(phi) + y' cos(phi); the maximum
    of |dz/dT| is hypot(x', y') at phi = atan2(x', y').
    """
    temp = params.t_target_k if temperature_k is None else float(temperature_k)
    times = np.atleast_1d(np.asarray(interrogation_time_s, dtype=float))
    phases = np.empty_like(times)
    zs = np.empty_like(times)
    dzs = np.empty_like(times)
    kwargs = {'operating_temperature_k': temp, 'params': params}
    if mw_frequency_hz is not None:
        kwargs['mw_frequency_hz'] = mw_frequency_hz
    for i, t in enumerate(times):
        r0 = response(ramsey(t, 0.0, **kwargs), temp, params)
        r1 = response(ramsey(t, 0.5 * math.pi, **kwargs), temp, params)
        a, b = float(r1.dz_dt_per_k), float(r0.dz_dt_per_k)
        phi = math.atan2(a, b)
        x, y = float(r1.z), float(r0.z)
        phases[i] = phi
        zs[i] = x * math.sin(phi) + y * math.cos(phi)
        dzs[i] = a * math.sin(phi) + b * math.cos(phi)
    shape = np.shape(interrogation_time_s)
    return RamseyOptimum(interrogation_time_s=times.reshape(shape),
                         phase_rad=phases.reshape(shape), z=zs.reshape(shape),
                         dz_dt_per_k=dzs.reshape(shape))


# ------------------------------------------------------------------ grids and rates
#: The paper's interrogation-time grid, t / T2* (docs/physics.md, "Notes for reproducing the
#: paper").
PAPER_GRID_T_OVER_T2STAR = (0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0)


def optimize_grid(depth: int, times_s: Sequence[float], *, restarts: int = 16,
                  rng: np.random.Generator, warm_start: bool = True,
                  progress=None, **kwargs: Any) -> List[ControlResult]:
    """
    Optimise a depth-d sequence at each interrogation time of a grid.

    With ``warm_start`` the optimum of the previous grid point (angles unchanged, tau rescaled)
    is tried first, beside the random restarts. ``progress`` is called once per point.
    ``rng`` (required) draws the random starts of every point, in order.
    """
    out: List[ControlResult] = []
    for t in times_s:
        init = [out[-1].angles_rad] if (warm_start and out) else None
        out.append(optimize_qsp(depth, float(t), restarts=restarts, rng=rng, initial=init,
                                **kwargs))
        if progress is not None:
            progress()
    return out


@dataclass(frozen=True)
class RateOptimum:
    """Continuous optimum over t of the Fisher rate F_C^(z) / t_cyc for one protocol."""

    protocol: str
    depth: int
    interrogation_time_s: float
    rate_per_k2_s: float
    fisher: float
    angles_rad: Optional[np.ndarray] = field(default=None)


def global_rate_optimum(depth: Optional[int], *, overhead_s: float = DEFAULT_OVERHEAD_S,
                        t_p_s: float = DEFAULT_T_P_S, t_dose_s: float = 0.0,
                        params: NVParameters = DEFAULT_PARAMETERS,
                        t_bounds_s: Tuple[float, float] = (0.05e-6, 12e-6),
                        restarts: int = 8, rng: Optional[np.random.Generator] = None,
                        xatol_s: float = 1e-10) -> RateOptimum:
    """
    Maximise F_C^(z)(t) / t_cyc(t) continuously over t (``depth=None``: Ramsey).

    A coarse geometric scan of ``t_bounds_s`` (16 points) brackets the optimum; at every scan
    point the angles are optimised from ``restarts`` seeded random starts plus the optimum of
    the previous scan point. A bounded Brent search then refines t inside the bracket; there
    each trial t is warm-started from the optimum of the nearest t already evaluated (no
    random restarts: the landscape moves smoothly with t).

    Parameters
    ----------
    depth
        QSP depth d, or ``None`` for phase-optimised Ramsey (closed-form phase).
    overhead_s, t_p_s, t_dose_s
        Cycle timing of Eq. tcyc-dose; n_p = d + 1 pulses for QSP, 2 for Ramsey.
    t_bounds_s
        Search interval of the interrogation time t [s].
    restarts, rng
        Random starts per scan point and their generator: required for QSP (no hidden
        default seed; :class:`~nv_core.errors.OptionError` without it); Ramsey
        (``depth=None``) draws nothing and needs none.
    params
        Sensor parameters (default: the paper's).
    xatol_s
        Absolute tolerance of the Brent search on t [s].

    """
    if depth is not None and not isinstance(rng, np.random.Generator):
        raise OptionError(f'rng must be a numpy.random.Generator, got {type(rng).__name__}')
    n_p = 2 if depth is None else depth + 1
    cache: Dict[float, Tuple[float, Optional[np.ndarray]]] = {}
    phase = {'scan': True}

    def fisher_at(t: float) -> Tuple[float, Optional[np.ndarray]]:
        if t in cache:
            return cache[t]
        if depth is None:
            val = float(optimize_ramsey(t, params=params).fisher)
            ang = None
        else:
            init = None
            if cache:
                nearest = min(cache, key=lambda u: abs(u - t))
                init = [cache[nearest][1]]
            res = optimize_qsp(depth, t, params=params,
                               restarts=restarts if phase['scan'] or not init else 0,
                               rng=rng, initial=init)
            val, ang = res.value, res.angles_rad
        cache[t] = (val, ang)
        return cache[t]

    def neg_rate(t: float) -> float:
        f, _ = fisher_at(t)
        return -f / float(cycle_time_s(t, n_p, t_p_s=t_p_s, overhead_s=overhead_s,
                                       t_dose_s=t_dose_s))

    lo, hi = t_bounds_s
    scan = np.geomspace(lo, hi, 16)
    vals = [neg_rate(float(t)) for t in scan]
    phase['scan'] = False
    i = int(np.argmin(vals))
    a, b = scan[max(i - 1, 0)], scan[min(i + 1, len(scan) - 1)]
    res = scipy.optimize.minimize_scalar(neg_rate, bounds=(a, b), method='bounded',
                                         options={'xatol': xatol_s})
    t_opt = float(res.x) if res.fun <= vals[i] else float(scan[i])
    f, ang = fisher_at(t_opt)
    return RateOptimum(protocol='ramsey' if depth is None else 'qsp',
                       depth=1 if depth is None else depth, interrogation_time_s=t_opt,
                       rate_per_k2_s=-neg_rate(t_opt), fisher=f, angles_rad=ang)


if __name__ == '__main__':      # python -m nv_core.control: the ROS-free commands
    # Named, not imported: the command line imports the library (nv_core.library), which
    # imports this module; the library itself has no import of its command line.
    import runpy
    runpy.run_module('nv_core.control_cli', run_name='__main__', alter_sys=True)
