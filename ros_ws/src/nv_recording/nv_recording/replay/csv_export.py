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
The export of ``nv-replay export``: CSV files of a recording (see :data:`EXPORT_FILES`).

The estimates (each with the truth of the batch it ends), Fisher diagnostics, programs (sent
and run), program status, ground truth, counts (one line per batch), the estimator's
temperature, ``/diagnostics`` and the invalid messages (topic, log time, type, reason:
:attr:`nv_recording.replay.reader.Recording.invalid`); floats written in full (``repr``),
structured values as JSON text.
"""

import csv
import json
from pathlib import Path
from typing import Any, Dict, Optional, Sequence

from nv_recording.replay.reader import NS_PER_S, recorded_with_truth, Recording
from nv_recording.replay.table import Table

#: Files written by ``export``.
EXPORT_FILES = ('estimates.csv', 'fisher.csv', 'programs.csv', 'programs_used.csv',
                'program_status.csv', 'truth.csv', 'counts.csv', 'temperature.csv',
                'diagnostics.csv', 'invalid_messages.csv')
#: The columns of ``invalid_messages.csv`` (written even when there is none).
INVALID_COLUMNS = ('log_time_ns', 'topic', 'type', 'reason')


def _cell(value: Any) -> Any:
    if isinstance(value, (dict, list, tuple)):
        return json.dumps(value)
    if isinstance(value, float):
        return repr(value)
    return '' if value is None else value


def write_csv(path: Path, rows: Any, columns: Optional[Sequence[str]] = None) -> None:
    """Write ``rows`` (a :class:`Table`, or dicts) as CSV with a header line (full floats)."""
    if isinstance(rows, Table):
        columns = rows.columns if columns is None else columns
        rows = rows.rows()
    elif columns is None:
        rows = list(rows)
        columns = []
        for row in rows:
            columns.extend(k for k in row if k not in columns)
    with open(path, 'w', newline='', encoding='utf-8') as fh:
        writer = csv.writer(fh)
        writer.writerow(columns)
        for row in rows:
            writer.writerow([_cell(row.get(name)) for name in columns])


def _with_lab_time(table: Table) -> Table:
    return table.with_columns({'lab_time_s': [s / NS_PER_S for s in table.column('stamp_ns')]})


def export(recording: Recording, out: Path) -> Dict[str, int]:
    """Write the CSV files of :data:`EXPORT_FILES` into ``out``; return rows per file."""
    tables = {
        'estimates.csv': _with_lab_time(recorded_with_truth(recording)),
        'fisher.csv': _with_lab_time(recording.fisher),
        'programs.csv': recording.programs,
        'programs_used.csv': recording.programs_used(),
        'program_status.csv': recording.status,
        'truth.csv': _with_lab_time(recording.truth),
        'counts.csv': recording.counts,
        'temperature.csv': recording.temperature,
        'diagnostics.csv': recording.diagnostics,
        'invalid_messages.csv': recording.invalid,
    }
    out.mkdir(parents=True, exist_ok=True)
    for name, rows in tables.items():
        write_csv(out / name, rows, INVALID_COLUMNS if name == 'invalid_messages.csv' else None)
    return {name: len(rows) for name, rows in tables.items()}
