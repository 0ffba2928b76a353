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
Fig. main_result drawn with matplotlib, an optional dependency (``nv_core[plot]``).

matplotlib is imported only when a figure is drawn; without it :func:`plot_main_result` raises
:class:`~nv_core.errors.NVCoreError` naming the missing package, which the CLI turns into a
one-line error (exit code 2).
"""

import importlib.util
from typing import Any, Dict, Optional, Sequence

from nv_core.errors import NVCoreError


def matplotlib_available() -> bool:
    """Whether matplotlib can be imported (without importing it)."""
    return importlib.util.find_spec('matplotlib') is not None


def _pyplot():
    try:
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise NVCoreError('the figure needs matplotlib: pip install matplotlib '
                          '(or the nv_core[plot] extra)') from exc
    return plt


def plot_main_result(rows: Sequence[Dict[str, Any]], path: str, *,
                     temperature_k: Optional[float] = None) -> None:
    """
    Draw Fig. main_result from :func:`~nv_core.paper.tables.main_result_curves` rows.

    Writes ``path`` (format from its suffix: PNG, PDF, SVG, ...); ``temperature_k`` goes into
    the title.
    """
    plt = _pyplot()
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
    title = 'Fig. main_result: thermal spin susceptibility'
    if temperature_k is not None:
        title += f' at $T$ = {temperature_k:.1f} K'
    ax.set_title(title)
    ax.set_xlim(0.0, max(t) + 0.1)
    ax.set_ylim(0.0, None)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc='upper left', bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
