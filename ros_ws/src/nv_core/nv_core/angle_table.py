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
Tables of optimal Euler angles: storage, validation, lookup and the shipped table.

An :class:`AngleTable` holds :class:`AngleEntry` optima of :func:`nv_core.control.optimize_qsp`
for ONE set of sensor parameters (the table's ``params``). Every entry carries those
parameters, so that :meth:`AngleEntry.program` builds a program whose drive is resonant at the
entry's operating temperature for the sensor the angles were optimised for, also after a JSON
round trip. Tables are regenerated with ``nv-core-paper angles``
(:func:`nv_core.paper.angle_table`).
"""

from dataclasses import dataclass, field
import importlib.resources
import json
import math
import numbers
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
from nv_core.control import ControlResult, OBJECTIVES
from nv_core.errors import ParameterError, TableError
from nv_core.parameters import DEFAULT_PARAMETERS, NVParameters, T_TARGET_K
from nv_core.programs import PulseProgram, qsp

#: Keys of an entry's JSON form, in order (the first six are required).
ENTRY_KEYS = ('depth', 't_over_t2star', 'tau_s', 'angles_rad', 'chi_per_k', 'fisher',
              'objective', 'temperature_k')


@dataclass(frozen=True)
class AngleEntry:
    """
    One tabulated optimum: depth, t/T2*, tau, angles and the figures it reached.

    ``params`` are the sensor parameters the angles were optimised for (the table's; in the
    JSON form they are stored once per table, not per entry).
    """

    depth: int
    t_over_t2star: float
    tau_s: float
    angles_rad: Tuple[Tuple[float, float, float], ...]
    chi_per_k: float
    fisher: float
    objective: str = 'fisher'
    temperature_k: float = T_TARGET_K
    params: NVParameters = field(default=DEFAULT_PARAMETERS, repr=False)

    def program(self, **timing: Any) -> PulseProgram:
        """
        Return the entry as a QSP pulse program.

        By default the drive is resonant at ``temperature_k`` for the entry's ``params`` (the
        frame the angles were optimised in); ``timing`` overrides (e.g. ``t_p_s``).
        """
        timing.setdefault('operating_temperature_k', self.temperature_k)
        timing.setdefault('params', self.params)
        return qsp([list(r) for r in self.angles_rad], self.tau_s, **timing)

    def to_dict(self) -> Dict[str, Any]:
        """JSON-serialisable form (the keys of :data:`ENTRY_KEYS`; no parameters)."""
        out = {k: getattr(self, k) for k in ENTRY_KEYS}
        out['angles_rad'] = [list(r) for r in self.angles_rad]
        return out


class AngleTable:
    """
    A set of optimal-angle entries for one set of sensor parameters, saved as JSON.

    The JSON form is ``{"format": "nv_core.angle_table/1", "parameters": {...},
    "entries": [{"depth": ..., "t_over_t2star": ..., "tau_s": ..., "angles_rad": [[...]],
    "chi_per_k": ..., "fisher": ..., "objective": ..., "temperature_k": ...}, ...]}``.

    Raises :class:`~nv_core.errors.TableError` if an entry (or an added result) was optimised
    for other sensor parameters than the table's.
    """

    FORMAT = 'nv_core.angle_table/1'

    def __init__(self, entries: Sequence[AngleEntry] = (),
                 params: NVParameters = DEFAULT_PARAMETERS) -> None:
        self.params = params
        self.entries: List[AngleEntry] = []
        for i, entry in enumerate(entries):
            self._check_params(entry.params, f'entry {i}')
            self.entries.append(entry)

    def _check_params(self, params: NVParameters, what: str) -> None:
        if params != self.params:
            mine, theirs = self.params.to_dict(), params.to_dict()
            differ = sorted(k for k in mine if mine[k] != theirs.get(k))
            raise TableError(f'{what} was optimised for other sensor parameters than the '
                             f"table's (differing: {differ})")

    def add(self, result: ControlResult) -> AngleEntry:
        """Append an optimisation result (optimised for the table's parameters)."""
        self._check_params(result.params, 'result')
        entry = AngleEntry(depth=result.depth,
                           t_over_t2star=result.interrogation_time_s / self.params.t2_star_s,
                           tau_s=result.tau_s,
                           angles_rad=tuple(tuple(float(a) for a in row)
                                            for row in result.angles_rad),
                           chi_per_k=result.chi_per_k, fisher=result.fisher,
                           objective=result.objective, temperature_k=result.temperature_k,
                           params=self.params)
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
                'entries': [e.to_dict() for e in self.entries]}

    @classmethod
    def from_dict(cls, data: Dict[str, Any]) -> 'AngleTable':
        """
        Validate and build from the JSON form.

        Raises :class:`~nv_core.errors.TableError` naming what is wrong: not an object, wrong
        ``format``, unknown top-level or entry keys, bad ``parameters``, ``entries`` not a
        list, an entry that is not an object or misses a field, a depth that is not an
        integer >= 1, non-positive t/T2*, tau or temperature, angles that are not a finite
        (d+1, 3) array, a non-finite or negative chi/F, an unknown objective.
        """
        if not isinstance(data, dict):
            raise TableError(f'angle table: expected a JSON object, got {type(data).__name__}')
        if data.get('format') != cls.FORMAT:
            raise TableError(f'angle table: expected format {cls.FORMAT!r}, '
                             f'got {data.get("format")!r}')
        unknown = sorted(set(data) - {'format', 'parameters', 'entries'})
        if unknown:
            raise TableError(f'angle table: unknown key(s) {unknown}')
        try:
            params = NVParameters.from_dict(data.get('parameters', {}))
        except (ParameterError, TypeError) as exc:
            raise TableError(f'angle table: bad parameters ({exc})') from exc
        raw_entries = data.get('entries', [])
        if not isinstance(raw_entries, list):
            raise TableError(f'angle table: entries must be a list, '
                             f'got {type(raw_entries).__name__}')
        return cls([_entry_from_dict(i, raw, params) for i, raw in enumerate(raw_entries)],
                   params)

    def save(self, path) -> None:
        """Write the table as JSON to a path or a writable text stream."""
        if hasattr(path, 'write'):
            json.dump(self.to_dict(), path, indent=1)
            return
        with open(path, 'w', encoding='utf-8') as fh:
            json.dump(self.to_dict(), fh, indent=1)

    @classmethod
    def load(cls, path) -> 'AngleTable':
        """Read a table written by :meth:`save` from a path or a readable text stream."""
        if hasattr(path, 'read'):
            return cls.from_json(path.read(), source='stream')
        with open(path, encoding='utf-8') as fh:
            return cls.from_json(fh.read(), source=str(path))

    @classmethod
    def from_json(cls, text: str, *, source: str = 'text') -> 'AngleTable':
        """Parse and validate the JSON text form."""
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise TableError(f'angle table {source}: invalid JSON ({exc})') from exc
        return cls.from_dict(data)


def _entry_from_dict(i: int, raw: Any, params: NVParameters) -> AngleEntry:
    if not isinstance(raw, dict):
        raise TableError(f'entry {i}: expected an object, got {type(raw).__name__}')
    unknown = sorted(set(raw) - set(ENTRY_KEYS))
    if unknown:
        raise TableError(f'entry {i}: unknown key(s) {unknown}; expected {list(ENTRY_KEYS)}')
    missing = [k for k in ENTRY_KEYS[:6] if k not in raw]
    if missing:
        raise TableError(f'entry {i}: missing field(s) {missing}')

    def number(key: str, positive: bool) -> float:
        value = raw[key]
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise TableError(f'entry {i}: {key} must be a number, got {value!r}')
        value = float(value)
        if not math.isfinite(value) or (value <= 0.0 if positive else value < 0.0):
            raise TableError(f'entry {i}: {key} must be finite and '
                             f'{"> 0" if positive else ">= 0"}, got {value!r}')
        return value

    depth = raw['depth']
    if isinstance(depth, bool) or not isinstance(depth, numbers.Integral) or depth < 1:
        raise TableError(f'entry {i}: depth must be an integer >= 1, got {depth!r}')
    depth = int(depth)
    try:
        ang = np.asarray(raw['angles_rad'], dtype=float)
    except (TypeError, ValueError) as exc:
        raise TableError(f'entry {i}: angles_rad must be a finite ({depth + 1}, 3) array '
                         f'({exc})') from exc
    if ang.shape != (depth + 1, 3) or not np.all(np.isfinite(ang)):
        raise TableError(f'entry {i}: angles_rad must be a finite ({depth + 1}, 3) array, '
                         f'got shape {ang.shape}')
    objective = raw.get('objective', 'fisher')
    if objective not in OBJECTIVES:
        raise TableError(f'entry {i}: objective must be one of {list(OBJECTIVES)}, '
                         f'got {objective!r}')
    temperature = number('temperature_k', True) if 'temperature_k' in raw else T_TARGET_K
    return AngleEntry(depth=depth, t_over_t2star=number('t_over_t2star', True),
                      tau_s=number('tau_s', True),
                      angles_rad=tuple(tuple(float(a) for a in row) for row in ang),
                      chi_per_k=number('chi_per_k', False), fisher=number('fisher', False),
                      objective=objective, temperature_k=temperature, params=params)


#: Resource name of the shipped angle table (inside the ``nv_core`` package).
DEFAULT_ANGLE_TABLE_RESOURCE = 'data/angle_table.json'


def load_default_angle_table() -> AngleTable:
    """
    Load the shipped table of optimal angles (``nv_core/data/angle_table.json``).

    It holds the F_C^(z)-optimal angles at T_target = 305.0 K of the default parameters for
    d in {1, 2, 3, 5, 7, 10, 15, 20} at every t/T2* of
    :data:`nv_core.control.PAPER_GRID_T_OVER_T2STAR`, produced by ``nv-core-paper angles``.
    Loaded with :mod:`importlib.resources`, so it works from an installed package, a wheel or
    a source tree.
    """
    resource = importlib.resources.files('nv_core').joinpath(DEFAULT_ANGLE_TABLE_RESOURCE)
    return AngleTable.from_json(resource.read_text(encoding='utf-8'),
                                source=f'nv_core/{DEFAULT_ANGLE_TABLE_RESOURCE}')
