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
The report's pulse timing diagrams: one shot of each protocol the run used, as compiled.

For each protocol and depth of the recording (:meth:`Recording.programs_used`) the program
that ran the most batches is taken as the batches carry it (the program as played by its
backend) and handed to the Pulse Streamer driver's ``nv-pulse-streamer diagram`` (a
subprocess: node packages do not import each other), which compiles it with the hardware
configuration (``nv-replay report --hardware-config FILE``, the driver's parameter file;
default the default configuration) and draws the compiled sequence
(``shot_<protocol>_d<depth>.png``). A program the device cannot play with that configuration
is not drawn and the report says why; without the driver installed nothing is drawn (said
too). A bad configuration file is a :class:`~nv_recording.replay.errors.ReplayError`.
"""

import json
from pathlib import Path
import shutil
import subprocess
import tempfile
from typing import Any, Dict, List, Optional, Tuple

from nv_bridge.from_msg import photon_counts_from_msg

from .errors import ReplayError
from .reader import Recording

#: The driver's executable and its diagram verb.
DRIVER_PACKAGE, DRIVER_EXECUTABLE = 'nv_pulse_streamer', 'nv-pulse-streamer'
#: Longest wait for one diagram [s].
DIAGRAM_TIMEOUT_S = 120.0


def shot_file(protocol: str, depth: int) -> str:
    """Return the file name of the diagram of ``protocol`` at ``depth``."""
    return f'shot_{protocol}_d{depth}.png'


def representative_programs(programs: List[Dict[str, Any]]) -> List[Dict[str, Any]]:
    """Return, per (protocol, depth) in order of first use, the row with the most batches."""
    best: Dict[Tuple[str, int], Dict[str, Any]] = {}
    for row in programs:
        key = (row['protocol'], row['depth'])
        if key not in best or row['batches'] > best[key]['batches']:
            best[key] = row
    return list(best.values())


def diagram_executable() -> Optional[str]:
    """Return the installed ``nv-pulse-streamer`` (None: the driver is not installed)."""
    try:
        from ament_index_python.packages import get_package_prefix, PackageNotFoundError
        try:
            path = Path(get_package_prefix(DRIVER_PACKAGE)) / 'lib' / DRIVER_PACKAGE / \
                DRIVER_EXECUTABLE
            if path.is_file():
                return str(path)
        except PackageNotFoundError:
            pass
    except ImportError:
        pass
    return shutil.which(DRIVER_EXECUTABLE)


def _draw(executable: str, program_json: str, out: Path, config_path: Optional[str],
          title: str) -> Tuple[Optional[Dict[str, Any]], str]:
    """Run the diagram verb on one program; return (its JSON, '') or (None, its error)."""
    with tempfile.TemporaryDirectory() as scratch:
        path = Path(scratch) / 'program.json'
        path.write_text(program_json, encoding='utf-8')
        argv = [executable, 'diagram', str(path), '--out', str(out), '--title', title]
        if config_path:
            argv += ['--config', str(config_path)]
        done = subprocess.run(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              timeout=DIAGRAM_TIMEOUT_S)
    if done.returncode == 0:
        return json.loads(done.stdout), ''
    error = done.stderr.strip().splitlines()[-1] if done.stderr.strip() else \
        f'exit code {done.returncode}'
    error = error.split(': error: ', 1)[-1]
    if config_path and error.startswith('--config'):
        raise ReplayError(f'--hardware-config {config_path}: '
                          f'{error.split(": ", 1)[-1]}')
    return None, error


def write_shot_diagrams(recording: Recording, out: Path,
                        config_path: Optional[str] = None) -> List[Dict[str, Any]]:
    """
    Draw one shot per protocol and depth of ``recording`` into ``out``; return what was done.

    Each entry: ``protocol``, ``depth``, ``program_id``, ``batches``, ``file`` (None if not
    drawn), ``period_ns``, ``pulses`` and ``error`` (why not drawn, else ``''``).
    """
    executable = diagram_executable()
    where = f'the configuration of {config_path}' if config_path else 'the default configuration'
    entries = []
    for row in representative_programs(recording.programs_used()):
        entry = {'protocol': row['protocol'], 'depth': row['depth'],
                 'program_id': row['program_id'], 'batches': row['batches'], 'file': None,
                 'period_ns': None, 'pulses': None, 'error': ''}
        entries.append(entry)
        if executable is None:
            entry['error'] = f'{DRIVER_EXECUTABLE} (package {DRIVER_PACKAGE}) is not installed'
            continue
        program = photon_counts_from_msg(recording.first_batch(row['content_hash'])).program
        name = shot_file(row['protocol'], row['depth'])
        title = (f'{row["protocol"]} d={row["depth"]} as run ({row["program_id"]}, '
                 f'{row["batches"]} batches), compiled with {where}')
        result, error = _draw(executable, program.to_json(), out / name, config_path, title)
        if result is None:
            entry['error'] = f'not playable on the Pulse Streamer with {where}: {error}'
            continue
        entry.update(file=name, period_ns=result['period_ns'], pulses=result['pulses'])
    return entries


def shots_markdown(entries: List[Dict[str, Any]], config_path: Optional[str]) -> List[str]:
    """Return the lines of the report's *Pulse timing diagrams* section."""
    where = f'`{config_path}`' if config_path else 'the default configuration (no ' \
        '`--hardware-config`)'
    lines = ['## Pulse timing diagrams', '',
             f'One shot of each protocol the run used (its program with the most batches), '
             f'compiled for the Pulse Streamer with {where}, drawn from the compiled sequence '
             '(nv-pulse-streamer diagram).', '']
    for entry in entries:
        name = f'{entry["protocol"]} d={entry["depth"]}'      # the program: summary.json
        if entry['file']:
            lines.append(f'- {name}: [{entry["file"]}]({entry["file"]}), '
                         f'{entry["period_ns"]} ns, {entry["pulses"]} pulses')
        else:
            lines.append(f'- {name}: not drawn, {entry["error"]}')
    return lines + ['']
