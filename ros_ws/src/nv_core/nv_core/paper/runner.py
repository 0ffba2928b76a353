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
The study runner: seeded, pure optimisation tasks, a process pool, the study's cache.

Grid points are independent tasks (depth, t) run in a process pool (``jobs``); each is seeded
from (seed, depth, t) alone (:func:`point_rng`), so results do not depend on the number of
jobs. A :class:`Study` holds the settings of one run and computes every grid point once,
whichever table asks for it first. Progress goes to stderr through :mod:`tqdm`. Every worker
of the pool limits BLAS to one thread when it starts (initializer
:func:`nv_core.threads.limit_blas_threads`; the processes are the parallelism), whether the
pool forks (Linux' default) or spawns its workers.
"""

from concurrent.futures import as_completed, ProcessPoolExecutor
from dataclasses import dataclass
import logging
import math
import os
import sys
from typing import Any, Callable, Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np
from nv_core import control
from nv_core.errors import OptionError
from nv_core.parameters import DEFAULT_PARAMETERS, DEFAULT_T_P_S, NVParameters
from nv_core.threads import limit_blas_threads
from tqdm import tqdm

_LOG = logging.getLogger(__name__)


# ------------------------------------------------------------------------ progress
def progress_bar(total: int, label: str, *, enabled: Optional[bool] = None,
                 stream: Optional[Any] = None) -> tqdm:
    """
    Return a :class:`tqdm.tqdm` bar of ``total`` items on ``stream`` (default stderr).

    ``enabled=None`` shows it only when the stream is a terminal (tqdm's ``disable=None``),
    ``True`` forces it, ``False`` hides it. Use it as a context manager and call
    ``update()``; stdout (the JSON of the commands) is never written to.
    """
    return tqdm(total=max(int(total), 0), desc=label, file=sys.stderr if stream is None
                else stream, disable=None if enabled is None else not enabled, leave=True,
                dynamic_ncols=True)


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
    t_p_s: float = DEFAULT_T_P_S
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
              progress: Optional[tqdm] = None) -> List[Any]:
    """
    Map ``func`` over ``tasks`` in order, in a process pool of ``jobs`` workers if > 1.

    Each worker limits its BLAS to one thread first (:func:`nv_core.threads.limit_blas_threads`,
    an explicit ``OPENBLAS_NUM_THREADS`` or similar in the environment wins).
    """
    tasks = list(tasks)
    if jobs <= 1 or len(tasks) <= 1:
        out = []
        for task in tasks:
            out.append(func(task))
            if progress is not None:
                progress.update()
        return out
    results: List[Any] = [None] * len(tasks)
    with ProcessPoolExecutor(max_workers=jobs, initializer=limit_blas_threads) as pool:
        futures = {pool.submit(func, task): i for i, task in enumerate(tasks)}
        for fut in as_completed(futures):
            results[futures[fut]] = fut.result()
            if progress is not None:
                progress.update()
    return results


def task_cost(task: Any) -> float:
    """Rough cost of a task, for scheduling the longest first."""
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


# ---------------------------------------------------------------------------- study
class Study:
    """
    Settings of one reproduction run and the optima computed so far (explicit cache).

    Every grid point is optimised once per study, whichever table asks for it first; the
    tables are pure functions of the study's results. ``seed`` is the base seed of every
    task (the CLI's ``--seed``); ``progress`` follows :func:`progress_bar`'s ``enabled``.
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

    def bar(self, total: int, label: str) -> tqdm:
        """Return a progress bar following the study's ``progress`` setting."""
        return progress_bar(total, label, enabled=self.progress)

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
        todo.sort(key=task_cost, reverse=True)
        if todo:
            _LOG.info('optimising %d grid points with %d job(s)', len(todo), self.jobs)
            with self.bar(len(todo), 'optimising') as bar:
                results = run_tasks(optimize_point, todo, jobs=self.jobs, progress=bar)
            for task, res in zip(todo, results):
                self._points[_key(task.depth, task.t_over_t2star)] = res
        return {d: [self._points[_key(d, t)] for t in grid] for d in depths}

    def ramsey(self, grid: Sequence[float]) -> control.RamseyOptimum:
        """Phase-optimised Ramsey on the grid (closed form, fast), for the study's params."""
        return control.optimize_ramsey(np.asarray(grid, float) * self.params.t2_star_s,
                                       params=self.params)

    def describe(self) -> Dict[str, Any]:
        """Return the settings, for the record."""
        return {'restarts': self.restarts, 'seed': self.seed, 'jobs': self.jobs,
                'bounds': self.bounds, 'objective': 'fisher',
                'temperature_k': self.params.t_target_k}
