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

    nv-replay info BAG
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
- ``repair``: rebuilds an unfinished recording (:func:`nv_estimator.bag.repair`).

A bad input (no such path, not a bag, a corrupt file, a bad option) prints one line
``error: ...`` on stderr and exits with code 2. A progress bar goes to stderr while reading
when stderr is a terminal (``--quiet`` turns it off).
"""

import argparse
import collections
import csv
import json
import math
from pathlib import Path
import struct
import sys
from typing import Any, Deque, Dict, Iterator, List, Optional, Sequence, Tuple

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
from nv_bridge.records import FISHER_DIAGNOSTICS, header_to_dict, MSG_TO_DICT, PHOTON_COUNTS, \
    photon_counts_from_msg, PROGRAM_STATUS, PULSE_PROGRAM, pulse_program_msg_to_dict, \
    TEMPERATURE_ESTIMATE
from nv_core.errors import NVCoreError
from nv_core.inference import TemperatureFilter
from tqdm import tqdm
import zstandard

#: Name of the console script.
PROGRAM = 'nv-replay'
#: 0 degrees Celsius in kelvin (``sensor_msgs/Temperature`` is in degrees Celsius).
ZERO_CELSIUS_K = 273.15
#: The magic bytes that open an MCAP file.
MCAP_MAGIC = b'\x89MCAP0\r\n'
#: Name of the MCAP metadata record that holds the run metadata (the recorder writes it).
RUN_METADATA = 'nv_run'
#: The other message types the replay reads.
TEMPERATURE = 'sensor_msgs/msg/Temperature'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'

#: The estimator's filter parameters, with the node's defaults (``estimator_node.PARAMETERS``,
#: which imports rclpy and cannot be imported here).
FILTER_DEFAULTS: Dict[str, Any] = {
    'prior_low_k': 295.0, 'prior_high_k': 315.0, 'grid_points': 1024,
    'drift_k2_per_s': 0.0, 'credible_level': 0.95, 'jump_batches': 2,
    'publish_period_s': 0.0,
}
_INTEGER_SETTINGS = ('grid_points', 'jump_batches')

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

    def message_count(self) -> Optional[int]:
        """Return the number of messages the files' summaries state (``None`` if unknown)."""
        total = 0
        for name in self.files:
            with open(name, 'rb') as fh:
                try:
                    summary = make_reader(fh).get_summary()
                except _READ_ERRORS:
                    return None
            if summary is None or summary.statistics is None:
                return None
            total += summary.statistics.message_count
        return total

    def messages(self, quiet: bool = True) -> Iterator[Tuple[str, str, int, Any]]:
        """Yield ``(topic, type name, log time [ns], decoded message)`` in file order."""
        bar = tqdm(total=self.message_count(), unit='msg', file=sys.stderr, leave=False,
                   disable=quiet or not sys.stderr.isatty(), desc=self.path.name)
        try:
            for name in self.files:
                with open(name, 'rb') as fh:
                    reader = make_reader(fh, decoder_factories=[DecoderFactory()])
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


class Recording:
    """Everything of a bag the analysis uses, read in one pass (file order)."""

    def __init__(self, bag: Bag, quiet: bool = True) -> None:
        self.bag = bag
        self.topics: Dict[str, Dict[str, Any]] = {}
        self.first_log_ns: Optional[int] = None
        self.last_log_ns: Optional[int] = None
        self.counts: List[Dict[str, Any]] = []        # one per batch, with the raw message
        self.estimates: List[Dict[str, Any]] = []
        self.fisher: List[Dict[str, Any]] = []
        self.programs: List[Dict[str, Any]] = []
        self.status: List[Dict[str, Any]] = []
        self.truth: List[Dict[str, Any]] = []
        self.temperature: List[Dict[str, Any]] = []
        self.diagnostics: List[Dict[str, Any]] = []
        by_type: Dict[str, List[Tuple[str, int, Any]]] = collections.defaultdict(list)
        for topic, type_name, log_ns, msg in bag.messages(quiet):
            entry = self.topics.setdefault(topic, {'type': type_name, 'count': 0})
            entry['count'] += 1
            self.first_log_ns = log_ns if self.first_log_ns is None else min(
                self.first_log_ns, log_ns)
            self.last_log_ns = log_ns if self.last_log_ns is None else max(
                self.last_log_ns, log_ns)
            by_type[type_name].append((topic, log_ns, msg))
        counts_topics = sorted(t for t, e in self.topics.items() if e['type'] == PHOTON_COUNTS)
        self.counts_topic = next((t for t in counts_topics if t.endswith('/counts')),
                                 counts_topics[0] if counts_topics else None)
        ns = self.counts_topic.rsplit('/', 1)[0] if self.counts_topic else '/nv'
        self.namespace = ns or '/'
        try:
            self._convert(by_type, ns)
        except NVCoreError as error:
            raise ReplayError(f'{bag.path}: a message does not convert ({error})') from None

    def _convert(self, by_type: Dict[str, List[Tuple[str, int, Any]]], ns: str) -> None:
        def on(type_name, topic):
            return [(log_ns, msg) for t, log_ns, msg in by_type.get(type_name, ())
                    if t == topic]

        for log_ns, msg in on(PHOTON_COUNTS, self.counts_topic):
            record = MSG_TO_DICT[PHOTON_COUNTS](msg)
            record['log_time_ns'] = log_ns
            record['raw'] = msg
            self.counts.append(record)
        for target, type_name, name in ((self.estimates, TEMPERATURE_ESTIMATE, 'estimate'),
                                        (self.fisher, FISHER_DIAGNOSTICS, 'fisher'),
                                        (self.status, PROGRAM_STATUS, 'program_status')):
            for log_ns, msg in on(type_name, f'{ns}/{name}'):
                record = MSG_TO_DICT[type_name](msg)
                header = record.pop('header')
                target.append({'log_time_ns': log_ns, 'stamp_ns': header['stamp_ns'],
                               'frame_id': header['frame_id'], **record})
        for log_ns, msg in on(PULSE_PROGRAM, f'{ns}/program'):
            record = pulse_program_msg_to_dict(msg)
            self.programs.append({'log_time_ns': log_ns,
                                  'stamp_ns': record['header']['stamp_ns'],
                                  'program_id': record['program_id'],
                                  'content_hash': record['content_hash'],
                                  **record['program']})
        for target, name in ((self.truth, 'sim/true_temperature'),
                             (self.temperature, 'temperature')):
            for log_ns, msg in on(TEMPERATURE, f'{ns}/{name}'):
                record = _temperature_to_dict(msg)
                target.append({'log_time_ns': log_ns,
                               'stamp_ns': record['header']['stamp_ns'],
                               'temperature_k': record['temperature'] + ZERO_CELSIUS_K,
                               'temperature_c': record['temperature'],
                               'variance': record['variance']})
        for _, log_ns, msg in by_type.get(DIAGNOSTIC_ARRAY, ()):
            for row in _diagnostics_to_dicts(msg):
                self.diagnostics.append({'log_time_ns': log_ns, **row})

    # ------------------------------------------------------------------ derived
    def truth_by_stamp(self) -> Dict[int, Deque[float]]:
        """Return the true temperatures [K] by stamp [ns] (in order, for repeated stamps)."""
        table: Dict[int, Deque[float]] = collections.defaultdict(collections.deque)
        for row in self.truth:
            table[row['stamp_ns']].append(row['temperature_k'])
        return table

    def batch_truth(self) -> List[Optional[float]]:
        """Return the truth of each batch (stamped at its lab midpoint), ``None`` if absent."""
        table = self.truth_by_stamp()
        out = []
        for batch in self.counts:
            key = _lab_ns(0.5 * (batch['lab_time_start_s'] + batch['lab_time_end_s']))
            values = table.get(key)
            out.append(values.popleft() if values else None)
        return out

    def programs_used(self) -> List[Dict[str, Any]]:
        """Return one row per program run (from the counts), in order of first use."""
        ids = {}
        for row in self.programs:
            ids.setdefault(row['content_hash'], row['program_id'])
        used: Dict[str, Dict[str, Any]] = {}
        for batch in self.counts:
            embedded = batch['program']
            program = embedded['program']
            key = embedded['content_hash']
            row = used.get(key)
            if row is None:
                row = used[key] = {
                    'content_hash': key,
                    'program_id': embedded['program_id'] or ids.get(key, ''),
                    'protocol': program['protocol'], 'depth': program['depth'],
                    'tau_s': program['tau_s'],
                    'operating_temperature_k': program['operating_temperature_k'],
                    'mw_frequency_hz': program['mw_frequency_hz'], 'shots': program['shots'],
                    't_init_s': program['t_init_s'], 't_read_s': program['t_read_s'],
                    't_dead_s': program['t_dead_s'], 't_dose_s': program['t_dose_s'],
                    't_p_s': program['t_p_s'], 'batches': 0, 'shots_run': 0,
                    'first_lab_time_s': batch['lab_time_start_s'],
                    'last_lab_time_s': batch['lab_time_end_s']}
            row['batches'] += 1
            row['shots_run'] += batch['shots']
            row['last_lab_time_s'] = batch['lab_time_end_s']
        return list(used.values())

    def program_changes(self) -> List[Dict[str, Any]]:
        """Return the batches where the running program changed: lab time, hash, protocol."""
        changes = []
        last = None
        for batch in self.counts:
            key = batch['program']['content_hash']
            if key != last:
                program = batch['program']['program']
                changes.append({'lab_time_s': batch['lab_time_start_s'], 'content_hash': key,
                                'program_id': batch['program']['program_id'],
                                'protocol': program['protocol'], 'depth': program['depth'],
                                'tau_s': program['tau_s'],
                                'operating_temperature_k': program[
                                    'operating_temperature_k']})
                last = key
        return changes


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
    """Return the filter settings and where each came from (flag, recording, default)."""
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
            value = int(value) if name in _INTEGER_SETTINGS else float(value)
        except (TypeError, ValueError):
            raise ReplayError(f'{name}: expected a number, got {value!r} ({source})') from None
        settings[name], sources[name] = value, source
    return settings, sources


def build_filter(settings: Dict[str, Any]) -> TemperatureFilter:
    """Return a new filter for ``settings`` (as ``estimator_node.build_filter``)."""
    try:
        return TemperatureFilter(
            settings['prior_low_k'], settings['prior_high_k'],
            grid_points=settings['grid_points'], drift_k2_per_s=settings['drift_k2_per_s'],
            credible_level=settings['credible_level'], jump_batches=settings['jump_batches'])
    except NVCoreError as error:
        raise ReplayError(str(error)) from None


# ============================================================================ the replay
class _StreamTracker:
    # The estimator node's StreamTracker (estimator_node imports rclpy): batches of one
    # backend instance need increasing batch_seq; a new instance id is a restart.

    def __init__(self) -> None:
        self.instance_id: Optional[str] = None
        self.next_seq = 0
        self.gaps = 0
        self.lost_batches = 0
        self.restarts = 0

    def see(self, instance_id: str, batch_seq: int) -> bool:
        if instance_id != self.instance_id:
            self.restarts += self.instance_id is not None
        elif batch_seq < self.next_seq:
            return False
        elif batch_seq > self.next_seq:
            self.gaps += 1
            self.lost_batches += batch_seq - self.next_seq
        self.instance_id = instance_id
        self.next_seq = batch_seq + 1
        return True


class Replay:
    """The estimator node's treatment of the recorded counts, with ``settings``."""

    def __init__(self, recording: Recording, settings: Dict[str, Any],
                 fisher: bool = False) -> None:
        from nv_core.inference.diagnostics import fisher_diagnostics, fisher_record

        self.settings = settings
        self.rows: List[Dict[str, Any]] = []     # one per batch used
        self.rejected: Dict[str, int] = {}
        self.widened = 0
        self.fisher: List[Dict[str, Any]] = []
        filt = build_filter(settings)
        stream = _StreamTracker()
        period = settings['publish_period_s']
        last_published: Optional[float] = None
        last_end: Optional[float] = None
        truths = recording.batch_truth()
        for batch, truth in zip(recording.counts, truths):
            msg = batch['raw']
            try:
                checked = photon_counts_from_msg(msg)
                error = None
            except NVCoreError as bad:
                checked, error = None, bad
            in_order = stream.see(batch['backend_instance_id'], batch['batch_seq'])
            start, end = batch['lab_time_start_s'], batch['lab_time_end_s']
            if not in_order:
                kind = 'batch_seq'
            elif error is not None:
                kind = str(getattr(error, 'field', '')) or type(error).__name__
            elif not (math.isfinite(start) and math.isfinite(end) and end >= start):
                kind = 'lab_time_end_s'
            else:
                kind = ''
            if not kind:
                try:
                    report = filt.update(checked.program, checked.histogram,
                                         lab_time_end_s=float(end),
                                         lab_span_s=float(end) - float(start))
                except NVCoreError as bad:
                    kind = str(getattr(bad, 'field', '')) or type(bad).__name__
            if kind:
                self.rejected[kind] = self.rejected.get(kind, 0) + 1
                continue
            self.widened += report.widened
            due = (last_published is None or period == 0.0
                   or (last_end is not None and end < last_end)
                   or end - last_published >= period)
            row = {'batch_seq': batch['batch_seq'],
                   'backend_instance_id': batch['backend_instance_id'],
                   'lab_time_start_s': start, 'lab_time_end_s': end,
                   'stamp_ns': _lab_ns(end), 'published': due, 'widened': report.widened,
                   'true_temperature_k': truth}
            if due:
                last_published = end
                summary = filt.summary()
                row.update(summary.as_dict())
                if fisher:
                    try:
                        record = fisher_record(fisher_diagnostics(checked.program,
                                                                  summary.mean_k), summary)
                    except NVCoreError:
                        record = None
                    if record is not None:
                        self.fisher.append({'stamp_ns': row['stamp_ns'], **record})
            last_end = end
            self.rows.append(row)
        self.gaps, self.lost_batches = stream.gaps, stream.lost_batches
        self.restarts = stream.restarts

    def published(self) -> List[Dict[str, Any]]:
        """Return the rows of the batches after which the node publishes an estimate."""
        return [row for row in self.rows if row['published']]


def compare_with_recorded(published: List[Dict[str, Any]], recorded: List[Dict[str, Any]]
                          ) -> Dict[str, Any]:
    """Pair the replayed and the recorded estimates by stamp; return the largest differences."""
    table: Dict[int, Deque[Dict[str, Any]]] = collections.defaultdict(collections.deque)
    for row in recorded:
        table[row['stamp_ns']].append(row)
    diffs = dict.fromkeys(COMPARED_FIELDS, 0.0)
    matched = 0
    for row in published:
        queue = table.get(row['stamp_ns'])
        if not queue:
            row['recorded'] = None
            continue
        other = queue.popleft()
        row['recorded'] = other
        matched += 1
        for name in COMPARED_FIELDS:
            diffs[name] = max(diffs[name], abs(row[name] - other[name]))
    result = {'recorded': len(recorded), 'replayed': len(published), 'matched': matched,
              'unmatched_recorded': len(recorded) - matched,
              'unmatched_replayed': len(published) - matched}
    result.update({f'max_abs_diff_{name}': (diffs[name] if matched else None)
                   for name in COMPARED_FIELDS})
    return result


def truth_statistics(rows: Sequence[Dict[str, Any]]) -> Optional[Dict[str, Any]]:
    """
    Return the error statistics of estimates against their truth (``None`` without truth).

    ``rows`` have ``mean_k``, ``std_k``, ``credible_low_k``, ``credible_high_k`` and
    ``true_temperature_k`` (``None``: no truth for it). Coverage is the fraction of estimates
    whose credible interval holds the truth.
    """
    rows = [r for r in rows if r.get('true_temperature_k') is not None]
    if not rows:
        return None
    err = np.array([r['mean_k'] - r['true_temperature_k'] for r in rows])
    std = np.array([r['std_k'] for r in rows])
    inside = [r['credible_low_k'] <= r['true_temperature_k'] <= r['credible_high_k']
              for r in rows]
    z = err / np.where(std > 0, std, np.nan)
    return {'estimates': len(rows), 'mean_error_k': float(err.mean()),
            'rms_error_k': float(np.sqrt(np.mean(err ** 2))),
            'max_abs_error_k': float(np.max(np.abs(err))),
            'coverage': float(np.mean(inside)),
            'rms_z': float(np.sqrt(np.nanmean(z ** 2))) if np.isfinite(z).any() else None}


def recorded_with_truth(recording: Recording) -> List[Dict[str, Any]]:
    """Return the recorded estimates, each with the truth of the batch it ends."""
    table: Dict[int, Deque[Optional[float]]] = collections.defaultdict(collections.deque)
    for batch, truth in zip(recording.counts, recording.batch_truth()):
        table[_lab_ns(batch['lab_time_end_s'])].append(truth)
    out = []
    for row in recording.estimates:
        queue = table.get(row['stamp_ns'])
        out.append({**row, 'true_temperature_k': queue.popleft() if queue else None})
    return out


# ============================================================================ CSV
def _cell(value: Any) -> Any:
    if isinstance(value, (dict, list, tuple)):
        return json.dumps(value)
    if isinstance(value, float):
        return repr(value)
    return '' if value is None else value


def write_csv(path: Path, rows: Sequence[Dict[str, Any]],
              columns: Optional[Sequence[str]] = None) -> None:
    """Write ``rows`` (dicts) as CSV with a header line (floats in full precision)."""
    if columns is None:
        columns = []
        for row in rows:
            columns.extend(k for k in row if k not in columns)
    with open(path, 'w', newline='', encoding='utf-8') as fh:
        writer = csv.writer(fh)
        writer.writerow(columns)
        for row in rows:
            writer.writerow([_cell(row.get(name)) for name in columns])


def _counts_rows(recording: Recording) -> List[Dict[str, Any]]:
    rows = []
    for batch in recording.counts:
        shots = batch['shots']
        rows.append({'log_time_ns': batch['log_time_ns'],
                     'stamp_ns': batch['header']['stamp_ns'],
                     'frame_id': batch['header']['frame_id'],
                     'backend_instance_id': batch['backend_instance_id'],
                     'batch_seq': batch['batch_seq'], 'shots': shots,
                     'total_photons': batch['total_photons'],
                     'mean_photons_per_shot': batch['total_photons'] / shots if shots else None,
                     'lab_time_start_s': batch['lab_time_start_s'],
                     'lab_time_end_s': batch['lab_time_end_s'],
                     'content_hash': batch['program']['content_hash'],
                     'program_id': batch['program']['program_id'],
                     'count_histogram': batch['count_histogram']})
    return rows


def export(recording: Recording, out: Path) -> Dict[str, int]:
    """Write the CSV files of :data:`EXPORT_FILES` into ``out``; return rows per file."""
    tables = {
        'estimates.csv': [{**r, 'lab_time_s': r['stamp_ns'] / _NS} for r in
                          recorded_with_truth(recording)],
        'fisher.csv': [{**r, 'lab_time_s': r['stamp_ns'] / _NS} for r in recording.fisher],
        'programs.csv': recording.programs,
        'programs_used.csv': recording.programs_used(),
        'program_status.csv': recording.status,
        'truth.csv': [{**r, 'lab_time_s': r['stamp_ns'] / _NS} for r in recording.truth],
        'counts.csv': _counts_rows(recording),
        'temperature.csv': recording.temperature,
        'diagnostics.csv': recording.diagnostics,
    }
    out.mkdir(parents=True, exist_ok=True)
    for name, rows in tables.items():
        write_csv(out / name, rows)
    return {name: len(rows) for name, rows in tables.items()}


# ============================================================================ summary
def _median(values: Sequence[float]) -> Optional[float]:
    values = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.median(values)) if values else None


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


def _gain_at_truth(recording: Recording, row: Dict[str, Any]) -> Optional[float]:
    from nv_core.inference.diagnostics import fisher_diagnostics

    truths = [t for batch, t in zip(recording.counts, recording.batch_truth())
              if t is not None and batch['program']['content_hash'] == row['content_hash']]
    raw = next(b['raw'] for b in recording.counts
               if b['program']['content_hash'] == row['content_hash'])
    try:
        program = photon_counts_from_msg(raw).program
        if not truths:
            return None
        return float(fisher_diagnostics(program, float(np.median(truths))).gain_over_ramsey)
    except NVCoreError:
        return None


def summarise(recording: Recording, fisher: List[Dict[str, Any]],
              estimates: List[Dict[str, Any]]) -> Dict[str, Any]:
    """
    Return the figures of ``summary.md``.

    ``estimates``: the estimates with their truth (:func:`recorded_with_truth`); ``fisher``:
    the Fisher diagnostics. eta_T, efficiency and gain: the median over the Fisher
    diagnostics (and the last value); coverage: :func:`truth_statistics`.
    """
    summary: Dict[str, Any] = {
        'estimates': len(estimates), 'fisher_diagnostics': len(fisher),
        'batches': len(recording.counts),
        'eta_t_k_sqrt_hz_median': _median([r['eta_t_k_sqrt_hz'] for r in fisher]),
        'eta_t_k_sqrt_hz_last': fisher[-1]['eta_t_k_sqrt_hz'] if fisher else None,
        'efficiency_median': _median([r['efficiency'] for r in fisher]),
        'efficiency_last': fisher[-1]['efficiency'] if fisher else None,
        'truth': truth_statistics(estimates),
    }
    by_hash: Dict[str, List[Dict[str, Any]]] = collections.defaultdict(list)
    for row in fisher:
        by_hash[row['content_hash']].append(row)
    cache: Dict[Any, Optional[float]] = {}
    programs = []
    for row in recording.programs_used():
        rows = by_hash.get(row['content_hash'], [])
        programs.append({
            'program_id': row['program_id'], 'protocol': row['protocol'],
            'depth': row['depth'], 'tau_s': row['tau_s'], 'batches': row['batches'],
            'content_hash': row['content_hash'],
            'eta_t_k_sqrt_hz_median': _median([r['eta_t_k_sqrt_hz'] for r in rows]),
            'gain_over_ramsey_median': _median([r['gain_over_ramsey'] for r in rows]),
            'gain_over_ramsey_at_truth': _gain_at_truth(recording, row),
            'model_gain_rate_over_ramsey': _model_gain(row, cache)})
    summary['programs'] = programs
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
             '', '## Programs', '',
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
def _figures(recording: Recording, estimates: List[Dict[str, Any]],
             fisher: List[Dict[str, Any]], out: Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    changes = recording.program_changes()

    def mark_changes(ax):
        for change in changes[1:]:
            ax.axvline(change['lab_time_s'], color='0.6', lw=0.6, ls=':')

    t = np.array([r['stamp_ns'] / _NS for r in estimates])
    fig, ax = plt.subplots(figsize=(8, 4.5))
    if estimates:
        ax.fill_between(t, [r['credible_low_k'] for r in estimates],
                        [r['credible_high_k'] for r in estimates], color='C0', alpha=0.3,
                        step='post', label='credible interval')
        ax.plot(t, [r['mean_k'] for r in estimates], color='C0', lw=1, label='estimate')
    if recording.truth:
        ax.plot([r['stamp_ns'] / _NS for r in recording.truth],
                [r['temperature_k'] for r in recording.truth], color='k', lw=1, ls='--',
                label='truth')
    mark_changes(ax)
    ax.set(xlabel='lab time [s]', ylabel='temperature [K]',
           title='Estimate with its credible interval against the truth')
    ax.legend(loc='best')
    fig.tight_layout()
    fig.savefig(out / 'estimate.png', dpi=100)
    plt.close(fig)

    tf = np.array([r['stamp_ns'] / _NS for r in fisher])
    fig, ax = plt.subplots(figsize=(8, 4.5))
    if fisher:
        ax.semilogy(tf, np.sqrt([r['posterior_variance_k2'] for r in fisher]),
                    label='posterior sd')
        ax.semilogy(tf, np.sqrt([r['cramer_rao_variance_k2'] for r in fisher]), ls='--',
                    label='Cramér-Rao bound')
    mark_changes(ax)
    ax.set(xlabel='lab time [s]', ylabel='width [K]',
           title='Posterior width against the Cramér-Rao bound')
    ax.legend(loc='best')
    fig.tight_layout()
    fig.savefig(out / 'width_vs_cramer_rao.png', dpi=100)
    plt.close(fig)

    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    if fisher:
        ax1.semilogy(tf, [r['info_per_second_k2_s'] for r in fisher], color='C2')
        ax2.semilogy(tf, [r['eta_t_k_sqrt_hz'] for r in fisher], color='C3')
    for ax in (ax1, ax2):
        mark_changes(ax)
    ax1.set(ylabel='Fisher rate [1/(K^2 s)]', title='Fisher-information rate and eta_T')
    ax2.set(xlabel='lab time [s]', ylabel='eta_T [K/sqrt(Hz)]')
    fig.tight_layout()
    fig.savefig(out / 'fisher_rate.png', dpi=100)
    plt.close(fig)

    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 5))
    if changes:
        end = recording.counts[-1]['lab_time_end_s']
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
    rec = Recording(bag, args.quiet)
    duration = ((rec.last_log_ns - rec.first_log_ns) / _NS
                if rec.first_log_ns is not None else 0.0)
    info = {
        'path': str(bag.path), 'files': [str(f) for f in bag.files],
        'messages': sum(e['count'] for e in rec.topics.values()),
        'duration_s': duration, 'start_time_ns': rec.first_log_ns,
        'end_time_ns': rec.last_log_ns, 'namespace': rec.namespace,
        'topics': {name: rec.topics[name] for name in sorted(rec.topics)},
        'batches': len(rec.counts),
        'lab_time_s': ([rec.counts[0]['lab_time_start_s'], rec.counts[-1]['lab_time_end_s']]
                       if rec.counts else None),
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
    build_filter(settings)                     # check the settings before reading
    rec = Recording(bag, args.quiet)
    replay = Replay(rec, settings)
    published = replay.published()
    comparison = compare_with_recorded(published, rec.estimates)
    result = {
        'path': str(bag.path), 'settings': settings, 'sources': sources,
        'batches': len(rec.counts), 'batches_used': len(replay.rows),
        'rejected': replay.rejected, 'gaps': replay.gaps, 'lost_batches': replay.lost_batches,
        'backend_restarts': replay.restarts, 'widened': replay.widened,
        'estimates': len(published),
        'final': ({name: published[-1][name] for name in
                   ('mean_k', 'std_k', 'credible_low_k', 'credible_high_k', 'shots_used')}
                  if published else None),
        'comparison': comparison,
        'truth': truth_statistics(published),
        'recorded_truth': truth_statistics(recorded_with_truth(rec)),
    }
    if args.out:
        rows = []
        for row in replay.rows:
            other = row.get('recorded') or {}
            rows.append({**{k: v for k, v in row.items() if k != 'recorded'},
                         'recorded_mean_k': other.get('mean_k'),
                         'recorded_std_k': other.get('std_k')})
        out = Path(args.out)
        if out.parent and not out.parent.is_dir():
            raise ReplayError(f'--out: no such directory {str(out.parent)!r}')
        write_csv(out, rows)
    json.dump(result, sys.stdout, indent=1)
    sys.stdout.write('\n')
    return 0


def _export(args) -> int:
    bag = Bag(args.bag)
    rec = Recording(bag, args.quiet)
    out = _out_dir(args.out)
    rows = export(rec, out)
    json.dump({'out': str(out), 'rows': rows}, sys.stdout, indent=1)
    sys.stdout.write('\n')
    return 0


def _report(args) -> int:
    bag = Bag(args.bag)
    rec = Recording(bag, args.quiet)
    out = _out_dir(args.out)
    estimates = recorded_with_truth(rec)
    fisher, source = rec.fisher, 'recorded'
    if not estimates or not fisher:
        settings, _ = resolve_settings(bag.run, {})
        replay = Replay(rec, settings, fisher=True)
        if not estimates:
            estimates = replay.published()
        if not fisher:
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
    from nv_estimator import bag as bag_module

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
    common.add_argument('--quiet', action='store_true', help='no progress bar')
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
