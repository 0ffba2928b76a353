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

Modules, one idea each:

* :mod:`~nv_core.paper.reference`: the paper's printed numbers, each with its table or
  section label, and our own regression pins (kept apart);
* :mod:`~nv_core.paper.runner`: seeded pure tasks, the process pool, :class:`Study` (the
  cache of optimised grid points), tqdm progress bars;
* :mod:`~nv_core.paper.tables`: the tables as functions of a study (summary, overhead and
  rates, robustness, reliability, mechanism, Fig. main_result curves, angle tables);
* :mod:`~nv_core.paper.reports`: text, JSON and CSV writers;
* :mod:`~nv_core.paper.figure`: Fig. main_result with matplotlib (optional, import-guarded);
* :mod:`~nv_core.paper.commands` and :mod:`~nv_core.paper.cli`: the command line.

Subcommands (each prints a table to stdout; ``--json OUT`` / ``--csv OUT`` write the rows):
``summary`` (Table summary, ``--continuous`` adds the continuous rate optimum over t),
``overhead`` (the overhead and rate tables), ``robustness``, ``mechanism`` (closed form,
echo/CPMG, t_eff, precision bounds), ``reliability``, ``figure``, ``evaluate`` (z and dz/dT
of a JSON program), ``angles`` (an angle table), ``all`` (everything, into one directory).

The names below are importable from ``nv_core.paper`` directly. They are resolved on first
use (PEP 562), so that importing the package, as ``python -m nv_core.paper`` does, stays
light (no numpy until a name is used).
"""

import importlib
from typing import Any

_EXPORTS = {
    'cli': ('main',),
    'commands': ('build_parser',),
    'figure': ('plot_main_result',),
    'reports': ('format_table', 'print_overhead', 'write_csv', 'write_json'),
    'runner': ('PointTask', 'RateTask', 'Study', 'default_jobs', 'optimize_point',
               'parse_depths', 'parse_grid', 'point_rng', 'progress_bar',
               'rate_optimum_point', 'run_tasks'),
    'tables': ('FIGURE_DEPTHS', 'FIGURE_GRID', 'MECHANISM_TIMES', 'OVERHEAD_DEPTHS',
               'OVERHEADS_T_OVER_T2STAR', 'RELIABILITY_CASES', 'ROBUSTNESS_CASES',
               'SUMMARY_DEPTHS', 'SUMMARY_OVERHEADS', 'angle_table', 'evaluate_program',
               'main_result_curves', 'mechanism_table', 'overhead_table', 'rates_table',
               'reliability_table', 'robustness_programs', 'robustness_table',
               'summary_table'),
}
_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}
#: Compatibility aliases of names the single-module version had.
_ALIASES = {'_SUMMARY_COLUMNS': ('reports', 'SUMMARY_COLUMNS')}
_SUBMODULES = ('cli', 'commands', 'figure', 'reference', 'reports', 'runner', 'tables')

__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    """Resolve a public name (or a submodule) on first use."""
    if name in _WHERE:
        module, attr = _WHERE[name], name
    elif name in _ALIASES:
        module, attr = _ALIASES[name]
    elif name in _SUBMODULES:
        return importlib.import_module(f'{__name__}.{name}')
    else:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    return getattr(importlib.import_module(f'{__name__}.{module}'), attr)


def __dir__():
    return sorted(set(globals()) | set(_WHERE) | set(_SUBMODULES))
