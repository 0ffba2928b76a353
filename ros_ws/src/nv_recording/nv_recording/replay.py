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
``<name>_0.mcap``, ...) or one ``.mcap`` file. It is read with ``mcap`` and
``mcap_ros2.decoder`` (no rclpy anywhere in the import chain), the messages turned into dicts
by :mod:`nv_bridge.records` (the nodes' own, duck-typed code).

- ``info``: topics (type, count), duration, the programs run (from the programs embedded in
  the counts: id, protocol, depth, tau, working point, batches, first and last lab time) and
  the run metadata; JSON on stdout.
- ``estimate``: runs :class:`nv_core.inference.TemperatureFilter` over the recorded counts in
  their recorded order exactly as the estimator node does (the same validation,
  :func:`nv_bridge.records.photon_counts_from_msg`, the same stream rule on ``batch_seq``, the
  same ``update(program, histogram, lab_time_end_s=, lab_span_s=)``, a summary where the node
  publishes one: every batch, or at ``publish_period_s`` of lab time). The settings are those
  of the recording's run metadata (the estimator's parameters) unless a flag overrides them.
  Compares with the recorded estimates (paired by their lab-time stamp, the end of the batch:
  max |difference| of mean and std) and with the ground truth when recorded (truth stamped
  at the batch midpoint: error, coverage of the credible interval). JSON on stdout, per-batch
  CSV with ``--out``.
- ``export``: CSV files of the estimates, Fisher diagnostics, programs (sent and run), program
  status, ground truth, counts (one line per batch) and ``/diagnostics`` (see
  :data:`EXPORT_FILES`).
- ``report``: PNG figures (matplotlib, Agg) and ``summary.md`` (and ``summary.json``): the
  estimate with its credible band against the truth; the posterior width against the
  Cramér-Rao bound; the Fisher-information rate and eta_T; the programs on the time axis;
  eta_T, efficiency, coverage and, per program, the measured gain over Ramsey beside the
  model's prediction (:func:`nv_core.inference.diagnostics.fisher_diagnostics` at the truth and
  :func:`nv_core.library.choose_protocol` for the program's overhead).
- ``repair``: rebuilds an unfinished recording (:func:`nv_recording.bag.repair`).

A bad input (no such path, not a bag, a corrupt file, a bad option) prints one line
``error: ...`` on stderr and exits with code 2. A progress bar goes to stderr while reading
when stderr is a terminal or ``--progress`` asks for it (``--quiet`` turns it off); stdout
holds the JSON only.

Memory. The recording is read once, in file order, with mcap's stream reader (one chunk at a
time), and each message becomes at once a row of a compact column table (:class:`Table`);
``estimate`` runs the filter during that pass. What is kept is ~0.1 kB per message, not the
messages (an hour of the default demo is about a million batches).
"""

import argparse
import array
import collections
import csv
import json
import math
from pathlib import Path
import struct
import sys
from typing import Any, Dict, Iterator, List, Mapping, Optional, Sequence, Tuple

from mcap.exceptions import McapError
from mcap.reader import make_reader, NonSeekingReader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
from nv_bridge.records import FISHER_DIAGNOSTICS, header_to_dict, MSG_TO_DICT, PHOTON_COUNTS, \
    photon_counts_from_msg, PROGRAM_STATUS, PULSE_PROGRAM, pulse_program_msg_to_dict, \
    TEMPERATURE_ESTIMATE
from nv_core.errors import FieldError, NVCoreError
from nv_core.inference import TemperatureFilter
from nv_core.parameters import ZERO_CELSIUS_K
from nv_estimator import streams
from nv_estimator.streams import check_settings, FILTER_DEFAULTS, lab_span, publication_due, \
    StreamTracker
from tqdm import tqdm
import zstandard

#: Name of the console script.
PROGRAM = 'nv-replay'
#: The magic bytes that open an MCAP file.
MCAP_MAGIC = b'\x89MCAP0\r\n'
#: Name of the MCAP metadata record that holds the run metadata (the recorder writes it).
RUN_METADATA = 'nv_run'
#: The other message types the replay reads.
TEMPERATURE = 'sensor_msgs/msg/Temperature'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'

#: Fields of an estimate compared with the replay.
COMPARED_FIELDS = ('mean_k', 'std_k', 'mode_k', 'credible_low_k', 'credible_high_k')

#: Files written by ``export``.
EXPORT_FILES = ('estimates.csv', 'fisher.csv', 'programs.csv', 'programs_used.csv',
                'program_status.csv', 'truth.csv', 'counts.csv', 'temperature.csv',
                'diagnostics.csv')
#: Figures written by ``report``.
REPORT_FIGURES = ('estimate.png', 'width_vs_cramer_rao.png', 'fisher_rate.png',
                  'programs.png')

_NS = 10 ** 9
_READ_ERRORS = (McapError, OSError, EOFError, ValueError, struct.error, IndexError, KeyError,
                UnicodeDecodeError, AssertionError, zstandard.ZstdError)


class ReplayError(Exception):
    """A bad input of the command: printed as one line ``error: ...``, exit code 2."""


# ============================================================================ reading
def _lab_ns(lab_s: float) -> int:
    # As the nodes stamp lab time (rclpy Time(nanoseconds=int(round(lab_s * 1e9)))).
    return int(round(lab_s * 1e9))


def _temperature_to_dict(msg: Any) -> Dict[str, Any]:
    return {'header': header_to_dict(msg.header), 'temperature': float(msg.temperature),
            'variance': float(msg.variance)}


def _level(value: Any) -> int:
    if isinstance(value, (bytes, bytearray)):
        return int(value[0]) if value else 0
    return int(value)


def _diagnostics_to_dicts(msg: Any) -> List[Dict[str, Any]]:
    header = header_to_dict(msg.header)
    return [{'stamp_ns': header['stamp_ns'], 'name': str(status.name),
             'level': _level(status.level), 'message': str(status.message),
             'hardware_id': str(status.hardware_id),
             'values': {str(kv.key): str(kv.value) for kv in status.values}}
            for status in msg.status]


class Bag:
    """A recording: its MCAP files, ``metadata.yaml`` (when there is one) and run metadata."""

    def __init__(self, path: str) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise ReplayError(f'{path}: no such file or directory')
        self.metadata: Optional[Dict[str, Any]] = None
        if self.path.is_dir():
            yaml_path = self.path / 'metadata.yaml'
            if yaml_path.is_file():
                self.metadata = _read_yaml(yaml_path)
            files = []
            if self.metadata is not None and self.metadata.get('relative_file_paths'):
                files = [self.path / name for name in self.metadata['relative_file_paths']]
                missing = [str(f) for f in files if not f.is_file()]
                if missing:
                    raise ReplayError(f'{path}: metadata.yaml names missing files: '
                                      f'{", ".join(missing)}')
            else:
                files = sorted(self.path.glob('*.mcap'))
            if not files:
                raise ReplayError(f'{path}: not a bag (no metadata.yaml naming .mcap files and '
                                  'no .mcap file)')
        else:
            files = [self.path]
        for name in files:
            with open(name, 'rb') as fh:
                if fh.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                    raise ReplayError(f'{name}: not an MCAP file')
        self.files: List[Path] = files
        self.run = self._run_metadata()

    def _run_metadata(self) -> Dict[str, Any]:
        # The recorder writes the run metadata twice: an MCAP metadata record 'nv_run' and
        # metadata.yaml's custom_data; each value a string, JSON where structured.
        run: Dict[str, Any] = {}
        if self.metadata is not None:
            run.update(_decode_values(self.metadata.get('custom_data') or {}))
        for name in self.files:
            with open(name, 'rb') as fh:
                reader = make_reader(fh)
                try:
                    records = list(reader.iter_metadata())
                except _READ_ERRORS as error:
                    raise ReplayError(f'{name}: cannot read the file ({_one_line(error)}); '
                                      f'an unfinished recording? try: {PROGRAM} repair '
                                      f'{self.path}') from None
            for record in records:
                if record.name == RUN_METADATA:
                    run.update(_decode_values(record.metadata))
        return run

    def _summaries(self) -> Optional[List[Any]]:
        # The files' summaries (None if one has none, or cannot be read).
        summaries = []
        for name in self.files:
            with open(name, 'rb') as fh:
                try:
                    summary = make_reader(fh).get_summary()
                except _READ_ERRORS:
                    return None
            if summary is None or summary.statistics is None:
                return None
            summaries.append(summary)
        return summaries

    def message_count(self) -> Optional[int]:
        """Return the number of messages the files' summaries state (``None`` if unknown)."""
        summaries = self._summaries()
        if summaries is None:
            return None
        return sum(s.statistics.message_count for s in summaries)

    def topic_counts(self) -> Optional[Dict[str, int]]:
        """Return the messages per topic the summaries state (``None`` if unknown)."""
        summaries = self._summaries()
        if summaries is None:
            return None
        counts: Dict[str, int] = {}
        for summary in summaries:
            for channel_id, n in summary.statistics.channel_message_counts.items():
                channel = summary.channels.get(channel_id)
                if channel is not None:
                    counts[channel.topic] = counts.get(channel.topic, 0) + n
        return counts

    def counts_topic(self) -> Optional[str]:
        """
        Return the topic of the count batches (from the summaries' channels).

        The ``PhotonCounts`` topic whose name ends in ``/counts`` (else the first by name);
        ``/nv/counts`` if the files have no summary; ``None`` if no topic has that type.
        """
        summaries = self._summaries()
        if summaries is None:
            return '/nv/counts'
        topics = set()
        for summary in summaries:
            for channel in summary.channels.values():
                schema = summary.schemas.get(channel.schema_id)
                if schema is not None and schema.name == PHOTON_COUNTS:
                    topics.add(channel.topic)
        topics = sorted(topics)
        return next((t for t in topics if t.endswith('/counts')), topics[0] if topics else None)

    def messages(self, quiet: bool = True, progress: bool = False
                 ) -> Iterator[Tuple[str, str, int, Any]]:
        """
        Yield ``(topic, type name, log time [ns], decoded message)`` in file order.

        A progress bar (tqdm, messages read of the summaries' count) goes to stderr when
        stderr is a terminal or ``progress`` is set, unless ``quiet``.
        """
        bar = tqdm(total=self.message_count(), unit='msg', file=sys.stderr, leave=False,
                   disable=quiet or not (progress or sys.stderr.isatty()),
                   desc=self.path.name, mininterval=0.5)
        try:
            for name in self.files:
                with open(name, 'rb') as fh:
                    # A stream reader: one chunk at a time, in file order (mcap's seeking
                    # reader, in file order, decompresses and queues the whole file first).
                    reader = NonSeekingReader(fh, decoder_factories=[DecoderFactory()])
                    try:
                        for schema, channel, message, decoded in reader.iter_decoded_messages(
                                log_time_order=False):
                            bar.update(1)
                            yield (channel.topic, schema.name if schema else '',
                                   message.log_time, decoded)
                    except _READ_ERRORS as error:
                        raise ReplayError(
                            f'{name}: cannot read the file ({_one_line(error)}); an unfinished '
                            f'recording? try: {PROGRAM} repair {self.path}') from None
        finally:
            bar.close()


def _read_yaml(path: Path) -> Dict[str, Any]:
    import yaml

    try:
        data = yaml.safe_load(path.read_text(encoding='utf-8'))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as error:
        raise ReplayError(f'{path}: cannot read ({_one_line(error)})') from None
    info = data.get('rosbag2_bagfile_information') if isinstance(data, dict) else None
    if not isinstance(info, dict):
        raise ReplayError(f'{path}: not a rosbag2 metadata file (no '
                          'rosbag2_bagfile_information)')
    return info


def _decode_values(values: Dict[str, Any]) -> Dict[str, Any]:
    out = {}
    for key, value in values.items():
        if isinstance(value, str):
            try:
                value = json.loads(value)
            except ValueError:
                pass
        out[str(key)] = value
    return out


def _one_line(error: BaseException) -> str:
    text = ' '.join(str(error).split())
    return f'{type(error).__name__}: {text}' if text else type(error).__name__


# ============================================================================ tables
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


class _MultiMap:
    # key -> values in order of insertion, taken first in first out; compact (most keys hold
    # one value: stored bare, a list only for repeated keys).

    def __init__(self) -> None:
        self._table: Dict[Any, Any] = {}

    def add(self, key: Any, value: Any) -> None:
        if key not in self._table:
            self._table[key] = value
            return
        held = self._table[key]
        if isinstance(held, _Repeated):
            held.append(value)
        else:
            self._table[key] = _Repeated([held, value])

    def take(self, key: Any) -> Any:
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


# ============================================================================ recording
_NO_STAMP = -2 ** 63


def _lab_key(lab_s: float) -> int:
    return _lab_ns(lab_s) if math.isfinite(lab_s) else _NO_STAMP


class Recording:
    """
    Everything of a bag the analysis uses, read in one pass in file order, kept compact.

    Each message becomes, on arrival, a row of its table (:class:`Table`) and is then
    dropped, so a long recording is never held whole in memory. ``replay`` (a
    :class:`Replay`) sees every batch of the counts topic during the pass;
    ``keep_counts`` keeps the counts' rows (``counts.csv``).
    """

    def __init__(self, bag: Bag, quiet: bool = True, *, replay: Optional['Replay'] = None,
                 keep_counts: bool = False, progress: bool = False) -> None:
        self.bag = bag
        self.topics: Dict[str, Dict[str, Any]] = {}
        self.first_log_ns: Optional[int] = None
        self.last_log_ns: Optional[int] = None
        self.batches = 0
        self.first_lab_start_s: Optional[float] = None
        self.last_lab_end_s: Optional[float] = None
        self.counts = Table()          # one row per batch (with keep_counts)
        self.estimates = Table()
        self.fisher = Table()
        self.programs = Table()
        self.status = Table()
        self.truth = Table()
        self.temperature = Table()
        self.diagnostics = Table()
        self._replay = replay
        self._keep_counts = keep_counts
        self._batch_mid_ns = array.array('q')
        self._batch_end_ns = array.array('q')
        self._batch_program = array.array('l')      # index into self._used
        self._used: Dict[str, Dict[str, Any]] = {}   # programs run, by content hash
        self._program_index: Dict[str, int] = {}     # content hash -> index in self._used
        self._first_batch: Dict[str, Any] = {}       # content hash -> its first message
        self._changes: List[Dict[str, Any]] = []
        self._estimates_with_truth: Optional[Table] = None
        self.counts_topic = bag.counts_topic()
        ns = self.counts_topic.rsplit('/', 1)[0] if self.counts_topic else '/nv'
        self.namespace = ns or '/'
        self._wanted = {
            (PHOTON_COUNTS, self.counts_topic): self._on_counts,
            (TEMPERATURE_ESTIMATE, f'{ns}/estimate'): self._on_result(
                TEMPERATURE_ESTIMATE, self.estimates),
            (FISHER_DIAGNOSTICS, f'{ns}/fisher'): self._on_result(
                FISHER_DIAGNOSTICS, self.fisher),
            (PROGRAM_STATUS, f'{ns}/program_status'): self._on_result(
                PROGRAM_STATUS, self.status),
            (PULSE_PROGRAM, f'{ns}/program'): self._on_program,
            (TEMPERATURE, f'{ns}/sim/true_temperature'): self._on_temperature(self.truth),
            (TEMPERATURE, f'{ns}/temperature'): self._on_temperature(self.temperature),
        }
        try:
            for topic, type_name, log_ns, msg in bag.messages(quiet, progress):
                entry = self.topics.get(topic)
                if entry is None:
                    entry = self.topics[topic] = {'type': type_name, 'count': 0}
                entry['count'] += 1
                if self.first_log_ns is None or log_ns < self.first_log_ns:
                    self.first_log_ns = log_ns
                if self.last_log_ns is None or log_ns > self.last_log_ns:
                    self.last_log_ns = log_ns
                handler = self._wanted.get((type_name, topic))
                if handler is not None:
                    handler(log_ns, msg)
                elif type_name == DIAGNOSTIC_ARRAY:
                    for row in _diagnostics_to_dicts(msg):
                        self.diagnostics.append({'log_time_ns': log_ns, **row})
        except NVCoreError as error:
            raise ReplayError(f'{bag.path}: a message does not convert ({error})') from None

    # ------------------------------------------------------------------ handlers
    def _on_counts(self, log_ns: int, msg: Any) -> None:
        record = MSG_TO_DICT[PHOTON_COUNTS](msg)
        embedded = record['program']
        program = embedded['program']
        key = embedded['content_hash']
        start, end = record['lab_time_start_s'], record['lab_time_end_s']
        row = self._used.get(key)
        if row is None:
            row = self._used[key] = {
                'content_hash': key, 'program_id': embedded['program_id'],
                'protocol': program['protocol'], 'depth': program['depth'],
                'tau_s': program['tau_s'],
                'operating_temperature_k': program['operating_temperature_k'],
                'mw_frequency_hz': program['mw_frequency_hz'], 'shots': program['shots'],
                't_init_s': program['t_init_s'], 't_read_s': program['t_read_s'],
                't_dead_s': program['t_dead_s'], 't_dose_s': program['t_dose_s'],
                't_p_s': program['t_p_s'], 'batches': 0, 'shots_run': 0,
                'first_lab_time_s': start, 'last_lab_time_s': end}
            self._first_batch[key] = msg
        row['batches'] += 1
        row['shots_run'] += record['shots']
        row['last_lab_time_s'] = end
        if not self._changes or self._changes[-1]['content_hash'] != key:
            self._changes.append({'lab_time_s': start, 'content_hash': key,
                                  'program_id': embedded['program_id'],
                                  'protocol': program['protocol'], 'depth': program['depth'],
                                  'tau_s': program['tau_s'],
                                  'operating_temperature_k': program[
                                      'operating_temperature_k']})
        index = self.batches
        self.batches += 1
        if self.first_lab_start_s is None:
            self.first_lab_start_s = start
        self.last_lab_end_s = end
        self._batch_mid_ns.append(_lab_key(0.5 * (start + end)))
        self._batch_end_ns.append(_lab_key(end))
        self._batch_program.append(self._program_index.setdefault(key,
                                                                  len(self._program_index)))
        if self._keep_counts:
            shots = record['shots']
            self.counts.append({
                'log_time_ns': log_ns, 'stamp_ns': record['header']['stamp_ns'],
                'frame_id': record['header']['frame_id'],
                'backend_instance_id': record['backend_instance_id'],
                'batch_seq': record['batch_seq'], 'shots': shots,
                'total_photons': record['total_photons'],
                'mean_photons_per_shot': record['total_photons'] / shots if shots else None,
                'lab_time_start_s': start, 'lab_time_end_s': end,
                'content_hash': key, 'program_id': embedded['program_id'],
                'count_histogram': json.dumps(record['count_histogram'])})
        if self._replay is not None:
            self._replay.feed(record, msg, index)

    @staticmethod
    def _on_result(type_name: str, table: Table):
        convert = MSG_TO_DICT[type_name]

        def handler(log_ns: int, msg: Any) -> None:
            record = convert(msg)
            header = record.pop('header')
            table.append({'log_time_ns': log_ns, 'stamp_ns': header['stamp_ns'],
                          'frame_id': header['frame_id'], **record})
        return handler

    def _on_program(self, log_ns: int, msg: Any) -> None:
        record = pulse_program_msg_to_dict(msg)
        self.programs.append({'log_time_ns': log_ns, 'stamp_ns': record['header']['stamp_ns'],
                              'program_id': record['program_id'],
                              'content_hash': record['content_hash'], **record['program']})

    @staticmethod
    def _on_temperature(table: Table):
        def handler(log_ns: int, msg: Any) -> None:
            record = _temperature_to_dict(msg)
            table.append({'log_time_ns': log_ns, 'stamp_ns': record['header']['stamp_ns'],
                          'temperature_k': record['temperature'] + ZERO_CELSIUS_K,
                          'temperature_c': record['temperature'],
                          'variance': record['variance']})
        return handler

    # ------------------------------------------------------------------ derived
    def batch_truth(self) -> List[Optional[float]]:
        """Return the truth of each batch (stamped at its lab midpoint), ``None`` if absent."""
        table = _MultiMap()
        for stamp, value in zip(self.truth.column('stamp_ns'),
                                self.truth.column('temperature_k')):
            table.add(stamp, value)
        return [table.take(key) for key in self._batch_mid_ns]

    def batch_programs(self) -> Sequence[int]:
        """Return, per batch, the index of its program in :meth:`programs_used`."""
        return self._batch_program

    def first_batch(self, content_hash: str) -> Any:
        """Return the first recorded ``PhotonCounts`` message of program ``content_hash``."""
        return self._first_batch[content_hash]

    def estimates_with_truth(self) -> Table:
        """Return the recorded estimates, each with the truth of the batch it ends."""
        if self._estimates_with_truth is None:
            table = _MultiMap()
            for key, truth in zip(self._batch_end_ns, self.batch_truth()):
                table.add(key, truth)
            self._estimates_with_truth = self.estimates.with_columns({
                'true_temperature_k': [table.take(s) for s in self.estimates.column(
                    'stamp_ns')]})
        return self._estimates_with_truth

    def programs_used(self) -> List[Dict[str, Any]]:
        """Return one row per program run (from the counts), in order of first use."""
        ids: Dict[str, str] = {}
        for key, program_id in zip(self.programs.column('content_hash'),
                                   self.programs.column('program_id')):
            ids.setdefault(key, program_id)
        return [{**row, 'program_id': row['program_id'] or ids.get(key, '')}
                for key, row in self._used.items()]

    def program_changes(self) -> List[Dict[str, Any]]:
        """Return the batches where the running program changed: lab time, hash, protocol."""
        return [dict(change) for change in self._changes]


# ============================================================================ settings
def _find_estimator_parameters(value: Any) -> Optional[Dict[str, Any]]:
    # The estimator's parameters somewhere in the run metadata: a mapping with the filter's
    # keys, under a key that names the estimator node (or flattened 'node.parameter' keys).
    if isinstance(value, dict):
        if 'prior_low_k' in value and 'grid_points' in value:
            return value
        flat = {k.rsplit('.', 1)[1]: v for k, v in value.items()
                if isinstance(k, str) and 'estimator' in k and '.' in k
                and k.rsplit('.', 1)[1] in FILTER_DEFAULTS}
        if flat:
            return flat
        keys = sorted(value, key=lambda k: 'estimator' not in str(k))
        for key in keys:
            found = _find_estimator_parameters(value[key])
            if found is not None:
                return found
    elif isinstance(value, list):
        for item in value:
            found = _find_estimator_parameters(item)
            if found is not None:
                return found
    return None


def resolve_settings(run: Dict[str, Any], flags: Dict[str, Any]
                     ) -> Tuple[Dict[str, Any], Dict[str, str]]:
    """
    Return the filter settings and where each came from (flag, recording, default).

    The settings and their defaults are the estimator node's
    (:data:`nv_estimator.streams.ESTIMATOR_SETTINGS`), checked as the node checks them.
    """
    recorded = _find_estimator_parameters(run) or {}
    settings, sources = {}, {}
    for name, default in FILTER_DEFAULTS.items():
        if flags.get(name) is not None:
            value, source = flags[name], 'flag'
        elif name in recorded:
            value, source = recorded[name], 'recording'
        else:
            value, source = default, 'default'
        try:
            value = int(value) if type(default) is int else float(value)
        except (TypeError, ValueError):
            raise ReplayError(f'{name}: expected a number, got {value!r} ({source})') from None
        settings[name], sources[name] = value, source
    try:
        check_settings(settings)
    except FieldError as error:
        raise ReplayError(f'{error} ({sources[error.field]})') from None
    return settings, sources


def build_filter(settings: Dict[str, Any]) -> TemperatureFilter:
    """Return a new filter for ``settings`` (:func:`nv_estimator.streams.build_filter`)."""
    try:
        return streams.build_filter(settings)
    except NVCoreError as error:
        raise ReplayError(str(error)) from None


# ============================================================================ the replay
class Replay:
    """
    The estimator node's treatment of the recorded counts, with ``settings``.

    Fed batch by batch during the pass over the recording (:meth:`feed`), with the node's
    rules from :mod:`nv_estimator.streams`: the validation, the stream tracker, the lab
    span, the filter update and the publication schedule. :attr:`rows` has one row per batch
    used; :meth:`finish` adds the truth of each.
    """

    def __init__(self, settings: Dict[str, Any], fisher: bool = False) -> None:
        self.settings = settings
        self.rows = Table()                      # one per batch used
        self.rejected: Dict[str, int] = {}
        self.widened = 0
        self.fisher = Table()
        self._want_fisher = fisher
        self._filter = build_filter(settings)
        self._stream = StreamTracker()
        self._last_published: Optional[float] = None
        self._last_end: Optional[float] = None
        self._batch_index = array.array('q')     # the batch of each row
        self.gaps = self.lost_batches = self.restarts = 0

    def feed(self, batch: Dict[str, Any], msg: Any, index: int) -> None:
        """Treat one recorded batch (its dict, its message, its index in the recording)."""
        from nv_core.inference.diagnostics import fisher_diagnostics, fisher_record

        error: Optional[NVCoreError] = None
        try:
            checked = photon_counts_from_msg(msg)
        except NVCoreError as bad:
            error = bad
        start, end = batch['lab_time_start_s'], batch['lab_time_end_s']
        try:
            # Every batch counts for the stream tracking, used or rejected (as the node).
            self._stream.see(batch['backend_instance_id'], batch['batch_seq'])
            if error is not None:
                raise error
            report = self._filter.update(checked.program, checked.histogram,
                                         lab_time_end_s=float(end),
                                         lab_span_s=lab_span(start, end))
        except NVCoreError as bad:
            kind = str(getattr(bad, 'field', '')) or type(bad).__name__
            self.rejected[kind] = self.rejected.get(kind, 0) + 1
            return
        finally:
            self.gaps, self.lost_batches = self._stream.gaps, self._stream.lost_batches
            self.restarts = self._stream.restarts
        self.widened += report.widened
        due = publication_due(end, self.settings['publish_period_s'], self._last_published,
                              self._last_end)
        row = {'batch_seq': batch['batch_seq'],
               'backend_instance_id': batch['backend_instance_id'],
               'lab_time_start_s': start, 'lab_time_end_s': end,
               'stamp_ns': _lab_ns(end), 'published': due, 'widened': report.widened,
               'true_temperature_k': None}
        if due:
            self._last_published = end
            summary = self._filter.summary()
            row.update(summary.as_dict())
            if self._want_fisher:
                try:
                    record = fisher_record(fisher_diagnostics(checked.program,
                                                              summary.mean_k), summary)
                except NVCoreError:
                    record = None
                if record is not None:
                    self.fisher.append({'stamp_ns': row['stamp_ns'], **record})
        self._last_end = end
        self.rows.append(row)
        self._batch_index.append(index)

    def finish(self, truths: Sequence[Optional[float]]) -> 'Replay':
        """Set each row's truth from ``truths`` (one per batch of the recording)."""
        self.rows.set_column('true_temperature_k', [truths[i] for i in self._batch_index])
        return self

    def published(self) -> Table:
        """Return the rows of the batches after which the node publishes an estimate."""
        return self.rows.take([i for i, due in enumerate(self.rows.column('published'))
                               if due])


def compare_with_recorded(published: Table, recorded: Table
                          ) -> Tuple[Dict[str, Any], List[Optional[int]]]:
    """
    Pair the replayed and the recorded estimates by stamp; return the largest differences.

    Also returns, per published row, the index of its recorded estimate (``None``: none).
    """
    table = _MultiMap()
    for index, stamp in enumerate(recorded.column('stamp_ns')):
        table.add(stamp, index)
    pairs = [table.take(stamp) for stamp in published.column('stamp_ns')]
    diffs = dict.fromkeys(COMPARED_FIELDS, 0.0)
    matched = sum(p is not None for p in pairs)
    for name in COMPARED_FIELDS:
        mine, theirs = published.column(name), recorded.column(name)
        for i, j in enumerate(pairs):
            if j is not None:
                diffs[name] = max(diffs[name], abs(mine[i] - theirs[j]))
    result = {'recorded': len(recorded), 'replayed': len(published), 'matched': matched,
              'unmatched_recorded': len(recorded) - matched,
              'unmatched_replayed': len(published) - matched}
    result.update({f'max_abs_diff_{name}': (diffs[name] if matched else None)
                   for name in COMPARED_FIELDS})
    return result, pairs


def truth_statistics(rows: Table) -> Optional[Dict[str, Any]]:
    """
    Return the error statistics of estimates against their truth (``None`` without truth).

    ``rows`` have ``mean_k``, ``std_k``, ``credible_low_k``, ``credible_high_k`` and
    ``true_temperature_k`` (``None``: no truth for it). Coverage is the fraction of estimates
    whose credible interval holds the truth.
    """
    truth = rows.floats('true_temperature_k')
    keep = np.isfinite(truth) if len(rows) else np.zeros(0, dtype=bool)
    if not keep.any():
        return None
    truth = truth[keep]
    err = rows.floats('mean_k')[keep] - truth
    std = rows.floats('std_k')[keep]
    inside = (rows.floats('credible_low_k')[keep] <= truth) & (
        truth <= rows.floats('credible_high_k')[keep])
    z = err / np.where(std > 0, std, np.nan)
    return {'estimates': int(keep.sum()), 'mean_error_k': float(err.mean()),
            'rms_error_k': float(np.sqrt(np.mean(err ** 2))),
            'max_abs_error_k': float(np.max(np.abs(err))),
            'coverage': float(np.mean(inside)),
            'rms_z': float(np.sqrt(np.nanmean(z ** 2))) if np.isfinite(z).any() else None}


def recorded_with_truth(recording: Recording) -> Table:
    """Return the recorded estimates, each with the truth of the batch it ends."""
    return recording.estimates_with_truth()


# ============================================================================ CSV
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
    return table.with_columns({'lab_time_s': [s / _NS for s in table.column('stamp_ns')]})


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
    }
    out.mkdir(parents=True, exist_ok=True)
    for name, rows in tables.items():
        write_csv(out / name, rows)
    return {name: len(rows) for name, rows in tables.items()}


# ============================================================================ summary
def _median(values: Sequence[Optional[float]]) -> Optional[float]:
    values = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.median(values)) if values else None


def _last(table: Table, name: str) -> Any:
    return table.column(name)[-1] if len(table) else None


def _model_gain(row: Dict[str, Any], cache: Dict[Any, Optional[float]]) -> Optional[float]:
    # The model's prediction: the gain over Ramsey of the program's protocol and depth at
    # the rate optimum of auto (nv_core.library.choose_protocol) for the program's overhead.
    if row['protocol'] == 'ramsey':
        return 1.0
    if row['protocol'] != 'qsp':
        return None
    from nv_core import library

    key = (row['t_init_s'] + row['t_read_s'] + row['t_dead_s'], row['t_p_s'], row['t_dose_s'],
           row['depth'])
    if key not in cache:
        try:
            choice = library.choose_protocol(key[0], key[1], key[2], depths=(key[3],))
            gains = [c.gain_rate_over_ramsey for c in choice.candidates
                     if c.protocol == 'qsp' and c.depth == key[3]]
            cache[key] = float(gains[0]) if gains else None
        except NVCoreError:
            cache[key] = None
    return cache[key]


def _gain_at_truth(recording: Recording, index: int, row: Dict[str, Any],
                   truths: Sequence[Optional[float]]) -> Optional[float]:
    from nv_core.inference.diagnostics import fisher_diagnostics

    values = [t for p, t in zip(recording.batch_programs(), truths)
              if t is not None and p == index]
    try:
        program = photon_counts_from_msg(recording.first_batch(row['content_hash'])).program
        if not values:
            return None
        return float(fisher_diagnostics(program, float(np.median(values))).gain_over_ramsey)
    except NVCoreError:
        return None


def summarise(recording: Recording, fisher: Table, estimates: Table) -> Dict[str, Any]:
    """
    Return the figures of ``summary.md``.

    ``estimates``: the estimates with their truth (:func:`recorded_with_truth`); ``fisher``:
    the Fisher diagnostics. eta_T, efficiency and gain: the median over the Fisher
    diagnostics (and the last value); coverage: :func:`truth_statistics`.
    """
    summary: Dict[str, Any] = {
        'estimates': len(estimates), 'fisher_diagnostics': len(fisher),
        'batches': recording.batches,
        'eta_t_k_sqrt_hz_median': _median(fisher.column('eta_t_k_sqrt_hz')),
        'eta_t_k_sqrt_hz_last': _last(fisher, 'eta_t_k_sqrt_hz'),
        'efficiency_median': _median(fisher.column('efficiency')),
        'efficiency_last': _last(fisher, 'efficiency'),
        'truth': truth_statistics(estimates),
    }
    by_hash: Dict[str, List[int]] = collections.defaultdict(list)
    for index, key in enumerate(fisher.column('content_hash')):
        by_hash[key].append(index)
    eta, gain = fisher.column('eta_t_k_sqrt_hz'), fisher.column('gain_over_ramsey')
    truths = recording.batch_truth()
    cache: Dict[Any, Optional[float]] = {}
    programs = []
    groups: Dict[Tuple[Any, ...], Dict[str, Any]] = {}
    for index, row in enumerate(recording.programs_used()):
        rows = by_hash.get(row['content_hash'], [])
        group = groups.setdefault((row['protocol'], row['depth'], row['tau_s']), {
            'protocol': row['protocol'], 'depth': row['depth'], 'tau_s': row['tau_s'],
            'programs': 0, 'batches': 0, 'rows': [],
            'model_gain_rate_over_ramsey': _model_gain(row, cache)})
        group['programs'] += 1
        group['batches'] += row['batches']
        group['rows'] += rows
        programs.append({
            'program_id': row['program_id'], 'protocol': row['protocol'],
            'depth': row['depth'], 'tau_s': row['tau_s'], 'batches': row['batches'],
            'content_hash': row['content_hash'],
            'eta_t_k_sqrt_hz_median': _median([eta[i] for i in rows]),
            'gain_over_ramsey_median': _median([gain[i] for i in rows]),
            'gain_over_ramsey_at_truth': _gain_at_truth(recording, index, row, truths),
            'model_gain_rate_over_ramsey': _model_gain(row, cache)})
    summary['programs'] = programs
    # The same protocol, depth and tau with another working point or drive frequency (the
    # loop's retunes) is one line here.
    summary['protocols'] = [
        {'protocol': g['protocol'], 'depth': g['depth'], 'tau_s': g['tau_s'],
         'programs': g['programs'], 'batches': g['batches'],
         'eta_t_k_sqrt_hz_median': _median([eta[i] for i in g['rows']]),
         'gain_over_ramsey_median': _median([gain[i] for i in g['rows']]),
         'model_gain_rate_over_ramsey': g['model_gain_rate_over_ramsey']}
        for g in groups.values()]
    return summary


def _fmt(value: Any, digits: int = 6) -> str:
    if value is None:
        return '-'
    if isinstance(value, float):
        return f'{value:.{digits}g}'
    return str(value)


def summary_markdown(bag: Bag, summary: Dict[str, Any], source: str) -> str:
    """Return the Markdown text of ``summary.md``."""
    truth = summary['truth'] or {}
    lines = [f'# Recording {bag.path.name}', '',
             f'{summary["batches"]} batches, {summary["estimates"]} estimates, '
             f'{summary["fisher_diagnostics"]} Fisher diagnostics ({source}).', '',
             '| quantity | value | definition |', '|---|---|---|',
             f'| eta_T median [K/sqrt(Hz)] | {_fmt(summary["eta_t_k_sqrt_hz_median"])} | '
             'median of eta_t_k_sqrt_hz over the Fisher diagnostics |',
             f'| eta_T last [K/sqrt(Hz)] | {_fmt(summary["eta_t_k_sqrt_hz_last"])} | '
             'eta_t_k_sqrt_hz of the last Fisher diagnostics |',
             f'| efficiency median | {_fmt(summary["efficiency_median"])} | median of '
             'cramer_rao_variance_k2 / posterior_variance_k2 over the Fisher diagnostics |',
             f'| efficiency last | {_fmt(summary["efficiency_last"])} | efficiency of the '
             'last Fisher diagnostics |',
             f'| coverage | {_fmt(truth.get("coverage"))} | fraction of the estimates whose '
             'credible interval holds the truth of their batch (stamped at its midpoint) |',
             f'| estimates with truth | {_fmt(truth.get("estimates"))} | estimates paired '
             'with a truth |',
             f'| rms error [K] | {_fmt(truth.get("rms_error_k"))} | sqrt of the mean of '
             '(mean_k - truth)^2 |',
             f'| max abs error [K] | {_fmt(truth.get("max_abs_error_k"))} | largest '
             '|mean_k - truth| |',
             '', '## Protocols', '',
             '| protocol | depth | tau [s] | programs | batches | eta_T median [K/sqrt(Hz)] | '
             'gain over Ramsey (median, live) | model: auto gain (choose_protocol) |',
             '|---|---|---|---|---|---|---|---|']
    for row in summary['protocols']:
        lines.append(
            f'| {row["protocol"]} | {row["depth"]} | {_fmt(row["tau_s"])} | '
            f'{row["programs"]} | {row["batches"]} | {_fmt(row["eta_t_k_sqrt_hz_median"])} | '
            f'{_fmt(row["gain_over_ramsey_median"])} | '
            f'{_fmt(row["model_gain_rate_over_ramsey"])} |')
    lines += ['', 'One line per protocol, depth and tau: the programs of a line differ only in '
              "their working point and drive frequency (the loop's retunes).", '',
              '## Programs', '',
              '| program | protocol | depth | tau [s] | batches | eta_T median [K/sqrt(Hz)] | '
              'gain over Ramsey (median, live) | gain at the truth (fisher_diagnostics) | '
              'model: auto gain (choose_protocol) |',
              '|---|---|---|---|---|---|---|---|---|']
    for row in summary['programs']:
        lines.append(
            f'| {row["program_id"] or row["content_hash"][:12]} | {row["protocol"]} | '
            f'{row["depth"]} | {_fmt(row["tau_s"])} | {row["batches"]} | '
            f'{_fmt(row["eta_t_k_sqrt_hz_median"])} | {_fmt(row["gain_over_ramsey_median"])} | '
            f'{_fmt(row["gain_over_ramsey_at_truth"])} | '
            f'{_fmt(row["model_gain_rate_over_ramsey"])} |')
    lines += ['', 'The live gain is the photon-counting information rate over that of the '
              'phase-optimised Ramsey program of the same overhead at the estimate; the '
              "model's is auto's binary-readout rate gain of the same protocol and depth at "
              'its optimal interrogation time for the same overhead, pulse length and dose '
              'floor (nv_core.library.choose_protocol).', '']
    return '\n'.join(lines)


# ============================================================================ figures
def _figures(recording: Recording, estimates: Table, fisher: Table, out: Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    changes = recording.program_changes()

    def mark_changes(ax):
        for change in changes[1:]:
            ax.axvline(change['lab_time_s'], color='0.6', lw=0.6, ls=':')

    t = estimates.floats('stamp_ns') / _NS
    mean = estimates.floats('mean_k')
    low, high = estimates.floats('credible_low_k'), estimates.floats('credible_high_k')
    truth_t = recording.truth.floats('stamp_ns') / _NS if len(recording.truth) else None
    truth = recording.truth.floats('temperature_k') if len(recording.truth) else None
    fig, (ax, ax_err) = plt.subplots(2, 1, sharex=True, figsize=(8, 6.5),
                                     gridspec_kw={'height_ratios': [3, 2]})
    if len(estimates):
        ax.fill_between(t, low, high, color='C0', alpha=0.3, step='post',
                        label='credible interval')
        ax.plot(t, mean, color='C0', lw=1, label='estimate')
    if truth is not None:
        ax.plot(truth_t, truth, color='k', lw=1, ls='--', label='truth')
    # The temperature axis spans the truth and the settled estimates, not the prior-wide
    # intervals of the first batches (which would flatten the whole run).
    span = np.concatenate([truth if truth is not None else np.zeros(0),
                           np.percentile(mean, [2, 98]) if len(estimates) else np.zeros(0)])
    if span.size:
        pad = max(0.15 * float(np.ptp(span)), 0.05)
        ax.set_ylim(float(span.min()) - pad, float(span.max()) + pad)
    ax.set(ylabel='temperature [K]',
           title='Estimate with its credible interval against the truth')
    ax.legend(loc='best')
    if len(estimates) and truth is not None:
        order = np.argsort(truth_t, kind='stable')
        at = np.interp(t, truth_t[order], truth[order])
        ax_err.fill_between(t, (low - at) * 1e3, (high - at) * 1e3, color='C0', alpha=0.3,
                            step='post', label='credible interval - truth')
        ax_err.plot(t, (mean - at) * 1e3, color='C0', lw=1, label='estimate - truth')
        ax_err.axhline(0.0, color='k', lw=0.8, ls='--')
        half = np.median((high - low) / 2.0) * 1e3
        ax_err.set_ylim(-6.0 * half, 6.0 * half)
        ax_err.legend(loc='best')
    ax_err.set(xlabel='lab time [s]', ylabel='error [mK]')
    mark_changes(ax_err)
    fig.tight_layout()
    fig.savefig(out / 'estimate.png', dpi=100)
    plt.close(fig)

    tf = fisher.floats('stamp_ns') / _NS
    fig, ax = plt.subplots(figsize=(8, 4.5))
    if len(fisher):
        ax.semilogy(tf, np.sqrt(fisher.floats('posterior_variance_k2')), label='posterior sd')
        ax.semilogy(tf, np.sqrt(fisher.floats('cramer_rao_variance_k2')), ls='--',
                    label='Cramér-Rao bound')
    mark_changes(ax)
    ax.set(xlabel='lab time [s]', ylabel='width [K]',
           title='Posterior width against the Cramér-Rao bound')
    ax.legend(loc='best')
    fig.tight_layout()
    fig.savefig(out / 'width_vs_cramer_rao.png', dpi=100)
    plt.close(fig)

    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    if len(fisher):
        ax1.semilogy(tf, fisher.floats('info_per_second_k2_s'), color='C2')
        ax2.semilogy(tf, fisher.floats('eta_t_k_sqrt_hz'), color='C3')
    for ax in (ax1, ax2):
        mark_changes(ax)
    ax1.set(ylabel='Fisher rate [1/(K^2 s)]', title='Fisher-information rate and eta_T')
    ax2.set(xlabel='lab time [s]', ylabel='eta_T [K/sqrt(Hz)]')
    fig.tight_layout()
    fig.savefig(out / 'fisher_rate.png', dpi=100)
    plt.close(fig)

    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 5))
    if changes:
        end = recording.last_lab_end_s
        times = [c['lab_time_s'] for c in changes] + [end]
        ax1.step(times, [c['tau_s'] * 1e6 for c in changes] + [changes[-1]['tau_s'] * 1e6],
                 where='post', color='C4')
        ax2.step(times, [c['operating_temperature_k'] for c in changes]
                 + [changes[-1]['operating_temperature_k']], where='post', color='C5')
        for change in changes:
            ax1.annotate(f'{change["protocol"]} d={change["depth"]}',
                         (change['lab_time_s'], change['tau_s'] * 1e6), fontsize=7,
                         rotation=45)
    for ax in (ax1, ax2):
        mark_changes(ax)
    ax1.set(ylabel='tau [us]', title=f'Programs run ({len(changes)} programs, '
            f'{max(len(changes) - 1, 0)} changes)')
    ax2.set(xlabel='lab time [s]', ylabel='working point [K]')
    fig.tight_layout()
    fig.savefig(out / 'programs.png', dpi=100)
    plt.close(fig)


# ============================================================================ commands
def _info(args) -> int:
    bag = Bag(args.bag)
    rec = Recording(bag, args.quiet, progress=args.progress)
    duration = ((rec.last_log_ns - rec.first_log_ns) / _NS
                if rec.first_log_ns is not None else 0.0)
    info = {
        'path': str(bag.path), 'files': [str(f) for f in bag.files],
        'messages': sum(e['count'] for e in rec.topics.values()),
        'duration_s': duration, 'start_time_ns': rec.first_log_ns,
        'end_time_ns': rec.last_log_ns, 'namespace': rec.namespace,
        'topics': {name: rec.topics[name] for name in sorted(rec.topics)},
        'batches': rec.batches,
        'lab_time_s': ([rec.first_lab_start_s, rec.last_lab_end_s] if rec.batches else None),
        'programs': rec.programs_used(),
        'program_changes': [{'lab_time_s': c['lab_time_s'], 'program_id': c['program_id'],
                             'content_hash': c['content_hash']}
                            for c in rec.program_changes()[1:]],
        'run': bag.run,
    }
    if bag.metadata is not None:
        declared = {t['topic_metadata']['name']: t['message_count']
                    for t in bag.metadata.get('topics_with_message_count') or []
                    if isinstance(t, dict) and 'topic_metadata' in t}
        info['metadata_message_count'] = bag.metadata.get('message_count')
        info['metadata_topic_counts_agree'] = all(
            declared.get(name) == entry['count'] for name, entry in rec.topics.items())
    json.dump(info, sys.stdout, indent=1, default=str)
    sys.stdout.write('\n')
    return 0


def _estimate(args) -> int:
    bag = Bag(args.bag)
    flags = {name: getattr(args, name) for name in FILTER_DEFAULTS}
    settings, sources = resolve_settings(bag.run, flags)
    if args.out:
        out = Path(args.out)
        if out.parent and not out.parent.is_dir():
            raise ReplayError(f'--out: no such directory {str(out.parent)!r}')
    replay = Replay(settings)                  # checks the settings before reading
    rec = Recording(bag, args.quiet, replay=replay, progress=args.progress)
    replay.finish(rec.batch_truth())
    published = replay.published()
    comparison, pairs = compare_with_recorded(published, rec.estimates)
    last = published.row(len(published) - 1) if len(published) else None
    result = {
        'path': str(bag.path), 'settings': settings, 'sources': sources,
        'batches': rec.batches, 'batches_used': len(replay.rows),
        'rejected': replay.rejected, 'gaps': replay.gaps, 'lost_batches': replay.lost_batches,
        'backend_restarts': replay.restarts, 'widened': replay.widened,
        'estimates': len(published),
        'final': ({name: last[name] for name in
                   ('mean_k', 'std_k', 'credible_low_k', 'credible_high_k', 'shots_used')}
                  if last else None),
        'comparison': comparison,
        'truth': truth_statistics(published),
        'recorded_truth': truth_statistics(recorded_with_truth(rec)),
    }
    if args.out:
        recorded_mean = [None] * len(replay.rows)
        recorded_std = [None] * len(replay.rows)
        rows = [i for i, due in enumerate(replay.rows.column('published')) if due]
        mean, std = rec.estimates.column('mean_k'), rec.estimates.column('std_k')
        for row, other in zip(rows, pairs):
            if other is not None:
                recorded_mean[row], recorded_std[row] = mean[other], std[other]
        write_csv(out, replay.rows.with_columns({'recorded_mean_k': recorded_mean,
                                                 'recorded_std_k': recorded_std}))
    json.dump(result, sys.stdout, indent=1)
    sys.stdout.write('\n')
    return 0


def _export(args) -> int:
    bag = Bag(args.bag)
    out = _out_dir(args.out)
    rec = Recording(bag, args.quiet, keep_counts=True, progress=args.progress)
    rows = export(rec, out)
    json.dump({'out': str(out), 'rows': rows}, sys.stdout, indent=1)
    sys.stdout.write('\n')
    return 0


def _report(args) -> int:
    bag = Bag(args.bag)
    out = _out_dir(args.out)
    # The filter runs during the pass only if the estimator's results may be missing.
    counts = bag.topic_counts()
    ns = (bag.counts_topic() or '/nv/counts').rsplit('/', 1)[0]
    replay = None
    if counts is None or not counts.get(f'{ns}/estimate') or not counts.get(f'{ns}/fisher'):
        replay = Replay(resolve_settings(bag.run, {})[0], fisher=True)
    rec = Recording(bag, args.quiet, replay=replay, keep_counts=True, progress=args.progress)
    estimates = recorded_with_truth(rec)
    fisher, source = rec.fisher, 'recorded'
    if replay is not None and (not len(estimates) or not len(fisher)):
        replay.finish(rec.batch_truth())
        if not len(estimates):
            estimates = replay.published()
        if not len(fisher):
            fisher = replay.fisher
        source = 'recomputed by the replay where not recorded'
    export(rec, out)
    _figures(rec, estimates, fisher, out)
    summary = summarise(rec, fisher, estimates)
    (out / 'summary.md').write_text(summary_markdown(bag, summary, source), encoding='utf-8')
    (out / 'summary.json').write_text(json.dumps(summary, indent=1) + '\n', encoding='utf-8')
    json.dump({'out': str(out), 'figures': list(REPORT_FIGURES), 'summary': summary},
              sys.stdout, indent=1)
    sys.stdout.write('\n')
    return 0


def _repair(args) -> int:
    from nv_recording import bag as bag_module

    path = Path(args.bag)
    if not path.is_dir():
        raise ReplayError(f'{args.bag}: not a bag directory')
    try:
        result = bag_module.repair(path)
    except (McapError, OSError, ValueError) as error:
        raise ReplayError(f'{args.bag}: cannot repair ({_one_line(error)})') from None
    json.dump(result, sys.stdout, indent=1, default=str)
    sys.stdout.write('\n')
    return 0


def _out_dir(value: str) -> Path:
    out = Path(value)
    if out.exists() and not out.is_dir():
        raise ReplayError(f'--out: {value!r} is not a directory')
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ReplayError(f'--out: cannot create {value!r} ({_one_line(error)})') from None
    return out


class _Parser(argparse.ArgumentParser):

    def error(self, message: str) -> None:         # one line and exit code 2, in main()
        raise ReplayError(message)


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``nv-replay``."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument('bag', metavar='BAG', help='bag directory (or one .mcap file)')
    bar = common.add_mutually_exclusive_group()
    bar.add_argument('--quiet', action='store_true', help='no progress bar')
    bar.add_argument('--progress', action='store_true',
                     help='a progress bar on stderr even when it is not a terminal')
    parser = _Parser(prog=PROGRAM, description='Analysis of a recording of the NV '
                     'thermometry suite, without ROS.')
    sub = parser.add_subparsers(dest='command', required=True, parser_class=_Parser)
    sub.add_parser('info', parents=[common], help='topics, counts, duration, programs')
    est = sub.add_parser('estimate', parents=[common],
                         help='re-run the estimator over the recorded counts and compare')
    est.add_argument('--prior-low-k', type=float, help='lower end of the prior [K]')
    est.add_argument('--prior-high-k', type=float, help='upper end of the prior [K]')
    est.add_argument('--grid-points', type=int, help='points of the grid')
    est.add_argument('--drift-k2-per-s', type=float, help='random-walk diffusion [K^2/s]')
    est.add_argument('--credible-level', type=float, help='credible-interval probability')
    est.add_argument('--jump-batches', type=int, help='flagged batches before widening')
    est.add_argument('--publish-period-s', type=float,
                     help='least lab time between two estimates [s] (0: every batch)')
    est.add_argument('--out', help='CSV file of the replayed estimate of every batch')
    exp = sub.add_parser('export', parents=[common], help='CSV files of the recording')
    exp.add_argument('--out', required=True, help='output directory')
    rep = sub.add_parser('report', parents=[common], help='PNG figures and summary.md')
    rep.add_argument('--out', required=True, help='output directory')
    sub.add_parser('repair', parents=[common], help='rebuild an unfinished recording')
    return parser


COMMANDS = {'info': _info, 'estimate': _estimate, 'export': _export, 'report': _report,
            'repair': _repair}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run ``nv-replay``; return the exit code (0, or 2 after a one-line error on stderr)."""
    try:
        args = build_parser().parse_args(argv)
        return COMMANDS[args.command](args)
    except ReplayError as error:
        print(f'error: {" ".join(str(error).split())}', file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0


if __name__ == '__main__':
    sys.exit(main())
