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
Reproduction of the paper's tables and figures (``python -m nv_core.paper``, ``nv-core-paper``).

Subcommands (each prints a table to stdout; ``--json OUT`` / ``--csv OUT`` write the rows):

* ``summary``: Table "summary" (tab:summary). Per depth d the F_C^(z)-optimal angles are found
  at every t/T2* of the grid; chi_T^peak and F^peak are maxima over the grid and
  G_chi = chi^peak_QSP / chi^peak_Ram, G_F = F^peak_QSP / F^peak_Ram,
  G_photon = max_t (F^(ph)/n̄_cyc)_QSP / max_t (F^(ph)/n̄_cyc)_Ram (Poisson model, Eq.
  Fperphoton), and the global Fisher-rate gains
  G_rate = max_t (F / t_cyc^(d)) / max_t (F / t_cyc^Ram) with t_p = 50 ns at
  t_ovh = 2.3 us and 100 us (Eq. peak-gains). ``--continuous`` adds the continuous optimum
  over t (:func:`nv_core.control.global_rate_optimum`).
* ``overhead``: the overhead table of Sec. "The duty cycle sets the rate gain" (G_rate at
  t_ovh/T2* in {0, 1.15, 4, 10, 50, 500}, d in {3, 5, 10, 20}, t_p = 50 ns) and the rate
  table of Sec. "Fisher-information rate ..." (G_rate vs d at 2.3 us, t_p = 0 and 50 ns).
* ``robustness``: Table robustness through :func:`nv_core.analysis.robustness_row`.
* ``reliability``: the optimizer-reliability table of the appendix, box and periodic bounds.
* ``figure``: Fig. main_result (needs matplotlib).
* ``evaluate``: z and dz/dT of a JSON pulse program at given temperatures.
* ``angles``: an :class:`~nv_core.control.AngleTable` of optimal angles.
* ``all``: everything, into one directory.

Grid points are independent tasks (depth, t) run in a process pool (``--jobs``); each is
seeded from (seed, depth, t) alone, so results do not depend on the number of jobs.
"""

import os

# The work is many tiny problems parallelised over processes; scipy's L-BFGS-B calls a
# multi-threaded OpenBLAS that only oversubscribes the cores (a d = 10 optimisation is ~8x
# slower on a loaded 2-core machine, see bench/README.md). The limit must be set before
# numpy/scipy are first imported, hence here; an explicit user setting wins.
for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_var, '1')

import argparse  # noqa: E402, I100, I202
from concurrent.futures import as_completed, ProcessPoolExecutor  # noqa: E402
import csv  # noqa: E402
from dataclasses import dataclass  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from typing import (  # noqa: E402
    Any, Callable, Dict, Iterable, List, Optional, Sequence, TextIO, Tuple)

import numpy as np  # noqa: E402
from nv_core import __version__, control  # noqa: E402
from nv_core.errors import NVCoreError, OptionError  # noqa: E402
from nv_core.information import fisher_photon_poisson, mean_photons, rate_gain  # noqa: E402
from nv_core.parameters import DEFAULT_PARAMETERS, NVParameters  # noqa: E402
from nv_core.programs import PulseProgram, ramsey  # noqa: E402
from nv_core.response import response  # noqa: E402

_LOG = logging.getLogger(__name__)

#: Depths of Table "summary" and of the rate table.
SUMMARY_DEPTHS = (1, 2, 3, 5, 7, 10, 15, 20)
#: Depths and overheads t_ovh / T2* of the overhead table.
OVERHEAD_DEPTHS = (3, 5, 10, 20)
OVERHEADS_T_OVER_T2STAR = (0.0, 1.15, 4.0, 10.0, 50.0, 500.0)
#: Pulse duration of the paper's rate tables [s], and the rate table's two assumptions.
T_P_S = 50e-9
RATE_T_P_S = (0.0, 50e-9)
#: The two overheads of Table "summary" [s] and their column names.
SUMMARY_OVERHEADS = (('2p3us', 2.3e-6), ('100us', 100e-6))
#: Fig. main_result: depths and default grid.
FIGURE_DEPTHS = (1, 2, 3, 5, 7, 10)
FIGURE_GRID = '0.25:10:0.25'
#: Table robustness: (depth, t / T2*) of the QSP rows (Ramsey at t = T2*).
ROBUSTNESS_CASES = ((3, 2.0), (5, 2.5), (10, 3.0))
ROBUSTNESS_KEYS = ('t2star_minus_10', 't2star_plus_10', 'amplitude_1pct', 'amplitude_5pct',
                   'bandwidth_mhz')
#: Optimizer reliability: (depth, t / T2*, restarts).
RELIABILITY_CASES = ((3, 2.0, 100), (5, 2.5, 100), (10, 3.0, 200))
#: Relative distance to the best value within which a restart counts as converged.
RELIABILITY_TOLERANCE = 1e-4
_CHUNK = 25


# ------------------------------------------------------------------------ progress
class Progress:
    """
    A self-contained progress bar on a text stream (stderr by default).

    Enabled by default only when the stream is a terminal; ``enabled=True`` forces it.
    Redraws at most ten times a second: ``label [#####-----] 12/96 8 s, ETA 20 s``.
    """

    def __init__(self, total: int, label: str = '', *, enabled: Optional[bool] = None,
                 stream: Optional[TextIO] = None, width: int = 28) -> None:
        self.stream = sys.stderr if stream is None else stream
        if enabled is None:
            enabled = bool(getattr(self.stream, 'isatty', lambda: False)())
        self.enabled = enabled
        self.total = max(int(total), 0)
        self.label = label
        self.width = width
        self.done = 0
        self._start = time.monotonic()
        self._last = -1.0

    def update(self, n: int = 1) -> None:
        """Count ``n`` finished items and redraw if due."""
        self.done += n
        now = time.monotonic()
        if self.enabled and (now - self._last >= 0.1 or self.done >= self.total):
            self._last = now
            self._draw(now)

    def _draw(self, now: float) -> None:
        frac = self.done / self.total if self.total else 1.0
        filled = int(round(self.width * min(frac, 1.0)))
        elapsed = now - self._start
        eta = elapsed / frac - elapsed if frac > 0 else float('nan')
        bar = '#' * filled + '-' * (self.width - filled)
        self.stream.write(f'\r{self.label} [{bar}] {self.done}/{self.total} '
                          f'{elapsed:5.0f} s, ETA {eta:4.0f} s ')
        self.stream.flush()

    def close(self) -> None:
        """Finish the line."""
        if self.enabled:
            self._draw(time.monotonic())
            self.stream.write('\n')
            self.stream.flush()

    def __enter__(self) -> 'Progress':
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


# --------------------------------------------------------------------- pure workers
def point_rng(seed: int, depth: int, t_over_t2star: float, *extra: int) -> np.random.Generator:
    """Return the generator of one (depth, t) task, seeded from (seed, depth, t, extra)."""
    key = [int(seed), int(depth), int(round(float(t_over_t2star) * 1e6))] + [int(e) for e in extra]
    return np.random.default_rng(np.random.SeedSequence(key))


@dataclass(frozen=True)
class PointTask:
    """One optimisation at fixed (depth, t / T2*): the arguments of :func:`optimize_point`."""

    depth: int
    t_over_t2star: float
    restarts: int = 16
    seed: int = 0
    params: NVParameters = DEFAULT_PARAMETERS
    bounds: str = 'periodic'
    objective: str = 'fisher'
    method: str = 'lbfgsb'
    chunk: int = 0


def optimize_point(task: PointTask) -> control.ControlResult:
    """Run one optimisation; pure (arguments in, result out), seeded by :func:`point_rng`."""
    rng = point_rng(task.seed, task.depth, task.t_over_t2star, task.chunk)
    return control.optimize_qsp(task.depth, task.t_over_t2star * task.params.t2_star_s,
                                params=task.params, restarts=task.restarts, rng=rng,
                                bounds=task.bounds, objective=task.objective,
                                method=task.method)


@dataclass(frozen=True)
class RateTask:
    """One continuous rate optimum: depth (None for Ramsey) at an overhead."""

    depth: Optional[int]
    overhead_s: float
    t_p_s: float = T_P_S
    restarts: int = 8
    seed: int = 0
    params: NVParameters = DEFAULT_PARAMETERS


def rate_optimum_point(task: RateTask) -> control.RateOptimum:
    """Continuous optimum over t of F/t_cyc; pure, seeded from (seed, depth, overhead)."""
    rng = point_rng(task.seed, 0 if task.depth is None else task.depth,
                    task.overhead_s / task.params.t2_star_s, 7)
    return control.global_rate_optimum(task.depth, overhead_s=task.overhead_s,
                                       t_p_s=task.t_p_s, params=task.params,
                                       restarts=task.restarts, rng=rng)


def default_jobs() -> int:
    """min(2, number of CPUs)."""
    return max(1, min(2, os.cpu_count() or 1))


def run_tasks(func: Callable[[Any], Any], tasks: Sequence[Any], *, jobs: int = 1,
              progress: Optional[Progress] = None) -> List[Any]:
    """Map ``func`` over ``tasks`` in order, in a process pool of ``jobs`` workers if > 1."""
    tasks = list(tasks)
    if jobs <= 1 or len(tasks) <= 1:
        out = []
        for task in tasks:
            out.append(func(task))
            if progress is not None:
                progress.update()
        return out
    results: List[Any] = [None] * len(tasks)
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(func, task): i for i, task in enumerate(tasks)}
        for fut in as_completed(futures):
            results[futures[fut]] = fut.result()
            if progress is not None:
                progress.update()
    return results


def _cost(task: Any) -> float:
    # Rough cost for scheduling the longest tasks first.
    depth = getattr(task, 'depth', None) or 1
    return depth ** 1.5 * getattr(task, 'restarts', 1)


# ---------------------------------------------------------------------------- grids
def parse_grid(text: str) -> Tuple[float, ...]:
    """
    Grid of t / T2*: ``'paper'`` (the paper's), ``'start:stop:step'`` (inclusive), or a list.

    Raises :class:`~nv_core.errors.OptionError` on a malformed or non-positive grid.
    """
    text = str(text).strip()
    if text == 'paper':
        return tuple(control.PAPER_GRID_T_OVER_T2STAR)
    try:
        if ':' in text:
            parts = [float(p) for p in text.split(':')]
            if len(parts) != 3 or parts[2] <= 0.0 or parts[1] < parts[0]:
                raise ValueError(text)
            count = int(math.floor((parts[1] - parts[0]) / parts[2] + 1e-9)) + 1
            values = [round(parts[0] + i * parts[2], 10) for i in range(count)]
        else:
            values = [float(p) for p in text.split(',') if p.strip()]
    except ValueError:
        raise OptionError(f"grid must be 'paper', 'start:stop:step' or a comma list, "
                          f'got {text!r}') from None
    if not values or any(not (math.isfinite(v) and v > 0.0) for v in values):
        raise OptionError(f'grid values t/T2* must be finite and > 0, got {text!r}')
    return tuple(sorted(set(values)))


def parse_depths(text: str) -> Tuple[int, ...]:
    """Comma list of depths >= 1, e.g. ``'1,2,3'``."""
    try:
        values = [int(p) for p in str(text).split(',') if p.strip()]
    except ValueError:
        raise OptionError(f'depths must be a comma list of integers, got {text!r}') from None
    if not values or min(values) < 1:
        raise OptionError(f'depths must be integers >= 1, got {text!r}')
    return tuple(sorted(set(values)))


def _key(depth: int, t_over: float) -> Tuple[int, float]:
    return int(depth), round(float(t_over), 9)


class Study:
    """
    Settings of one reproduction run and the optima computed so far (explicit cache).

    Every grid point is optimised once per study, whichever table asks for it first; the
    tables are pure functions of the study's results.
    """

    def __init__(self, *, params: NVParameters = DEFAULT_PARAMETERS, restarts: int = 16,
                 seed: int = 0, jobs: Optional[int] = None, progress: Optional[bool] = None,
                 bounds: str = 'periodic') -> None:
        if isinstance(restarts, bool) or not isinstance(restarts, int) or restarts < 1:
            raise OptionError(f'restarts must be an integer >= 1, got {restarts!r}')
        if bounds not in ('periodic', 'box'):
            raise OptionError(f"bounds must be 'periodic' or 'box', got {bounds!r}")
        self.params = params
        self.restarts = restarts
        self.seed = int(seed)
        self.jobs = default_jobs() if jobs is None else max(1, int(jobs))
        self.progress = progress
        self.bounds = bounds
        self._points: Dict[Tuple[int, float], control.ControlResult] = {}

    def bar(self, total: int, label: str) -> Progress:
        """Return a progress bar following the study's ``progress`` setting."""
        return Progress(total, label, enabled=self.progress)

    def qsp(self, depths: Iterable[int], grid: Sequence[float]
            ) -> Dict[int, List[control.ControlResult]]:
        """Optimal QSP results for each depth at each grid point (computed once)."""
        depths = list(depths)
        todo = []
        for d in depths:
            for t in grid:
                if _key(d, t) not in self._points:
                    todo.append(PointTask(depth=int(d), t_over_t2star=float(t),
                                          restarts=self.restarts, seed=self.seed,
                                          params=self.params, bounds=self.bounds))
        todo.sort(key=_cost, reverse=True)
        if todo:
            _LOG.info('optimising %d grid points with %d job(s)', len(todo), self.jobs)
            with self.bar(len(todo), 'optimising') as bar:
                results = run_tasks(optimize_point, todo, jobs=self.jobs, progress=bar)
            for task, res in zip(todo, results):
                self._points[_key(task.depth, task.t_over_t2star)] = res
        return {d: [self._points[_key(d, t)] for t in grid] for d in depths}

    def ramsey(self, grid: Sequence[float]) -> control.RamseyOptimum:
        """Phase-optimised Ramsey on the grid (closed form, fast)."""
        return control.optimize_ramsey(np.asarray(grid, float) * self.params.t2_star_s,
                                       params=self.params)

    def describe(self) -> Dict[str, Any]:
        """Return the settings, for the record."""
        return {'restarts': self.restarts, 'seed': self.seed, 'jobs': self.jobs,
                'bounds': self.bounds, 'objective': 'fisher',
                'temperature_k': self.params.t_target_k}


def _curves(results: Sequence[control.ControlResult], params: NVParameters):
    z = np.array([r.z for r in results])
    dz = np.array([r.dz_dt_per_k for r in results])
    return z, dz


def _photon_per_photon(z, dz, params: NVParameters) -> np.ndarray:
    # F^(ph) / n̄_cyc with the paper's Poisson model and n̄_cyc = readout photons.
    return fisher_photon_poisson(z, dz, params) / mean_photons(z, params)


# ---------------------------------------------------------------------------- tables
def summary_table(study: Study, depths: Sequence[int] = SUMMARY_DEPTHS,
                  grid: Sequence[float] = control.PAPER_GRID_T_OVER_T2STAR, *,
                  continuous: bool = False, t_p_s: float = T_P_S) -> List[Dict[str, Any]]:
    """
    Rows of Table "summary": Ramsey first (protocol ``'ramsey'``, depth 1), then QSP depths.

    Keys: ``protocol``, ``depth``, ``t_opt_over_t2star``, ``chi_peak_per_k``, ``g_chi``,
    ``g_f``, ``g_rate_2p3us``, ``g_rate_100us`` (the paper's columns), and beside them
    ``fisher_peak_per_k2``, ``z_at_peak``, ``g_photon``, the grid rate optima
    ``t_rate_opt_<ovh>_over_t2star``, and with ``continuous`` the continuous optima
    ``g_rate_<ovh>_continuous`` and ``t_rate_opt_<ovh>_continuous_over_t2star``.
    """
    grid = tuple(grid)
    times = np.asarray(grid) * study.params.t2_star_s
    ram = study.ramsey(grid)
    qsp = study.qsp(depths, grid)
    ram_f = np.asarray(ram.fisher)
    ram_chi = np.asarray(ram.chi_per_k)
    ram_ph = _photon_per_photon(ram.z, ram.dz_dt_per_k, study.params)

    def row(protocol: str, depth: int, z, dz) -> Dict[str, Any]:
        chi = np.abs(dz)
        fisher = dz ** 2 / np.maximum(1.0 - z ** 2, 1e-300)
        i = int(np.argmax(chi))
        out = {'protocol': protocol, 'depth': int(depth),
               't_opt_over_t2star': float(grid[i]), 'chi_peak_per_k': float(chi[i]),
               'g_chi': float(np.max(chi) / np.max(ram_chi)),
               'g_f': float(np.max(fisher) / np.max(ram_f))}
        n_p = 1 if protocol == 'ramsey' else depth
        for name, ovh in SUMMARY_OVERHEADS:
            out[f'g_rate_{name}'] = rate_gain(fisher, ram_f, times, n_p, t_p_s=t_p_s,
                                              overhead_s=ovh)
        out['fisher_peak_per_k2'] = float(np.max(fisher))
        out['z_at_peak'] = float(z[i])
        out['g_photon'] = float(np.max(_photon_per_photon(z, dz, study.params))
                                / np.max(ram_ph))
        for name, ovh in SUMMARY_OVERHEADS:
            tcyc = ovh + times + (n_p + 1) * t_p_s
            out[f't_rate_opt_{name}_over_t2star'] = float(grid[int(np.argmax(fisher / tcyc))])
        return out

    rows = [row('ramsey', 1, np.asarray(ram.z), np.asarray(ram.dz_dt_per_k))]
    for d in depths:
        z, dz = _curves(qsp[d], study.params)
        rows.append(row('qsp', d, z, dz))
    if continuous:
        tasks = [RateTask(depth=d, overhead_s=ovh, t_p_s=t_p_s, seed=study.seed,
                          params=study.params)
                 for d in [None] + list(depths) for _, ovh in SUMMARY_OVERHEADS]
        order = sorted(range(len(tasks)), key=lambda i: -(tasks[i].depth or 1))
        with study.bar(len(tasks), 'continuous') as bar:
            done = run_tasks(rate_optimum_point, [tasks[i] for i in order], jobs=study.jobs,
                             progress=bar)
        optima = {(tasks[i].depth, tasks[i].overhead_s): res
                  for i, res in zip(order, done)}
        for r in rows:
            d = None if r['protocol'] == 'ramsey' else r['depth']
            for name, ovh in SUMMARY_OVERHEADS:
                opt, ref = optima[(d, ovh)], optima[(None, ovh)]
                r[f'g_rate_{name}_continuous'] = opt.rate_per_k2_s / ref.rate_per_k2_s
                r[f't_rate_opt_{name}_continuous_over_t2star'] = (
                    opt.interrogation_time_s / study.params.t2_star_s)
    return rows


def overhead_table(study: Study, depths: Sequence[int] = OVERHEAD_DEPTHS,
                   grid: Sequence[float] = control.PAPER_GRID_T_OVER_T2STAR, *,
                   overheads_t_over_t2star: Sequence[float] = OVERHEADS_T_OVER_T2STAR,
                   t_p_s: float = T_P_S) -> List[Dict[str, Any]]:
    """Global rate gains at each overhead t_ovh / T2* and depth (``table: 'overhead'``)."""
    grid = tuple(grid)
    times = np.asarray(grid) * study.params.t2_star_s
    ram_f = np.asarray(study.ramsey(grid).fisher)
    qsp = study.qsp(depths, grid)
    rows = []
    for ratio in overheads_t_over_t2star:
        ovh = float(ratio) * study.params.t2_star_s
        for d in depths:
            fisher = np.array([r.fisher for r in qsp[d]])
            rows.append({'table': 'overhead', 't_ovh_over_t2star': float(ratio),
                         't_ovh_s': ovh, 't_p_s': t_p_s, 'depth': int(d),
                         'g_rate': rate_gain(fisher, ram_f, times, d, t_p_s=t_p_s,
                                             overhead_s=ovh)})
    return rows


def rates_table(study: Study, depths: Sequence[int] = SUMMARY_DEPTHS,
                grid: Sequence[float] = control.PAPER_GRID_T_OVER_T2STAR, *,
                t_p_values_s: Sequence[float] = RATE_T_P_S,
                overhead_s: float = 2.3e-6) -> List[Dict[str, Any]]:
    """G_rate against depth at one overhead for each pulse duration (``table: 'rates'``)."""
    grid = tuple(grid)
    times = np.asarray(grid) * study.params.t2_star_s
    ram_f = np.asarray(study.ramsey(grid).fisher)
    qsp = study.qsp(depths, grid)
    rows = []
    for t_p in t_p_values_s:
        for d in depths:
            fisher = np.array([r.fisher for r in qsp[d]])
            rows.append({'table': 'rates',
                         't_ovh_over_t2star': overhead_s / study.params.t2_star_s,
                         't_ovh_s': overhead_s, 't_p_s': float(t_p), 'depth': int(d),
                         'g_rate': rate_gain(fisher, ram_f, times, d, t_p_s=float(t_p),
                                             overhead_s=overhead_s)})
    return rows


def _robustness_task(args: Tuple[Dict[str, Any], NVParameters]) -> Dict[str, float]:
    from nv_core import analysis
    program_dict, params = args
    row = analysis.robustness_row(PulseProgram.from_dict(program_dict), params)
    return {k: float(row[k]) for k in ROBUSTNESS_KEYS}


def robustness_table(study: Study, cases: Sequence[Tuple[int, float]] = ROBUSTNESS_CASES, *,
                     sets: int = 4) -> List[Dict[str, Any]]:
    """
    Table robustness via :func:`nv_core.analysis.robustness_row`.

    Ramsey at t = T2* with its optimal readout phase, then QSP at each (d, t/T2*). Many angle
    sets are equally optimal and their robustness differs, so each QSP row is evaluated on
    ``sets`` independently optimised sets that reach the best F_C^(z) to 1e-6 relative: the
    row reports the best set's values and ``<key>_min`` / ``<key>_max`` over the sets.
    """
    try:
        from nv_core import analysis  # noqa: F401
    except ImportError as exc:
        raise NVCoreError(f'robustness needs nv_core.analysis, which is not available '
                          f'({exc})') from exc
    params = study.params
    t2 = params.t2_star_s
    ram = control.optimize_ramsey(t2, params=params)
    ram_program = ramsey(t2, float(ram.phase_rad), operating_temperature_k=params.t_target_k)
    programs = [('ramsey', 1, 1.0, 0, ram_program)]
    tasks = [PointTask(depth=d, t_over_t2star=t, restarts=study.restarts, seed=study.seed,
                       params=params, bounds=study.bounds, chunk=j)
             for d, t in cases for j in range(max(1, int(sets)))]
    with study.bar(len(tasks), 'optimising') as bar:
        results = run_tasks(optimize_point, tasks, jobs=study.jobs, progress=bar)
    for d, t in cases:
        group = [r for task, r in zip(tasks, results)
                 if (task.depth, task.t_over_t2star) == (d, t)]
        best = max(r.value for r in group)
        group = sorted((r for r in group if r.value >= best * (1.0 - 1e-6)),
                       key=lambda r: -r.value)
        for j, r in enumerate(group):
            programs.append(('qsp', d, t, j, r.program()))
    args = [(p.to_dict(), params) for *_, p in programs]
    with study.bar(len(args), 'robustness') as bar:
        evaluated = run_tasks(_robustness_task, args, jobs=study.jobs, progress=bar)
    rows: List[Dict[str, Any]] = []
    for (protocol, d, t, j, _), vals in zip(programs, evaluated):
        if j == 0:
            rows.append(dict({'protocol': protocol, 'depth': d, 't_over_t2star': t}, **vals,
                             n_sets=0))
        cur = rows[-1]
        cur['n_sets'] += 1
        for k in ROBUSTNESS_KEYS:
            cur[f'{k}_min'] = min(cur.get(f'{k}_min', math.inf), vals[k])
            cur[f'{k}_max'] = max(cur.get(f'{k}_max', -math.inf), vals[k])
    return rows


def reliability_table(*, cases: Sequence[Tuple[int, float, int]] = RELIABILITY_CASES,
                      bounds: Sequence[str] = ('box', 'periodic'), seed: int = 0,
                      params: NVParameters = DEFAULT_PARAMETERS, jobs: Optional[int] = None,
                      progress: Optional[bool] = None) -> List[Dict[str, Any]]:
    """
    Compute the optimizer-reliability table: random restarts and differential evolution.

    Per (case, bounds): the best F_C^(z) over all restarts, the relative spread of the best 10
    (F_1 - F_10) / F_1, the DE ratio F_DE / F_best (DE followed by L-BFGS-B polishing with the
    same bounds) and the fraction of restarts within 1e-4 (relative) of the best. Restarts
    run in seeded chunks of 25, so the numbers do not depend on ``jobs``.
    """
    jobs = default_jobs() if jobs is None else max(1, int(jobs))
    tasks = []
    for d, t, n in cases:
        for b in bounds:
            tasks.append(PointTask(depth=d, t_over_t2star=t, restarts=0, seed=seed,
                                   params=params, bounds=b, method='de', chunk=10_000))
            for c in range(int(math.ceil(n / _CHUNK))):
                tasks.append(PointTask(depth=d, t_over_t2star=t, seed=seed, params=params,
                                       restarts=min(_CHUNK, n - c * _CHUNK), bounds=b,
                                       chunk=c))
    order = sorted(range(len(tasks)), key=lambda i: -(tasks[i].depth * (
        40 if tasks[i].method == 'de' else tasks[i].restarts)))
    with Progress(len(tasks), 'reliability', enabled=progress) as bar:
        done = run_tasks(optimize_point, [tasks[i] for i in order], jobs=jobs, progress=bar)
    results = dict(zip(order, done))
    rows = []
    for d, t, n in cases:
        for b in bounds:
            idx = [i for i, task in enumerate(tasks)
                   if (task.depth, task.t_over_t2star, task.bounds) == (d, t, b)]
            de = [results[i] for i in idx if tasks[i].method == 'de'][0]
            values = np.sort(np.concatenate([results[i].restart_values for i in idx
                                             if tasks[i].method == 'lbfgsb']))[::-1]
            best = float(values[0])
            tenth = float(values[min(9, len(values) - 1)])
            rows.append({'depth': int(d), 't_over_t2star': float(t), 'bounds': b,
                         'restarts': int(len(values)), 'best_fisher': best,
                         'spread_best10': (best - tenth) / best,
                         'de_ratio': de.value / best,
                         'fraction_within_1e-4': float(np.mean(
                             values >= best * (1.0 - RELIABILITY_TOLERANCE))),
                         'worst_relative': float(values[-1] / best)})
    return rows


def main_result_curves(study: Study, depths: Sequence[int] = FIGURE_DEPTHS,
                       grid: Sequence[float] = parse_grid(FIGURE_GRID)
                       ) -> List[Dict[str, Any]]:
    """chi_T against t/T2* for Ramsey and each depth (rows: protocol, depth, t, chi, z)."""
    ram = study.ramsey(grid)
    rows = [{'protocol': 'ramsey', 'depth': 1, 't_over_t2star': float(t),
             'chi_per_k': float(c), 'z': float(z)}
            for t, c, z in zip(grid, np.asarray(ram.chi_per_k), np.asarray(ram.z))]
    for d, results in study.qsp(depths, grid).items():
        rows += [{'protocol': 'qsp', 'depth': int(d), 't_over_t2star': float(t),
                  'chi_per_k': r.chi_per_k, 'z': r.z} for t, r in zip(grid, results)]
    return rows


def plot_main_result(rows: Sequence[Dict[str, Any]], path: str) -> None:
    """Draw Fig. main_result from :func:`main_result_curves` rows into ``path`` (PNG, ...)."""
    try:
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise NVCoreError('the figure needs matplotlib: pip install matplotlib '
                          '(or the nv_core[plot] extra)') from exc
    fig, ax = plt.subplots(figsize=(8.2, 4.4), dpi=150)
    pts = [(r['t_over_t2star'], r['chi_per_k']) for r in rows if r['protocol'] == 'ramsey']
    t, c = zip(*pts)
    ax.plot(t, c, 's-', ms=6.0, lw=1.0, color='tab:red', zorder=2,
            label='Ramsey (optimal phase)')
    depths = sorted({r['depth'] for r in rows if r['protocol'] == 'qsp'})
    cmap = plt.get_cmap('viridis')
    for i, d in enumerate(depths):
        pts = [(r['t_over_t2star'], r['chi_per_k']) for r in rows
               if r['protocol'] == 'qsp' and r['depth'] == d]
        tq, cq = zip(*pts)
        ax.plot(tq, cq, 'o-', ms=3.0, lw=1.0, zorder=3,
                color=cmap(i / max(1, len(depths) - 1) * 0.9), label=f'QSP d = {d}')
    ax.set_xlabel(r'$t / T_2^*$')
    ax.set_ylabel(r'$\chi_T = |\partial_T \langle\sigma_z\rangle|$  [K$^{-1}$]')
    ax.set_title(r'Fig. main_result: thermal spin susceptibility at $T$ = 305.0 K')
    ax.set_xlim(0.0, max(t) + 0.1)
    ax.set_ylim(0.0, None)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc='upper left', bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def angle_table(study: Study, depths: Sequence[int] = SUMMARY_DEPTHS,
                grid: Sequence[float] = control.PAPER_GRID_T_OVER_T2STAR
                ) -> control.AngleTable:
    """Build an :class:`~nv_core.control.AngleTable` of the optimal angles at every (d, t)."""
    table = control.AngleTable(params=study.params)
    for d, results in study.qsp(depths, grid).items():
        for r in results:
            table.add(r)
    return table


def evaluate_program(program: PulseProgram, temperatures_k: Sequence[float],
                     params: NVParameters = DEFAULT_PARAMETERS) -> Dict[str, List[float]]:
    """``{'z': [...], 'dz_dT_per_k': [...]}`` of ``program`` at the temperatures."""
    res = response(program, np.asarray(temperatures_k, dtype=float), params)
    return {'z': [float(v) for v in np.atleast_1d(res.z)],
            'dz_dT_per_k': [float(v) for v in np.atleast_1d(res.dz_dt_per_k)]}


# ---------------------------------------------------------------------------- output
def format_table(rows: Sequence[Dict[str, Any]], columns: Sequence[Tuple[str, str, str]]
                 ) -> str:
    """Plain-text table: ``columns`` are (key, header, format spec)."""
    cells = [[h for _, h, _ in columns]]
    for r in rows:
        cells.append([('' if r.get(k) is None else format(r[k], f) if f else str(r[k]))
                      for k, _, f in columns])
    widths = [max(len(c[i]) for c in cells) for i in range(len(columns))]
    lines = ['  '.join(c.rjust(w) for c, w in zip(line, widths)) for line in cells]
    lines.insert(1, '  '.join('-' * w for w in widths))
    return '\n'.join(lines)


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value


def write_json(path: str, data: Any) -> None:
    """Write ``data`` as JSON (``'-'``: stdout)."""
    text = json.dumps(_jsonable(data), indent=1)
    if path == '-':
        sys.stdout.write(text + '\n')
        return
    with open(path, 'w', encoding='utf-8') as fh:
        fh.write(text + '\n')


def write_csv(path: str, rows: Sequence[Dict[str, Any]]) -> None:
    """Write rows as CSV with the union of their keys as header (``'-'``: stdout)."""
    keys: List[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    fh = sys.stdout if path == '-' else open(path, 'w', encoding='utf-8', newline='')
    try:
        writer = csv.DictWriter(fh, fieldnames=keys)
        writer.writeheader()
        for r in rows:
            writer.writerow({k: (json.dumps(_jsonable(v)) if isinstance(v, (list, tuple))
                                 else _jsonable(v)) for k, v in r.items()})
    finally:
        if fh is not sys.stdout:
            fh.close()


_SUMMARY_COLUMNS = (('protocol', 'protocol', ''), ('depth', 'd', 'd'),
                    ('t_opt_over_t2star', '(t/T2*)opt', '.2f'),
                    ('chi_peak_per_k', 'chi_peak [1/K]', '.4f'), ('g_chi', 'G_chi', '.4f'),
                    ('g_f', 'G_F', '.4f'), ('g_photon', 'G_photon', '.4f'),
                    ('g_rate_2p3us', 'G_rate 2.3us', '.4f'),
                    ('g_rate_100us', 'G_rate 100us', '.4f'))
_CONTINUOUS_COLUMNS = (('g_rate_2p3us_continuous', 'G_rate 2.3us cont.', '.4f'),
                       ('t_rate_opt_2p3us_continuous_over_t2star', 't/T2* 2.3us', '.3f'),
                       ('g_rate_100us_continuous', 'G_rate 100us cont.', '.4f'),
                       ('t_rate_opt_100us_continuous_over_t2star', 't/T2* 100us', '.3f'))
_RELIABILITY_COLUMNS = (('depth', 'd', 'd'), ('t_over_t2star', 't/T2*', '.1f'),
                        ('bounds', 'bounds', ''), ('restarts', 'restarts', 'd'),
                        ('best_fisher', 'best F [1/K^2]', '.4f'),
                        ('spread_best10', 'spread (best 10)', '.2e'),
                        ('de_ratio', 'DE ratio', '.6f'),
                        ('fraction_within_1e-4', 'within 1e-4', '.3f'),
                        ('worst_relative', 'worst/best', '.4f'))


def _wide(rows: Sequence[Dict[str, Any]], row_key: str, row_fmt: str, label: str) -> str:
    depths = sorted({r['depth'] for r in rows})
    keys = sorted({r[row_key] for r in rows})
    wide = []
    for k in keys:
        w = {row_key: k}
        for r in rows:
            if r[row_key] == k:
                w[f'd{r["depth"]}'] = r['g_rate']
        wide.append(w)
    cols = [(row_key, label, row_fmt)] + [(f'd{d}', f'd={d}', '.3f') for d in depths]
    return format_table(wide, cols)


def print_overhead(rows: Sequence[Dict[str, Any]], out: TextIO) -> None:
    """Print the overhead and rate tables in the paper's wide layout."""
    ovh = [r for r in rows if r['table'] == 'overhead']
    rat = [dict(r, t_p_ns=r['t_p_s'] * 1e9) for r in rows if r['table'] == 'rates']
    if ovh:
        out.write('Global rate gain G_rate (t_p = 50 ns) against overhead t_ovh / T2*\n')
        out.write(_wide(ovh, 't_ovh_over_t2star', 'g', 't_ovh/T2*') + '\n\n')
    if rat:
        out.write('Global rate gain G_rate against depth at t_ovh = 2.3 us\n')
        out.write(_wide(rat, 't_p_ns', '.0f', 't_p [ns]') + '\n')


# ------------------------------------------------------------------------------- CLI
def _common(parser: argparse.ArgumentParser, *, depths: Optional[str], grid: Optional[str],
            tables: bool = True, study: bool = True) -> None:
    if depths is not None:
        parser.add_argument('--depths', default=depths,
                            help=f'comma list of depths (default {depths})')
    if grid is not None:
        parser.add_argument('--grid', default=grid,
                            help="t/T2* grid: 'paper' (default for tables), 'start:stop:step' "
                                 f'or a comma list (default {grid})')
    if study:
        parser.add_argument('--restarts', type=int, default=16,
                            help='random restarts per grid point (default 16)')
    parser.add_argument('--seed', type=int, default=0, help='base seed (default 0)')
    parser.add_argument('--jobs', type=int, default=default_jobs(),
                        help='worker processes (default min(2, CPUs))')
    if study:
        parser.add_argument('--bounds', choices=('periodic', 'box'), default='periodic',
                            help='angle bounds of the optimiser (default periodic)')
    parser.add_argument('--progress', action='store_true', default=None,
                        help='force the progress bar on stderr (default: only on a TTY)')
    if tables:
        parser.add_argument('--json', metavar='OUT', help="write the rows as JSON ('-': stdout)")
        parser.add_argument('--csv', metavar='OUT', help="write the rows as CSV ('-': stdout)")


def build_parser() -> argparse.ArgumentParser:
    """Build the argparse parser of ``nv-core-paper``."""
    p = argparse.ArgumentParser(
        prog='nv-core-paper',
        description="Reproduce the tables and figures of 'Optimal control for "
                    "duty-cycle-limited interferometry with single-NV centers'.")
    p.add_argument('-v', '--verbose', action='count', default=0, help='log more (repeatable)')
    sub = p.add_subparsers(dest='command', required=True, metavar='COMMAND')
    s = sub.add_parser('summary', help='Table summary (peak chi, G_chi, G_F, G_rate)')
    _common(s, depths=','.join(map(str, SUMMARY_DEPTHS)), grid='paper')
    s.add_argument('--continuous', action='store_true',
                   help='add the continuous rate optimum over t (slower)')
    s = sub.add_parser('overhead', help='overhead table and rate table (G_rate)')
    _common(s, depths=None, grid='paper')
    s.add_argument('--depths', default=None,
                   help='depths of both tables (default 3,5,10,20 and 1,2,3,5,7,10,15,20)')
    s = sub.add_parser('robustness', help='Table robustness (needs nv_core.analysis)')
    _common(s, depths=None, grid=None)
    s.add_argument('--sets', type=int, default=4,
                   help='equally optimal angle sets per QSP row (ranges; default 4)')
    s = sub.add_parser('mechanism', help='closed form, echo/CPMG, t_eff, precision bounds')
    _common(s, depths=None, grid=None)
    s = sub.add_parser('reliability', help='optimizer-reliability table (box and periodic)')
    _common(s, depths=None, grid=None, study=False)
    s.add_argument('--cases', default='3:2.0:100,5:2.5:100,10:3.0:200',
                   help="comma list of depth:t/T2*:restarts (default the paper's)")
    s.add_argument('--bounds-modes', default='box,periodic',
                   help='bounds compared (default box,periodic)')
    s = sub.add_parser('figure', help='Fig. main_result (needs matplotlib)')
    _common(s, depths=','.join(map(str, FIGURE_DEPTHS)), grid=FIGURE_GRID)
    s.add_argument('--out', default='main_result.png', help='image file (default %(default)s)')
    s = sub.add_parser('evaluate', help='z and dz/dT of a JSON pulse program')
    s.add_argument('--program', required=True, help="program JSON file ('-': stdin)")
    s.add_argument('--temperatures', required=True, help='comma list of temperatures [K]')
    s = sub.add_parser('angles', help='compute and save an angle table')
    _common(s, depths=','.join(map(str, SUMMARY_DEPTHS)), grid='paper', tables=False)
    s.add_argument('--out', required=True, help='angle table JSON file')
    s = sub.add_parser('all', help='everything, into one directory')
    _common(s, depths=None, grid=None, tables=False)
    s.add_argument('--out-dir', required=True, help='output directory')
    s.add_argument('--continuous', action='store_true', help='summary with continuous optima')
    return p


def _study(args: argparse.Namespace) -> Study:
    return Study(restarts=args.restarts, seed=args.seed, jobs=args.jobs,
                 progress=args.progress, bounds=args.bounds)


def _emit(args: argparse.Namespace, rows: Sequence[Dict[str, Any]]) -> None:
    if getattr(args, 'json', None):
        write_json(args.json, rows)
    if getattr(args, 'csv', None):
        write_csv(args.csv, rows)


def _parse_cases(text: str) -> Tuple[Tuple[int, float, int], ...]:
    try:
        cases = []
        for item in text.split(','):
            d, t, n = item.split(':')
            cases.append((int(d), float(t), int(n)))
    except ValueError:
        raise OptionError(f'cases must be depth:t/T2*:restarts,..., got {text!r}') from None
    if any(d < 1 or t <= 0 or n < 1 for d, t, n in cases):
        raise OptionError(f'cases need depth >= 1, t > 0, restarts >= 1, got {text!r}')
    return tuple(cases)


def _cmd_summary(args, out: TextIO) -> List[Dict[str, Any]]:
    study = _study(args)
    rows = summary_table(study, parse_depths(args.depths), parse_grid(args.grid),
                         continuous=args.continuous)
    out.write('Table summary (T = 305.0 K; peaks over the t/T2* grid; G_rate with t_p = 50 ns)\n')
    cols = _SUMMARY_COLUMNS + (_CONTINUOUS_COLUMNS if args.continuous else ())
    out.write(format_table(rows, cols) + '\n')
    return rows


def _cmd_overhead(args, out: TextIO) -> List[Dict[str, Any]]:
    study = _study(args)
    grid = parse_grid(args.grid)
    if args.depths:
        d_ovh = d_rate = parse_depths(args.depths)
    else:
        d_ovh, d_rate = OVERHEAD_DEPTHS, SUMMARY_DEPTHS
    study.qsp(sorted(set(d_ovh) | set(d_rate)), grid)
    rows = overhead_table(study, d_ovh, grid) + rates_table(study, d_rate, grid)
    print_overhead(rows, out)
    return rows


#: t/T2* of the paper's t_eff table (d = 10).
MECHANISM_TIMES = (1.0, 3.0, 5.0, 10.0)


def mechanism_table(study: Study) -> List[Dict[str, Any]]:
    """
    Return the paper's physics checks as rows ``{quantity, value, unit, paper}``.

    The depth-two closed form (Eq. d2-closed) against the numerical d = 2 optimum at
    t = 1.5 T2*; spin echo and CPMG-2/4/8 against Ramsey at t = T2*, and the echo with the
    decoherence rates frozen (exactly zero: Sec. Mechanism); the effective sensing time and
    the blocks held near the pole of the optimised d = 10 sequences (t_eff table); Ramsey
    against the free-evolution bound and the best F/t against kappa^2 / (2 gamma)
    (Sec. Relation to precision bounds).
    """
    from nv_core import analysis

    params = study.params
    t2s = params.t2_star_s
    rows: List[Dict[str, Any]] = []

    def add(quantity: str, value: float, unit: str, paper: Optional[float]) -> None:
        rows.append({'quantity': quantity, 'value': float(value), 'unit': unit,
                     'paper': paper})

    d2 = study.qsp([2], [1.5])[2][0]
    add('d=2 t=1.5T2*: numerical optimum chi', d2.chi_per_k, '1/K', 11.101)
    add('d=2 t=1.5T2*: closed form chi (T2*)',
        analysis.d2_closed_form_chi(1.5 * t2s, params), '1/K', 11.106)
    add('d=2 t=1.5T2*: closed form chi (T2(305 K))',
        analysis.d2_closed_form_chi(1.5 * t2s, params, temperature_k=params.t_target_k),
        '1/K', None)
    chi_ram = analysis.ramsey_chi(t2s, params)
    chi_echo = analysis.spin_echo_chi(t2s, params)
    add('Ramsey t=T2*: chi', chi_ram, '1/K', 10.27)
    add('spin echo t=T2*: chi', chi_echo, '1/K', 2.2e-3)
    add('Ramsey / spin echo', chi_ram / chi_echo, '', 4.7e3)
    for n_pi in (2, 4, 8):
        add(f'CPMG-{n_pi} t=T2*: chi', analysis.cpmg_chi(n_pi, t2s, params), '1/K', None)
    add('spin echo, rates frozen: chi',
        analysis.spin_echo_chi(t2s, params, frozen_rates_k=params.t_target_k), '1/K', 0.0)
    paper_teff = {1.0: 1.58, 3.0: 2.32, 5.0: 2.55, 10.0: 2.92}
    paper_pole = {1.0: 3, 3.0: 6, 5.0: 6, 10.0: 6}
    for res in study.qsp([10], MECHANISM_TIMES)[10]:
        t_over = res.interrogation_time_s / t2s
        prog = res.program()
        add(f'd=10 t={t_over:g}T2*: t_eff',
            analysis.effective_sensing_time_s(prog, params) * 1e6, 'us', paper_teff[t_over])
        near, total = analysis.pole_blocks(prog, params, at='free_evolution')
        add(f'd=10 t={t_over:g}T2*: states near the pole (of {total})', near, '',
            paper_pole[t_over])
    ramsey_peak = control.optimize_ramsey(t2s, params=params)
    add('Ramsey t=T2*: F / free-evolution bound',
        float(ramsey_peak.fisher) / float(analysis.free_evolution_bound(t2s, params)), '',
        1.0 - 0.0009)
    half = control.optimize_ramsey(0.5 * t2s, params=params)     # F/t peaks at T2*/2
    add('Ramsey t=T2*/2: (F/t) / (kappa^2 / 2 gamma)',
        float(half.fisher) / float(half.interrogation_time_s)
        / analysis.dephasing_rate_scale(params), '', 0.368)
    return rows


def _cmd_mechanism(args, out: TextIO) -> List[Dict[str, Any]]:
    rows = mechanism_table(_study(args))
    out.write("The paper's physics checks (closed form, refocusing, t_eff, precision bounds)\n")
    cols = (('quantity', 'quantity', ''), ('value', 'value', '.6g'), ('unit', 'unit', ''),
            ('paper', 'paper', ''))
    out.write(format_table(rows, cols) + '\n')
    return rows


def _cmd_robustness(args, out: TextIO) -> List[Dict[str, Any]]:
    rows = robustness_table(_study(args), sets=args.sets)
    out.write('Table robustness: retention chi(error)/chi(0) with the angles fixed '
              '(QSP: best set; ranges over equally optimal sets in the JSON/CSV)\n')
    cols = (('protocol', 'protocol', ''), ('depth', 'd', 'd'),
            ('t_over_t2star', 't/T2*', '.1f'), ('t2star_minus_10', 'T2*-10%', '.3f'),
            ('t2star_plus_10', 'T2*+10%', '.3f'), ('amplitude_1pct', 'ampl 1%', '.3f'),
            ('amplitude_5pct', 'ampl 5%', '.3f'), ('bandwidth_mhz', 'bandwidth [MHz]', '.3f'),
            ('bandwidth_mhz_min', 'bw min', '.3f'), ('bandwidth_mhz_max', 'bw max', '.3f'),
            ('n_sets', 'sets', 'd'))
    out.write(format_table(rows, cols) + '\n')
    return rows


def _cmd_reliability(args, out: TextIO) -> List[Dict[str, Any]]:
    modes = tuple(m.strip() for m in args.bounds_modes.split(',') if m.strip())
    bad = [m for m in modes if m not in ('box', 'periodic')]
    if bad or not modes:
        raise OptionError(f"bounds modes must be 'box' and/or 'periodic', got {bad or modes}")
    rows = reliability_table(cases=_parse_cases(args.cases), bounds=modes, seed=args.seed,
                             jobs=args.jobs, progress=args.progress)
    out.write('Optimizer reliability (independent L-BFGS-B restarts; DE + L-BFGS-B polish)\n')
    out.write(format_table(rows, _RELIABILITY_COLUMNS) + '\n')
    return rows


def _cmd_figure(args, out: TextIO) -> List[Dict[str, Any]]:
    rows = main_result_curves(_study(args), parse_depths(args.depths), parse_grid(args.grid))
    plot_main_result(rows, args.out)
    out.write(f'wrote {args.out} ({len(rows)} points)\n')
    return rows


def _cmd_evaluate(args, out: TextIO) -> None:
    try:
        temps = [float(v) for v in args.temperatures.split(',') if v.strip()]
    except ValueError:
        raise OptionError(f'temperatures must be a comma list of numbers, '
                          f'got {args.temperatures!r}') from None
    if not temps or any(not (math.isfinite(t) and t > 0.0) for t in temps):
        raise OptionError(f'temperatures must be finite and > 0 K, got {args.temperatures!r}')
    if args.program == '-':
        text = sys.stdin.read()
    else:
        try:
            with open(args.program, encoding='utf-8') as fh:
                text = fh.read()
        except OSError as exc:
            raise OptionError(f'cannot read program {args.program}: {exc.strerror}') from None
    program = PulseProgram.from_json(text)
    out.write(json.dumps(evaluate_program(program, temps)) + '\n')


def _cmd_angles(args, out: TextIO) -> None:
    table = angle_table(_study(args), parse_depths(args.depths), parse_grid(args.grid))
    table.save(args.out)
    out.write(f'wrote {args.out} ({len(table.entries)} entries)\n')


def _cmd_all(args, out: TextIO) -> None:
    os.makedirs(args.out_dir, exist_ok=True)
    path = lambda name: os.path.join(args.out_dir, name)  # noqa: E731
    study = _study(args)
    record: Dict[str, Any] = {'nv_core_version': __version__, 'settings': study.describe(),
                              'python': platform.python_version(),
                              'numpy': np.__version__, 'timings_s': {}}
    t_all = time.perf_counter()

    def step(name: str, func: Callable[[], Any]) -> Any:
        t0 = time.perf_counter()
        res = func()
        record['timings_s'][name] = round(time.perf_counter() - t0, 2)
        return res

    fig_grid = parse_grid(FIGURE_GRID)
    paper_grid = control.PAPER_GRID_T_OVER_T2STAR

    def optimise() -> None:
        # Fig. main_result's grid contains the paper grid: its points are reused (same seeds).
        study.qsp(FIGURE_DEPTHS, fig_grid)
        study.qsp(SUMMARY_DEPTHS, paper_grid)

    step('optimise', optimise)
    rows = step('summary', lambda: summary_table(study, continuous=args.continuous))
    out.write(format_table(rows, _SUMMARY_COLUMNS + (
        _CONTINUOUS_COLUMNS if args.continuous else ())) + '\n\n')
    write_json(path('summary.json'), rows)
    write_csv(path('summary.csv'), rows)
    rows = overhead_table(study) + rates_table(study)
    print_overhead(rows, out)
    write_json(path('overhead.json'), rows)
    write_csv(path('overhead.csv'), rows)
    table = angle_table(study)
    table.save(path('angle_table.json'))
    entry = table.lookup(10, 3.0)
    prog = entry.program()
    with open(path('program_d10.json'), 'w', encoding='utf-8') as fh:
        fh.write(prog.to_json() + '\n')
    write_json(path('evaluate_d10.json'), evaluate_program(prog, [304.9, 305.0, 305.1]))
    rows = main_result_curves(study, FIGURE_DEPTHS, fig_grid)
    write_json(path('main_result.json'), rows)
    write_csv(path('main_result.csv'), rows)
    try:
        plot_main_result(rows, path('main_result.png'))
    except NVCoreError as exc:
        _LOG.warning('figure skipped: %s', exc)
    rows = step('reliability', lambda: reliability_table(seed=args.seed, jobs=study.jobs,
                                                         progress=study.progress))
    out.write('\n' + format_table(rows, _RELIABILITY_COLUMNS) + '\n')
    write_json(path('reliability.json'), rows)
    write_csv(path('reliability.csv'), rows)
    rows = step('mechanism', lambda: mechanism_table(study))
    write_json(path('mechanism.json'), rows)
    write_csv(path('mechanism.csv'), rows)
    try:
        rows = step('robustness', lambda: robustness_table(study))
        write_json(path('robustness.json'), rows)
        write_csv(path('robustness.csv'), rows)
    except NVCoreError as exc:
        _LOG.warning('robustness skipped: %s', exc)
    record['timings_s']['total'] = round(time.perf_counter() - t_all, 2)
    write_json(path('run.json'), record)
    out.write(f'\nwrote {args.out_dir} in {record["timings_s"]["total"]:.1f} s\n')


_COMMANDS = {'summary': _cmd_summary, 'overhead': _cmd_overhead,
             'robustness': _cmd_robustness, 'mechanism': _cmd_mechanism,
             'reliability': _cmd_reliability,
             'figure': _cmd_figure, 'evaluate': _cmd_evaluate, 'angles': _cmd_angles,
             'all': _cmd_all}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``nv-core-paper``; returns the exit code (2 on bad input)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING - 10 * min(args.verbose, 2),
                        format='%(levelname)s %(name)s: %(message)s')
    if getattr(args, 'restarts', 1) < 1:
        parser.error('--restarts must be >= 1')
    try:
        rows = _COMMANDS[args.command](args, sys.stdout)
        if rows is not None:
            _emit(args, rows)
    except NVCoreError as exc:
        msg = str(exc).replace('\n', ' ')
        sys.stderr.write(f'{parser.prog} {args.command}: error: {msg}\n')
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
