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
The protocol library: ready-to-run pulse programs and the duty-cycle-aware choice ``auto``.

:func:`build_program` turns the settings a sequencer exposes (protocol, depth, interrogation
time, pulse duration, overhead t_init/t_read/t_dead, dose floor, shots, operating temperature)
into a validated :class:`~nv_core.programs.PulseProgram`, for

* ``'ramsey'``: readout phase optimised in closed form at the operating temperature
  (:func:`nv_core.control.optimize_ramsey`);
* ``'qsp'``: depth d from the shipped angle table
  (:func:`nv_core.angle_table.load_default_angle_table`), the entry at t/T2*;
* ``'spin_echo'`` and ``'cpmg'`` (for comparison), readout phase optimised in closed form
  (:func:`nv_core.analysis.optimize_readout_phase`).

Every program's drive is resonant at ``operating_temperature_k`` for the sensor ``params``,
so that the working point (the zero crossing of the fringe where the optimiser put it) sits
on the operating temperature: a sequencer that follows the temperature rebuilds the program
with a new operating temperature. The table's angles were optimised at 305.0 K; with the drive
retuned they stay optimal to within a relative 1.2e-4 in F_C^(z) for operating temperatures
within 1 K of it and lose about 1 % at 3 K (measured for d = 3, 5, 10, 20; the angles depend on
the temperature only through the decoherence rates and kappa(T), and an optimum is stationary).
``polish=True`` re-optimises them at the operating temperature (one L-BFGS-B run from the
table's angles, ~10 ms for d = 3 to ~0.15 s for d = 20; a build without it takes ~0.2 ms).

:func:`choose_protocol` is the ``auto`` mode: the protocol, depth and interrogation time that
maximise the binary Fisher-information rate F_C^(z) / t_cyc (Eq. rate-z, the quantity of the
paper's rate-gain tables, Eq. peak-gains) for an overhead, a pulse duration and a dose floor,
with t optimised continuously (or on the paper's grid), and the expected gain over
phase-optimised Ramsey at its own rate optimum. The overhead is split into t_init and t_read
by :func:`split_overhead`. The command ``python -m nv_core.control auto`` prints it as JSON
(:mod:`nv_core.control_cli`).

:func:`target_program` is the sequencer's target: its ``protocol`` (``'auto'`` or one of the
library's), depth, tau or t/T2*, timing and shots as the node's parameters give them, built
by :func:`choose_protocol` or :func:`build_program`; the node and the ROS-free loop
simulation (:mod:`nv_core.closed_loop.simulate`) share it.

Every malformed setting raises :class:`~nv_core.errors.ProgramError` (a
:class:`~nv_core.errors.FieldError`) naming the setting in ``.field`` (``'protocol'``,
``'depth'``, ``'interrogation_time_s'``, ``'t_over_t2star'``, ``'t_p_s'``, ``'t_ovh_s'``,
``'operating_temperature_k'``, ``'shots'``, ``'params'``, ``'depths'``, ...).
"""

from dataclasses import dataclass
import functools
import numbers
from typing import Any, Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np
from nv_core import analysis, control
from nv_core.angle_table import AngleEntry, AngleTable, load_default_angle_table
from nv_core.checks import real_number
from nv_core.errors import OptionError, ProgramError
from nv_core.information import cycle_time_s
from nv_core.parameters import (DEFAULT_PARAMETERS, DEFAULT_T_DEAD_S, DEFAULT_T_DOSE_S,
                                DEFAULT_T_INIT_S, DEFAULT_T_P_S, DEFAULT_T_READ_S,
                                NVParameters, T_TARGET_K)
from nv_core.programs import (cpmg, DEFAULT_SHOTS, MAX_DEPTH, PROTOCOLS, PulseProgram, qsp,
                              ramsey, spin_echo)
import scipy.optimize

__all__ = [
    'AUTO_TIE_TOLERANCE', 'AutoCandidate', 'AutoChoice', 'T_SEARCH_MODES', 'TARGET_PROTOCOLS',
    'build_program', 'choose_protocol', 'split_overhead', 'target_program',
]

#: How ``auto`` searches the interrogation time: continuously (bounded Brent search around
#: the best point of the table's grid, angles re-optimised at each trial t from the nearest
#: known optimum), or on the paper's grid (the shipped table's entries as they are).
T_SEARCH_MODES = ('continuous', 'paper_grid')
#: Protocols of :func:`target_program` (the sequencer's ``protocol`` parameter).
TARGET_PROTOCOLS = ('auto',) + tuple(PROTOCOLS)
#: ``auto`` picks a QSP depth only if its rate beats Ramsey's by more than this relative
#: margin; a tie (e.g. t_ovh = t_p = 0, where the optimum is Ramsey itself) goes to Ramsey.
AUTO_TIE_TOLERANCE = 1e-4
#: Relative tolerance within which a requested t/T2* is taken as a grid point of the table.
_GRID_MATCH = 1e-9
#: Decimal digits of the overhead split (1 fs).
_FS_DIGITS = 15
#: Absolute tolerance of the Brent search over t [s].
_XATOL_S = 1e-10


# ----------------------------------------------------------------------- validation
def _number(field: str, value: Any, *, positive: bool = False) -> float:
    return real_number(field, value, ProgramError, positive=positive, nonnegative=True)


def _depth(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        if not (isinstance(value, float) and value.is_integer()):
            raise ProgramError('depth', f'expected an integer, got {value!r}')
    depth = int(value)
    if not 1 <= depth <= MAX_DEPTH:
        raise ProgramError('depth', f'expected an integer in [1, {MAX_DEPTH}], got {depth}')
    return depth


def _check_table(table: Optional[AngleTable], params: NVParameters,
                 polish: bool) -> AngleTable:
    if not isinstance(params, NVParameters):
        raise ProgramError('params', f'expected NVParameters, got {type(params).__name__}')
    table = _default_table() if table is None else table
    if not isinstance(table, AngleTable):
        raise ProgramError('table', f'expected an AngleTable, got {type(table).__name__}')
    if table.params != params and not polish:
        mine, theirs = table.params.to_dict(), params.to_dict()
        differ = sorted(k for k in mine if mine[k] != theirs[k])
        raise ProgramError('params', 'the angle table was optimised for other sensor '
                           f'parameters (differing: {differ}); pass a table computed for '
                           'them, or polish=True')
    return table


@functools.lru_cache(maxsize=1)
def _default_table() -> AngleTable:
    return load_default_angle_table()


def _entries(table: AngleTable, depth: int) -> List[AngleEntry]:
    entries = sorted((e for e in table.entries if e.depth == depth),
                     key=lambda e: e.t_over_t2star)
    if not entries:
        raise ProgramError('depth', f'no angle-table entry of depth {depth}; depths in the '
                           f'table: {sorted({e.depth for e in table.entries})}')
    return entries


def split_overhead(t_ovh_s: float) -> Tuple[float, float, float]:
    """
    Split an overhead t_ovh = t_init + t_read + t_dead into (t_init, t_read, t_dead) [s].

    As the paper does (Sec. "Operating point, control parameters, and timing"): the nominal
    2.3 us is t_init = 2.0 us of optical pumping plus t_read = 0.3 us of readout, and t_dead =
    0. A larger overhead is a longer readout (the paper's nuclear-spin-assisted repetitive
    readout, tens of us to ms): t_init stays 2.0 us and t_read = t_ovh - 2.0 us. A smaller
    one scales the nominal split: t_init = t_ovh x 2.0/2.3, t_read = t_ovh x 0.3/2.3 (so
    t_ovh = 0 is t_init = t_read = 0). The rates depend on the sum only; the split decides
    what the backend's optical-duty interlock sees (laser on during t_init + t_read, the same
    sum) and the photons of initialisation (n̄_init = n̄_read t_init / t_read). Both parts
    are rounded to 1 fs (the sum stays within 1 fs of t_ovh).
    """
    ovh = _number('t_ovh_s', t_ovh_s)
    nominal = DEFAULT_T_INIT_S + DEFAULT_T_READ_S
    t_init = DEFAULT_T_INIT_S if ovh >= nominal else ovh * DEFAULT_T_INIT_S / nominal
    # rounded to 1 fs, so that 2.3 us gives exactly the paper's 2 us + 300 ns
    t_init = round(t_init, _FS_DIGITS)
    return t_init, max(round(ovh - t_init, _FS_DIGITS), 0.0), 0.0


def _timing(t_p_s, t_init_s, t_read_s, t_dead_s, t_dose_s, shots, operating_temperature_k,
            params) -> Dict[str, Any]:
    timing = {'t_p_s': t_p_s, 't_init_s': t_init_s, 't_read_s': t_read_s,
              't_dead_s': t_dead_s, 't_dose_s': t_dose_s, 'shots': shots}
    for name, value in timing.items():
        if name != 'shots':
            timing[name] = _number(name, value)
    timing['operating_temperature_k'] = _number('operating_temperature_k',
                                                operating_temperature_k, positive=True)
    timing['params'] = params
    # A probe program validates the shots and any remaining field with the program's rules.
    ramsey(1e-6, 0.0, **timing)
    return timing


def _interrogation_time(interrogation_time_s, t_over_t2star,
                        params: NVParameters) -> Tuple[Optional[float], str]:
    if interrogation_time_s is not None and t_over_t2star is not None:
        raise ProgramError('interrogation_time_s',
                           'give interrogation_time_s or t_over_t2star, not both')
    if t_over_t2star is not None:
        return (_number('t_over_t2star', t_over_t2star, positive=True) * params.t2_star_s,
                't_over_t2star')
    if interrogation_time_s is not None:
        return (_number('interrogation_time_s', interrogation_time_s, positive=True),
                'interrogation_time_s')
    return None, 'interrogation_time_s'


# -------------------------------------------------------------------------- builders
def _polish(depth: int, t_s: float, angles: np.ndarray, temperature_k: float,
            params: NVParameters) -> np.ndarray:
    # One L-BFGS-B run from known angles (restarts=0: the generator draws nothing).
    res = control.optimize_qsp(depth, t_s, temperature_k=temperature_k, params=params,
                               restarts=0, rng=np.random.default_rng(0),
                               initial=[np.asarray(angles, dtype=float)])
    return res.angles_rad


def _qsp_program(depth, t_s, field, table, params, timing, polish) -> PulseProgram:
    entries = _entries(table, depth)
    t2 = table.params.t2_star_s
    if t_s is None:
        entry = max(entries, key=lambda e: e.fisher)
        t_s = entry.t_over_t2star * t2
        off_grid = False
    else:
        lo, hi = entries[0].t_over_t2star, entries[-1].t_over_t2star
        ratio = t_s / t2
        if not lo * (1.0 - _GRID_MATCH) <= ratio <= hi * (1.0 + _GRID_MATCH):
            value = ratio if field == 't_over_t2star' else t_s
            unit = '' if field == 't_over_t2star' else ' s'
            raise ProgramError(field, f'expected t/T2* in [{lo:g}, {hi:g}] (the angle '
                               f'table of depth {depth}: t = {lo * t2:g}..{hi * t2:g} s), '
                               f'got {value!r}{unit}')
        entry = min(entries, key=lambda e: abs(e.t_over_t2star - ratio))
        off_grid = abs(entry.t_over_t2star - ratio) > _GRID_MATCH * ratio
    if not (off_grid or polish):
        return qsp([list(r) for r in entry.angles_rad], entry.tau_s, **timing)
    angles = _polish(depth, t_s, np.asarray(entry.angles_rad, dtype=float),
                     timing['operating_temperature_k'], params)
    return qsp(angles.tolist(), t_s / depth, **timing)


def build_program(protocol: str, *, depth: Optional[int] = None,
                  interrogation_time_s: Optional[float] = None,
                  t_over_t2star: Optional[float] = None,
                  t_p_s: float = DEFAULT_T_P_S, t_init_s: float = DEFAULT_T_INIT_S,
                  t_read_s: float = DEFAULT_T_READ_S, t_dead_s: float = DEFAULT_T_DEAD_S,
                  t_dose_s: float = DEFAULT_T_DOSE_S, shots: int = DEFAULT_SHOTS,
                  operating_temperature_k: float = T_TARGET_K,
                  params: NVParameters = DEFAULT_PARAMETERS,
                  table: Optional[AngleTable] = None, polish: bool = False) -> PulseProgram:
    """
    Build the program of a protocol of the library, resonant at the operating temperature.

    Parameters
    ----------
    protocol
        ``'ramsey'``, ``'qsp'``, ``'spin_echo'`` or ``'cpmg'``.
    depth
        The program's depth (number of free-evolution blocks): ``'qsp'`` needs one present
        in the angle table; ``'cpmg'`` needs an even 2n (CPMG-n, n pi pulses); ``'ramsey'``
        and ``'spin_echo'`` take None or their fixed depth (1, 2).
    interrogation_time_s, t_over_t2star
        The nominal interrogation time t = d tau, in seconds or in units of ``params``'
        T2* (at most one of them). Default: the per-shot optimum, the table's entry of
        largest F_C^(z) for ``'qsp'`` and t = T2* for the others. For ``'qsp'`` t must lie in
        the table's range of that depth (the paper grid, 0.25-5 T2*); a t between its grid
        points is re-optimised from the nearest entry's angles (one L-BFGS-B run).
    t_p_s, t_init_s, t_read_s, t_dead_s, t_dose_s, shots
        Timing of the cycle (Eq. tcyc-dose) and shots per batch (program fields).
    operating_temperature_k
        Working point: the drive is resonant there for ``params``; the Ramsey, echo and
        CPMG readout phases are optimised there.
    params
        Sensor parameters; for ``'qsp'`` those of the table unless ``polish``.
    table
        Angle table (default: the shipped one).
    polish
        ``'qsp'``: re-optimise the table's angles at the operating temperature and ``params``
        (one local L-BFGS-B run from them).

    Returns
    -------
    PulseProgram
        The validated program (``mw_frequency_hz`` resonant at the operating temperature).

    Raises
    ------
    ProgramError
        A :class:`~nv_core.errors.FieldError` naming the bad setting in ``.field``.

    """
    if not isinstance(protocol, str) or protocol not in PROTOCOLS:
        raise ProgramError('protocol', f'expected one of {list(PROTOCOLS)}, got {protocol!r}')
    if not isinstance(params, NVParameters):
        raise ProgramError('params', f'expected NVParameters, got {type(params).__name__}')
    timing = _timing(t_p_s, t_init_s, t_read_s, t_dead_s, t_dose_s, shots,
                     operating_temperature_k, params)
    temp = timing['operating_temperature_k']
    depth = None if depth is None else _depth(depth)
    t_s, field = _interrogation_time(interrogation_time_s, t_over_t2star, params)
    if protocol == 'qsp':
        if depth is None:
            raise ProgramError('depth', 'a qsp program needs a depth (an angle-table depth)')
        table = _check_table(table, params, polish)
        return _qsp_program(depth, t_s, field, table, params, timing, polish)
    fixed = {'ramsey': 1, 'spin_echo': 2}
    if protocol in fixed and depth not in (None, fixed[protocol]):
        raise ProgramError('depth', f'a {protocol} program has depth {fixed[protocol]}, '
                           f'got {depth}')
    if protocol == 'cpmg' and (depth is None or depth % 2):
        raise ProgramError('depth', 'a cpmg program has an even depth 2n (CPMG-n, n pi '
                           f'pulses), got {depth}')
    t_s = params.t2_star_s if t_s is None else t_s
    try:
        if protocol == 'ramsey':
            ramsey(t_s, 0.0, **timing)          # validates tau before the optimisation
            opt = control.optimize_ramsey(t_s, temperature_k=temp, params=params)
            return ramsey(t_s, float(opt.phase_rad), **timing)
        if protocol == 'spin_echo':
            base = spin_echo(t_s, 0.0, **timing)
        else:
            base = cpmg(depth // 2, t_s, 0.0, **timing)
    except ProgramError as exc:
        if exc.field == 'tau_s':        # report it as the setting the caller gave
            n_blocks = {'ramsey': 1, 'spin_echo': 2}.get(protocol, depth)
            raise ProgramError(field, f'the free-evolution block t/{n_blocks} is out of range '
                               f'({exc.reason})') from exc
        raise
    return analysis.optimize_readout_phase(base, params, temperature_k=temp).program


# ------------------------------------------------------------------------------ auto
@dataclass(frozen=True)
class AutoCandidate:
    """
    The rate optimum of one protocol of ``auto``'s comparison.

    ``rate_per_k2_s`` is F_C^(z) / t_cyc at ``t_over_t2star`` (the search's optimum);
    ``gain_rate_over_ramsey`` its ratio to Ramsey's optimum of the same search;
    ``gain_rate_over_ramsey_paper_grid`` the paper's G_rate (Eq. peak-gains: maxima over the
    paper's t/T2* grid of the shipped table, as in its rate-gain tables).
    """

    protocol: str
    depth: int
    t_over_t2star: float
    rate_per_k2_s: float
    gain_rate_over_ramsey: float
    gain_rate_over_ramsey_paper_grid: float

    def to_dict(self) -> Dict[str, Any]:
        """Plain, JSON-serialisable form."""
        return {'protocol': self.protocol, 'depth': self.depth,
                't_over_t2star': self.t_over_t2star, 'rate_per_k2_s': self.rate_per_k2_s,
                'gain_rate_over_ramsey': self.gain_rate_over_ramsey,
                'gain_rate_over_ramsey_paper_grid': self.gain_rate_over_ramsey_paper_grid}


@dataclass(frozen=True)
class AutoChoice:
    """
    The outcome of :func:`choose_protocol`: the chosen protocol, its program, the comparison.

    ``protocol``, ``depth``, ``t_over_t2star``, ``gain_rate_over_ramsey``,
    ``gain_rate_over_ramsey_paper_grid`` are those of the chosen candidate (Ramsey: depth 1,
    gains 1); ``program`` is ready to run; ``candidates`` holds Ramsey first, then every depth
    compared; ``t_search`` how t was searched (:data:`T_SEARCH_MODES`).
    """

    protocol: str
    depth: int
    t_over_t2star: float
    gain_rate_over_ramsey: float
    gain_rate_over_ramsey_paper_grid: float
    program: PulseProgram
    t_search: str
    candidates: Tuple[AutoCandidate, ...]

    def to_dict(self) -> Dict[str, Any]:
        """JSON form printed by ``python -m nv_core.control auto``."""
        return {'protocol': self.protocol, 'depth': self.depth,
                't_over_t2star': self.t_over_t2star,
                'gain_rate_over_ramsey': self.gain_rate_over_ramsey,
                'program': self.program.to_dict(),
                'gain_rate_over_ramsey_paper_grid': self.gain_rate_over_ramsey_paper_grid,
                't_search': self.t_search,
                'candidates': [c.to_dict() for c in self.candidates]}


def _rate(fisher, t_s, n_pulses: int, cyc: Dict[str, float]):
    return np.asarray(fisher, dtype=float) / cycle_time_s(t_s, n_pulses, **cyc)


def _continuous_qsp(depth: int, entries: Sequence[AngleEntry], cyc: Dict[str, float],
                    params: NVParameters) -> Tuple[float, float, np.ndarray]:
    """Return (t, rate, angles) of the continuous rate optimum around the best grid point."""
    t2 = params.t2_star_s
    times = np.array([e.t_over_t2star * t2 for e in entries])
    rates = _rate([e.fisher for e in entries], times, depth + 1, cyc)
    known: Dict[float, Tuple[float, np.ndarray]] = {
        float(t): (e.fisher, np.asarray(e.angles_rad, dtype=float))
        for t, e in zip(times, entries)}

    def neg_rate(t: float) -> float:
        t = float(t)
        if t not in known:
            nearest = min(known, key=lambda u: abs(u - t))
            res = control.optimize_qsp(depth, t, params=params, restarts=0,
                                       rng=np.random.default_rng(0),
                                       initial=[known[nearest][1]])
            known[t] = (res.value, res.angles_rad)
        return -float(_rate(known[t][0], t, depth + 1, cyc))

    i = int(np.argmax(rates))
    lo, hi = times[max(i - 1, 0)], times[min(i + 1, len(times) - 1)]
    res = scipy.optimize.minimize_scalar(neg_rate, bounds=(lo, hi), method='bounded',
                                         options={'xatol': _XATOL_S})
    t_best = float(res.x) if -res.fun > rates[i] else float(times[i])
    return t_best, -neg_rate(t_best), known[t_best][1]


def choose_protocol(t_ovh_s: float, t_p_s: float = DEFAULT_T_P_S,
                    t_dose_s: float = DEFAULT_T_DOSE_S, *,
                    depths: Optional[Iterable[int]] = None,
                    params: NVParameters = DEFAULT_PARAMETERS,
                    table: Optional[AngleTable] = None,
                    operating_temperature_k: float = T_TARGET_K,
                    shots: int = DEFAULT_SHOTS,
                    t_search: str = 'continuous') -> AutoChoice:
    """
    Choose the protocol, depth and t of the largest Fisher-information rate (``auto``).

    The figure of merit is the binary-readout rate F_C^(z)(t) / t_cyc(t), with
    t_cyc = max(t_ovh + t + n_p t_p, t_dose) (Eqs. rate-z, tcyc-dose; n_p = d + 1 for QSP, 2
    for Ramsey), each protocol at its own optimal t: the paper's global rate gain
    (Eq. peak-gains). Ramsey's readout phase is optimised in closed form
    (:func:`nv_core.control.global_rate_optimum`); a QSP depth uses the shipped table's
    angles, optimal at every (d, t) of the paper's grid (at fixed t the F-optimal angles are
    also rate-optimal: t_cyc depends on t only). With ``t_search='continuous'`` (default) t is
    refined by a bounded Brent search between the grid neighbours of the best grid point,
    each trial t re-optimised by one L-BFGS-B run from the nearest known optimum; with
    ``'paper_grid'`` the best grid entry is taken as it is (the paper's tables; no
    optimisation). A depth wins only if it beats Ramsey by more than
    :data:`AUTO_TIE_TOLERANCE` (relative); depth 1 is Ramsey itself and is not a separate
    candidate.

    Parameters
    ----------
    t_ovh_s, t_p_s, t_dose_s
        Overhead t_init + t_read + t_dead (split by :func:`split_overhead`), pulse duration
        and dose floor [s], each finite and >= 0.
    depths
        QSP depths compared (default: every depth of the table).
    params, table
        Sensor parameters and the angle table computed for them (default: the shipped one).
    operating_temperature_k, shots
        Of the returned program (drive resonant there; the rates are those of the table's
        temperature, 305.0 K).
    t_search
        ``'continuous'`` or ``'paper_grid'``.

    Raises
    ------
    ProgramError
        A setting out of range (``.field`` names it: ``'t_ovh_s'``, ``'t_p_s'``,
        ``'t_dose_s'``, ``'depths'``, ``'params'``, ...).
    OptionError
        An unknown ``t_search``.

    """
    if t_search not in T_SEARCH_MODES:
        raise OptionError(f't_search must be one of {list(T_SEARCH_MODES)}, got {t_search!r}')
    t_ovh = _number('t_ovh_s', t_ovh_s)
    t_init, t_read, t_dead = split_overhead(t_ovh)
    timing = _timing(t_p_s, t_init, t_read, t_dead, t_dose_s, shots, operating_temperature_k,
                     params)
    table = _check_table(table, params, polish=False)
    present = sorted({e.depth for e in table.entries})
    if depths is None:
        chosen_depths = [d for d in present if d > 1]
    else:
        try:
            raw = list(depths)
        except TypeError:
            raise ProgramError('depths', f'expected a list of depths, got {depths!r}') from None
        chosen_depths = []
        for d in raw:
            if isinstance(d, bool) or not isinstance(d, numbers.Integral) or d not in present:
                raise ProgramError('depths', f'expected depths of the angle table {present}, '
                                   f'got {d!r}')
            if int(d) > 1 and int(d) not in chosen_depths:
                chosen_depths.append(int(d))
        chosen_depths.sort()
    cyc = {'t_p_s': timing['t_p_s'], 'overhead_s': t_ovh, 't_dose_s': timing['t_dose_s']}
    t2 = params.t2_star_s

    grid_t = np.asarray(control.PAPER_GRID_T_OVER_T2STAR) * t2
    ram_grid = control.optimize_ramsey(grid_t, params=params)
    ram_grid_rate = float(np.max(_rate(ram_grid.fisher, grid_t, 2, cyc)))
    if t_search == 'continuous':
        opt = control.global_rate_optimum(None, params=params, **cyc)
        ram_t, ram_rate = opt.interrogation_time_s, opt.rate_per_k2_s
    else:
        i = int(np.argmax(_rate(ram_grid.fisher, grid_t, 2, cyc)))
        ram_t, ram_rate = float(grid_t[i]), ram_grid_rate
    candidates = [AutoCandidate('ramsey', 1, ram_t / t2, ram_rate, 1.0, 1.0)]
    best = (ram_rate * (1.0 + AUTO_TIE_TOLERANCE), None, None)
    for d in chosen_depths:
        entries = _entries(table, d)
        times = np.array([e.t_over_t2star * t2 for e in entries])
        rates = _rate([e.fisher for e in entries], times, d + 1, cyc)
        paper_gain = float(np.max(rates)) / ram_grid_rate
        if t_search == 'continuous':
            t_d, rate_d, angles = _continuous_qsp(d, entries, cyc, params)
        else:
            i = int(np.argmax(rates))
            t_d, rate_d, angles = float(times[i]), float(rates[i]), None
        candidates.append(AutoCandidate('qsp', d, t_d / t2, rate_d, rate_d / ram_rate,
                                        paper_gain))
        if rate_d > best[0]:
            best = (rate_d, candidates[-1], angles)
    _, chosen, angles = best
    if chosen is None:
        chosen = candidates[0]
        program = build_program('ramsey', interrogation_time_s=ram_t, **timing)
    elif angles is None:
        program = build_program('qsp', depth=chosen.depth, t_over_t2star=chosen.t_over_t2star,
                                table=table, **timing)
    else:
        program = qsp(angles.tolist(), chosen.t_over_t2star * t2 / chosen.depth, **timing)
    return AutoChoice(protocol=chosen.protocol, depth=chosen.depth,
                      t_over_t2star=chosen.t_over_t2star,
                      gain_rate_over_ramsey=chosen.gain_rate_over_ramsey,
                      gain_rate_over_ramsey_paper_grid=chosen.gain_rate_over_ramsey_paper_grid,
                      program=program, t_search=t_search, candidates=tuple(candidates))


# ---------------------------------------------------------------------- the target
def target_program(protocol: str = 'auto', *, depth: int = 10, tau_s: float = 0.0,
                   t_over_t2star: float = 0.0, t_p_s: float = DEFAULT_T_P_S,
                   t_init_s: float = DEFAULT_T_INIT_S, t_read_s: float = DEFAULT_T_READ_S,
                   t_dead_s: float = DEFAULT_T_DEAD_S, t_dose_s: float = DEFAULT_T_DOSE_S,
                   shots: int = DEFAULT_SHOTS, operating_temperature_k: float = T_TARGET_K,
                   params: NVParameters = DEFAULT_PARAMETERS) -> Tuple[PulseProgram, str]:
    """
    Return the sequencer's target program for its settings, and a one-line description.

    ``'auto'``: :func:`choose_protocol` for the overhead t_init + t_read + t_dead, ``t_p_s``
    and ``t_dose_s`` (continuous t), the program then given the configured split of the
    overhead (``auto`` splits it as the paper does; the rates depend on the sum only);
    ``depth``, ``tau_s`` and ``t_over_t2star`` are not used. Otherwise :func:`build_program`
    of ``protocol``: ``depth`` for ``'qsp'`` and ``'cpmg'`` only; the interrogation time
    ``tau_s`` x the number of blocks if ``tau_s`` > 0, else ``t_over_t2star`` if > 0, else
    the library's default. The defaults are the sequencer node's parameter defaults.

    Raises
    ------
    ProgramError
        A :class:`~nv_core.errors.FieldError` naming the setting (``'protocol'``,
        ``'tau_s'`` for an interrogation time out of range, ``'depth'``, ``'shots'``, ...).

    """
    if not isinstance(protocol, str) or protocol not in TARGET_PROTOCOLS:
        raise ProgramError('protocol', f'expected one of {list(TARGET_PROTOCOLS)}, got '
                           f'{protocol!r}')
    timing = {'t_p_s': t_p_s, 't_init_s': t_init_s, 't_read_s': t_read_s,
              't_dead_s': t_dead_s, 't_dose_s': t_dose_s}
    if protocol == 'auto':
        overhead = (_number('t_init_s', t_init_s) + _number('t_read_s', t_read_s)
                    + _number('t_dead_s', t_dead_s))
        choice = choose_protocol(overhead, t_p_s, t_dose_s, params=params, shots=shots,
                                 operating_temperature_k=operating_temperature_k)
        program = choice.program.replace(**timing)
        return program, (f'auto: {choice.protocol} d = {choice.depth}, t = '
                         f'{choice.t_over_t2star:.3g} T2*, expected rate gain over Ramsey '
                         f'{choice.gain_rate_over_ramsey:.4g}')
    depth_arg = depth if protocol in ('qsp', 'cpmg') else None
    n_blocks = depth_arg if depth_arg else (2 if protocol == 'spin_echo' else 1)
    t_kwargs = ({'interrogation_time_s': tau_s * n_blocks} if tau_s > 0.0 else
                {'t_over_t2star': t_over_t2star} if t_over_t2star > 0.0 else {})
    try:
        program = build_program(protocol, depth=depth_arg, shots=shots,
                                operating_temperature_k=operating_temperature_k,
                                params=params, **timing, **t_kwargs)
    except ProgramError as error:
        field = {'interrogation_time_s': 'tau_s'}.get(error.field, error.field)
        raise ProgramError(field, error.reason) from None
    return program, f'{protocol} d = {program.depth}, tau = {program.tau_s:.4g} s'
