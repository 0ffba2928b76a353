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

"""Optimal control: decoherence-aware Euler angles, the Ramsey phase, global rate optima.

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

from dataclasses import asdict, dataclass, field
import json
import math
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
import scipy.optimize

from nv_core.errors import OptionError, TableError
from nv_core.information import cycle_time_s, fisher_binary
from nv_core.parameters import DEFAULT_PARAMETERS, NVParameters
from nv_core.programs import PulseProgram, qsp, ramsey
from nv_core.response import BlockModel, response

OBJECTIVES = ('fisher', 'chi', 'photon_rate')
_SAT = 1e-12


def wrap_angles(angles: np.ndarray) -> np.ndarray:
    """Wrap angles into [-pi, pi)."""
    return (np.asarray(angles, dtype=float) + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class ControlResult:
    """Outcome of one optimisation at fixed (d, t).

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
        """The optimum as a QSP pulse program (resonant at ``temperature_k`` by default)."""
        timing.setdefault('operating_temperature_k', self.temperature_k)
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
        nbar0 = self.params.mean_photons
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
            nbar0 = self.params.mean_photons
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


_LBFGS_OPTIONS = {'maxiter': 5000, 'ftol': 1e-15, 'gtol': 1e-10, 'maxcor': 20}


def optimize_qsp(depth: int, interrogation_time_s: float, *,
                 temperature_k: Optional[float] = None,
                 params: NVParameters = DEFAULT_PARAMETERS,
                 objective: str = 'fisher', restarts: int = 16,
                 rng: Optional[np.random.Generator] = None,
                 bounds: str = 'periodic', method: str = 'lbfgsb',
                 gradient: str = 'analytic',
                 initial: Optional[Sequence[np.ndarray]] = None,
                 t_p_s: float = 50e-9, overhead_s: float = 2.3e-6,
                 options: Optional[Dict[str, Any]] = None) -> ControlResult:
    """Maximise an objective over the Euler angles of a depth-d sequence at fixed t = d tau.

    Parameters
    ----------
    depth, interrogation_time_s
        Depth d >= 1 and nominal interrogation time t [s]; tau = t / d.
    temperature_k
        Operating temperature (default ``params.t_target_k``); the drive is resonant there.
    objective
        One of ``'fisher'``, ``'chi'``, ``'photon_rate'``.
    restarts
        Number of uniformly random starts (seeded by ``rng``; default seed 0).
    bounds
        ``'periodic'`` (unbounded, wrapped) or ``'box'`` ([-pi, pi] as in the paper).
    method
        ``'lbfgsb'`` or ``'de'`` (differential evolution + L-BFGS-B polish).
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
            raise OptionError(f'unknown L-BFGS-B option(s) {unknown}; '
                              f'allowed {sorted(_LBFGS_OPTIONS)}')
        opts.update(options)
    depth = int(depth)
    if depth < 1:
        raise OptionError(f'depth must be >= 1, got {depth}')
    if not interrogation_time_s > 0.0:
        raise OptionError(f'interrogation_time_s must be > 0, got {interrogation_time_s!r}')
    if rng is None:
        rng = np.random.default_rng(0)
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

    starts = [np.asarray(s, dtype=float).reshape(-1) for s in (initial or [])]
    starts += [rng.uniform(-math.pi, math.pi, n) for _ in range(int(restarts))]
    if not starts:
        raise OptionError('restarts must be >= 1 when no initial point is given')
    values = []
    best_x, best_f = None, math.inf
    if method == 'de':
        seed = int(rng.integers(2 ** 31))
        de = scipy.optimize.differential_evolution(
            fun.value_only, box, seed=seed, polish=False, tol=1e-10, maxiter=3000)
        starts = [de.x] + starts[:len(initial or [])]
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
                         n_evaluations=fun.n_evaluations)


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
    """Ramsey with the readout phase maximising chi_T, in closed form, at each time t.

    With U_1 = Rx(pi/2) Rz(phi) the measured z is the y component after Rz(phi), so
    z(phi) = x sin(phi) + y cos(phi) and dz/dT(phi) = x' sin(phi) + y' cos(phi); the maximum
    of |dz/dT| is hypot(x', y') at phi = atan2(x', y').
    """
    temp = params.t_target_k if temperature_k is None else float(temperature_k)
    times = np.atleast_1d(np.asarray(interrogation_time_s, dtype=float))
    phases = np.empty_like(times)
    zs = np.empty_like(times)
    dzs = np.empty_like(times)
    kwargs = {'operating_temperature_k': temp}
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
    return RamseyOptimum(interrogation_time_s=times.reshape(shape), phase_rad=phases.reshape(shape),
                         z=zs.reshape(shape), dz_dt_per_k=dzs.reshape(shape))


# ------------------------------------------------------------------ grids and rates
#: The paper's interrogation-time grid, t / T2* (see DESIGN.md notes).
PAPER_GRID_T_OVER_T2STAR = (0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0)


def optimize_grid(depth: int, times_s: Sequence[float], *, restarts: int = 16,
                  rng: Optional[np.random.Generator] = None, warm_start: bool = True,
                  progress=None, **kwargs: Any) -> List[ControlResult]:
    """Optimise a depth-d sequence at each interrogation time of a grid.

    With ``warm_start`` the optimum of the previous grid point (angles unchanged, tau rescaled)
    is tried first, beside the random restarts. ``progress`` is called once per point.
    """
    if rng is None:
        rng = np.random.default_rng(0)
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


def global_rate_optimum(depth: Optional[int], *, overhead_s: float = 2.3e-6,
                        t_p_s: float = 50e-9, t_dose_s: float = 0.0,
                        params: NVParameters = DEFAULT_PARAMETERS,
                        t_bounds_s: Tuple[float, float] = (0.05e-6, 12e-6),
                        restarts: int = 8, rng: Optional[np.random.Generator] = None,
                        xatol_s: float = 1e-10) -> RateOptimum:
    """Maximise F_C^(z)(t) / t_cyc(t) continuously over t (``depth=None``: Ramsey).

    The angles are re-optimised at every trial t (warm-started from the best so far, with
    ``restarts`` random starts on the first evaluations), inside a bounded Brent search
    seeded by a coarse scan of ``t_bounds_s``.
    """
    if rng is None:
        rng = np.random.default_rng(0)
    n_p = 2 if depth is None else depth + 1
    cache: Dict[float, Tuple[float, Optional[np.ndarray]]] = {}
    best: Dict[str, Any] = {'angles': None}

    def fisher_at(t: float) -> Tuple[float, Optional[np.ndarray]]:
        if t in cache:
            return cache[t]
        if depth is None:
            val = float(optimize_ramsey(t, params=params).fisher)
            ang = None
        else:
            init = [best['angles']] if best['angles'] is not None else None
            res = optimize_qsp(depth, t, params=params, restarts=restarts, rng=rng,
                               initial=init)
            val, ang = res.value, res.angles_rad
            best['angles'] = ang
        cache[t] = (val, ang)
        return cache[t]

    def neg_rate(t: float) -> float:
        f, _ = fisher_at(t)
        return -f / float(cycle_time_s(t, n_p, t_p_s=t_p_s, overhead_s=overhead_s,
                                       t_dose_s=t_dose_s))

    lo, hi = t_bounds_s
    scan = np.geomspace(lo, hi, 16)
    vals = [neg_rate(float(t)) for t in scan]
    i = int(np.argmin(vals))
    a, b = scan[max(i - 1, 0)], scan[min(i + 1, len(scan) - 1)]
    res = scipy.optimize.minimize_scalar(neg_rate, bounds=(a, b), method='bounded',
                                         options={'xatol': xatol_s})
    t_opt = float(res.x) if res.fun <= vals[i] else float(scan[i])
    f, ang = fisher_at(t_opt)
    return RateOptimum(protocol='ramsey' if depth is None else 'qsp',
                       depth=1 if depth is None else depth, interrogation_time_s=t_opt,
                       rate_per_k2_s=-neg_rate(t_opt), fisher=f, angles_rad=ang)


# --------------------------------------------------------------------- angle tables
@dataclass(frozen=True)
class AngleEntry:
    """One tabulated optimum: depth, t/T2*, tau, angles and the figures it reached."""

    depth: int
    t_over_t2star: float
    tau_s: float
    angles_rad: Tuple[Tuple[float, float, float], ...]
    chi_per_k: float
    fisher: float
    objective: str = 'fisher'
    temperature_k: float = 305.0

    def program(self, **timing: Any) -> PulseProgram:
        """The entry as a QSP pulse program."""
        timing.setdefault('operating_temperature_k', self.temperature_k)
        return qsp([list(r) for r in self.angles_rad], self.tau_s, **timing)


class AngleTable:
    """A set of optimal-angle entries that can be saved to / loaded from JSON.

    The JSON form is ``{"format": "nv_core.angle_table/1", "parameters": {...},
    "entries": [{"depth": ..., "t_over_t2star": ..., "tau_s": ..., "angles_rad": [[...]],
    "chi_per_k": ..., "fisher": ..., "objective": ..., "temperature_k": ...}, ...]}``.
    """

    FORMAT = 'nv_core.angle_table/1'

    def __init__(self, entries: Sequence[AngleEntry] = (),
                 params: NVParameters = DEFAULT_PARAMETERS) -> None:
        self.entries: List[AngleEntry] = list(entries)
        self.params = params

    def add(self, result: ControlResult) -> AngleEntry:
        """Append an optimisation result."""
        entry = AngleEntry(depth=result.depth,
                           t_over_t2star=result.interrogation_time_s / self.params.t2_star_s,
                           tau_s=result.tau_s,
                           angles_rad=tuple(tuple(float(a) for a in row)
                                            for row in result.angles_rad),
                           chi_per_k=result.chi_per_k, fisher=result.fisher,
                           objective=result.objective, temperature_k=result.temperature_k)
        self.entries.append(entry)
        return entry

    def lookup(self, depth: int, t_over_t2star: Optional[float] = None) -> AngleEntry:
        """Entry of a depth at t/T2* (nearest), or the one of largest Fisher information."""
        cands = [e for e in self.entries if e.depth == depth]
        if not cands:
            raise TableError(f'no entry of depth {depth}; depths present: '
                             f'{sorted({e.depth for e in self.entries})}')
        if t_over_t2star is None:
            return max(cands, key=lambda e: e.fisher)
        return min(cands, key=lambda e: abs(e.t_over_t2star - t_over_t2star))

    def to_dict(self) -> Dict[str, Any]:
        """JSON-serialisable form."""
        return {'format': self.FORMAT, 'parameters': self.params.to_dict(),
                'entries': [dict(asdict(e), angles_rad=[list(r) for r in e.angles_rad])
                            for e in self.entries]}

    @classmethod
    def from_dict(cls, data: Dict[str, Any]) -> 'AngleTable':
        """Validate and build from the JSON form."""
        if not isinstance(data, dict) or data.get('format') != cls.FORMAT:
            raise TableError(f'angle table: expected format {cls.FORMAT!r}')
        params = NVParameters.from_dict(data.get('parameters', {}))
        entries = []
        for i, raw in enumerate(data.get('entries', [])):
            try:
                ang = np.asarray(raw['angles_rad'], dtype=float)
                depth = int(raw['depth'])
                if ang.shape != (depth + 1, 3) or not np.all(np.isfinite(ang)):
                    raise TableError(f'entry {i}: angles_rad must be a finite '
                                     f'({depth + 1}, 3) array, got shape {ang.shape}')
                entries.append(AngleEntry(
                    depth=depth, t_over_t2star=float(raw['t_over_t2star']),
                    tau_s=float(raw['tau_s']),
                    angles_rad=tuple(tuple(float(a) for a in row) for row in ang),
                    chi_per_k=float(raw['chi_per_k']), fisher=float(raw['fisher']),
                    objective=str(raw.get('objective', 'fisher')),
                    temperature_k=float(raw.get('temperature_k', 305.0))))
            except (KeyError, TypeError, ValueError) as exc:
                if isinstance(exc, TableError):
                    raise
                raise TableError(f'entry {i}: malformed ({exc!r})') from exc
        return cls(entries, params)

    def save(self, path) -> None:
        """Write the table as JSON."""
        with open(path, 'w', encoding='utf-8') as fh:
            json.dump(self.to_dict(), fh, indent=1)

    @classmethod
    def load(cls, path) -> 'AngleTable':
        """Read a table written by :meth:`save`."""
        with open(path, encoding='utf-8') as fh:
            try:
                data = json.load(fh)
            except json.JSONDecodeError as exc:
                raise TableError(f'angle table {path}: invalid JSON ({exc})') from exc
        return cls.from_dict(data)
