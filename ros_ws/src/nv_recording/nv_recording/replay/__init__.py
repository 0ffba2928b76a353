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
``nv-replay``: analysis of a recording of the suite without ROS.

::

    nv-replay info BAG [--quiet | --progress]
    nv-replay estimate BAG [--prior-low-k L] [--prior-high-k H] [--grid-points N]
        [--drift-k2-per-s D] [--credible-level C] [--jump-batches J] [--publish-period-s P]
        [--out CSV]
    nv-replay export BAG --out DIR
    nv-replay report BAG --out DIR
    nv-replay repair BAG

``BAG`` is a recording in the rosbag2 layout (a directory with ``metadata.yaml`` and
``<name>_0.mcap``, ...) or one ``.mcap`` file.

- ``info``: topics (type, count), duration, the programs run (from the programs embedded in
  the counts: id, protocol, depth, tau, working point, batches, first and last lab time) and
  the run metadata; JSON on stdout.
- ``estimate``: re-runs the estimator over the recorded counts, with the settings of the
  recording's run metadata unless a flag overrides them, and compares with the recorded
  estimates (max |difference| of mean and std) and with the ground truth when recorded
  (error, coverage of the credible interval). JSON on stdout, per-batch CSV with ``--out``.
- ``export``: CSV files of the recording (:data:`EXPORT_FILES`).
- ``report``: PNG figures (:data:`REPORT_FIGURES`), ``summary.md``, ``summary.json`` and
  ``programs.csv`` (one line per program run).
- ``repair``: rebuilds an unfinished recording (:func:`nv_recording.bag.repair`).

A bad input prints one line ``error: ...`` on stderr and exits with code 2; stdout holds the
JSON only.

One module per part: :mod:`~nv_recording.replay.reader` (:class:`Bag`, :class:`Recording`),
:mod:`~nv_recording.replay.table` (:class:`Table`), :mod:`~nv_recording.replay.estimation`
(:func:`resolve_settings`, :class:`Replay`, :func:`compare_with_recorded`),
:mod:`~nv_recording.replay.csv_export` (:func:`export`), :mod:`~nv_recording.replay.report`
(:func:`summarise`), :mod:`~nv_recording.replay.figures` (the figures, :func:`text_overlaps`)
and :mod:`~nv_recording.replay.cli` (:func:`main`).
"""

from nv_recording.replay.cli import build_parser, COMMANDS, main
from nv_recording.replay.csv_export import export, EXPORT_FILES, write_csv
from nv_recording.replay.errors import PROGRAM, ReplayError
from nv_recording.replay.estimation import build_filter, compare_with_recorded, \
    COMPARED_FIELDS, FILTER_DEFAULTS, Replay, resolve_settings, truth_statistics
from nv_recording.replay.figures import build_figures, REPORT_FIGURES, text_overlaps, \
    write_figures
from nv_recording.replay.reader import Bag, DIAGNOSTIC_ARRAY, MCAP_MAGIC, recorded_with_truth, \
    Recording, RUN_METADATA, TEMPERATURE
from nv_recording.replay.report import summarise, summary_markdown
from nv_recording.replay.table import Table

__all__ = [
    'Bag', 'build_figures', 'build_filter', 'build_parser', 'COMMANDS', 'compare_with_recorded',
    'COMPARED_FIELDS', 'DIAGNOSTIC_ARRAY', 'export', 'EXPORT_FILES', 'FILTER_DEFAULTS', 'main',
    'MCAP_MAGIC', 'PROGRAM', 'recorded_with_truth', 'Recording', 'Replay', 'ReplayError',
    'REPORT_FIGURES', 'resolve_settings', 'RUN_METADATA', 'summarise', 'summary_markdown',
    'Table', 'TEMPERATURE', 'text_overlaps', 'truth_statistics', 'write_csv',
    'write_figures',
]
