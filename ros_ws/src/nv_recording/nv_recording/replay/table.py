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
Compact tables of the rows read from a recording.

:class:`Table` holds rows of one kind by column; :class:`MultiMap` pairs rows of two tables by
a key (a stamp), first in first out.
"""

import array
from typing import Any, Dict, Iterator, List, Mapping, Sequence

import numpy as np


def _new_column(value: Any) -> Any:
    if isinstance(value, float):
        return array.array('d')
    if type(value) is int:
        return array.array('q')
    return []


class Table:
    """
    Rows of one kind (dicts with the same keys), stored by column.

    A float column is an ``array('d')``, an integer column an ``array('q')`` (a value of
    another type turns the column into a list), anything else a list: an hour of recording
    holds about a million rows per topic, which as dicts would take ~10 times the memory.
    Columns keep their order of first appearance; a row without a column holds ``None``.
    """

    def __init__(self) -> None:
        self.columns: List[str] = []
        self._data: Dict[str, Any] = {}
        self._length = 0
        self._strings: Dict[str, str] = {}

    def __len__(self) -> int:
        return self._length

    def append(self, row: Mapping[str, Any]) -> None:
        """Append one row."""
        for name in row:
            if name not in self._data:
                self.columns.append(name)
                self._data[name] = ([None] * self._length if self._length
                                    else _new_column(row[name]))
        for name in self.columns:
            self._put(name, row.get(name))
        self._length += 1

    def _put(self, name: str, value: Any) -> None:
        column = self._data[name]
        if isinstance(column, array.array):
            if column.typecode == 'd' and isinstance(value, float):
                column.append(value)
                return
            if column.typecode == 'q' and type(value) is int and -2 ** 63 <= value < 2 ** 63:
                column.append(value)
                return
            column = self._data[name] = list(column)
        if type(value) is str and len(self._strings) < 4096:
            value = self._strings.setdefault(value, value)     # one copy of repeated text
        column.append(value)

    def column(self, name: str) -> Sequence[Any]:
        """Return the values of column ``name`` (``None`` for each row if absent; read-only)."""
        return self._data[name] if name in self._data else [None] * self._length

    def floats(self, name: str) -> np.ndarray:
        """Return column ``name`` as a float array (``None`` -> nan)."""
        return np.array([np.nan if v is None else v for v in self.column(name)], dtype=float)

    def row(self, index: int) -> Dict[str, Any]:
        """Return row ``index`` as a dict."""
        return {name: self._data[name][index] for name in self.columns}

    def rows(self) -> Iterator[Dict[str, Any]]:
        """Yield the rows as dicts, in order."""
        columns = [self._data[name] for name in self.columns]
        for index in range(self._length):
            yield dict(zip(self.columns, (column[index] for column in columns)))

    def set_column(self, name: str, values: Sequence[Any]) -> None:
        """Replace (or add, last) column ``name`` by ``values`` (one per row)."""
        if len(values) != self._length:
            raise ValueError(f'{name}: {len(values)} values for {self._length} rows')
        if name not in self._data:
            self.columns.append(name)
        self._data[name] = list(values)

    def with_columns(self, extra: Mapping[str, Sequence[Any]]) -> 'Table':
        """Return a table of these rows with the columns ``extra`` added (shared storage)."""
        table = Table()
        table.columns, table._data, table._length = list(self.columns), dict(self._data), len(
            self)
        for name, values in extra.items():
            table.set_column(name, values)
        return table

    def take(self, indices: Sequence[int]) -> 'Table':
        """Return a table of the rows at ``indices``."""
        table = Table()
        table.columns, table._length = list(self.columns), len(indices)
        table._data = {name: [self._data[name][i] for i in indices] for name in self.columns}
        return table


class MultiMap:
    """
    Values by key, in order of insertion, taken first in first out.

    Compact: a key holding one value (most keys) stores it bare, a list only for a repeated
    key.
    """

    def __init__(self) -> None:
        self._table: Dict[Any, Any] = {}

    def add(self, key: Any, value: Any) -> None:
        """Add ``value`` after the values already held under ``key``."""
        if key not in self._table:
            self._table[key] = value
            return
        held = self._table[key]
        if isinstance(held, _Repeated):
            held.append(value)
        else:
            self._table[key] = _Repeated([held, value])

    def take(self, key: Any) -> Any:
        """Remove and return the first value under ``key`` (``None`` if there is none)."""
        if key not in self._table:
            return None
        held = self._table[key]
        if isinstance(held, _Repeated):
            value = held.pop(0)
            if not held:
                del self._table[key]
            return value
        del self._table[key]
        return held


class _Repeated(list):
    pass
