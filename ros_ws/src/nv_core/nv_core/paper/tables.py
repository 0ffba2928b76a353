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
The paper's tables as pure functions of a :class:`~nv_core.paper.runner.Study`.

Each function returns rows (plain dicts, the JSON/CSV output of the CLI); their keys are a
contract (docs/physics.md, "Reproducing the paper"). The paper's own values of the
``mechanism`` rows come from :mod:`nv_core.paper.reference`.
"""

import math
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
from nv_core import analysis, control
from nv_core.angle_table import AngleTable
from nv_core.information import fisher_photon_poisson, mean_photons, rate_gain
from nv_core.paper import reference
from nv_core.paper.runner import (default_jobs, optimize_point, parse_grid, PointTask,
                                  progress_bar, rate_optimum_point, RateTask, run_tasks, Study)
from nv_core.parameters import (DEFAULT_OVERHEAD_S, DEFAULT_PARAMETERS, DEFAULT_T_P_S,
                                NVParameters)
from nv_core.programs import PulseProgram, ramsey
from nv_core.response import response

#: Depths of Table "summary" and of the rate table.
SUMMARY_DEPTHS = (1, 2, 3, 5, 7, 10, 15, 20)
#: Depths and overheads t_ovh / T2* of the overhead table.
OVERHEAD_DEPTHS = (3, 5, 10, 20)
OVERHEADS_T_OVER_T2STAR = (0.0, 1.15, 4.0, 10.0, 50.0, 500.0)
#: Pulse duration of the paper's rate tables [s], and the rate table's two assumptions.
T_P_S = DEFAULT_T_P_S
RATE_T_P_S = (0.0, DEFAULT_T_P_S)
#: The two overheads of Table "summary" [s] (single-shot readout, nuclear-spin-assisted
#: repetitive readout) and their column names.
SUMMARY_OVERHEADS = (('2p3us', DEFAULT_OVERHEAD_S), ('100us', 100e-6))
#: Fig. main_result: depths and default grid.
FIGURE_DEPTHS = (1, 2, 3, 5, 7, 10)
FIGURE_GRID = '0.25:10:0.25'
#: Table robustness: (depth, t / T2*) of the QSP rows (Ramsey at t = T2*).
ROBUSTNESS_CASES = ((3, 2.0), (5, 2.5), (10, 3.0))
ROBUSTNESS_KEYS = reference.ROBUSTNESS_COLUMNS
#: Optimizer reliability: (depth, t / T2*, restarts).
RELIABILITY_CASES = ((3, 2.0, 100), (5, 2.5, 100), (10, 3.0, 200))
#: Relative distance to the best value within which a restart counts as converged.
RELIABILITY_TOLERANCE = 1e-4
#: t/T2* of the paper's t_eff table (d = 10).
MECHANISM_TIMES = (1.0, 3.0, 5.0, 10.0)
_CHUNK = 25


def _photon_per_photon(z, dz, params: NVParameters) -> np.ndarray:
    # F^(ph) / n̄_cyc with the paper's Poisson model and n̄_cyc = readout photons.
    return fisher_photon_poisson(z, dz, params) / mean_photons(z, params)


# --------------------------------------------------------------------- Table summary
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

    chi_T^peak and F^peak are maxima over the grid; G_chi = chi^peak_QSP / chi^peak_Ram,
    G_F = F^peak_QSP / F^peak_Ram, G_photon = max_t (F^(ph)/n̄_cyc)_QSP / max_t (...)_Ram
    (Poisson model, Eq. Fperphoton) and G_rate = max_t (F / t_cyc^(d)) / max_t (F / t_cyc^Ram)
    (Eq. peak-gains).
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
        z = np.array([r.z for r in qsp[d]])
        dz = np.array([r.dz_dt_per_k for r in qsp[d]])
        rows.append(row('qsp', d, z, dz))
    if continuous:
        _add_continuous(study, rows, depths, t_p_s)
    return rows


def _add_continuous(study: Study, rows: List[Dict[str, Any]], depths: Sequence[int],
                    t_p_s: float) -> None:
    tasks = [RateTask(depth=d, overhead_s=ovh, t_p_s=t_p_s, seed=study.seed,
                      params=study.params)
             for d in [None] + list(depths) for _, ovh in SUMMARY_OVERHEADS]
    order = sorted(range(len(tasks)), key=lambda i: -(tasks[i].depth or 1))
    with study.bar(len(tasks), 'continuous') as bar:
        done = run_tasks(rate_optimum_point, [tasks[i] for i in order], jobs=study.jobs,
                         progress=bar)
    optima = {(tasks[i].depth, tasks[i].overhead_s): res for i, res in zip(order, done)}
    for r in rows:
        d = None if r['protocol'] == 'ramsey' else r['depth']
        for name, ovh in SUMMARY_OVERHEADS:
            opt, ref = optima[(d, ovh)], optima[(None, ovh)]
            r[f'g_rate_{name}_continuous'] = opt.rate_per_k2_s / ref.rate_per_k2_s
            r[f't_rate_opt_{name}_continuous_over_t2star'] = (
                opt.interrogation_time_s / study.params.t2_star_s)


# ------------------------------------------------------ overhead and rate tables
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
                overhead_s: float = DEFAULT_OVERHEAD_S) -> List[Dict[str, Any]]:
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


# ---------------------------------------------------------------- Table robustness
def _robustness_task(args: Tuple[Dict[str, Any], NVParameters]) -> Dict[str, float]:
    program_dict, params = args
    row = analysis.robustness_row(PulseProgram.from_dict(program_dict), params)
    return {k: float(row[k]) for k in ROBUSTNESS_KEYS}


def robustness_programs(study: Study, cases: Sequence[Tuple[int, float]] = ROBUSTNESS_CASES,
                        *, sets: int = 4) -> List[Tuple[str, int, float, int, PulseProgram]]:
    """
    Programs of Table robustness: ``(protocol, depth, t/T2*, set index, program)``.

    Ramsey at t = T2* with its optimal readout phase, then at each QSP case the ``sets``
    independently optimised angle sets that reach the best F_C^(z) to 1e-6 relative (best
    first). Every program is resonant at T_target for the study's sensor parameters.
    """
    params = study.params
    t2 = params.t2_star_s
    ram = control.optimize_ramsey(t2, params=params)
    ram_program = ramsey(t2, float(ram.phase_rad), operating_temperature_k=params.t_target_k,
                         params=params)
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
    return programs


def robustness_table(study: Study, cases: Sequence[Tuple[int, float]] = ROBUSTNESS_CASES, *,
                     sets: int = 4) -> List[Dict[str, Any]]:
    """
    Table robustness via :func:`nv_core.analysis.robustness_row`.

    Rows of :func:`robustness_programs`. Many angle sets are equally optimal and their
    robustness differs, so each QSP row reports the best set's values and ``<key>_min`` /
    ``<key>_max`` over the sets, and ``n_sets``.
    """
    programs = robustness_programs(study, cases, sets=sets)
    args = [(p.to_dict(), study.params) for *_, p in programs]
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


# ------------------------------------------------------------ optimizer reliability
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
    with progress_bar(len(tasks), 'reliability', enabled=progress) as bar:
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


# ------------------------------------------------------------------- mechanism
def mechanism_table(study: Study) -> List[Dict[str, Any]]:
    """
    Return the paper's physics checks as rows ``{quantity, value, unit, paper}``.

    The depth-two closed form (Eq. d2-closed) against the numerical d = 2 optimum at
    t = 1.5 T2*; spin echo and CPMG-2/4/8 against Ramsey at t = T2*, and the echo with the
    decoherence rates frozen (exactly zero: Sec. Mechanism); the effective sensing time and
    the blocks held near the pole of the optimised d = 10 sequences (t_eff table); Ramsey
    against the free-evolution bound and the best F/t against kappa^2 / (2 gamma)
    (Sec. Relation to precision bounds). ``paper`` is the printed value
    (:data:`nv_core.paper.reference.MECHANISM`) or ``None``.
    """
    params = study.params
    t2s = params.t2_star_s
    rows: List[Dict[str, Any]] = []

    def add(quantity: str, value: float, unit: str) -> None:
        ref = reference.MECHANISM.get(quantity)
        paper = None if ref is None else ref.value
        if paper is not None and 'states near the pole' in quantity:
            paper = int(paper)
        rows.append({'quantity': quantity, 'value': float(value), 'unit': unit,
                     'paper': paper})

    d2 = study.qsp([2], [1.5])[2][0]
    add('d=2 t=1.5T2*: numerical optimum chi', d2.chi_per_k, '1/K')
    add('d=2 t=1.5T2*: closed form chi (T2*)',
        analysis.d2_closed_form_chi(1.5 * t2s, params), '1/K')
    add('d=2 t=1.5T2*: closed form chi (T2(305 K))',
        analysis.d2_closed_form_chi(1.5 * t2s, params, temperature_k=params.t_target_k),
        '1/K')
    chi_ram = analysis.ramsey_chi(t2s, params)
    chi_echo = analysis.spin_echo_chi(t2s, params)
    add('Ramsey t=T2*: chi', chi_ram, '1/K')
    add('spin echo t=T2*: chi', chi_echo, '1/K')
    add('Ramsey / spin echo', chi_ram / chi_echo, '')
    for n_pi in (2, 4, 8):
        add(f'CPMG-{n_pi} t=T2*: chi', analysis.cpmg_chi(n_pi, t2s, params), '1/K')
    add('spin echo, rates frozen: chi',
        analysis.spin_echo_chi(t2s, params, frozen_rates_k=params.t_target_k), '1/K')
    for res in study.qsp([10], MECHANISM_TIMES)[10]:
        t_over = res.interrogation_time_s / t2s
        prog = res.program()
        add(f'd=10 t={t_over:g}T2*: t_eff',
            analysis.effective_sensing_time_s(prog, params) * 1e6, 'us')
        near, total = analysis.pole_blocks(prog, params, at='free_evolution')
        add(f'd=10 t={t_over:g}T2*: states near the pole (of {total})', near, '')
    ramsey_peak = control.optimize_ramsey(t2s, params=params)
    add('Ramsey t=T2*: F / free-evolution bound',
        float(ramsey_peak.fisher) / float(analysis.free_evolution_bound(t2s, params)), '')
    half = control.optimize_ramsey(0.5 * t2s, params=params)     # F/t peaks at T2*/2
    add('Ramsey t=T2*/2: (F/t) / (kappa^2 / 2 gamma)',
        float(half.fisher) / float(half.interrogation_time_s)
        / analysis.dephasing_rate_scale(params), '')
    return rows


# --------------------------------------------------------- figure data, angles, evaluate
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


def angle_table(study: Study, depths: Sequence[int] = SUMMARY_DEPTHS,
                grid: Sequence[float] = control.PAPER_GRID_T_OVER_T2STAR) -> AngleTable:
    """Build an :class:`~nv_core.angle_table.AngleTable` of the optimal angles at every (d, t)."""
    table = AngleTable(params=study.params)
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
